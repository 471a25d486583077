"""Issue 18: compensation's figures (true-robot accuracy, real UR10, speed).

``python -m benchmarks.compensation [--only iiwa,ur10,speed] [--seeds 0 1 2 3 4]`` merges its
sections into ``benchmarks/results/compensation.json`` (each with its commit and load).

* **iiwa**: per seed, ``manipcal simulate --urdf iiwa7 --poses 100 --effect compliance@2=2e-5
  --fix 3=0 --seed S`` (the same :class:`~manipcal.arm.simulate.SimSpec`), written to a tracker CSV
  and read back as ``calibrate`` reads it, then the default calibration (the diagnosis, as
  ``manipcal calibrate sim.csv --test-fraction 0``). A program taught on the nominal model:
  200 random commands (q3 = 0, 90 % of each range), their targets where the nominal model puts
  the reflector (the true tool point, the true base in the tracker). Compensated with
  ``fixed={3: 0}`` (``--fix 3=0``) and the commands as ``q_near``; the TRUE simulated robot
  (``Truth.robot``, the simulator's own code path, noise-free) is driven to the compensated and
  to the nominal commands. Targets (issue 18): mean <= 0.02 mm, max <= 0.06 mm; the nominal
  miss is reported (the issue expected ~1.5 mm).
* **ur10**: IPA UR10, the default calibration on 300 random poses of series C (seeded as
  ``real_data_diagnosis.py``), then the rest of C and series B compensated: the measured points
  as targets (station C, tracker frame), the commands as ``q_near``, their approach directions
  and temperatures; once more as full-pose targets (the measured probe orientations too).
  Reported: how far the compensated commands move from the commanded ones, and the residuals
  the calibrated model predicts. The robot cannot be re-measured here: the
  figures say what the calibration asks for, not what the robot then does.
* **speed**: a geometry + compliance calibration (the default run on 400 simulated iiwa poses,
  hidden compliance@2), 10,000 position targets on the calibrated model, commands 0.02 rad per
  joint off a solution as the start; ``Calibration.compensate`` batched against the same number
  of plain Pinocchio IK solves (a CLIK loop per target on the nominal model: forwardKinematics,
  ``computeFrameJacobian`` LOCAL_WORLD_ALIGNED at the tool point, damped least-squares full
  step, to the same 1e-9 m), same targets and starts. Target (issue 18): >= 5000 targets/s.
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from manipcal.pipeline.run import run_calibrate  # noqa: E402
from manipcal.arm.robot import load_robot  # noqa: E402
from manipcal.arm.simulate import SimSpec, random_commands, simulate  # noqa: E402
from manipcal.io.tracker import TrackerData, read_tracker_csv, write_tracker_csv  # noqa: E402

RESULTS = bc.REPO / "benchmarks" / "results" / "compensation.json"
SECTIONS = ("iiwa", "ur10", "speed")
N_TARGETS = 200
N_SPEED = 10_000


def _commands(robot, n: int, seed: int, fixed=None) -> np.ndarray:
    return random_commands(robot, n, np.random.default_rng(seed), 0.9, fixed)


def _stats_mm(d_m: np.ndarray) -> dict:
    return {"mean_mm": float(d_m.mean() * 1e3), "max_mm": float(d_m.max() * 1e3)}


def _simulated_calibration(robot, spec: SimSpec, workdir: Path):
    """``manipcal simulate`` + the default ``manipcal calibrate --test-fraction 0``, in-process."""
    cols, truth = simulate(robot, spec)
    n = spec.n_poses
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=cols["temp_c"], rot=cols["rot"],
                       direction=cols["direction"], source="", rows=np.arange(1, n + 1))
    csv = workdir / "sim.csv"
    write_tracker_csv(csv, data)
    data = read_tracker_csv(csv, robot.n_joints, robot.lower, robot.upper, joint_types=robot.joint_types())
    res = run_calibrate(robot, data, workdir / "cal", plots=False, test_fraction=0)
    return res, truth


def bench_iiwa(seeds=range(5)) -> dict:
    robot = load_robot("iiwa7")
    rows = []
    for seed in seeds:
        spec = SimSpec(n_poses=100, seed=seed, compliance={2: 2e-5}, q_fixed={3: 0.0})
        with tempfile.TemporaryDirectory(prefix="bench18_") as tmp:
            t0 = time.perf_counter()
            res, truth = _simulated_calibration(robot, spec, Path(tmp))
            cal_s = time.perf_counter() - t0
        cal = res.calibration
        q_nom = _commands(robot, N_TARGETS, 1000 + seed, {3: 0.0})
        M = truth.base_in_tracker["0"]
        targets = robot.tip_positions(q_nom, truth.tool_in_tip) @ M.rotation.T + M.translation
        t0 = time.perf_counter()
        comp = cal.compensate(targets, q_nom, fixed={3: 0.0})
        comp_s = time.perf_counter() - t0
        reached = np.linalg.norm(truth.robot.points(comp.q) - targets, axis=1)
        missed = np.linalg.norm(truth.robot.points(q_nom) - targets, axis=1)
        q_other = _commands(robot, N_TARGETS, 2000 + seed, {3: 0.0})
        own = np.linalg.norm(cal.predict(q_other) - truth.robot.points(q_other), axis=1)
        row = {"seed": seed, "selected": res.report["selected"], "n_targets": N_TARGETS,
               "status": {k: int(np.sum(comp.status == k)) for k in ("ok", "limit", "unreachable")},
               "q3_max_abs": float(np.abs(comp.q[:, 2]).max()),
               "compensated": _stats_mm(reached), "nominal": _stats_mm(missed),
               "model_error_other_poses": _stats_mm(own),
               "predicted_residual_max_mm": float(comp.residual_m.max() * 1e3),
               "dq_max_deg": float(np.degrees(np.abs(comp.dq).max())),
               "iterations_max": int(comp.iterations.max()), "calibrate_s": cal_s, "compensate_s": comp_s,
               "load": bc.load()}
        rows.append(row)
        _progress("iiwa", row)
    return {"rows": rows}


def _compensate_series(cal, s, idx=None, full_pose: bool = False) -> dict:
    """Compensate the measured points (and, ``full_pose``, the measured probe orientations) of
    series ``s`` (rows ``idx``) with their commands as q_near."""
    q = s.poses.q if idx is None else s.poses.q[idx]
    pick = (lambda a: a) if idx is None else (lambda a: None if a is None else a[idx])
    station = np.array(s.stations)[pick(s.poses.station)]
    temp, direction, p = pick(s.poses.temp_c), pick(s.poses.direction), pick(s.p)
    rot = pick(s.data.rot) if full_pose else None
    t0 = time.perf_counter()
    comp = cal.compensate(p, q, rotation=rot, station=station, temp_c=temp, direction=direction)
    wall = time.perf_counter() - t0
    before = np.linalg.norm(cal.predict(q, station=station, temp_c=temp, direction=direction) - p, axis=1)
    moved = np.degrees(np.abs(comp.dq).max(axis=1))
    robot = cal.model.robot
    tool = cal.x[cal.model.tool_slice]
    shift = np.linalg.norm(robot.tip_positions(comp.q, tool) - robot.tip_positions(q, tool), axis=1)
    per_joint = np.degrees(np.abs(comp.dq))
    return {"n": int(len(q)),
            "status": {k: int(np.sum(comp.status == k)) for k in ("ok", "limit", "unreachable")},
            "predicted_residual_max_mm": float(comp.residual_m.max() * 1e3),
            "predicted_residual_median_mm": float(np.median(comp.residual_m) * 1e3),
            "calibrated_error_at_command_mm": _stats_mm(before),
            "dq_max_joint_deg": {"median": float(np.median(moved)), "p95": float(np.percentile(moved, 95)),
                                 "max": float(moved.max())},
            "dq_rms_per_joint_deg": np.sqrt(np.mean(per_joint ** 2, axis=0)).tolist(),
            "nominal_tool_shift_mm": {"median": float(np.median(shift) * 1e3), "max": float(shift.max() * 1e3)},
            "iterations_max": int(comp.iterations.max()), "compensate_s": wall,
            "predicted_residual_max_deg": None if comp.residual_rad is None else float(np.degrees(comp.residual_rad.max()))}


def bench_ur10(seeds=(0,)) -> dict:
    from benchmarks import ur10_common as uc

    if not uc.DATA_DIR.is_dir():
        return {"skipped": f"{uc.DATA_DIR} is absent"}
    from benchmarks.real_data_diagnosis import ur10_c300_runs

    rows = []
    for seed, C, B, rest, res, cal_s, err in ur10_c300_runs(seeds):
        if err:
            rows.append({"seed": seed, "error": err})
            continue
        cal = res.calibration
        row = {"seed": seed, "selected": res.report["selected"],
               "labels": list(dict.fromkeys(e.label for e in cal.model.effects)), "calibrate_s": cal_s,
               "rest_of_C": _compensate_series(cal, C, rest), "B": _compensate_series(cal, B),
               "rest_of_C_full_pose": _compensate_series(cal, C, rest, full_pose=True),
               "B_full_pose": _compensate_series(cal, B, full_pose=True), "load": bc.load()}
        rows.append(row)
        _progress("ur10", row)
    return {"rows": rows, "note": "the UR10 cannot be re-measured here: the figures are the calibrated model's, "
                                  "not a measurement of the compensated robot"}


def _clik(model, data, fid, q0: np.ndarray, target: np.ndarray, eps: float = 1e-9, damp: float = 1e-6,
          it_max: int = 50) -> tuple[np.ndarray, int, bool]:
    """A standard closed-loop IK for one position target (Pinocchio's inverse-kinematics example,
    position rows, full damped least-squares steps)."""
    q = q0.copy()
    for it in range(it_max):
        pin.forwardKinematics(model, data, q)
        err = pin.updateFramePlacement(model, data, fid).translation - target
        if err @ err < eps * eps:
            return q, it, True
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        v = -J.T @ np.linalg.solve(J @ J.T + damp * np.eye(3), err)
        q = pin.integrate(model, q, v)
    return q, it_max, False


def bench_speed(n: int = N_SPEED) -> dict:
    robot = load_robot("iiwa7")
    spec = SimSpec(n_poses=400, seed=0, compliance={2: 2e-5}, q_fixed={3: 0.0})
    with tempfile.TemporaryDirectory(prefix="bench18_") as tmp:
        res, _ = _simulated_calibration(robot, spec, Path(tmp))
    cal = res.calibration
    q_sol = _commands(robot, n, 7)
    targets = cal.predict(q_sol, frame="base")
    rng = np.random.default_rng(8)
    q_start = np.clip(q_sol + rng.normal(0.0, 0.02, q_sol.shape), robot.lower, robot.upper)
    # plain Pinocchio on the nominal model, the tool point as a frame
    model = pin.Model(robot.model)
    fid = model.addFrame(pin.Frame("tool", robot.model.frames[robot.tip_id].parentJoint, robot.tip_id,
                                   robot.model.frames[robot.tip_id].placement
                                   * pin.SE3(np.eye(3), cal.x[cal.model.tool_slice]), pin.FrameType.OP_FRAME))
    data = model.createData()
    rows = []
    for rep in range(3):
        load0 = bc.load()
        t0 = time.perf_counter()
        comp = cal.compensate(targets, q_start, frame="base", tolerance_m=1e-9)
        t_comp = time.perf_counter() - t0
        t0 = time.perf_counter()
        iters, conv = [], 0
        for k in range(n):
            _, it, ok = _clik(model, data, fid, q_start[k], targets[k])
            iters.append(it)
            conv += ok
        t_pin = time.perf_counter() - t0
        rows.append({"rep": rep, "manipcal_s": t_comp, "manipcal_targets_per_s": n / t_comp,
                     "manipcal_ok": int(comp.ok.sum()), "manipcal_iterations_mean": float(comp.iterations.mean()),
                     "pinocchio_s": t_pin, "pinocchio_targets_per_s": n / t_pin, "pinocchio_converged": int(conv),
                     "pinocchio_iterations_mean": float(np.mean(iters)), "load_start": load0, "load_end": bc.load()})
        _progress("speed", rows[-1])
    best = max(rows, key=lambda r: r["manipcal_targets_per_s"])
    return {"n_targets": n, "calibration": res.report["selected"],
            "labels": list(dict.fromkeys(e.label for e in cal.model.effects)), "rows": rows,
            "best_manipcal_targets_per_s": best["manipcal_targets_per_s"],
            "best_pinocchio_targets_per_s": max(r["pinocchio_targets_per_s"] for r in rows)}


def targets(sections: dict) -> list[dict]:
    out = []
    rows = sections.get("iiwa", {}).get("rows", [])
    if rows:
        mean = max(r["compensated"]["mean_mm"] for r in rows)
        mx = max(r["compensated"]["max_mm"] for r in rows)
        out.append({"target": "iiwa: true robot at the compensated commands, mean <= 0.02 mm", "worst": mean,
                    "met": mean <= 0.02, "seeds": len(rows)})
        out.append({"target": "iiwa: ... max <= 0.06 mm", "worst": mx, "met": mx <= 0.06, "seeds": len(rows)})
    sp = sections.get("speed")
    if sp:
        out.append({"target": ">= 5000 position targets/s batched (geometry + compliance)",
                    "worst": sp["best_manipcal_targets_per_s"], "met": sp["best_manipcal_targets_per_s"] >= 5000})
    return out


def _progress(section: str, row: dict) -> None:
    print(f"  [{time.strftime('%H:%M:%S')}] {section}: {json.dumps(row, default=float)}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = bc.section_parser(__doc__, SECTIONS, "seeds (default: iiwa 0..4, ur10 0)", RESULTS)
    args = ap.parse_args(argv)
    runners = {"iiwa": lambda: bench_iiwa(args.seeds if args.seeds is not None else range(5)),
               "ur10": lambda: bench_ur10(args.seeds if args.seeds is not None else (0,)),
               "speed": bench_speed}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # limit-tolerance and coverage notes of the data sets
        doc = bc.run_sections(ap, args.only, SECTIONS, runners, args.json, targets)
    print(json.dumps(doc["targets"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
