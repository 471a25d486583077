"""``manipcal fleet calibrate DIR --jobs N``: every unit of a folder, in parallel processes.

The units are independent: each unit's tracker CSV (``DIR/*.csv``, one file a unit) is
calibrated as ``manipcal calibrate`` does (the generic prior: the fleet is estimated from the
units' own data), each in a process of a :class:`concurrent.futures.ProcessPoolExecutor` of
``jobs`` workers (one BLAS thread each: the calibration's linear algebra is many small problems).
Then the fleet prior (:func:`manipcal.fleet.prior.estimate_fleet`) and the fleet report: the
spread of every parameter across the units with a plot, the fleet mean as findings, the outlying
units. A unit that fails (a file that does not read, too few poses) is reported and left out; the
others go on.

The outputs, built in a temporary folder and moved into ``OUT`` whole (:func:`manipcal.io.files.
output_folder`)::

    OUT/units/UNIT/...        each unit's calibrate outputs (calibration.json, report.md, ...)
    OUT/fleet_prior.json      the fleet's prior (manipcal calibrate --prior, manipcal plan --prior)
    OUT/fleet_report.md, fleet_report.json, fleet_spread.png

On a cluster the same call splits into the same three steps (docs/fleet.md): one job per unit
(``manipcal calibrate UNIT.csv --out units/UNIT``, an array job), then one job after them all
(``manipcal fleet prior units/*/calibration.json``).
"""
from __future__ import annotations

import json
import logging
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..io.files import output_folder, write_text_atomic

log = logging.getLogger(__name__)

#: Units per parameter row of the spread plot's panels.
PLOT_PARAMS_PER_PANEL = 24


def unit_files(folder) -> list[Path]:
    """The units' tracker CSVs of ``folder`` (``*.csv``, sorted by name).

    Raises
    ------
    CalibrationError
        Not a folder, or no CSV in it.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f"{folder}: expected a folder of the units' tracker CSVs (one file a unit)")
    files = sorted(p for p in folder.glob("*.csv") if p.is_file())
    if not files:
        raise CalibrationError(f"{folder}: no *.csv in it; expected one tracker CSV a unit")
    return files


def calibrate_unit(job: tuple) -> dict:
    """One unit's ``calibrate`` (a process pool's task): ``job = (csv, out, urdf, tip, seed, plots)``.

    Returns
    -------
    dict
        ``name``, ``csv``, ``ok`` and, when it worked, ``calibration`` (its path), ``selected``,
        ``named`` (the effects named), ``n_poses``, ``cv_mm``, ``wall_s``, ``cpu_s`` (the
        process's CPU time for it); else ``error``.
    """
    csv, out, urdf, tip, seed, plots = job
    logging.getLogger("manipcal").setLevel(logging.WARNING)   # a worker's steps: not on the terminal
    from ..arm.robot import load_robot
    from ..io.tracker import read_tracker_csv
    from ..pipeline.run import run_calibrate

    t0, c0 = time.perf_counter(), time.process_time()
    name = Path(csv).stem
    try:
        robot = load_robot(urdf, tip)
        data = read_tracker_csv(csv, robot.n_joints, robot.lower, robot.upper, joint_types=robot.joint_types())
        res = run_calibrate(robot, data, out, seed=seed, plots=plots)
    except CalibrationError as exc:
        return {"name": name, "csv": str(csv), "ok": False, "error": " ".join(str(exc).split())}
    rep = res.report
    return {"name": name, "csv": str(csv), "ok": True, "calibration": str(Path(out) / "calibration.json"),
            "selected": rep["selected"], "n_poses": rep["n_poses"],
            "named": [d["effect"] for d in rep["decisions"] if d["status"] == "named"],
            "cv_mm": rep["models"][-1]["cv_mean_mm"], "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0}


def calibrate_fleet(folder, out=None, *, urdf: str = "iiwa7", tip: str | None = None, jobs: int = 1, seed: int = 0,
                    plots: bool = False, force: bool = False) -> dict:
    """Calibrate every unit of ``folder`` in ``jobs`` processes, then the fleet (module docstring).

    Parameters
    ----------
    folder : path-like
        The units' tracker CSVs.
    out : path-like, optional
        Output folder (default ``FOLDER_fleet`` beside ``folder``).
    urdf, tip : str
        The robot model (as ``calibrate --urdf --tip``).
    jobs : int
        Worker processes (1: in this process, one after the other).
    seed : int
        Every unit's ``calibrate --seed``.
    plots : bool
        Each unit's plots (the fleet's spread plot is always drawn).
    force : bool
        Replace an ``out`` that is not a manipcal output.

    Returns
    -------
    dict
        ``units`` (per unit, :func:`calibrate_unit`'s), ``fleet`` (the :class:`FleetPrior`, or None
        when fewer than two units calibrated), ``wall_s`` of the units' part, ``summary`` (text).
    """
    from ..arm.calibration import load_calibration
    from .prior import MIN_UNITS, estimate_fleet, summary

    folder = Path(folder)
    files = unit_files(folder)
    out = Path(out) if out is not None else folder.parent / f"{folder.name}_fleet"
    if jobs < 1:
        raise CalibrationError(f"--jobs: expected a positive number of processes, got {jobs}")
    with output_folder(out, command="fleet calibrate", force=force, inputs={"DIR": folder}) as tmp:
        (tmp / "units").mkdir()
        tasks = [(str(f), str(tmp / "units" / f.stem), urdf, tip, seed, plots) for f in files]
        log.info(f"{len(files)} unit(s) of {folder}, {jobs} process(es)")
        t0 = time.perf_counter()
        if jobs == 1:
            units = [calibrate_unit(t) for t in tasks]
        else:
            # spawned, not forked: a fork of a process with threads (a caller's BLAS pool, a plot
            # worker's pipe reader) can copy a lock some thread holds, and the child waits on it for
            # ever (seen: the workers of a pytest run hung at 0 s CPU)
            with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
                units = list(pool.map(calibrate_unit, tasks))
        wall = time.perf_counter() - t0
        for u in units:
            log.info(f"{u['name']}: " + (f"{u['selected']} ({u['n_poses']} poses, CV {u['cv_mm']:.4f} mm)" if u["ok"]
                                         else f"failed: {u['error']}"))
        ok = [u for u in units if u["ok"]]
        fleet = None
        cals = [load_calibration(u["calibration"]) for u in ok]
        for u in ok:   # where it will be, in OUT
            u["calibration"] = f"units/{u['name']}/calibration.json"
        if len(ok) >= MIN_UNITS:
            fleet = estimate_fleet(cals, [u["name"] for u in ok])
            fleet.save(tmp / "fleet_prior.json")
            plot = write_spread_plot(tmp / "fleet_spread.png", fleet, cals, [u["name"] for u in ok])
        else:
            plot = None
        rep = fleet_report(units, fleet, wall, jobs, plot)
        write_text_atomic(tmp / "fleet_report.json", json.dumps(rep, indent=1, default=_default) + "\n")
        write_text_atomic(tmp / "fleet_report.md", fleet_markdown(rep))
    text = (f"{len(ok)} of {len(units)} unit(s) calibrated in {wall:.1f} s ({jobs} process(es)); "
            + (summary(fleet, out / "fleet_prior.json") if fleet is not None else
               f"fewer than {MIN_UNITS} calibrated: no fleet prior")
            + f"\nfleet report: {out / 'fleet_report.md'}")
    return {"units": units, "fleet": fleet, "wall_s": wall, "summary": text, "out": out}


def fleet_report(units: list[dict], fleet, wall_s: float, jobs: int, plot) -> dict:
    """The fleet report's content (JSON-ready): the units, the spread per parameter, the findings
    and the outlying units."""
    rep = {"units": units, "jobs": jobs, "wall_s": wall_s, "plot": plot, "n_units": len(units),
           "n_calibrated": sum(u["ok"] for u in units)}
    if fleet is None:
        return rep
    d = fleet.to_json()
    rep.update(parameters=d["parameters"], findings=d["findings"], shrinkage=fleet.shrinkage,
               inflation=fleet.inflation,
               outlying=[{"name": u["name"], "blocks": u.get("unusual_blocks", []),
                          "own_effects": u["own_effects"]} for u in fleet.units if u["outlying"]])
    return rep


def fleet_markdown(rep: dict) -> str:
    """``fleet_report.md``."""
    from .prior import shown_unit

    lines = ["# Fleet report", "",
             f"{rep['n_calibrated']} of {rep['n_units']} units calibrated ({rep['jobs']} process(es), "
             f"{rep['wall_s']:.1f} s).", ""]
    failed = [u for u in rep["units"] if not u["ok"]]
    if failed:
        lines += ["Failed (left out of the fleet):", ""] + [f"- `{u['csv']}`: {u['error']}" for u in failed] + [""]
    if "parameters" not in rep:
        return "\n".join(lines + ["Fewer than two units calibrated: no fleet prior.", ""])
    lines += ["## What every unit shares", ""]
    lines += [f"- {f['text']}" for f in rep["findings"]] or ["No systematic deviation from the URDF shared by the fleet."]
    lines += ["", "## Outlying units", ""]
    if rep["outlying"]:
        for u in rep["outlying"]:
            lines.append(f"- **{u['name']}**: " + "; ".join(
                [f"block {b} beyond the 99th percentile over the number of blocks" for b in u["blocks"]]
                + [f"{e}, which the fleet lacks" for e in u["own_effects"]]))
    else:
        lines.append("None: every unit lies within its fleet (per block, its Mahalanobis distance below the 99th "
                     "percentile over the number of blocks, and no effect the fleet lacks).")
    lines += ["", "## The spread of every parameter", "",
              f"Unit-to-unit covariance shrunk towards its diagonal by {rep['shrinkage']:.2f}; the prior of a new unit "
              f"is widened {rep['inflation']:.2f}x for the number of units. *Share*: the fleet mean's part of "
              "mean^2 + spread^2.", ""]
    if rep.get("plot"):
        lines += [f"![spread]({rep['plot']})", ""]
    lines += ["| parameter | block | mean | unit spread | prior std | generic std | share | units |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for p in rep["parameters"]:
        m, u = shown_unit(p["mean"], p["unit"])
        s, _ = shown_unit(p["unit_spread"], p["unit"])
        sd, _ = shown_unit(p["prior_std"], p["unit"])
        g, _ = shown_unit(p["generic_std"], p["unit"])
        lines.append(f"| `{p['name']}` | {p['block']} | {m:+.4g} {u} | {s:.3g} | {sd:.3g} | {g:.3g} | "
                     f"{p['share']:.0%} | {p['n_units']} |")
    lines += ["", "## Units", "", "| unit | model | poses | CV [mm] | s |", "|---|---|---:|---:|---:|"]
    for u in rep["units"]:
        if u["ok"]:
            lines.append(f"| {u['name']} | {u['selected']} | {u['n_poses']} | {u['cv_mm']:.4f} | {u['wall_s']:.1f} |")
    return "\n".join(lines) + "\n"


def write_spread_plot(path: Path, fleet, cals, names) -> str:
    """Every unit's value of every fleet parameter, in the parameter's generic prior sigmas, with
    the fleet mean and its +-2 unit spread band; outlying units in red. Returns the file name."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = fleet.generic_std()
    # the mass parts of a compliance trade against its stiffness on any poses (the split is the
    # generic prior's in the units' fits): their fleet mean is no unit's value; left out of the plot
    shown = [k for k, b in enumerate(fleet.blocks) if not b.endswith("+mass")]
    F = len(shown)
    outlying = {u["name"] for u in fleet.units if u["outlying"]}
    panels = int(np.ceil(F / PLOT_PARAMS_PER_PANEL))
    fig, axes = plt.subplots(panels, 1, figsize=(12, 3.2 * panels), squeeze=False)
    spread = np.sqrt(np.clip(np.diag(fleet.population), 0.0, None))
    for p, ax in enumerate(axes[:, 0]):
        ks = shown[p * PLOT_PARAMS_PER_PANEL: (p + 1) * PLOT_PARAMS_PER_PANEL]
        for x0, k in enumerate(ks):
            m, s = fleet.mean[k] / g[k], spread[k] / g[k]
            ax.add_patch(plt.Rectangle((x0 - 0.35, m - 2 * s), 0.7, 4 * s, color="0.85", zorder=0))
            ax.plot([x0 - 0.35, x0 + 0.35], [m, m], color="k", lw=1.5, zorder=2)
            for cal, nm in zip(cals, names):
                sp = cal.model.space().names
                if fleet.names[k] in sp:
                    v = cal.x[sp.index(fleet.names[k])] / g[k]
                    ax.plot(x0, v, ".", color="tab:red" if nm in outlying else "tab:blue", ms=4, zorder=3)
        ax.set_xticks(range(len(ks)))
        ax.set_xticklabels([fleet.names[k] for k in ks], rotation=60, ha="right", fontsize=7)
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_ylabel("value / generic prior sigma")
    axes[0, 0].set_title(f"fleet of {fleet.n_units}: every unit's value (red: outlying units), the fleet mean "
                         "(black) and +-2 unit spread (grey); mass parts not shown")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))
