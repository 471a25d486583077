#!/usr/bin/env python3
"""Acceptance figures of issue 13 ("diagnosis that holds on real measured data").

    python -m benchmarks.real_data_diagnosis [--only ur10,few,outliers,scale] [--seeds 0 1 2 3]
                                             [--json benchmarks/results/real_data_diagnosis.json]

Every figure goes through the default product path, ``manipcal.pipeline.run.run_calibrate(robot,
data, out)`` without ``effects=`` (the diagnosis; only ``plots=False`` and, where stated,
``test_fraction``), and is read from the returned ``Result``: ``.report``, ``.calibration``
(``predict``, ``model.effects`` labels) and ``report.get("outliers", [])`` (absent: none flagged).
A run that raises is recorded with its error and fails its targets.

Sections:

* ``ur10``: IPA UR10 series C, 300 random training poses (``default_rng(seed).choice``, seeds
  0..4); the calibration predicts the other 2473 poses of C and all of series B (same station).
  Targets: rest of C mean <= 0.30 mm and max <= 1.6 mm, B mean <= 0.70 mm, ``compliance@2`` in
  the model.
* ``few``: simulated iiwa, N = 20, 30, 50 training poses (``test_fraction=0``), 600 more
  predicted; "compliant" (hidden compliance on joints 2 and 4, each sized as
  ``hidden_effect_scenario`` sizes it) and "geometric" (SimSpec defaults). Held-out mean
  error / noise floor. Targets: <= 1.3 at N = 30, <= 2 at N = 20, both kinds, every seed.
* ``outliers``: the hidden-compliance iiwa of ``hidden_effect_scenario`` with 400 + 600 poses;
  12 of the 400 training rows (3 %) moved 5 mm; default ``test_fraction``. Held-out ratio on the
  600, recall of the bad rows in ``report["outliers"]``, good rows flagged; also clean.
  Targets: ratio <= 1.15, recall >= 80 %, <= 2 good rows flagged.
* ``scale``: IPA series A, all 11,911 poses and the first 3000, each in a fresh subprocess: wall
  time of ``run_calibrate``, the child's start-up (interpreter + imports, to its first line) and
  peak RSS (``VmHWM``). Targets: <= 30 s and <= 600 MB at 11,911 poses.

The JSON is merged section by section into ``--json`` (written atomically), each section with
its commit, date and load; the script prints one markdown table per section and the targets.
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from manipcal.pipeline.run import run_calibrate  # noqa: E402
from manipcal.arm.robot import load_robot  # noqa: E402
from manipcal.arm.simulate import (IIWA_HIDDEN_JOINTS, SimSpec, compliant_scenario,  # noqa: E402
                               hidden_effect_scenario, simulate)
from manipcal.io.tracker import TrackerData  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "real_data_diagnosis.json"
SECTIONS = ("ur10", "few", "outliers", "scale")
FEW_N = (20, 30, 50)
N_TEST_SIM = 600
COMPLIANT_JOINTS = (2, 4)
NON_PHYSICAL = ("geometry", "joint_offset")


# --- shared ----------------------------------------------------------------------------------

def calibrate(robot, data: TrackerData, **kw) -> tuple[object | None, float, str | None]:
    """One default ``run_calibrate`` (the diagnosis) into a temporary folder.

    Parameters
    ----------
    robot : manipcal.Robot
    data : TrackerData
    **kw
        ``test_fraction`` only, where a section says so.

    Returns
    -------
    result : Result or None
        None when the run raised.
    wall_s : float
    error : str or None
        ``"Type: message"`` of the exception.
    """
    with tempfile.TemporaryDirectory(prefix="bench13_") as out:
        t0 = time.perf_counter()
        try:
            res = run_calibrate(robot, data, out, plots=False, **kw)
        except Exception as exc:  # the code under test changes: record, do not stop the benchmark
            return None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
        return res, time.perf_counter() - t0, None


def model_summary(res) -> dict:
    """Selected model, effect labels and physical findings of a run, read defensively.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``selected``, ``labels`` (the calibration model's effect labels, in order, once each),
        ``physical_findings`` (``[effect, joint, value, unit, gain_mm]`` of every finding that is
        not geometry or a joint offset), ``n_outliers_flagged``.
    """
    labels = list(dict.fromkeys(e.label for e in res.calibration.model.effects))
    findings = [[f.get("effect"), f.get("joint"), f.get("value"), f.get("unit"), f.get("gain_mm")]
                for f in res.report.get("findings", []) or [] if f.get("effect") not in NON_PHYSICAL]
    return {"selected": res.report.get("selected"), "labels": labels, "physical_findings": findings,
            "n_outliers_flagged": len(res.report.get("outliers", []) or [])}


def sim_data(cols: dict, idx: np.ndarray) -> TrackerData:
    """Tracker data of simulated rows ``idx`` (as ``manipcal simulate`` writes them; rows 1-based).

    Parameters
    ----------
    cols : dict
        The columns of :func:`manipcal.arm.simulate.simulate`.
    idx : ndarray of int

    Returns
    -------
    TrackerData
    """
    return TrackerData(q=cols["q"][idx], p=cols["p"][idx], station=cols["station"][idx], temp_c=cols["temp_c"][idx],
                       rot=cols["rot"][idx], direction=cols["direction"][idx], source="",
                       rows=np.arange(1, len(idx) + 1))


def held_out_ratio(cal, cols: dict, truth, test: np.ndarray) -> tuple[float, float]:
    """Held-out mean distance error of a calibration and its ratio to the noise floor.

    Parameters
    ----------
    cal : Calibration
    cols : dict
        Simulated columns.
    truth : manipcal.arm.simulate.Truth
    test : ndarray of int
        Held-out rows.

    Returns
    -------
    mean_mm : float
    ratio : float
        ``mean_mm`` over the floor: the mean distance between the true and the measured points.
    """
    p = cal.predict(cols["q"][test], station=cols["station"][test], temp_c=cols["temp_c"][test],
                    direction=cols["direction"][test])
    mean_mm = float(np.linalg.norm(p - cols["p"][test], axis=1).mean() * 1e3)
    floor_mm = float(np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean() * 1e3)
    return mean_mm, mean_mm / floor_mm


# --- sections --------------------------------------------------------------------------------

def ur10_c300_runs(seeds):
    """The default calibration of the IPA UR10 on 300 random poses of series C, per seed.

    The draw is ``ur10_common.train_split``; the training data keep the approach directions of
    the whole series' order, as the predictions on the other poses use them. Shared by the
    diagnosis, compensation and u95 benchmarks, so they report the same calibrations.

    Parameters
    ----------
    seeds : iterable of int

    Yields
    ------
    tuple
        ``(seed, C, B, rest, result, wall_s, error)``: the loaded series C and B
        (``ur10_common.Series``), the indices of C not drawn, and :func:`calibrate`'s outputs.
    """
    from benchmarks import ur10_common as uc

    robot = uc.ur10()
    C, B = uc.load_series("C"), uc.load_series("B")
    for seed in seeds:
        train, rest = uc.train_split(C.data.n, uc.N_TRAIN, seed)
        tr = C.subset(train)
        res, wall, err = calibrate(robot, dataclasses.replace(tr.data, direction=tr.poses.direction))
        yield seed, C, B, rest, res, wall, err


def bench_ur10(seeds=range(5)) -> dict:
    """IPA UR10: 300 random poses of series C in, the rest of C and series B predicted.

    The training data keep the approach directions of the whole series' order (the robot came
    to each pose from the one before it in the file), as the predictions use them.

    Parameters
    ----------
    seeds : iterable of int
        Seeds of the 300-pose draws.

    Returns
    -------
    dict
        ``rows``: per seed the errors [mm], the selected model, its labels, wall time.
    """
    from benchmarks import ur10_common as uc

    rows = []
    for seed, C, B, rest, res, wall, err in ur10_c300_runs(seeds):
        row = {"seed": seed, "wall_s": wall, "load": bc.load()}
        if err:
            row["error"] = err
        else:
            eC, eB = uc.errors_mm(res.calibration, C.subset(rest)), uc.errors_mm(res.calibration, B)
            row.update(model_summary(res), rest_C_mean_mm=float(eC.mean()), rest_C_max_mm=float(eC.max()),
                       n_rest_C=int(eC.size), B_mean_mm=float(eB.mean()), B_max_mm=float(eB.max()), n_B=int(eB.size))
            row["compliance2"] = any(lab.startswith("compliance@2") for lab in row["labels"])
        rows.append(row)
        _progress("ur10", row)
    return {"rows": rows}


def compliant_spec(robot, n_poses: int, seed: int) -> SimSpec:
    """Hidden compliance on joints 2 and 4, each moving the reflector ~0.3 mm at its lever
    (:func:`manipcal.arm.simulate.compliant_scenario`)."""
    return compliant_scenario(robot, n_poses, seed, COMPLIANT_JOINTS)


def bench_few(seeds=range(4), sizes=FEW_N) -> dict:
    """Few training poses: held-out error / noise floor of the default diagnosis.

    Parameters
    ----------
    seeds : iterable of int
        SimSpec seeds.
    sizes : tuple of int
        Training poses N (``test_fraction=0``); 600 more are predicted.

    Returns
    -------
    dict
        ``rows``: per kind, N and seed the ratio, the selected model and its physical findings.
    """
    robot = load_robot("iiwa7")
    rows = []
    for kind in ("compliant", "geometric"):
        for seed in seeds:
            for n in sizes:
                total = n + N_TEST_SIM
                spec = compliant_spec(robot, total, seed) if kind == "compliant" else SimSpec(n_poses=total, seed=seed)
                cols, truth = simulate(robot, spec)
                res, wall, err = calibrate(robot, sim_data(cols, np.arange(n)), test_fraction=0)
                row = {"kind": kind, "n": n, "seed": seed, "wall_s": wall,
                       "hidden": {str(j): c for j, c in spec.compliance.items()}}
                if err:
                    row["error"] = err
                else:
                    mean_mm, ratio = held_out_ratio(res.calibration, cols, truth, np.arange(n, total))
                    row.update(model_summary(res), test_mean_mm=mean_mm, ratio=ratio)
                rows.append(row)
                _progress("few", row)
    return {"rows": rows}


def bench_outliers(seeds=range(4), n_train: int = 400, n_bad: int = 12, shift_m: float = 5e-3) -> dict:
    """Gross errors in the training rows: are they flagged, does the prediction hold?

    Parameters
    ----------
    seeds : iterable of int
        Scenario seeds (``hidden_effect_scenario(robot, "compliance", seed)``).
    n_train : int
        Training rows (the default ``test_fraction`` holds out a share of them for the report).
    n_bad : int
        Rows moved (by ``default_rng(seed + 100)``) by ``shift_m`` in a uniform random direction.
    shift_m : float [m]

    Returns
    -------
    dict
        ``rows``: per seed and case (clean / outliers) the held-out ratio, recall, good rows flagged.
    """
    robot = load_robot("iiwa7")
    rows = []
    for seed in seeds:
        joint, spec = hidden_effect_scenario(robot, "compliance", seed, joints=IIWA_HIDDEN_JOINTS["compliance"])
        cols, truth = simulate(robot, dataclasses.replace(spec, n_poses=n_train + N_TEST_SIM))
        rng = np.random.default_rng(seed + 100)
        bad = np.sort(rng.choice(n_train, n_bad, replace=False))
        u = rng.normal(size=(n_bad, 3))
        shift = shift_m * u / np.linalg.norm(u, axis=1, keepdims=True)
        for case in ("clean", "outliers"):
            data = sim_data(cols, np.arange(n_train))
            if case == "outliers":
                p = data.p.copy()
                p[bad] += shift
                data = dataclasses.replace(data, p=p)
            res, wall, err = calibrate(robot, data)
            row = {"case": case, "seed": seed, "hidden_joint": joint, "wall_s": wall,
                   "bad_rows": (bad + 1).tolist() if case == "outliers" else []}
            if err:
                row["error"] = err
            else:
                mean_mm, ratio = held_out_ratio(res.calibration, cols, truth, np.arange(n_train, n_train + N_TEST_SIM))
                flagged = sorted(int(o["row"]) for o in res.report.get("outliers", []) or [])
                bad_rows = set(row["bad_rows"])
                row.update(model_summary(res), test_mean_mm=mean_mm, ratio=ratio, flagged_rows=flagged,
                           flagged_residual_mm=[o.get("residual_mm") for o in res.report.get("outliers", []) or []],
                           n_bad_flagged=len(bad_rows & set(flagged)),
                           recall=len(bad_rows & set(flagged)) / len(bad_rows) if bad_rows else None,
                           n_good_flagged=len(set(flagged) - bad_rows))
            rows.append(row)
            _progress("outliers", row)
    return {"rows": rows}


def bench_scale(sizes=(3000, None)) -> dict:
    """Series A (all poses, and the first 3000) through ``run_calibrate``, each in a fresh process.

    Parameters
    ----------
    sizes : tuple of int or None
        Number of leading rows of series A (None: all).

    Returns
    -------
    dict
        ``rows``: per size the run's wall time, the child's start-up to its first line, its
        total wall time, peak RSS [MB] (before the run and at the end).
    """
    rows = []
    for n in sizes:
        with tempfile.TemporaryFile("w+") as err:
            t0 = time.perf_counter()
            proc = subprocess.Popen(bc.module_command("real_data_diagnosis", "--scale-child", n or 0),
                                    stdout=subprocess.PIPE, stderr=err, text=True, cwd=bc.REPO)
            first = proc.stdout.readline()
            t_first = time.perf_counter() - t0
            rest = proc.stdout.read()
            rc = proc.wait()
            total = time.perf_counter() - t0
            err.seek(0)
            stderr = err.read()
        row = {"n_rows_asked": n or "all", "startup_s": t_first, "child_total_s": total, "load": bc.load()}
        if rc != 0 or not first.startswith("ready"):
            row["error"] = (stderr.strip().splitlines() or [f"exit {rc}"])[-1]
        else:
            row.update(json.loads(rest.strip().splitlines()[-1]))
        rows.append(row)
        _progress("scale", row)
    return {"rows": rows}


def scale_child(n: int) -> None:
    """Child of :func:`bench_scale`: prints ``ready`` after the imports, then one JSON line.

    Parameters
    ----------
    n : int
        Leading rows of series A (0: all).
    """
    from benchmarks.bench_core import vm_kib  # VmHWM: this process's peak alone (not ru_maxrss, see there)

    from benchmarks import ur10_common as uc

    print("ready", flush=True)
    t0 = time.perf_counter()
    data = uc.load_series("A").data
    if n:
        data = data.subset(np.arange(min(n, data.n)))
    robot = uc.ur10()
    load_s = time.perf_counter() - t0
    before = vm_kib("VmHWM")
    res, wall, err = calibrate(robot, data)
    out = {"n_poses": data.n, "load_data_s": load_s, "wall_s": wall, "peak_rss_mb": vm_kib("VmHWM") / 1024,
           "rss_before_run_mb": before / 1024}
    out.update({"error": err} if err else model_summary(res))
    print(json.dumps(out, default=float), flush=True)


# --- targets and tables ----------------------------------------------------------------------

def _ok(rows, key, pred) -> tuple[object, str, bool]:
    """Worst value of ``key`` over ``rows`` and whether ``pred`` holds on every row (errors fail)."""
    vals = [r.get(key) for r in rows]
    good = [v for v in vals if v is not None]
    met = bool(rows) and len(good) == len(rows) and all(pred(v) for v in good)
    n_met = sum(1 for v in good if pred(v))
    return good, f"{n_met}/{len(rows)}", met


def targets(sections: dict) -> list[dict]:
    """The issue's targets on the figures present, each with its worst value and the rows meeting it.

    Parameters
    ----------
    sections : dict
        Section name -> result of its ``bench_*`` function.

    Returns
    -------
    list of dict
        ``{"section", "target", "worst", "rows_met", "met"}``.
    """
    out = []

    def add(sec, what, rows, key, bound, upper=True):
        good, n_met, met = _ok(rows, key, (lambda v: v <= bound) if upper else (lambda v: v >= bound))
        worst = None if not good else (max(good) if upper else min(good))
        out.append({"section": sec, "target": what, "worst": worst, "rows_met": n_met, "met": met})

    if "ur10" in sections:
        rows = sections["ur10"]["rows"]
        add("ur10", "rest of C mean <= 0.30 mm", rows, "rest_C_mean_mm", 0.30)
        add("ur10", "rest of C max <= 1.6 mm", rows, "rest_C_max_mm", 1.6)
        add("ur10", "B mean <= 0.70 mm", rows, "B_mean_mm", 0.70)
        add("ur10", "compliance@2 in model", rows, "compliance2", True, upper=False)
    if "few" in sections:
        rows = sections["few"]["rows"]
        for kind in ("compliant", "geometric"):
            for n, bound in ((30, 1.3), (20, 2.0)):
                sub = [r for r in rows if r["kind"] == kind and r["n"] == n]
                if sub:
                    add("few", f"{kind} N={n}: ratio <= {bound}", sub, "ratio", bound)
    if "outliers" in sections:
        rows = [r for r in sections["outliers"]["rows"] if r["case"] == "outliers"]
        add("outliers", "ratio <= 1.15", rows, "ratio", 1.15)
        add("outliers", "recall >= 80 %", rows, "recall", 0.8, upper=False)
        add("outliers", "<= 2 good rows flagged", rows, "n_good_flagged", 2)
    if "scale" in sections:
        rows = [r for r in sections["scale"]["rows"] if r.get("n_rows_asked") == "all"]
        add("scale", "11,911 poses: run <= 30 s", rows, "wall_s", 30.0)
        add("scale", "11,911 poses: peak RSS <= 600 MB", rows, "peak_rss_mb", 600.0)
    return out


def md_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Markdown table: ``columns`` are (key, header, format) triples; missing cells print '-'.

    Parameters
    ----------
    rows : list of dict
    columns : list of (str, str, str)

    Returns
    -------
    str
    """
    def cell(v, fmt):
        if v is None:
            return "-"
        if isinstance(v, (list, tuple)):
            return ", ".join(map(str, v)) or "none"
        return format(v, fmt) if fmt and not isinstance(v, (str, bool)) else str(v)

    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(k), f) for k, _, f in columns) + " |" for r in rows]
    return "\n".join(lines)


def _findings_text(row: dict) -> str:
    return "; ".join(f"{f[0]}@{f[1]}" for f in row.get("physical_findings", [])) or "none"


TABLES = {
    "ur10": [("seed", "seed", ""), ("rest_C_mean_mm", "rest C mean mm (<= 0.30)", ".3f"),
             ("rest_C_max_mm", "rest C max mm (<= 1.6)", ".3f"), ("B_mean_mm", "B mean mm (<= 0.70)", ".3f"),
             ("B_max_mm", "B max mm", ".3f"), ("compliance2", "compliance@2", ""), ("selected", "selected", ""),
             ("n_outliers_flagged", "flagged", ""), ("wall_s", "wall s", ".1f"), ("error", "error", "")],
    "few": [("kind", "kind", ""), ("n", "N", ""), ("seed", "seed", ""),
            ("ratio", "ratio (N=30 <= 1.3, N=20 <= 2)", ".3f"), ("test_mean_mm", "held-out mean mm", ".4f"),
            ("selected", "selected", ""), ("findings", "physical findings", ""), ("wall_s", "wall s", ".1f"),
            ("error", "error", "")],
    "outliers": [("case", "case", ""), ("seed", "seed", ""), ("hidden_joint", "compliance@", ""),
                 ("ratio", "ratio (<= 1.15)", ".3f"), ("n_bad_flagged", "bad flagged of 12 (>= 10)", ""),
                 ("n_good_flagged", "good flagged (<= 2)", ""), ("selected", "selected", ""),
                 ("wall_s", "wall s", ".1f"), ("error", "error", "")],
    "scale": [("n_poses", "poses", ""), ("wall_s", "run s (<= 30)", ".1f"),
              ("peak_rss_mb", "peak RSS MB (<= 600)", ".0f"), ("rss_before_run_mb", "RSS before run MB", ".0f"),
              ("startup_s", "child start-up s", ".1f"), ("load_data_s", "read data s", ".1f"),
              ("child_total_s", "child total s", ".1f"), ("selected", "selected", ""), ("error", "error", "")],
}


def render(name: str, section: dict) -> str:
    """Markdown table of one section.

    Parameters
    ----------
    name : str
    section : dict

    Returns
    -------
    str
    """
    rows = [dict(r, findings=_findings_text(r)) for r in section["rows"]]
    return (f"### {name} ({section['wall_s']:.0f} s, load {section['load_start']} -> {section['load_end']}, "
            f"commit {section['git']['commit'][:7]})\n\n" + md_table(rows, TABLES[name]))


def render_targets(tgts: list[dict]) -> str:
    """Markdown table of :func:`targets`."""
    return "### targets\n\n" + md_table([dict(t, met="yes" if t["met"] else "NO") for t in tgts], [
        ("section", "section", ""), ("target", "target", ""), ("worst", "worst", ".3f"),
        ("rows_met", "rows met", ""), ("met", "met", "")])


def _progress(section: str, row: dict) -> None:
    keep = {k: v for k, v in row.items() if k not in ("physical_findings", "labels", "hidden", "flagged_residual_mm")}
    print(f"  [{time.strftime('%H:%M:%S')}] {section}: {json.dumps(keep, default=float)}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """Run the chosen sections, merge them into the JSON, print the tables and the targets."""
    ap = bc.section_parser(__doc__, SECTIONS, "seeds of every section run (default: ur10 0..4, few and outliers 0..3)",
                           RESULTS)
    ap.add_argument("--scale-child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.scale_child is not None:
        scale_child(args.scale_child)
        return 0
    runners = {"ur10": lambda: bench_ur10(args.seeds if args.seeds is not None else range(5)),
               "few": lambda: bench_few(args.seeds if args.seeds is not None else range(4)),
               "outliers": lambda: bench_outliers(args.seeds if args.seeds is not None else range(4)),
               "scale": bench_scale}
    doc = bc.run_sections(ap, args.only, SECTIONS, runners, args.json, targets, render)
    print(render_targets(doc["targets"]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
