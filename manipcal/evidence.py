"""Evidence plots: for every named physical cause, the data it explains against its driver.

For a finding (``compliance@2``, ``transmission@5``, ``backlash@3``, ``ripple@4``, ``thermal@4``)
the selected model is evaluated with the effect's blocks set to zero and the rest held:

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
ripple) [deg], the approach direction -1 / +1 (backlash), the temperature [deg C] (thermal).
Every PNG has a CSV beside it with the plotted data (``row, split, driver, point, fitted,
fitted_sd, noise_per_m``; ``split`` is ``train``, ``held out`` or ``outlier``, the latter not
drawn), so a test can check that the points lie on the curve.

The geometry as a whole (joint offsets and error frames, :func:`geometry_evidence_data`) has one
plot too: at each pose, what the model without it leaves along the displacement it makes, against
that displacement (the points on the diagonal).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .effects import JointOffset
from .effects.base import PoseSet, is_prismatic
from .io import save_png, write_csv_atomic

#: Effects with an evidence plot and what drives them.
DRIVERS = {"compliance": "gravity torque", "transmission": "angle", "ripple": "angle",
           "backlash": "direction", "thermal": "temperature"}


def _matching(model, effect: str, joint: int | None) -> list[int]:
    """Indices of ``model.effects`` that make up finding (effect, joint): every part of it
    (``compliance@2`` and ``compliance@2+mass`` both are joint 2's compliance)."""
    return [i for i, e in enumerate(model.effects) if e.name == effect and e.joint == joint]


def _with_and_without(model, x: np.ndarray, poses: PoseSet, idx: list):
    """Predicted points (N, 3) [m] of the fitted model and with effects ``idx`` set to zero (the
    rest held), and that parameter vector (P,)."""
    x0 = np.array(x, dtype=float)
    for i in idx:
        x0[model.effect_slices()[i]] = 0.0
    p_sel, _ = model.evaluate(x, poses, jacobian=False)
    p_wo, _ = model.evaluate(x0, poses, jacobian=False)
    return p_sel, p_wo, x0


def _joint_column(model, x: np.ndarray, poses: PoseSet, joint: int) -> np.ndarray:
    """d p / d q_j (N, 3) at the fitted model's configuration [m per rad or per m]: the analytic
    Jacobian column of an offset of joint j (the model's own, or one added at zero)."""
    for e, sl in zip(model.effects, model.effect_slices()):
        if e.name == "joint_offset" and e.joint == joint:
            return model.evaluate(x, poses)[1][:, :, sl.start]
    probe = model.with_effects(list(model.effects) + [JointOffset(joint)])
    return probe.evaluate(np.append(x, 0.0), poses)[1][:, :, -1]


def evidence_data(finding: dict, model, x: np.ndarray, std: np.ndarray | None, robot, poses: PoseSet,
                  p_meas: np.ndarray) -> dict | None:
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

    Returns
    -------
    dict or None
        ``driver``, ``point``, ``fitted``, ``fitted_sd``, ``noise_per_m`` (arrays, shape (N,)),
        ``driver_label``, ``quantity_label``, ``unit`` (``"rad"`` or ``"m"``); None when the effect
        has no evidence plot or is not in the model.
    """
    effect, joint = finding["effect"], finding.get("joint")
    if effect not in DRIVERS:
        return None
    idx = _matching(model, effect, joint)
    if not idx:
        return None
    slices = model.effect_slices()
    p_sel, p_wo, x0 = _with_and_without(model, x, poses, idx)
    e = p_meas - p_wo
    std = np.zeros(len(x)) if std is None else np.asarray(std, dtype=float)
    if effect == "thermal":
        # growth direction at +1 K from the reference temperature, for k = 1 / K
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
        fitted = np.sum(w * (p_sel - p_wo), axis=1)
        dT = poses.temp_c - t0
        k_sd = float(np.sqrt(sum(float(np.sum(std[slices[i]] ** 2)) for i in idx)))
        return {"driver": np.asarray(poses.temp_c, dtype=float), "point": point, "fitted": fitted, "curve": True,
                "fitted_sd": np.abs(length * dT) * k_sd, "noise_per_m": np.ones(poses.n), "unit": "m",
                "driver_label": "temperature [deg C]",
                "quantity_label": f"link {joint} growth along its direction"}
    j = joint - 1
    dq = np.zeros(poses.n)
    var = np.zeros(poses.n)
    for i in idx:
        A = model.effects[i].joint_map(robot, poses)[:, j, :]
        dq += A @ x[slices[i]]
        var += (A ** 2) @ (std[slices[i]] ** 2)
    d = _joint_column(model, x, poses, joint)
    lever = np.linalg.norm(d, axis=1)
    point = np.sum(d * e, axis=1) / np.maximum(lever ** 2, 1e-300)
    prismatic = is_prismatic(robot, joint)
    if effect == "compliance":
        from .coverage import urdf_gravity_torques

        driver = urdf_gravity_torques(robot, poses.q)[:, j]
        dl = f"joint {joint} URDF gravity {'force [N]' if prismatic else 'torque [N m]'}"
    elif effect == "backlash":
        driver = np.asarray(poses.direction[:, j], dtype=float)
        dl = f"joint {joint} approach direction"
    else:
        driver = poses.q[:, j] * 1e3 if prismatic else np.degrees(poses.q[:, j])
        dl = f"joint {joint} {'position [mm]' if prismatic else 'angle [deg]'}"
    # the mass part of a compliance makes the sag more than a function of the URDF torque
    curve = not any(getattr(model.effects[i], "part", "torque") != "torque" for i in idx)
    return {"driver": driver, "point": point, "fitted": dq, "fitted_sd": np.sqrt(var), "curve": curve,
            "noise_per_m": 1.0 / np.maximum(lever, 1e-300), "unit": "m" if prismatic else "rad",
            "driver_label": dl, "quantity_label": f"joint {joint} {'position' if prismatic else 'angle'} correction"}


def _plot(plt, ev: dict, split: np.ndarray, title: str, backlash: bool):
    """The figure of one evidence plot (points by split, fitted curve and band)."""
    scale, unit = (1e3, "mrad") if ev["unit"] == "rad" else (1e3, "mm")
    fig, ax = plt.subplots(figsize=(6, 4))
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
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return fig


_COLUMNS = ["row", "split", "driver", "point", "fitted", "fitted_sd", "noise_per_m"]


def _splits(n: int, test, outlier_rows, rows) -> np.ndarray:
    """``train`` / ``held out`` / ``outlier`` of every pose, shape (n,)."""
    split = np.full(n, "train", dtype=object)
    split[np.asarray(test, dtype=int)] = "held out"
    split[np.isin(np.asarray(rows), list(outlier_rows))] = "outlier"
    return split


def _write_csv(path: Path, ev: dict, split: np.ndarray, rows) -> None:
    """The plotted data of an evidence plot (:data:`_COLUMNS`), atomically."""
    write_csv_atomic(path, _COLUMNS, [[int(rows[k]), split[k]] + [repr(float(ev[c][k])) for c in _COLUMNS[2:]]
                                      for k in range(len(split))])


def geometry_evidence_data(model, x: np.ndarray, poses: PoseSet, p_meas: np.ndarray) -> dict | None:
    """The evidence of the geometry as a whole (joint offsets and error frames).

    Per pose, c_k = p_sel - p_without (the displacement the geometric blocks make at the fit,
    the rest held) and e_k = p_meas - p_without: ``fitted`` = |c_k|, ``point`` = the part of e_k
    along c_k / |c_k|, both [m]; ``driver`` is ``fitted`` (the points lie on the diagonal when
    the geometry explains what its absence leaves).

    Returns
    -------
    dict or None
        As :func:`evidence_data`; None without geometric blocks.
    """
    idx = [i for i, e in enumerate(model.effects) if e.name in ("geometry", "joint_offset")]
    if not idx:
        return None
    p_sel, p_wo, _ = _with_and_without(model, x, poses, idx)
    c = p_sel - p_wo
    size = np.linalg.norm(c, axis=1)
    u = c / np.maximum(size, 1e-300)[:, None]
    return {"driver": size, "point": np.sum(u * (p_meas - p_wo), axis=1), "fitted": size,
            "fitted_sd": np.zeros(poses.n), "noise_per_m": np.ones(poses.n), "unit": "m", "curve": True,
            "driver_label": "displacement the fitted geometry makes at the point [mm]",
            "quantity_label": "what the model without it leaves, along it"}


def write_geometry_evidence(out: Path, model, x, poses: PoseSet, p_meas: np.ndarray, test, outlier_rows,
                            rows) -> dict | None:
    """Write ``evidence_geometry.png`` and ``.csv`` (:func:`geometry_evidence_data`).

    Returns
    -------
    dict or None
        ``{"plot", "csv", "correlation"}`` (file names in ``out``); None without geometry.
    """
    from .scene import import_pyplot

    ev = geometry_evidence_data(model, x, poses, p_meas)
    if ev is None:
        return None
    plt = import_pyplot()
    split = _splits(poses.n, test, outlier_rows, rows)
    ok = split != "outlier"
    r = float(np.corrcoef(ev["point"][ok], ev["fitted"][ok])[0, 1]) if ok.sum() > 2 else float("nan")
    ev_mm = dict(ev, driver=ev["driver"] * 1e3)
    fig = _plot(plt, ev_mm, split, f"geometry (joint offsets and error frames) as a whole (correlation {r:.3f})", False)
    save_png(fig, out / "evidence_geometry.png", bbox_inches="tight")
    _write_csv(out / "evidence_geometry.csv", ev, split, rows)
    return {"plot": "evidence_geometry.png", "csv": "evidence_geometry.csv",
            "correlation": None if np.isnan(r) else r}


def write_evidence_plots(out: Path, findings: list[dict], model, x, std, robot, poses: PoseSet,
                         p_meas: np.ndarray, test: np.ndarray, outlier_rows, rows, say=None) -> list[dict]:
    """Write ``evidence_<effect>_<joint>.png`` and ``.csv`` for every physical finding.

    Parameters
    ----------
    out : Path
        Folder written to (atomically, file by file).
    findings : list of dict
        ``report.json`` findings; each physical one that gets a plot gets the keys
        ``evidence_plot`` and ``evidence_csv`` (file names in ``out``), ``evidence_driver`` and
        ``evidence_quantity`` (axis labels) in place.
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
    say : callable, optional

    Returns
    -------
    list of str
        PNG names written.
    """
    from .scene import import_pyplot

    plt = import_pyplot()
    split = _splits(poses.n, test, outlier_rows, rows)
    names, done = [], {}
    for f in findings:
        stem = f"evidence_{f['effect']}_{f['joint']}" if f.get("joint") is not None else f"evidence_{f['effect']}"
        if stem in done:   # another part of the same effect (compliance@2+mass): the same plot
            f.update(done[stem])
            continue
        ev = evidence_data(f, model, x, std, robot, poses, p_meas)
        if ev is None:
            continue
        ok = split != "outlier"
        r = np.corrcoef(ev["point"][ok], ev["fitted"][ok])[0, 1] if ok.sum() > 2 and np.std(ev["fitted"][ok]) > 0 else np.nan
        title = (f"{f['effect']} at joint {f['joint']}: the model without it, projected on it "
                 f"(correlation {r:.3f})")
        fig = _plot(plt, ev, split, title, f["effect"] == "backlash")
        save_png(fig, out / f"{stem}.png", bbox_inches="tight")
        _write_csv(out / f"{stem}.csv", ev, split, rows)
        f.update(evidence_plot=f"{stem}.png", evidence_csv=f"{stem}.csv",
                 evidence_driver=ev["driver_label"], evidence_quantity=f"{ev['quantity_label']} [{ev['unit']}]",
                 evidence_correlation=None if np.isnan(r) else float(r))
        done[stem] = {k: f[k] for k in f if k.startswith("evidence_")}
        names.append(f"{stem}.png")
        if say:
            say(f"evidence plot {stem}.png (points against the fitted effect: correlation {r:.3f})")
    return names
