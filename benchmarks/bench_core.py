"""Speed and memory of manipcal's arm core: Jacobian, diagnosis, prediction, peak memory.

Each ``bench_*`` function returns a dict (JSON-ready) with its figures; ``benchmarks/run.py``
prints and saves them. Run this file with ``--memory-child N`` to get one diagnosis's peak RSS
(used by :func:`bench_memory` in a fresh subprocess, so earlier work does not inflate the peak),
or with ``--cli-child CSV OUT`` for one default ``python -m manipcal calibrate`` run's wall time
and peak RSS (:func:`bench_series_a`).
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import argparse
import cProfile
import io
import json
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import manipcal
from manipcal.arm.model import ArmModel
from manipcal.arm.calibration import Calibration
from manipcal.diagnosis.search import diagnose
from manipcal.effects import ErrorFrames, error_frame_names
from manipcal.effects.effect import PoseSet

#: Central-difference step [m or rad]: truncation ~h^2/6 |p'''| ~ 2e-11 m (lever ~1 m) and
#: round-off ~eps |p| / h ~ 2e-11 m, so both Jacobians should agree to ~1e-10 m per unit.
FD_STEP = 1e-5


def bench_jacobian(n_poses: int = 800, seed: int = 0) -> dict:
    """Analytic identification Jacobian against central finite differences.

    iiwa, full error frames (6 per joint, 42) + the tool (3): 45 columns, base frame (the
    registration columns are zero there and left out). Evaluated at a perturbed point (error
    twists ~1 mrad / 1 mm, so the ``Jexp6`` factors are exercised) on random poses; the maps are
    computed once and shared by both.
    """
    robot = bc.iiwa()
    rng = np.random.default_rng(seed)
    n = robot.n_joints
    model = ArmModel(robot, ("0",), (ErrorFrames(tuple(error_frame_names(n, "full"))),))
    lo, hi = robot.lower, robot.upper
    poses = PoseSet(rng.uniform(lo, hi, (n_poses, n)) * 0.9, np.zeros(n_poses, dtype=int))
    P = len(model.space())
    x = np.zeros(P)
    x[6:9] = [0.01, -0.02, 0.05]
    x[9:] = rng.normal(0.0, 1e-3, P - 9)
    cols = np.arange(6, P)  # tool + error frames
    maps = model.maps(poses)

    def analytic():
        return model.evaluate(x, poses, maps, jacobian=True, frame="base")[1][:, :, cols]

    def numeric():
        J = np.empty((n_poses, 3, len(cols)))
        for k, c in enumerate(cols):
            xp, xm = x.copy(), x.copy()
            xp[c] += FD_STEP
            xm[c] -= FD_STEP
            pp = model.evaluate(xp, poses, maps, jacobian=False, frame="base")[0]
            pm = model.evaluate(xm, poses, maps, jacobian=False, frame="base")[0]
            J[:, :, k] = (pp - pm) / (2 * FD_STEP)
        return J

    t_a, Ja = bc.best_time(analytic, 3)
    t_n, Jn = bc.best_time(numeric, 1)
    diff = np.abs(Ja - Jn)
    return {"n_poses": n_poses, "n_params": len(cols), "fd_step": FD_STEP,
            "analytic_s": t_a, "finite_diff_s": t_n, "speedup": t_n / t_a,
            "max_abs_diff": float(diff.max()), "max_abs_entry": float(np.abs(Ja).max()),
            "load": bc.load()}


def bench_diagnosis(sizes=(100, 400, 800, 3000), scenario: str = "geometry+compliance", seed: int = 0,
                    target_s: float = 60.0) -> dict:
    """Wall time of the full diagnosis against the number of poses (simulated iiwa)."""
    robot = bc.iiwa()
    rows = []
    for n in sizes:
        _, poses, p = bc.simulated_all(scenario, n, seed, robot)
        t0 = time.perf_counter()
        diag = diagnose(robot, poses, p, ("0",), seed=seed)
        dt = time.perf_counter() - t0
        rows.append({"n_poses": n, "wall_s": dt, "selected": diag.selected.name,
                     "cv_mm": diag.selected.cv_m * 1e3, "load": bc.load()})
    t800 = next((r["wall_s"] for r in rows if r["n_poses"] == 800), None)
    return {"scenario": scenario, "rows": rows, "target_s_800": target_s,
            "met": None if t800 is None else bool(t800 < target_s)}


def _fk_loop(robot, Q: np.ndarray) -> np.ndarray:
    """Nominal flange positions by one ``pin.framesForwardKinematics`` per pose (the reference)."""
    model = robot.model
    data = model.createData()
    out = np.empty((len(Q), 3))
    for k, q in enumerate(Q):
        pin.framesForwardKinematics(model, data, q)
        out[k] = data.oMf[robot.tip_id].translation
    return out


def _profile(fn, top: int = 10) -> list[str]:
    """The ``top`` functions by own time of one call (cProfile), as printed lines."""
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    lines = [ln.rstrip() for ln in buf.getvalue().splitlines() if ln.strip()]
    start = next((i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls")), 0)
    return lines[start: start + top + 1]


def bench_prediction(batch_sizes=(1000, 10000), n_loop: int = 1000, n_fit: int = 400, seed: int = 0) -> dict:
    """Throughput of ``Calibration.predict`` against a plain Pinocchio FK loop [poses/s].

    Two calibrations fitted on ``n_fit`` simulated poses (geometry + compliance scenario), each
    saved and reloaded with ``manipcal.load_calibration``: the diagnosis's selected model
    (joint offsets + identifiable error frames + compliance@2) and its geometry step alone.
    ``predict`` is timed batched (N poses in one call) and one pose per call in a loop, and
    ``Calibration.point_predictor()`` (the fitted geometry baked into a Pinocchio model,
    :mod:`manipcal.arm.predictor`) one pose per call; the reference is
    ``pin.framesForwardKinematics`` per pose on the nominal model, timed in alternation with
    each case (``bench_common.paired_best_times``, best of 2-7 rounds).
    Target: batched calibrated prediction at least half the FK-loop throughput. Where the time
    goes: cProfile of one batched call (N = max of ``batch_sizes``) and of 200 one-pose calls,
    the top functions by own time (``profiles``).
    """
    robot, poses, p = bc.simulated_all("geometry+compliance", n_fit, seed)
    diag = diagnose(robot, poses, p, ("0",), seed=seed)
    steps = [diag.selected] + [s for s in diag.steps if s.name == "geometry" and s is not diag.selected]
    rng = np.random.default_rng(seed + 5)
    Q = rng.uniform(robot.lower, robot.upper, (max(batch_sizes), robot.n_joints)) * 0.9
    Ql = Q[:n_loop]
    rows, profiles = [], {}
    for step in steps:
        with tempfile.TemporaryDirectory(prefix="bench_cal_") as tmp:
            Calibration(step.model, step.x).save(Path(tmp) / "calibration.json")
            cal = manipcal.load_calibration(Path(tmp) / "calibration.json")
        point = cal.point_predictor()
        cases = [(f"batched N={N}", N, (lambda N=N: _fk_loop(robot, Q[:N])), (lambda N=N: cal.predict(Q[:N])), 5)
                 for N in batch_sizes]
        cases += [(f"one pose per call x{n_loop}", n_loop, lambda: _fk_loop(robot, Ql),
                   lambda: [cal.predict(q) for q in Ql], 2),
                  (f"point_predictor x{n_loop}", n_loop, lambda: _fk_loop(robot, Ql),
                   lambda: [point(q) for q in Ql], 7)]
        for case, N, fk, pred, repeat in cases:
            t_fk, t_cal = bc.paired_best_times(fk, pred, repeat)
            rows.append({"model": step.name, "case": case, "n": N, "fk_loop_per_s": N / t_fk,
                         "predict_per_s": N / t_cal, "ratio": t_fk / t_cal})
        profiles[step.name] = {"batched": _profile(lambda: cal.predict(Q)),
                               "one_pose": _profile(lambda: [cal.predict(q) for q in Ql[:200]])}
    batched = [r for r in rows if r["case"].startswith("batched")]
    one = [r for r in rows if r["case"].startswith("one pose")]
    point = [r for r in rows if r["case"].startswith("point_predictor")]
    return {"rows": rows, "target_ratio": 0.5,
            "met_batched": bool(min(r["ratio"] for r in batched) >= 0.5),
            "met_one_pose": bool(min(r["ratio"] for r in one) >= 0.5),
            "met_point_predictor": bool(min(r["ratio"] for r in point) >= 0.5),
            "profiles": profiles, "load": bc.load()}


def vm_kib(key: str) -> int:
    """A ``/proc/self/status`` figure [KiB] (``VmRSS``, ``VmHWM``: the peak RSS of this process).

    ``VmHWM`` belongs to the address space created by ``execve``, so unlike ``ru_maxrss`` (kept
    across ``execve``, hence the parent's peak when the child was started by vfork) it measures
    the child alone. Falls back to ``ru_maxrss`` off Linux.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _memory_child(n: int, seed: int = 0) -> dict:
    """Peak RSS of one diagnosis of ``n`` simulated poses (run in a fresh process)."""
    robot, poses, p = bc.simulated_all("geometry+compliance", n, seed)
    before = vm_kib("VmHWM")
    t0 = time.perf_counter()
    diagnose(robot, poses, p, ("0",), seed=seed)
    dt = time.perf_counter() - t0
    after = vm_kib("VmHWM")
    return {"n_poses": n, "peak_rss_mb": after / 1024, "before_diagnosis_mb": before / 1024,
            "diagnosis_increase_mb": (after - before) / 1024, "wall_s": dt}


def bench_memory(sizes=(800, 3000)) -> dict:
    """Peak memory (``VmHWM``, the peak RSS) of the diagnosis, each size in its own subprocess."""
    rows = []
    for n in sizes:
        proc = subprocess.run(bc.module_command("bench_core", "--memory-child", n),
                              capture_output=True, text=True, timeout=1800, cwd=bc.REPO)
        if proc.returncode != 0:
            rows.append({"n_poses": n, "error": proc.stderr.strip().splitlines()[-1:]})
            continue
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return {"rows": rows, "load": bc.load()}


#: Issue 13 point 6 ("linear cost"): the default run on IPA series A (11911 poses, orientations).
SERIES_A_TARGET_S = 30.0
SERIES_A_TARGET_MB = 600.0


def _cli_child(csv: str, out: str) -> dict:
    """The default ``python -m manipcal calibrate CSV --urdf ur10 --tip tool0 --no-plots`` in this
    (fresh) process: its wall time from the command line to the written outputs, and the peak RSS."""
    import contextlib

    from manipcal.__main__ import main as cli

    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = cli(["calibrate", csv, "--urdf", "ur10", "--tip", "tool0", "--no-plots", "--out", out])
    dt = time.perf_counter() - t0
    report = json.loads((Path(out) / "report.json").read_text())
    return {"n_poses": report["n_poses"], "rc": rc, "wall_s": dt, "peak_rss_mb": vm_kib("VmHWM") / 1024,
            "selected": report["selected"], "suggested_effects": report["suggested_effects"]}


def bench_series_a(sizes=(1500, 3000, 6000, None)) -> dict:
    """The default calibrate run on IPA series A (its first n poses; None: all), each in a fresh
    subprocess: the run's wall time (``wall_s``; ``process_s`` adds interpreter start-up and
    imports) and the process's peak RSS (``VmHWM``). The IPA file is converted to a tracker CSV
    in a temporary folder (the data folder is never written)."""
    from manipcal.io.ipa import import_ipa

    if not bc.IPA_SERIES_A.is_file():
        return {"rows": [], "skipped": f"IPA series A not found at {bc.IPA_SERIES_A}: skipped"}
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_series_a_") as tmp:
        full = Path(tmp) / "A.csv"
        n_all = import_ipa(bc.IPA_SERIES_A, full)
        lines = full.read_text().splitlines(keepends=True)
        for n in sizes:
            csv = full
            if n is not None and n < n_all:
                csv = Path(tmp) / f"A_{n}.csv"
                csv.write_text("".join(lines[: n + 1]))
            out = Path(tmp) / f"out_{n}"
            t0 = time.perf_counter()
            proc = subprocess.run(bc.module_command("bench_core", "--cli-child", csv, out),
                                  capture_output=True, text=True, timeout=3600, cwd=bc.REPO)
            process_s = time.perf_counter() - t0
            if proc.returncode != 0:
                rows.append({"n_poses": n or n_all, "error": proc.stderr.strip().splitlines()[-1:]})
                continue
            rows.append(dict(json.loads(proc.stdout.strip().splitlines()[-1]), process_s=process_s, load=bc.load()))
    full_row = next((r for r in rows if r.get("n_poses") == n_all and "error" not in r), None)
    met = None if full_row is None else bool(full_row["process_s"] <= SERIES_A_TARGET_S
                                             and full_row["peak_rss_mb"] <= SERIES_A_TARGET_MB)
    return {"rows": rows, "met": met, "target_s": SERIES_A_TARGET_S, "target_mb": SERIES_A_TARGET_MB}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="child process of bench_memory / bench_series_a")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--memory-child", type=int, metavar="N")
    group.add_argument("--cli-child", nargs=2, metavar=("CSV", "OUT"))
    args = parser.parse_args(argv)
    if args.cli_child:
        print(json.dumps(_cli_child(*args.cli_child)))
    else:
        print(json.dumps(_memory_child(args.memory_child)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
