"""Evidence plots for base findings (issue 19): what the model *without* an effect leaves, against
the effect's driver, with the fitted effect drawn through.

For every finding of the base diagnosis (:func:`manipcal.mobile.diagnose.diagnose`) of effect
``wheelbase``, ``wheel_diameter`` or ``scale``, the diagnosis' joint fit ``x_all`` (the sum of the
findings' values in the full parameter space) is compared with ``x_wo`` (the same without this
finding's parameters), both run through :func:`manipcal.mobile.base.odometry` from the run's
ground-truth start pose:

===================  ===============================================  ==============================
effect               driver (nominal odometry, from the run's start)  quantity
===================  ===============================================  ==============================
``wheelbase``        heading turned [rad] (signed)                    heading error [rad]
``wheel_diameter``   distance rolled by that wheel [m] (signed,       heading error [rad]
                     nominal radius times its rotation)
``scale``            distance driven [m] (forward, every sample's     distance error [m]
                     step in its start heading, summed)
===================  ===============================================  ==============================

The point is ``truth - odometry(x_wo)``, the fitted curve ``odometry(x_all) - odometry(x_wo)``:
where the finding is real the points follow the curve (a line through the origin for these
three effects, the residual's other causes scattered about it). The heading is unwrapped, and
the distance error is the same forward sum taken on the ground truth minus that of the odometry,
so neither depends on where the run went. Other effects (mounting angle, reference offset) get
no plot. Samples every :data:`STEP` cycles (1 s at 20 Hz) keep the files small.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import save_png, write_csv_atomic
from . import base as B
from . import trace as T

__all__ = ["base_evidence_data", "write_base_evidence"]

STEP = 20
_DRIVER = {"wheelbase": ("heading turned [deg]", np.degrees),
           "wheel_diameter": ("distance rolled by wheel {w} [m]", None),
           "scale": ("distance driven [m]", None)}
_QUANTITY = {"wheelbase": ("heading error [mrad]", 1e3), "wheel_diameter": ("heading error [mrad]", 1e3),
             "scale": ("distance error [mm]", 1e3)}
_COLUMNS = ["run", "sample", "driver", "point", "fitted"]


def _forward(pose: np.ndarray) -> np.ndarray:
    """Cumulative forward distance [m]: each sample's step in the heading it starts from."""
    d = np.diff(pose[:, :2], axis=0)
    c, s = np.cos(pose[:-1, 2]), np.sin(pose[:-1, 2])
    return np.concatenate([[0.0], np.cumsum(c * d[:, 0] + s * d[:, 1])])


def _heading(pose: np.ndarray) -> np.ndarray:
    th = np.unwrap(pose[:, 2])
    return th - th[0]


def _x_of(spec: B.BaseSpec, findings: list[dict]) -> tuple[np.ndarray, list[np.ndarray]]:
    from .diagnose import candidates

    x = np.zeros(len(B.param_space(spec)))
    masks = []
    for f in findings:
        cand = next(c for c in candidates(spec, (f["effect"],)) if c.wheel == f["wheel"])
        x[cand.mask] = f["value"]
        masks.append(cand.mask)
    return x, masks


def base_evidence_data(runs, spec: B.BaseSpec, findings: list[dict]) -> list[dict]:
    """Driver, point and fitted curve of every plotted finding (see the module docstring).

    Parameters
    ----------
    runs : list of RunData
    spec : BaseSpec
        The nominal spec the findings were fitted on.
    findings : list of dict
        ``effect``, ``wheel``, ``value`` (the diagnosis' findings).

    Returns
    -------
    list of dict
        Per plotted finding: ``effect``, ``wheel``, ``run`` (names), ``sample`` (int), ``driver``,
        ``point``, ``fitted`` (ndarrays over the samples of all runs, SI units) and
        ``correlation`` of point and fitted.
    """
    x_all, masks = _x_of(spec, findings)
    out = []
    for f, mask in zip(findings, masks):
        if f["effect"] not in _DRIVER:
            continue
        x_wo = np.where(mask, 0.0, x_all)
        cols = {k: [] for k in _COLUMNS}
        for run in runs:
            start = T.start_pose(run)
            wo = B.odometry(spec, x_wo, run.dphi, start)
            w = B.odometry(spec, x_all, run.dphi, start)
            if f["effect"] == "scale":
                drv, q = _forward(wo), _forward
            elif f["effect"] == "wheelbase":
                drv, q = _heading(wo), _heading
            else:
                r = spec.wheels[f["wheel"] - 1].diameter / 2
                drv, q = np.cumsum(r * run.dphi[:, f["wheel"] - 1]), _heading
            idx = np.arange(0, len(run.pose), STEP)
            cols["run"] += [run.name] * len(idx)
            cols["sample"].append(idx)
            cols["driver"].append(drv[idx])
            cols["point"].append((q(run.pose) - q(wo))[idx])
            cols["fitted"].append((q(w) - q(wo))[idx])
        ev = {k: (np.array(v) if k == "run" else np.concatenate(v)) for k, v in cols.items()}
        ok = np.std(ev["point"]) > 0 and np.std(ev["fitted"]) > 0
        ev.update(effect=f["effect"], wheel=f["wheel"],
                  correlation=float(np.corrcoef(ev["point"], ev["fitted"])[0, 1]) if ok else float("nan"))
        out.append(ev)
    return out


def write_base_evidence(folder, runs, spec: B.BaseSpec, findings: list[dict]) -> list[str]:
    """``base_evidence_<effect>[_<wheel>].png`` and ``.csv`` per plotted finding in ``folder``.

    Returns
    -------
    list of str
        The PNG file names written.
    """
    from ..scene import import_pyplot

    plt = import_pyplot()
    folder = Path(folder)
    names = []
    for ev in base_evidence_data(runs, spec, findings):
        stem = f"base_evidence_{ev['effect']}" + (f"_{ev['wheel']}" if ev["wheel"] is not None else "")
        write_csv_atomic(folder / f"{stem}.csv", _COLUMNS,
                         [[ev["run"][k], int(ev["sample"][k])] + [repr(float(ev[c][k])) for c in _COLUMNS[2:]]
                          for k in range(len(ev["sample"]))])
        xlabel, xf = _DRIVER[ev["effect"]]
        ylabel, yk = _QUANTITY[ev["effect"]]
        xv = xf(ev["driver"]) if xf else ev["driver"]
        fig, ax = plt.subplots(figsize=(6.2, 4.2))
        for name in dict.fromkeys(ev["run"]):
            sel = ev["run"] == name
            ax.plot(xv[sel], yk * ev["point"][sel], ".", ms=3, alpha=0.6)
        order = np.argsort(xv)
        ax.plot(xv[order], yk * ev["fitted"][order], "k-", lw=1.5, label="fitted effect")
        ax.plot([], [], ".", color="0.5", label="truth - odometry without it (one colour a run)")
        ax.axhline(0, color="0.6", lw=0.7)
        ax.grid(alpha=0.3)
        ax.set_xlabel(xlabel.format(w=ev["wheel"]) + " (nominal odometry)")
        ax.set_ylabel(ylabel)
        label = ev["effect"] + (f"[wheel {ev['wheel']}]" if ev["wheel"] is not None else "")
        ax.set_title(f"{label}: correlation of points and fitted effect {ev['correlation']:.3f}", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_png(fig, folder / f"{stem}.png", dpi=110)
        names.append(f"{stem}.png")
    return names
