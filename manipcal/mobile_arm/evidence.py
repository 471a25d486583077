"""Evidence plots of a mobile manipulator's named causes: the data each explains against its driver.

As for an arm (:mod:`manipcal.report.evidence`), the calibrated model is evaluated with the
cause's block set to zero and the rest held; ``e_k = p_meas_k - p_without_k`` is what the model
without it leaves at measured row k, ``f_k = p_k - p_without_k`` what the fitted cause moves the
point by.

* **Odometry** (``wheel_diameter@i``, ``wheelbase``, any wheel effect): the point of row k is
  ``e_k`` along the fitted displacement, ``u_k . e_k`` with ``u_k = f_k / |f_k|``, the fitted value
  ``|f_k|`` [mm]; against the distance driven since the start of the session (wheel diameters)
  or the turn driven since the start (the wheelbase and the other effects that act through the
  heading), from the nominal odometry [m], [rad]. An odometry error grows along the path; a
  registration error would not.
* **Base tilt**: per axis (roll, pitch), the tilt angle that best explains ``e_k`` less the other
  axis's fitted part, ``d_k . (e_k - f_other_k) / |d_k|^2`` with ``d_k`` the point's derivative
  by that tilt angle [rad], against the arm's gravity moment about that axis [N m]; the fitted
  line is the compliance times the moment. The shoulder's compliance would not lie on it (its
  axis turns with the first arm joint).
* **The arm's joint effects** (``compliance@j``, ...): the arm's own evidence plot
  (:func:`manipcal.report.evidence.write_evidence_plot`) on the calibrated joint model.

Every PNG has a CSV beside it with the plotted data (``row, station, split, driver, point,
fitted``; ``row`` the session file's row, ``split`` ``train`` or ``held out``).
"""
from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..io.files import save_png, write_csv_atomic
from ..mobile import model as B
from ..report.figlayout import EDGE, Margins, grid, set_title, top_margin, wrap
from ..effects.platform import BaseTilt, OdometryBlock

log = logging.getLogger(__name__)

__all__ = ["odometry_evidence_data", "tilt_evidence_data", "path_driven", "write_mobile_evidence"]

_COLUMNS = ["row", "station", "split", "driver", "point", "fitted"]


def path_driven(spec, dphi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] and turn [rad] driven since the start at every sample, from the nominal
    odometry (sums of ``|ds|`` and ``|dtheta|``), each shape (T,)."""
    M = B.odometry_matrix(spec, np.zeros(len(B.param_space(spec))))
    d = dphi @ M.T
    return np.cumsum(np.hypot(d[:, 0], d[:, 1])), np.cumsum(np.abs(d[:, 2]))


def _without(model, x, obs, blocks):
    x0 = np.array(x, dtype=float)
    for i in blocks:
        x0[model.effect_slices()[i]] = 0.0
    return model.evaluate(x0, obs, jacobian=False)[0]


def odometry_evidence_data(model, x: np.ndarray, obs, block: int) -> dict:
    """The points and fitted values of odometry block ``block`` (index into ``model.effects``);
    module docstring. Returns ``driver, point, fitted`` (N,) [m; m or rad], ``driver_label``."""
    e = model.effects[block]
    p = model.evaluate(x, obs, jacobian=False)[0]
    p_wo = _without(model, x, obs, [block])
    f = p - p_wo
    size = np.linalg.norm(f, axis=1)
    u = f / np.maximum(size, 1e-300)[:, None]
    dist, turn = path_driven(model.mm.spec, obs.dphi)
    by_turn = e.driver != "distance driven"
    return {"driver": (turn if by_turn else dist)[obs.sample], "point": np.sum(u * (obs.p_meas - p_wo), axis=1),
            "fitted": size, "curve": False, "unit": "m", "quantity": "error along the fitted odometry displacement",
            "driver_label": "turn driven since the start [rad]" if by_turn else "distance driven since the start [m]"}


def tilt_evidence_data(model, x: np.ndarray, obs, block: int) -> list[dict]:
    """The roll and pitch panels of the base tilt (module docstring), each ``driver`` [N m],
    ``point``, ``fitted`` [rad]."""
    sl = model.effect_slices()[block]
    p_wo = _without(model, x, obs, [block])
    unit = replace(obs, moment=np.ones_like(obs.moment))
    x0 = np.array(x, dtype=float)
    x0[sl] = 0.0
    J = model.evaluate(x0, unit)[1][:, :, sl]          # d p / d (tilt angle), per axis
    out = []
    for a, name in enumerate(("roll", "pitch")):
        other = np.array(x, dtype=float)
        other[sl.start + a] = 0.0
        f_other = model.evaluate(other, obs, jacobian=False)[0] - p_wo      # the other axis's fitted part
        d = J[:, :, a]
        point = np.sum(d * (obs.p_meas - p_wo - f_other), axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-300)
        out.append({"driver": obs.moment[:, a], "point": point, "fitted": x[sl.start + a] * obs.moment[:, a],
                    "curve": True, "unit": "rad", "quantity": f"{name} tilt", "axis": name,
                    "driver_label": f"arm's gravity moment about the platform's {'x' if a == 0 else 'y'} axis [N m]"})
    return out


def _draw(plt, panels, split, title):
    fig, axes, layout = grid(plt, 1, len(panels), 4.2, 3.0, Margins(right=0.3, bottom=0.6))
    for ax, ev in zip(axes[0], panels):
        scale, unit = 1e3, "mrad" if ev["unit"] == "rad" else "mm"
        for name, colour, marker in (("train", "tab:blue", "."), ("held out", "tab:orange", "x")):
            m = split == name
            if m.any():
                ax.plot(ev["driver"][m], ev["point"][m] * scale, marker, color=colour, ms=4, alpha=0.6, ls="none",
                        label=f"{name} rows ({m.sum()})")
        o = np.argsort(ev["driver"])
        if ev["curve"]:
            ax.plot(ev["driver"][o], ev["fitted"][o] * scale, "k-", lw=1.2, label="fitted")
        else:       # not a function of the driver alone (the path's geometry): per row
            ax.plot(ev["driver"], ev["fitted"] * scale, "k_", ms=5, label="fitted (per row)")
        ax.set_xlabel(ev["driver_label"])
        ax.set_ylabel(f"{ev['quantity']} [{unit}]")
        ax.legend(fontsize=7)
    raised = set_title(axes[0, 0], wrap(title, layout.axes_w + 0.5, 9), 9, layout.axes_h)
    bottom, left = layout.place_labels(axes)
    gaps = {"wspace": float(left[0, 1:].max()) + 0.3} if len(panels) > 1 else {}
    layout.set_margins(left=left[0, 0] + EDGE, bottom=bottom.max() + EDGE, top=top_margin(axes[0, 0], 9, raised=raised),
                       **gaps)
    return fig


def _correlation(ev) -> float:
    return float(np.corrcoef(ev["point"], ev["fitted"])[0, 1]) if len(ev["point"]) > 2 and np.ptp(ev["fitted"]) > 0 \
        else float("nan")


def write_mobile_evidence(out, model, x: np.ndarray, obs, named, rows, held_out=None) -> list[dict]:
    """Write the evidence plot of every named cause with a driver (module docstring).

    Parameters
    ----------
    out : path-like
        The report's folder.
    model : MobileArmModel
    x : ndarray
    obs : Observations
        The rows the plots show.
    named : sequence of str
        Labels of the named causes.
    rows : ndarray of int, shape (obs.n,)
        The session file's row of each observation.
    held_out : ndarray of bool, shape (obs.n,), optional
        Rows drawn as held out.

    Returns
    -------
    list of dict
        Per plot: ``effect``, ``plot``, ``csv``, ``driver``, ``correlation``.
    """
    from ..viz.scene import import_pyplot
    out = Path(out)
    plt = import_pyplot()
    split = np.where(np.zeros(obs.n, bool) if held_out is None else held_out, "held out", "train")
    written = []
    for i, e in enumerate(model.effects):
        if e.label not in named:
            continue
        if isinstance(e, OdometryBlock):
            panels = [odometry_evidence_data(model, x, obs, i)]
        elif isinstance(e, BaseTilt):
            panels = tilt_evidence_data(model, x, obs, i)
        else:
            continue
        stem = "evidence_" + e.label.replace("@", "_")
        r = [_correlation(ev) for ev in panels]
        stat = ", ".join(f"{ev.get('axis', '')} correlation {c:.3f}".strip() for ev, c in zip(panels, r))
        fig = _draw(plt, panels, split, f"{e.label}: the model without it, against its driver ({stat})")
        save_png(fig, out / f"{stem}.png")
        csv_rows = []
        for ev in panels:
            csv_rows += [[int(rows[k]), int(obs.station[k]) + 1, split[k], repr(float(ev["driver"][k])),
                          repr(float(ev["point"][k])), repr(float(ev["fitted"][k]))] for k in range(obs.n)]
        write_csv_atomic(out / f"{stem}.csv", _COLUMNS, csv_rows)
        written.append({"effect": e.label, "plot": f"{stem}.png", "csv": f"{stem}.csv",
                        "driver": " / ".join(ev["driver_label"] for ev in panels), "correlation": r})
        log.info(f"evidence plot {stem}.png ({stat})")
    written += _arm_evidence(out, model, x, obs, named, rows, split)
    return written


class _OnRows:
    """The joint model seen as the arm's evidence code sees an arm model: ``evaluate(x, poses)``
    on the session's rows (``poses`` is ``obs.poses``)."""

    def __init__(self, model, obs):
        self.model, self.obs = model, obs
        self.effects = model.effects

    def effect_slices(self):
        return self.model.effect_slices()

    def evaluate(self, x, poses, jacobian=True):
        return self.model.evaluate(x, self.obs, jacobian)

    def with_effects(self, effects):
        return _OnRows(self.model.with_effects(effects), self.obs)


def _arm_evidence(out, model, x, obs, named, rows, split) -> list[dict]:
    """The arm's evidence plots (its joint effects) on the joint model."""
    from ..report.evidence import has_evidence_plot, write_evidence_plot
    written = []
    for e in model.effects:
        if e.label not in named or not has_evidence_plot(getattr(e, "name", "")) or e.joint is None:
            continue
        f = {"effect": e.name, "joint": e.joint}
        got = write_evidence_plot(out, [f], _OnRows(model, obs), x, None, model.robot, obs.poses, obs.p_meas,
                                  np.flatnonzero(split == "held out"), (), rows)
        if got:
            written.append({"effect": e.label, "plot": got["evidence_plot"], "csv": got["evidence_csv"],
                            "driver": got["evidence_driver"], "correlation": [got["evidence_correlation"]]})
    return written
