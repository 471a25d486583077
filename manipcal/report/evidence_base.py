"""Evidence plots for base findings (issue 19): what the model *without* an effect leaves, against
the effect's driver, with the fitted effect drawn through.

For every finding of the base diagnosis (:func:`manipcal.mobile.diagnose.diagnose`), the
diagnosis' joint fit ``x_all`` (the sum of the findings' values in the full parameter space) is
compared with ``x_wo`` (the same without this finding's parameters), both run through
:func:`manipcal.mobile.model.odometry` from the run's ground-truth start pose. The error is
decomposed along the path, in the base's own frame: the **forward** and **lateral** distance are
the sums of every sample's step along and across the heading it starts from, the **heading** is
unwrapped from the start; none depends on where the run went. Per effect:

=====================  ===============================================  ==========================
effect                 driver (nominal odometry, from the run's start)  quantity
=====================  ===============================================  ==========================
``wheelbase``          heading turned [rad] (signed)                    heading error [rad]
``wheel_diameter``     distance rolled by that wheel [m] (signed,       heading error [rad]
                       nominal radius times its rotation)
``scale``              distance driven [m] (the forward sum)            forward error [m]
``wheel_mount_angle``  distance rolled by that wheel (by every wheel,    forward, lateral [m] and
                       the forward sum, for the common crab angle)      heading error [rad]
``reference_offset``   heading turned [rad]                             forward, lateral error [m]
=====================  ===============================================  ==========================

The point is the quantity of the truth minus that of ``odometry(x_wo)``, the fitted curve that of
``odometry(x_all)`` minus ``odometry(x_wo)``: where the finding is real the points follow the
curve (to first order a line through the origin for every effect here: each changes the body
twist in proportion to the wheel rotations, or, for the reference offset, moves the tracked
point by (-ref_y, ref_x) per radian turned in the base frame), the residual's other causes
scattered about it. Its band is +-2 sd of the finding's value (``evidence["std"]``) scaling the
curve (``fitted_sd = |fitted| sd / |value|``, linear in the value to first order). Runs of other
sessions (``held_out``, e.g. ``calibrate_base.py --validate``) are drawn apart, with the same
parameters. Samples every :data:`STEP` cycles (1 s at 20 Hz) keep the files small.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from ..effects.effect import effect_trait
from ..io.files import save_png, write_csv_atomic
from ..mobile import model as B
from ..mobile import trace as T

__all__ = ["base_evidence_data", "write_base_evidence"]

STEP = 20
#: Each driver an effect is drawn against (its ``driver``, :class:`manipcal.effects.wheels.WheelEffect`):
#: label, unit scale for the plot.
_DRIVER = {"heading": ("heading turned [deg]", np.degrees),
           "wheel distance": ("distance rolled by wheel {w} [m]", None),
           "distance": ("distance driven [m]", None)}
_LABEL = {"forward": ("forward distance error [mm]", 1e3), "lateral": ("lateral distance error [mm]", 1e3),
          "heading": ("heading error [mrad]", 1e3)}
_COLUMNS = ["run", "split", "sample", "quantity", "driver", "point", "fitted", "fitted_sd"]


def _driver(effect: str) -> str:
    """What effect ``effect``'s evidence is drawn against (``""``: no plot)."""
    return effect_trait(effect, "driver", "")


def _quantities(effect: str) -> tuple[str, ...]:
    """The path errors effect ``effect`` changes: one panel each of its plot."""
    return effect_trait(effect, "quantities", ())


def _driver_label(effect: str, wheel: int | None) -> str:
    """The x-axis label of an effect's plot: a finding of no one wheel (the common crab angle of
    fixed wheels) is drawn against the distance driven, as :func:`base_evidence_data` computes."""
    label = _DRIVER[_driver(effect)][0]
    if wheel is None and "{w}" in label:
        return _DRIVER["distance"][0]
    return label.format(w=wheel)


def _along(pose: np.ndarray, lateral: bool) -> np.ndarray:
    """Cumulative distance [m] along (or, ``lateral``, to the left of) the heading each sample's step starts from."""
    d = np.diff(pose[:, :2], axis=0)
    c, s = np.cos(pose[:-1, 2]), np.sin(pose[:-1, 2])
    step = -s * d[:, 0] + c * d[:, 1] if lateral else c * d[:, 0] + s * d[:, 1]
    return np.concatenate([[0.0], np.cumsum(step)])


def _forward(pose: np.ndarray) -> np.ndarray:
    """Cumulative forward distance [m]: each sample's step in the heading it starts from."""
    return _along(pose, False)


def _lateral(pose: np.ndarray) -> np.ndarray:
    """Cumulative lateral distance [m]: each sample's step across the heading it starts from (left +)."""
    return _along(pose, True)


def _heading(pose: np.ndarray) -> np.ndarray:
    th = np.unwrap(pose[:, 2])
    return th - th[0]


_OF = {"forward": _forward, "lateral": _lateral, "heading": _heading}


def _x_of(spec: B.BaseSpec, findings: list[dict]) -> tuple[np.ndarray, list[np.ndarray]]:
    from ..mobile.diagnose import candidates

    x = np.zeros(len(B.param_space(spec)))
    masks = []
    for f in findings:
        cand = next(c for c in candidates(spec, (f["effect"],)) if c.wheel == f["wheel"])
        x[cand.mask] = f["value"]
        masks.append(cand.mask)
    return x, masks


def base_evidence_data(runs, spec: B.BaseSpec, findings: list[dict], held_out=()) -> list[dict]:
    """Driver, point and fitted curve of every plotted finding (see the module docstring).

    Parameters
    ----------
    runs : list of RunData
        The runs the findings were fitted on (split ``train``).
    spec : BaseSpec
        The nominal spec the findings were fitted on.
    findings : list of dict
        ``effect``, ``wheel``, ``value`` (the diagnosis' findings), ``evidence["std"]`` optional.
    held_out : list of RunData
        Runs not fitted on (split ``held out``).

    Returns
    -------
    list of dict
        Per plotted finding: ``effect``, ``wheel``, ``run`` (names), ``split``, ``quantity``,
        ``sample`` (int), ``driver``, ``point``, ``fitted``, ``fitted_sd`` (ndarrays over the
        samples of all runs and the effect's quantities, SI units); ``correlations`` of point and
        fitted per quantity on the training runs; ``main_quantity``, the one where the fitted
        effect's RMS is the largest share of the points', its ``correlation`` and
        ``correlation_held_out`` (on the other runs, NaN without).
    """
    x_all, masks = _x_of(spec, findings)
    out = []
    for f, mask in zip(findings, masks):
        if _driver(f["effect"]) not in _DRIVER:
            continue   # an effect with no evidence plot (none of the diagnosis' today)
        x_wo = np.where(mask, 0.0, x_all)
        value = np.atleast_1d(np.asarray(f["value"], dtype=float))
        sd = (f.get("evidence") or {}).get("std")
        # a two-parameter finding (the reference offset): the relative sd of its size
        rel_sd = (float(np.linalg.norm(np.atleast_1d(sd)) / np.linalg.norm(value))
                  if sd is not None and np.any(value) else 0.0)
        cols = {k: [] for k in _COLUMNS}
        M_wo, M_all = B.odometry_matrix(spec, x_wo), B.odometry_matrix(spec, x_all)
        for split, group in (("train", runs), ("held out", held_out)):
            for run in group:
                start = T.start_pose(run)
                wo = B.odometry(spec, x_wo, run.dphi, start, matrix=M_wo)
                w = B.odometry(spec, x_all, run.dphi, start, matrix=M_all)
                if _driver(f["effect"]) == "heading":
                    drv = _heading(wo)
                elif f["wheel"] is None:   # scale, the common crab angle of fixed wheels
                    drv = _forward(wo)
                else:
                    r = spec.wheels[f["wheel"] - 1].diameter / 2
                    drv = np.cumsum(r * run.dphi[:, f["wheel"] - 1])
                idx = np.arange(0, len(run.pose), STEP)
                for qname in _quantities(f["effect"]):
                    q = _OF[qname]
                    fitted = (q(w) - q(wo))[idx]
                    cols["run"] += [run.name] * len(idx)
                    cols["split"] += [split] * len(idx)
                    cols["quantity"] += [qname] * len(idx)
                    cols["sample"].append(idx)
                    cols["driver"].append(drv[idx])
                    cols["point"].append((q(run.pose) - q(wo))[idx])
                    cols["fitted"].append(fitted)
                    cols["fitted_sd"].append(np.abs(fitted) * rel_sd)
        ev = {k: (np.array(v) if k in ("run", "split", "quantity") else np.concatenate(v)) for k, v in cols.items()}
        corr = {}
        for split in ("train", "held out"):
            for qname in _quantities(f["effect"]):
                m = (ev["split"] == split) & (ev["quantity"] == qname)
                ok = m.sum() > 2 and np.std(ev["point"][m]) > 0 and np.std(ev["fitted"][m]) > 0
                corr[split, qname] = float(np.corrcoef(ev["point"][m], ev["fitted"][m])[0, 1]) if ok else float("nan")
        # the main quantity: where the fitted effect is the largest share of what the points show
        tr = ev["split"] == "train"
        share = {q: np.sqrt(np.mean(ev["fitted"][tr & (ev["quantity"] == q)] ** 2))
                 / max(np.sqrt(np.mean(ev["point"][tr & (ev["quantity"] == q)] ** 2)), 1e-300)
                 for q in _quantities(f["effect"])}
        main = max(share, key=share.get)
        ev.update(effect=f["effect"], wheel=f["wheel"], main_quantity=main, correlation=corr["train", main],
                  correlation_held_out=corr["held out", main],
                  correlations={q: corr["train", q] for q in _quantities(f["effect"])})
        out.append(ev)
    return out


def write_base_evidence(folder, runs, spec: B.BaseSpec, findings: list[dict], held_out=()) -> list[str]:
    """``base_evidence_<effect>[_<wheel>].png`` and ``.csv`` per plotted finding in ``folder``
    (:func:`base_evidence_data`; ``held_out`` runs drawn apart). Each file is written
    atomically.

    Parameters
    ----------
    folder : path
        Existing output folder.
    runs, spec, findings, held_out
        As :func:`base_evidence_data`.

    Returns
    -------
    list of str
        The PNG file names written.
    """
    from ..viz.scene import import_pyplot

    plt = import_pyplot()
    folder = Path(folder)
    names = []
    for ev in base_evidence_data(runs, spec, findings, held_out):
        stem = f"base_evidence_{ev['effect']}" + (f"_{ev['wheel']}" if ev["wheel"] is not None else "")
        write_csv_atomic(folder / f"{stem}.csv", _COLUMNS,
                         [[ev["run"][k], ev["split"][k], int(ev["sample"][k]), ev["quantity"][k]]
                          + [repr(float(ev[c][k])) for c in _COLUMNS[4:]] for k in range(len(ev["sample"]))])
        xf = _DRIVER[_driver(ev["effect"])][1]
        xv = xf(ev["driver"]) if xf else ev["driver"]
        quantities = _quantities(ev["effect"])
        fig, axes = plt.subplots(1, len(quantities), figsize=(6.2 * len(quantities), 4.2), squeeze=False)
        for ax, qname in zip(axes[0], quantities):
            ylabel, yk = _LABEL[qname]
            mq = ev["quantity"] == qname
            for split, colour, marker in (("train", "tab:blue", "."), ("held out", "tab:orange", "x")):
                sel = mq & (ev["split"] == split)
                if sel.any():
                    n_runs = len(set(ev["run"][sel]))
                    ax.plot(xv[sel], yk * ev["point"][sel], marker, color=colour, ms=3, alpha=0.5, ls="none",
                            label=f"truth - odometry without it, {'fitted' if split == 'train' else 'held-out'} "
                                  f"runs ({n_runs})")
            # the fitted effect run by run in time order (a driver need not be monotonic: the
            # distance a wheel rolls goes back and forth), +-2 sd dotted
            for i, name in enumerate(dict.fromkeys(ev["run"][mq])):
                k = np.flatnonzero(mq & (ev["run"] == name))
                f, b = yk * ev["fitted"][k], yk * ev["fitted_sd"][k]
                ax.plot(xv[k], f, "k-", lw=1.2, label="fitted effect" if i == 0 else None)
                if np.any(b > 0):
                    for sgn in (-1, 1):
                        ax.plot(xv[k], f + sgn * 2 * b, "k:", lw=0.7, label="+-2 sd" if i == 0 and sgn < 0 else None)
            ax.axhline(0, color="0.6", lw=0.7)
            ax.grid(alpha=0.3)
            ax.set_xlabel(_driver_label(ev["effect"], ev["wheel"]) + " (nominal odometry)")
            ax.set_ylabel(ylabel)
        axes[0, 0].legend(fontsize=8)
        label = ev["effect"] + (f"[wheel {ev['wheel']}]" if ev["wheel"] is not None else "")
        held = "" if np.isnan(ev["correlation_held_out"]) else f", held-out runs {ev['correlation_held_out']:.3f}"
        each = ("" if len(quantities) == 1 else
                f" ({ev['main_quantity']}; " + ", ".join(f"{q} {r:.3f}" for q, r in ev["correlations"].items()
                                                         if q != ev["main_quantity"]) + ")")
        fig.suptitle(textwrap.fill(f"{label}: correlation of points and fitted effect {ev['correlation']:.3f}{each}"
                                   f"{held}", 60 * len(quantities)), fontsize=10)
        fig.tight_layout()
        save_png(fig, folder / f"{stem}.png", dpi=110)
        names.append(f"{stem}.png")
    return names
