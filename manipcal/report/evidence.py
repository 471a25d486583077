"""Evidence plots: for every named cause, the data it explains against its driver.

For a finding (``compliance@2``, ``transmission@5``, ``backlash@3``, ``ripple@4``, ``thermal@4``,
``joint_offset@3``) the selected model is evaluated with the effect's blocks set to zero and the rest held:

    e_k = p_meas_k - p_without_k            (what the model without the effect leaves, pose k)

A joint effect changes joint j's angle by ``dq_j = A_k x_e`` (``Effect.joint_map``): that is the
**fitted** value drawn as a curve. The **point** of pose k is the joint-angle change that best
explains e_k on its own, the least squares of the 3-row problem ``d_k dq ~ e_k`` with d_k = dp/dq_j
(the position Jacobian of joint j, analytic: the column of an offset of joint j): ``point_k = d_k . e_k / |d_k|^2``.
Were the model exact, ``point_k - fitted_k`` would be the tracker noise along d_k divided by the
lever arm |d_k|: ``noise_per_m = 1 / |d_k|`` is written beside it. Thermal growth (a frame effect)
is shown as the growth of its link [m] along the growth direction w_k (the unit displacement of
the tip for k = 1 / K at T0 + 1 K): ``point_k = w_k . e_k``, ``fitted_k = w_k . (p_sel - p_without)``.

Drivers: the URDF gravity torque of the joint (compliance) [N m], the joint angle (transmission,
ripple, joint offset: a flat line) [deg], the approach direction -1 / +1 (backlash), the
temperature [deg C] (thermal).
Every PNG has a CSV beside it with the plotted data (``row, split, driver, point, fitted,
fitted_sd, noise_per_m``; ``split`` is ``train``, ``held out`` or ``outlier``, the latter not
drawn), so a test can check that the points lie on the curve.

An error frame (the ``geometry`` finding of joint j, :func:`frame_evidence_data`) is shown as
signed components in the tracker frame: per pose and axis, what the model without the frame's
components leaves against the displacement the fitted frame makes (the diagonal), and both against
the joints 1..j that move the frame (a constant error in the frame turns with them). The geometry
as a whole (joint offsets and error frames, :func:`geometry_evidence_data`) has one plot too: at
each pose, what the model without it leaves along the displacement it makes, against that
displacement. A learned residual model (:func:`write_learned_evidence`) is shown as its
prediction against what the physical model leaves, per axis of the base frame.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..effects import ErrorFrames, JointOffset
from ..effects.effect import PoseSet, effect_class, effect_trait, is_prismatic, registered_effects
from .figlayout import EDGE, Margins, grid, set_title, suptitle_top, top_margin, wrap
from ..io.files import save_png, write_csv_atomic

log = logging.getLogger(__name__)

def has_evidence_plot(effect: str) -> bool:
    """Whether a finding of ``effect`` gets an evidence plot: an arm's effect with a driver
    (``Effect.driver``: gravity torque, angle, direction, temperature) to draw it against."""
    cls = registered_effects("arm").get(effect)
    return cls is not None and bool(cls.driver)


def _matching(model, effect: str, joint: int | None) -> list[int]:
    """Indices of ``model.effects`` that make up finding (effect, joint): every part of it
    (``compliance@2`` and ``compliance@2+mass`` both are joint 2's compliance)."""
    return [i for i, e in enumerate(model.effects) if e.name == effect and e.joint == joint]


class SelectedFit:
    """The selected model's predicted points and Jacobian at its fit on every pose, each computed
    once (when first asked for) and shared by the evidence plots that need them.

    Parameters
    ----------
    model, x : ArmModel, ndarray (P,)
    poses : PoseSet
    """

    def __init__(self, model, x: np.ndarray, poses: PoseSet):
        self.model, self.x, self.poses = model, x, poses
        self._p = self._J = None

    @property
    def p(self) -> np.ndarray:
        """Predicted points, shape (N, 3) [m]."""
        if self._p is None:
            self._p = self.model.evaluate(self.x, self.poses, jacobian=False)[0]
        return self._p

    @property
    def J(self) -> np.ndarray:
        """d p / d x, shape (N, 3, P) [m per unit parameter]."""
        if self._J is None:
            self._J = self.model.evaluate(self.x, self.poses)[1]
        return self._J

    def computed(self) -> "SelectedFit":
        """Both computed now (before forking the processes that share them)."""
        self.p, self.J   # noqa: B018  (the properties compute and keep them)
        return self


def _with_and_without(model, x: np.ndarray, poses: PoseSet, idx: list, params=None,
                      fit: SelectedFit | None = None):
    """Predicted points (N, 3) [m] of the fitted model (``fit.p``) and with effects ``idx`` (and
    parameters ``params``, indices into x) set to zero, the rest held, and that parameter vector (P,)."""
    x0 = np.array(x, dtype=float)
    for i in idx:
        x0[model.effect_slices()[i]] = 0.0
    if params is not None:
        x0[np.asarray(params, dtype=int)] = 0.0
    p_sel = (fit or SelectedFit(model, x, poses)).p
    p_wo, _ = model.evaluate(x0, poses, jacobian=False)
    return p_sel, p_wo, x0


def _joint_column(model, x: np.ndarray, poses: PoseSet, joint: int, fit: SelectedFit | None = None) -> np.ndarray:
    """d p / d q_j (N, 3) at the fitted model's configuration [m per rad or per m]: the analytic
    Jacobian column of an offset of joint j (the model's own, or one added at zero)."""
    for e, sl in zip(model.effects, model.effect_slices()):
        if isinstance(e, JointOffset) and e.joint == joint:
            return (fit or SelectedFit(model, x, poses)).J[:, :, sl.start]
    probe = model.with_effects(list(model.effects) + [JointOffset(joint)])
    return probe.evaluate(np.append(x, 0.0), poses)[1][:, :, -1]


def evidence_data(finding: dict, model, x: np.ndarray, std: np.ndarray | None, robot, poses: PoseSet,
                  p_meas: np.ndarray, fit: SelectedFit | None = None) -> dict | None:
    """The points and fitted curve of one finding's evidence plot.

    Parameters
    ----------
    finding : dict
        A ``report.json`` finding (``effect``, ``joint``).
    model : ArmModel
        The selected model, fitted at ``x`` (on the training poses of the report).
    x : ndarray, shape (P,)
    std : ndarray, shape (P,), optional
        Parameter standard deviations (``Calibration.std``; 0 where not identifiable); the band
        ``fitted_sd`` ignores their correlations (exact for one-parameter effects).
    robot : Robot
    poses : PoseSet
        All poses.
    p_meas : ndarray, shape (N, 3) [m]
    fit : SelectedFit, optional
        ``model`` at ``x`` on ``poses``, shared with other plots (computed here when not given).

    Returns
    -------
    dict or None
        ``driver``, ``point``, ``fitted``, ``fitted_sd``, ``noise_per_m`` (arrays, shape (N,)),
        ``driver_label``, ``quantity_label``, ``unit`` (``"rad"`` or ``"m"``); None when the effect
        has no evidence plot or is not in the model.
    """
    effect, joint = finding["effect"], finding.get("joint")
    if not has_evidence_plot(effect):
        return None
    driven_by = effect_class(effect).driver
    idx = _matching(model, effect, joint)
    if not idx:
        return None
    slices = model.effect_slices()
    p_sel, p_wo, x0 = _with_and_without(model, x, poses, idx, fit=fit)
    e = p_meas - p_wo
    std = np.zeros(len(x)) if std is None else np.asarray(std, dtype=float)
    if driven_by == "temperature":
        return _thermal_evidence(model, x0, std, idx, poses, e, p_sel - p_wo, joint)
    j = joint - 1
    dq = np.zeros(poses.n)
    var = np.zeros(poses.n)
    for i in idx:
        A = model.effects[i].joint_map(robot, poses)[:, j, :]
        dq += A @ x[slices[i]]
        var += (A ** 2) @ (std[slices[i]] ** 2)
    d = _joint_column(model, x, poses, joint, fit)
    lever = np.linalg.norm(d, axis=1)
    point = np.sum(d * e, axis=1) / np.maximum(lever ** 2, 1e-300)
    prismatic = is_prismatic(robot, joint)
    driver, dl = _joint_driver(robot, poses, joint, driven_by)
    # the mass part of a compliance makes the sag more than a function of the URDF torque
    curve = not any(getattr(model.effects[i], "part", "torque") != "torque" for i in idx)
    return {"driver": driver, "point": point, "fitted": dq, "fitted_sd": np.sqrt(var), "curve": curve,
            "noise_per_m": 1.0 / np.maximum(lever, 1e-300), "unit": "m" if prismatic else "rad",
            "driver_label": dl, "quantity_label": f"joint {joint} {'position' if prismatic else 'angle'} correction"}


def _thermal_evidence(model, x0: np.ndarray, std: np.ndarray, idx: list, poses: PoseSet, e: np.ndarray,
                      explained: np.ndarray, joint: int) -> dict:
    """:func:`evidence_data` of a thermal effect: the errors along the link's growth direction
    against the temperature.

    The growth direction is that of +1 K from the reference temperature, for k = 1 / K.

    Parameters
    ----------
    model : ArmModel
    x0 : ndarray, shape (P,)
        The parameters without the effect.
    std : ndarray, shape (P,)
        Parameter standard deviations.
    idx : list of int
        The effect's entries in ``model.effects`` (the first gives the reference temperature).
    poses : PoseSet
    e : ndarray, shape (N, 3) [m]
        Measured minus the model without the effect.
    explained : ndarray, shape (N, 3) [m]
        The fitted effect's displacement (with minus without).
    joint : int
        The effect's link (from 1), named in the label.

    Returns
    -------
    dict
        As :func:`evidence_data` (unit ``"m"``).
    """
    slices = model.effect_slices()
    e_th = model.effects[idx[0]]
    t0 = e_th.t0_c or 0.0
    unit_pose = PoseSet(q=poses.q, station=poses.station, temp_c=np.full(poses.n, t0 + 1.0),
                        direction=poses.direction)
    xk = x0.copy()
    xk[slices[idx[0]]] = 1.0
    g = model.evaluate(xk, unit_pose, jacobian=False)[0] - model.evaluate(x0, unit_pose, jacobian=False)[0]
    length = np.linalg.norm(g, axis=1)
    w = g / np.maximum(length, 1e-300)[:, None]
    point = np.sum(w * e, axis=1)
    fitted = np.sum(w * explained, axis=1)
    dT = poses.temp_c - t0
    k_sd = float(np.sqrt(sum(float(np.sum(std[slices[i]] ** 2)) for i in idx)))
    return {"driver": np.asarray(poses.temp_c, dtype=float), "point": point, "fitted": fitted, "curve": True,
            "fitted_sd": np.abs(length * dT) * k_sd, "noise_per_m": np.ones(poses.n), "unit": "m",
            "driver_label": "temperature [deg C]",
            "quantity_label": f"link {joint} growth along its direction"}


def _joint_driver(robot, poses: PoseSet, joint: int, driven_by: str) -> tuple[np.ndarray, str]:
    """The x axis of a joint effect's evidence plot and its label.

    Returns
    -------
    driver : ndarray, shape (N,)
        The URDF gravity torque [N m] (force [N] of a prismatic joint), the approach direction
        (-1/0/1), or the joint's value [deg; mm prismatic].
    label : str
    """
    j = joint - 1
    prismatic = is_prismatic(robot, joint)
    if driven_by == "gravity torque":
        from ..arm.coverage import urdf_gravity_torques

        return (urdf_gravity_torques(robot, poses.q)[:, j],
                f"joint {joint} URDF gravity {'force [N]' if prismatic else 'torque [N m]'}")
    if driven_by == "direction":
        return np.asarray(poses.direction[:, j], dtype=float), f"joint {joint} approach direction"
    return (poses.q[:, j] * 1e3 if prismatic else np.degrees(poses.q[:, j]),
            f"joint {joint} {'position [mm]' if prismatic else 'angle [deg]'}")


def _plot(plt, ev: dict, split: np.ndarray, title: str, backlash: bool, ax=None, legend: bool = True):
    """The figure of one evidence plot (points by split, fitted curve and band), or that plot
    drawn into ``ax`` (then the figure is ``ax``'s, laid out by its owner).

    A figure of its own has a fixed layout (:mod:`manipcal.report.figlayout`): 4.9 x 3.0 in axes, the
    title wrapped to them, the margins measured from the tick labels, one draw when saved."""
    scale, unit = (1e3, "mrad") if ev["unit"] == "rad" else (1e3, "mm")
    layout = None
    if ax is None:
        fig, axes, layout = grid(plt, 1, 1, 4.9, 3.0, Margins(right=0.3, bottom=0.6))
        ax = axes[0, 0]
    else:
        fig = ax.figure
    drv, pt, fit, sd = ev["driver"], ev["point"] * scale, ev["fitted"] * scale, ev["fitted_sd"] * scale
    shown = split != "outlier"
    rng = np.random.default_rng(0)
    for name, colour, marker in (("train", "tab:blue", "."), ("held out", "tab:orange", "x")):
        m = split == name
        if not m.any():
            continue
        xs = drv[m] + (rng.uniform(-0.15, 0.15, m.sum()) if backlash else 0.0)
        ax.plot(xs, pt[m], marker, color=colour, ms=4 if marker == "." else 4, alpha=0.6, ls="none",
                label=f"{name} poses ({m.sum()})")
    if backlash:
        for s in (-1.0, 1.0):
            m = shown & (drv == s)
            if m.any():
                f, b = float(np.mean(fit[m])), float(np.mean(sd[m]))
                ax.plot([s - 0.3, s + 0.3], [f, f], "k-", lw=2, label="fitted" if s < 0 else None)
                ax.fill_between([s - 0.3, s + 0.3], f - 2 * b, f + 2 * b, color="k", alpha=0.15,
                                label="+-2 sd" if s < 0 else None)
        ax.set_xticks([-1, 1])
        ax.set_xticklabels(["-1", "+1"])
        ax.set_xlim(-2, 2)
    else:
        o = np.argsort(drv[shown])
        xs, f, b = drv[shown][o], fit[shown][o], sd[shown][o]
        if ev["curve"]:
            ax.plot(xs, f, "k-", lw=1.5, label="fitted effect")
        else:
            ax.plot(xs, f, "k_", ms=5, label="fitted effect (per pose)")
        if np.any(b > 0):
            ax.fill_between(xs, f - 2 * b, f + 2 * b, color="k", alpha=0.15, lw=0, label="+-2 sd")
    # the y range from the fitted curve and the bulk of the points (a pose near the joint's axis
    # has a long lever-arm division and would set the scale alone)
    if shown.any():
        lo, hi = np.percentile(pt[shown], [1, 99])
        lo, hi = min(lo, fit[shown].min()), max(hi, fit[shown].max())
        pad = 0.1 * (hi - lo) or 1e-6
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(ev["driver_label"])
    ax.set_ylabel(f"{ev['quantity_label']} [{unit}]")
    if legend:
        ax.legend(fontsize=7)
    if layout is None:
        ax.set_title(title, fontsize=9)
    else:
        raised = set_title(ax, wrap(title, layout.axes_w + 0.5, 9), 9, layout.axes_h)
        bottom, left = layout.place_labels(axes)
        layout.set_margins(left=left[0, 0] + EDGE, bottom=bottom[0, 0] + EDGE, top=top_margin(ax, 9, raised=raised))
    return fig


_COLUMNS = ["row", "split", "driver", "point", "fitted", "fitted_sd", "noise_per_m"]


def pose_splits(n: int, test, outlier_rows, rows) -> np.ndarray:
    """``train`` / ``held out`` / ``outlier`` of every pose, shape (n,).

    Parameters
    ----------
    n : int
        Number of poses.
    test : array_like of int
        Indices of the held-out poses.
    outlier_rows : iterable of int
        File rows of the poses flagged as outliers (an outlier is one whatever its split).
    rows : array_like of int, shape (n,)
        The file row of every pose.
    """
    split = np.full(n, "train", dtype=object)
    split[np.asarray(test, dtype=int)] = "held out"
    split[np.isin(np.asarray(rows), list(outlier_rows))] = "outlier"
    return split


def _pyplot_and_splits(poses: PoseSet, test, outlier_rows, rows):
    """``matplotlib.pyplot`` (Agg) and the split of every pose (:func:`pose_splits`)."""
    from ..viz.scene import import_pyplot

    return import_pyplot(), pose_splits(poses.n, test, outlier_rows, rows)


def _write_csv(path: Path, ev: dict, split: np.ndarray, rows) -> None:
    """The plotted data of an evidence plot (:data:`_COLUMNS`), atomically."""
    write_csv_atomic(path, _COLUMNS, [[int(rows[k]), split[k]] + [repr(float(ev[c][k])) for c in _COLUMNS[2:]]
                                      for k in range(len(split))])


def _frame_params(model, frame: int | None) -> list[int]:
    """Indices into x of the geometric parameters: of error frame ``frame`` (the frame after
    joint ``frame``), or every error-frame component and joint offset (``frame=None``)."""
    out = []
    for e, sl in zip(model.effects, model.effect_slices()):
        if isinstance(e, ErrorFrames):
            out += [sl.start + k for k, (j, _) in enumerate(e.components) if frame is None or j == frame]
        elif isinstance(e, JointOffset) and frame is None:
            out += list(range(sl.start, sl.stop))
    return out


def geometry_evidence_data(model, x: np.ndarray, poses: PoseSet, p_meas: np.ndarray, frame: int | None = None,
                           std: np.ndarray | None = None, fit: SelectedFit | None = None) -> dict | None:
    """The evidence of the geometry as a whole (joint offsets and error frames), or of one error frame.

    Per pose, c_k = p_sel - p_without (the displacement the geometric parameters make at the fit,
    the rest held) and e_k = p_meas - p_without: ``fitted`` = |c_k|, ``point`` = the part of e_k
    along u_k = c_k / |c_k|, both [m] (the points follow the fitted values when the geometry
    explains what its absence leaves).

    Parameters
    ----------
    model, x : ArmModel, ndarray (P,)
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
    frame : int, optional
        The error frame after joint ``frame`` alone (its components of the ``geometry`` effect).
    std : ndarray, shape (P,), optional
        Parameter standard deviations: ``fitted_sd`` is then the sd of u_k . c_k through the
        position Jacobian, their correlations ignored (0 without).
    fit : SelectedFit, optional
        As :func:`evidence_data`.

    Returns
    -------
    dict or None
        As :func:`evidence_data` with ``driver`` = ``fitted``; None without those parameters.
    """
    params = _frame_params(model, frame)
    if not params:
        return None
    fit = fit or SelectedFit(model, x, poses)
    p_sel, p_wo, _ = _with_and_without(model, x, poses, [], params, fit)
    c = p_sel - p_wo
    size = np.linalg.norm(c, axis=1)
    u = c / np.maximum(size, 1e-300)[:, None]
    sd = np.zeros(poses.n)
    if std is not None and np.any(np.asarray(std)[params] > 0):
        J = fit.J[:, :, params]          # (N, 3, m) [m per unit parameter]
        sd = np.sqrt(np.einsum("nc,ncm->nm", u, J) ** 2 @ (np.asarray(std)[params] ** 2))
    what = "geometry" if frame is None else f"frame {frame}"
    return {"driver": size, "point": np.sum(u * (p_meas - p_wo), axis=1), "fitted": size,
            "fitted_sd": sd, "noise_per_m": np.ones(poses.n), "unit": "m", "curve": True,
            "driver_label": f"displacement the fitted {what} makes at the point [mm]",
            "quantity_label": "what the model without it leaves, along it"}


def write_geometry_evidence(out: Path, model, x, poses: PoseSet, p_meas: np.ndarray, test, outlier_rows,
                            rows, fit: SelectedFit | None = None) -> dict | None:
    """Write ``evidence_geometry.png`` and ``.csv`` (:func:`geometry_evidence_data`; ``fit`` as there).

    Returns
    -------
    dict or None
        ``{"plot", "csv", "correlation"}`` (file names in ``out``); None without geometry.
    """
    ev = geometry_evidence_data(model, x, poses, p_meas, fit=fit)
    if ev is None:
        return None
    plt, split = _pyplot_and_splits(poses, test, outlier_rows, rows)
    ok = split != "outlier"
    r = float(np.corrcoef(ev["point"][ok], ev["fitted"][ok])[0, 1]) if ok.sum() > 2 else float("nan")
    ev_mm = dict(ev, driver=ev["driver"] * 1e3)
    fig = _plot(plt, ev_mm, split, f"geometry (joint offsets and error frames) as a whole (correlation {r:.3f})", False)
    save_png(fig, out / "evidence_geometry.png")
    _write_csv(out / "evidence_geometry.csv", ev, split, rows)
    return {"plot": "evidence_geometry.png", "csv": "evidence_geometry.csv",
            "correlation": None if np.isnan(r) else r}


def evidence_plot_groups(findings: list[dict]) -> list[list[dict]]:
    """The findings in groups that share one evidence plot (the parts of one effect at one joint,
    ``compliance@2`` and ``compliance@2+mass``), in the order of each group's first finding."""
    groups: dict[str, list[dict]] = {}
    for f in findings:
        groups.setdefault(_stem(f), []).append(f)
    return list(groups.values())


def _stem(f: dict) -> str:
    return f"evidence_{f['effect']}_{f['joint']}" if f.get("joint") is not None else f"evidence_{f['effect']}"


def write_evidence_plot(out: Path, group: list[dict], model, x, std, robot, poses: PoseSet, p_meas: np.ndarray,
                        test: np.ndarray, outlier_rows, rows, fit: SelectedFit | None = None) -> dict | None:
    """Write the evidence plot (``evidence_<effect>_<joint>.png`` and ``.csv``) of one group of
    :func:`evidence_plot_groups`; the arguments as :func:`write_evidence_plots`, ``fit`` as
    :func:`evidence_data`.

    Returns
    -------
    dict or None
        The keys its findings get (``evidence_plot``, ``evidence_csv``, ``evidence_driver``,
        ``evidence_quantity``, ``evidence_correlation``, ``evidence_stat``); None when no plot was
        written (an effect without a driver or not in the model, every pose a flagged outlier).
        The findings are not changed.
    """
    plt, split = _pyplot_and_splits(poses, test, outlier_rows, rows)
    for f in group:
        stem = _stem(f)
        ev = evidence_data(f, model, x, std, robot, poses, p_meas, fit)
        if ev is None:
            continue
        ok = split != "outlier"
        if not ok.any():         # nothing to plot, and no spread (np.ptp) of nothing to take
            log.info(f"evidence plot {stem}.png not written: every pose is a flagged outlier")
            continue
        scale, unit = 1e3, "mrad" if ev["unit"] == "rad" else "mm"
        if np.ptp(ev["fitted"][ok]) <= 1e-9 * np.max(np.abs(ev["fitted"][ok])):
            # a constant (a joint offset): no correlation; the points' mean weighted by the lever
            # arm squared (the least-squares estimate of a constant from them) against the value
            r, pts, npm = np.nan, ev["point"][ok], ev["noise_per_m"][ok]
            w = 1.0 / npm ** 2
            mean = float(np.sum(w * pts) / np.sum(w))
            se = float(np.sqrt(np.mean(((pts - mean) / npm) ** 2) / np.sum(w)))
            stat = (f"points' lever-weighted mean {mean * scale:.4g} +- {se * scale:.2g} {unit}, "
                    f"fitted {ev['fitted'][ok][0] * scale:.4g} {unit}")
        else:
            r = np.corrcoef(ev["point"][ok], ev["fitted"][ok])[0, 1] if ok.sum() > 2 else np.nan
            stat = f"correlation {r:.3f}"
        title = f"{f['effect']} at joint {f['joint']}: the model without it, projected on it ({stat})"
        fig = _plot(plt, ev, split, title, effect_trait(f["effect"], "driver") == "direction")
        save_png(fig, out / f"{stem}.png")
        _write_csv(out / f"{stem}.csv", ev, split, rows)
        log.info(f"evidence plot {stem}.png (points against the fitted effect: {stat})")
        return dict(evidence_plot=f"{stem}.png", evidence_csv=f"{stem}.csv", evidence_driver=ev["driver_label"],
                    evidence_quantity=f"{ev['quantity_label']} [{ev['unit']}]",
                    evidence_correlation=None if np.isnan(r) else float(r), evidence_stat=stat)
    return None


def write_evidence_plots(out: Path, findings: list[dict], model, x, std, robot, poses: PoseSet,
                         p_meas: np.ndarray, test: np.ndarray, outlier_rows, rows) -> list[str]:
    """Write ``evidence_<effect>_<joint>.png`` and ``.csv`` for every finding of an effect with a driver
    (:func:`has_evidence_plot`).

    Parameters
    ----------
    out : Path
        Folder written to (atomically, file by file).
    findings : list of dict
        ``report.json`` findings; each physical one that gets a plot gets the keys
        ``evidence_plot`` and ``evidence_csv`` (file names in ``out``), ``evidence_driver`` and
        ``evidence_quantity`` (axis labels) in place; the parts of one effect share its plot.
    model, x : ArmModel, ndarray
        The selected model and its fit on the training poses.
    std : ndarray, optional
        Parameter standard deviations for the band.
    robot : Robot
    poses : PoseSet
        All poses; ``p_meas`` their measured points [m].
    test : ndarray of int
        Held-out poses (the others are training poses).
    outlier_rows, rows : sequence of int
        Input rows flagged as gross outliers, and the input row of every pose.

    Returns
    -------
    list of str
        PNG names written.
    """
    names, fit = [], SelectedFit(model, x, poses)
    for group in evidence_plot_groups(findings):
        keys = write_evidence_plot(out, group, model, x, std, robot, poses, p_meas, test, outlier_rows, rows,
                                   fit)
        if keys is not None:
            for f in group:
                f.update(keys)
            names.append(keys["evidence_plot"])
    return names


def frame_evidence_data(model, x: np.ndarray, poses: PoseSet, p_meas: np.ndarray, frame: int,
                        std: np.ndarray | None = None, fit: SelectedFit | None = None) -> dict | None:
    """The evidence of the error frame after joint ``frame``, as signed components in the tracker frame.

    Per pose and axis a of the tracker frame: ``point`` = e_ka, e_k = p_meas - p_without (what the
    model without this frame's components leaves, the rest held), and ``fitted`` = c_ka,
    c_k = p_sel - p_without (the displacement the fitted frame makes); their difference is the
    selected model's residual. A frame error is constant in the frame's own coordinates, so its
    displacement in the tracker frame turns with the joints that move the frame: the components
    are drawn against them.

    Parameters
    ----------
    model, x : ArmModel, ndarray (P,)
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
    frame : int
        Joint j of the frame after joint j.
    std : ndarray, shape (P,), optional
        Parameter standard deviations: ``fitted_sd`` is the sd of c_ka through the position
        Jacobian, their correlations ignored (0 without).
    fit : SelectedFit, optional
        As :func:`evidence_data`.

    Returns
    -------
    dict or None
        ``point``, ``fitted``, ``fitted_sd``, shape (N, 3) [m]; None when the model has no
        component of that frame.
    """
    params = _frame_params(model, frame)
    if not params:
        return None
    fit = fit or SelectedFit(model, x, poses)
    p_sel, p_wo, _ = _with_and_without(model, x, poses, [], params, fit)
    sd = np.zeros((poses.n, 3))
    if std is not None and np.any(np.asarray(std)[params] > 0):
        J = fit.J[:, :, params]          # (N, 3, m) [m per unit parameter]
        sd = np.sqrt(J ** 2 @ (np.asarray(std)[params] ** 2))
    return {"point": p_meas - p_wo, "fitted": p_sel - p_wo, "fitted_sd": sd}


_FRAME_COLUMNS = ["row", "split", "axis", "driver", "point", "fitted", "fitted_sd"]


def write_frame_evidence(out: Path, findings: list[dict], model, x, robot, poses: PoseSet, p_meas: np.ndarray,
                         test, outlier_rows, rows, std=None) -> list[str]:
    """``evidence_geometry_<j>.png`` and ``.csv`` per ``geometry`` finding (the error frame after joint j).

    From :func:`frame_evidence_data`: one panel of the points against the fitted values, the
    three tracker axes together (on the diagonal when the frame explains what its absence
    leaves), and one per joint i <= j, the joints that move the frame: the points against q_i,
    the fitted value of each pose a black dash (+-2 sd) beside them. The CSV holds ``row, split, axis``
    (x, y, z), ``driver`` (q_j [deg or mm]), ``point, fitted, fitted_sd`` [m] and ``q1..qj``
    [deg or mm]. Findings get the keys of :func:`write_evidence_plots`.

    Returns
    -------
    list of str
        PNG names written.
    """
    names, fit = [], SelectedFit(model, x, poses)
    for f in findings:
        keys = write_frame_evidence_plot(out, f, model, x, robot, poses, p_meas, test, outlier_rows, rows, std,
                                         fit)
        if keys is not None:
            f.update(keys)
            names.append(keys["evidence_plot"])
    return names


def write_frame_evidence_plot(out: Path, finding: dict, model, x, robot, poses: PoseSet, p_meas: np.ndarray,
                              test, outlier_rows, rows, std=None,
                              fit: SelectedFit | None = None) -> dict | None:
    """The plot of :func:`write_frame_evidence` of one ``geometry`` finding (the arguments as
    there, ``fit`` as :func:`evidence_data`).

    Returns
    -------
    dict or None
        The keys the finding gets (``evidence_plot`` ...), None when the model has no component
        of its frame. The finding is not changed.
    """
    plt, split = _pyplot_and_splits(poses, test, outlier_rows, rows)
    ok = split != "outlier"
    types = robot.joint_types()
    colours = ("tab:red", "tab:green", "tab:blue")
    j = int(finding["joint"])
    ev = frame_evidence_data(model, x, poses, p_meas, j, std, fit)
    if ev is None:
        return None
    stem = f"evidence_geometry_{j}"
    pt, fit = ev["point"] * 1e3, ev["fitted"] * 1e3
    r = (float(np.corrcoef(pt[ok].ravel(), fit[ok].ravel())[0, 1])
         if ok.sum() > 2 and np.std(fit[ok]) > 0 else float("nan"))
    qs = [poses.q[:, i] * 1e3 if types[i] == "prismatic" else np.degrees(poses.q[:, i]) for i in range(j)]
    qnames = [f"q{i + 1}_{'mm' if types[i] == 'prismatic' else 'deg'}" for i in range(j)]
    fig, axes, layout = grid(plt, 1, j + 1, 2.55, 2.4, Margins(right=0.3, bottom=0.6, wspace=0.15),
                             sharey=True)
    ax = axes[0, 0]
    for a, axis in enumerate("xyz"):
        for name, marker in (("train", "."), ("held out", "x")):
            m = split == name
            ax.plot(fit[m, a], pt[m, a], marker, color=colours[a], ms=3, alpha=0.5, ls="none",
                    label=f"{axis}, {name}")
    lim = [float(min(fit[ok].min(), pt[ok].min())), float(max(fit[ok].max(), pt[ok].max()))]
    ax.plot(lim, lim, "k-", lw=1, label="fitted")
    ax.set_xlabel("fitted displacement [mm]")
    ax.set_ylabel("what the model without it leaves [mm]")
    ax.legend(fontsize=6, ncol=2)
    # the fitted value of each pose (a black dash) and its +-2 sd (a bar), the three axes in
    # one artist each: a bar per pose as one line broken by NaNs (an errorbar call per axis
    # and joint made 800 path objects each)
    yf = fit[ok].T.ravel()
    bar = 2e3 * ev["fitted_sd"][ok].T.ravel()
    for i in range(j):
        ax = axes[0, i + 1]
        for a in range(3):
            ax.plot(qs[i][ok], pt[ok, a], ".", color=colours[a], ms=3, alpha=0.5, ls="none")
        xq = np.tile(qs[i][ok], 3)
        ax.plot(xq, yf, "k_", ms=3, alpha=0.6, ls="none")
        if np.any(bar > 0):
            nan = np.full_like(xq, np.nan)
            ax.plot(np.column_stack([xq, xq, nan]).ravel(), np.column_stack([yf - bar, yf + bar, nan]).ravel(),
                    "k-", lw=0.6, alpha=0.6)
        ax.set_xlabel(qnames[i].replace("_", " [") + "]")
    # the titles at one height (the panels share the y axis and its offset text)
    raised = max(set_title(ax, f"frame {j}: correlation {r:.3f}" if i == 0 else f"against joint {i}", 9,
                           layout.axes_h) for i, ax in enumerate(axes[0]))
    sup = wrap(f"error frame after joint {j}: what the model without it leaves, x y z of the tracker frame, "
               "against the fitted displacement and the joints that move the frame (black: fitted, +-2 sd)",
               layout.size[0] - 0.3, 9)
    bottom, left = layout.place_labels(axes)
    layout.set_margins(left=left[0, 0] + EDGE, bottom=bottom.max() + EDGE,
                       top=top_margin(axes[0, 0], 9, extra_lines=sup.count("\n") + 1, raised=raised))
    suptitle_top(fig, sup, 9)
    save_png(fig, out / f"{stem}.png")
    write_csv_atomic(out / f"{stem}.csv", _FRAME_COLUMNS + qnames,
                     [[int(rows[k]), split[k], axis, repr(float(qs[j - 1][k]))]
                      + [repr(float(ev[c][k, a])) for c in ("point", "fitted", "fitted_sd")]
                      + [repr(float(v[k])) for v in qs]
                      for k in range(poses.n) for a, axis in enumerate("xyz")])
    log.info(f"evidence plot {stem}.png (points against the fitted frame: correlation {r:.3f})")
    return dict(evidence_plot=f"{stem}.png", evidence_csv=f"{stem}.csv",
                evidence_driver="the joint angles that move the frame",
                evidence_quantity="tracker-frame components [m]",
                evidence_correlation=None if np.isnan(r) else r, evidence_stat=f"correlation {r:.3f}")


def learned_evidence_data(learned, model, x, poses: PoseSet, p_meas: np.ndarray) -> dict:
    """The learned residual model's prediction against what the physical model leaves.

    Returns
    -------
    dict
        ``measured`` (:func:`manipcal.arm.learned.base_residual` of the selected model) and
        ``predicted`` (``learned.predict``), both shape (N, 3) [m], robot base frame.
    """
    from ..arm.learned import base_residual

    return {"measured": base_residual(model, x, poses, p_meas), "predicted": learned.predict(poses.q)}


def write_learned_evidence(out: Path, learned, model, x, poses: PoseSet, p_meas: np.ndarray, test, outlier_rows,
                           rows) -> dict:
    """``evidence_learned.png`` and ``.csv``: per axis of the base frame, the residual the physical
    model leaves (measured) against the learned model's prediction, the diagonal drawn.

    The CSV holds ``row, split, axis, driver`` (the prediction), ``point`` (the measured residual)
    and ``fitted`` (the prediction again, the curve), all [m].

    Returns
    -------
    dict
        ``{"plot", "csv", "correlation"}`` (over the three axes, outliers left out).
    """
    ev = learned_evidence_data(learned, model, x, poses, p_meas)
    plt, split = _pyplot_and_splits(poses, test, outlier_rows, rows)
    ok = split != "outlier"
    meas, pred = ev["measured"] * 1e3, ev["predicted"] * 1e3
    r = float(np.corrcoef(meas[ok].ravel(), pred[ok].ravel())[0, 1]) if ok.sum() > 2 else float("nan")
    fig, axes, layout = grid(plt, 1, 3, 2.9, 2.9, Margins(right=0.2, bottom=0.6, wspace=0.9))
    for a, (ax, axis) in enumerate(zip(axes[0], "xyz")):
        for name, colour, marker in (("train", "tab:blue", "."), ("held out", "tab:orange", "x")):
            m = split == name
            if m.any():
                ax.plot(pred[m, a], meas[m, a], marker, color=colour, ms=4, alpha=0.6, ls="none",
                        label=f"{name} poses ({m.sum()})")
        lim = [min(pred[ok, a].min(), meas[ok, a].min()), max(pred[ok, a].max(), meas[ok, a].max())]
        ax.plot(lim, lim, "k-", lw=1, label="measured = predicted")
        ax.set_xlabel(f"learned prediction, base {axis} [mm]")
        ax.set_ylabel(f"what the physical model leaves, {axis} [mm]")
    axes[0, 0].legend(fontsize=7)
    # each panel has its own y scale: the gap between them holds its tick labels and label
    bottom, left = layout.place_labels(axes)
    layout.set_margins(left=left[0, 0] + EDGE, wspace=left[0, 1:].max() + 0.3, bottom=bottom.max() + EDGE,
                       top=top_margin(axes[0, 0], 9, extra_lines=1))
    suptitle_top(fig, f"learned residual model: predicted against measured (correlation {r:.3f})", 9)
    save_png(fig, out / "evidence_learned.png")
    write_csv_atomic(out / "evidence_learned.csv", ["row", "split", "axis", "driver", "point", "fitted"],
                     [[int(rows[k]), split[k], axis, repr(float(ev["predicted"][k, a])),
                       repr(float(ev["measured"][k, a])), repr(float(ev["predicted"][k, a]))]
                      for k in range(poses.n) for a, axis in enumerate("xyz")])
    return {"plot": "evidence_learned.png", "csv": "evidence_learned.csv", "correlation": None if np.isnan(r) else r}
