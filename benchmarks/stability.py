"""Does the default diagnosis decide the same way its report reads, and hold on noise?

    python -m benchmarks.stability compliant100 --seeds 100-119
    python -m benchmarks.stability planned20 --seeds 200-209
    python -m benchmarks.stability family --seeds 0-29
    python -m benchmarks.stability extrapolation --seeds 0-4

Every figure goes through the default product path (:func:`manipcal.pipeline.run.run_calibrate`
without ``effects=``, ``plots=False``), reads the returned report and calibration, and scores
the calibration on 600 new poses of the same simulated robot: the held-out mean distance over
the noise floor (the mean distance between the measured and the noise-free true points).

Sections:

* ``compliant100``: the iiwa with hidden compliance at joints 2 and 4 (each moving the
  reflector ~0.3 mm at its lever), true link masses +-15 % off the URDF's, random geometry
  0.2 mm / 0.2 mrad; 100 random training poses. Target: <= 1.15x on every seed; hidden effects
  named exactly.
* ``planned20``: the same robot with q3 held at 0, 20 poses from ``make_plan(robot, 20,
  fixed={3: 0})``, ``test_fraction=0``. Target: <= 1.45x on every seed, median <= 1.30x.
* ``family``: robots drawn over the family of the issue: 1-3 compliant joints (5e-6 to 3e-5
  rad/(N m)), masses off by up to 30 %, geometry 0.2-1 mm / mrad, joint offsets up to 2 mrad,
  gear harmonics on one joint in three, 20-800 poses, random and planned. The self-check of
  every report (:func:`manipcal.pipeline.run.self_check`) must pass.
* ``extrapolation``: the iiwa and the TIAGo trained on the inner 60 % of each joint's range,
  tested beyond it, with and without a hidden compliance. The selected model must be no worse
  than geometry alone there.

Results are merged into ``benchmarks/results/stability.json`` (one row per section and seed).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec, compliant_scenario, simulate
from manipcal.io.tracker import TrackerData

RESULTS = Path(__file__).resolve().parent / "results" / "stability.json"
N_TEST = 600
NON_PHYSICAL = ("geometry", "joint_offset")


def sim_data(cols: dict, idx: np.ndarray) -> TrackerData:
    """Tracker data of simulated rows ``idx`` (rows numbered from 1)."""
    return TrackerData(q=cols["q"][idx], p=cols["p"][idx], station=cols["station"][idx], temp_c=cols["temp_c"][idx],
                       rot=None, direction=cols["direction"][idx], source="", rows=np.arange(1, len(idx) + 1))


def held_out(cal, cols: dict, truth, test: np.ndarray) -> tuple[float, float]:
    """Held-out mean distance [mm] and its ratio to the noise floor."""
    p = cal.predict(cols["q"][test], station=cols["station"][test], temp_c=cols["temp_c"][test],
                    direction=cols["direction"][test])
    mean_mm = float(np.linalg.norm(p - cols["p"][test], axis=1).mean() * 1e3)
    floor_mm = float(np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean() * 1e3)
    return mean_mm, mean_mm / floor_mm


def compliant_spec(robot, n_poses: int, seed: int, joints=(2, 4)) -> SimSpec:
    """Hidden compliance on ``joints``, each moving the reflector ~0.3 mm at its lever."""
    return compliant_scenario(robot, n_poses, seed, joints)


def family_spec(robot, seed: int) -> tuple[SimSpec, int, bool]:
    """A robot of the family: ``(spec, n_train, planned)``."""
    rng = np.random.default_rng(5000 + seed)
    gravity = [2, 4, 6] if robot.n_joints == 7 else [2, 3, 5]
    k = int(rng.integers(1, 4))
    joints = sorted(rng.choice(gravity, size=k, replace=False).tolist())
    comp = {int(j): float(np.exp(rng.uniform(np.log(5e-6), np.log(3e-5)))) for j in joints}
    geo = float(rng.uniform(2e-4, 1e-3))
    offsets = {j: float(rng.uniform(-2e-3, 2e-3)) for j in range(2, robot.n_joints)}
    trans = {int(rng.integers(1, robot.n_joints + 1)): 5e-5} if rng.uniform() < 1 / 3 else {}
    n_train = int(rng.choice([20, 30, 50, 100, 200, 400, 800]))
    planned = bool(n_train <= 50 and rng.uniform() < 0.5)
    spec = SimSpec(n_poses=n_train + N_TEST, seed=seed, geometry_m=geo, geometry_rad=geo, compliance=comp,
                   joint_offset=offsets, transmission=trans, mass_scatter=float(rng.uniform(0.0, 0.3)))
    return spec, n_train, planned


def calibrate(robot, data, **kw):
    """One default run into a temporary folder: ``(result or None, wall s, error or None)``."""
    from manipcal.pipeline.run import run_calibrate

    with tempfile.TemporaryDirectory(prefix="stability_") as out:
        t0 = time.perf_counter()
        try:
            res = run_calibrate(robot, data, out, plots=False, **kw)
        except Exception as exc:  # the code under test changes: record it, do not stop
            return None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
        return res, time.perf_counter() - t0, None


def summary(res) -> dict:
    """What a run selected and named."""
    rep = res.report
    labels = list(dict.fromkeys(e.label for e in res.calibration.model.effects))
    named = sorted(d["effect"] for d in rep["decisions"] if d["status"] == "named"
                   and d["effect"].split("@")[0] not in NON_PHYSICAL + ("ripple",) and d["effect"] != "geometry")
    # effects a tie did not keep as no effect of plausible size (search.MIN_SAG_RAD: where this is
    # empty the run decided as before that rule)
    implausible = sorted(d["effect"] for d in rep["decisions"] if d["status"] == "left out"
                         and "plausible size" in d.get("why", ""))
    return {"selected": rep["selected"], "labels": labels, "named": named, "implausible": implausible,
            "self_check": rep.get("self_check", {}).get("ok")}


def oracle_ratio(robot, cols, truth, train, test, spec, scales=(1.0,)) -> dict:
    """The ceiling of any selection: the true effects (geometry, and the stiffness and mass part
    of every hidden compliance) fitted on the training poses as a MAP at the stated priors and
    the simulator's own noise times each of ``scales`` (positions only), scored as the default
    run is. ``{scale: ratio}``; the best of them is what a perfect choice of model and prior
    weight would reach."""
    from manipcal.arm.model import ArmModel
    from manipcal.diagnosis.search import geometry_effects
    from manipcal.effects.effect import PoseSet
    from manipcal.arm.fitting import calibrate_model, fit_model, prior_sigma
    from manipcal.core.identify import Prior, identifiability
    from manipcal.pipeline.run import per_joint_effects

    def poses(idx):
        return PoseSet(q=cols["q"][idx], station=np.zeros(len(idx), dtype=int), temp_c=cols["temp_c"][idx],
                       direction=cols["direction"][idx])

    tr, te, p_tr = poses(train), poses(test), cols["p"][train]
    nominal = ArmModel(robot, ("0",), ())
    x0, _, _ = calibrate_model(nominal, tr, p_tr)
    eff = geometry_effects(nominal, tr, x0)
    labels = [f"compliance@{j}" for j in sorted(spec.compliance)]
    eff += per_joint_effects(robot, tr, labels + [f"{lab}+mass" for lab in labels], eff)
    model = nominal.with_effects(eff)
    x = np.concatenate([x0, np.zeros(len(model.space()) - len(x0))])
    _, J = model.evaluate(x, tr)
    free = np.zeros(len(x), dtype=bool)
    free[identifiability(J.reshape(-1, len(x)), model.space(), groups=model.groups()).kept] = True
    floor = np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean()
    out = {}
    for g in scales:
        xg, _ = fit_model(model, tr, p_tr, x, free, prior=Prior(prior_sigma(model), g * spec.noise_m))
        p, _ = model.evaluate(xg, te, jacobian=False)
        out[g] = float(np.linalg.norm(p - cols["p"][test], axis=1).mean() / floor)
    return out


def run_one(robot, spec, n_train: int, planned: bool, fixed=None, oracle: bool = False) -> dict:
    cols, truth = simulate(robot, spec)
    if planned:
        from manipcal.arm.plan import make_plan

        plan = make_plan(robot, n_train, fixed=fixed, seed=spec.seed)
        q = cols["q"].copy()
        q[:n_train] = plan.q
        cols, truth = simulate(robot, spec, q=q)
    train, test = np.arange(n_train), np.arange(n_train, spec.n_poses)
    res, wall, err = calibrate(robot, sim_data(cols, train), test_fraction=0)
    row = {"seed": spec.seed, "n_train": n_train, "planned": planned, "wall_s": wall,
           "hidden": {str(j): c for j, c in spec.compliance.items()}}
    if err:
        row["error"] = err
        return row
    mean_mm, ratio = held_out(res.calibration, cols, truth, test)
    row.update(summary(res), test_mean_mm=mean_mm, ratio=ratio)
    if oracle:
        from manipcal.diagnosis.search import PRIOR_GRID

        o = oracle_ratio(robot, cols, truth, train, test, spec, scales=PRIOR_GRID[1:])
        row.update(oracle_ratio_at_noise=o[1.0], oracle_ratio_best_prior=min(o.values()))
    return row


def section_compliant100(seeds) -> list[dict]:
    robot = load_robot("iiwa7")
    rows = []
    for seed in seeds:
        spec = compliant_spec(robot, 100 + N_TEST, seed)
        row = run_one(robot, spec, 100, False, oracle=True)
        row["exact"] = row.get("named") is not None and {lab.split("+")[0] for lab in row["named"]} == {
            f"compliance@{j}" for j in spec.compliance}
        rows.append(row)
        _say("compliant100", row)
    return rows


def section_planned20(seeds) -> list[dict]:
    robot = load_robot("iiwa7")
    rows = []
    for seed in seeds:
        spec = dataclasses.replace(compliant_spec(robot, 20 + N_TEST, seed), q_fixed={3: 0.0})
        row = run_one(robot, spec, 20, True, fixed={3: 0.0}, oracle=True)
        rows.append(row)
        _say("planned20", row)
    return rows


def section_family(seeds) -> list[dict]:
    robot = load_robot("iiwa7")
    rows = []
    for seed in seeds:
        spec, n_train, planned = family_spec(robot, seed)
        row = run_one(robot, spec, n_train, planned)
        rows.append(row)
        _say("family", row)
    return rows


#: The training poses' share of each joint's range (the middle of it) in the extrapolation check.
INNER = 0.6


def extrapolation_poses(robot, n_train: int, n_test: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint values: ``n_train`` poses inside the middle :data:`INNER` of every joint's range
    (of the 90 % the simulator samples), ``n_test`` poses of the whole 90 % with at least one
    joint beyond that middle. Shapes (n_train, n), (n_test, n) [rad, m]."""
    rng = np.random.default_rng(7000 + seed)
    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2, 0.45 * (hi - lo)
    q_train = mid + half * INNER * rng.uniform(-1, 1, (n_train, robot.n_joints))
    q_test = np.zeros((0, robot.n_joints))
    while len(q_test) < n_test:
        q = mid + half * rng.uniform(-1, 1, (4 * n_test, robot.n_joints))
        q_test = np.vstack([q_test, q[np.any(np.abs(q - mid) > INNER * half, axis=1)]])
    return q_train, q_test[:n_test]


def gravity_pair(robot) -> tuple[int, int]:
    """The two joints that carry the most gravity torque (URDF masses, RMS over random poses):
    2 and 4 on the iiwa; on the TIAGo, behind its torso lift, its shoulder and elbow."""
    from manipcal.arm.coverage import urdf_gravity_torques

    rng = np.random.default_rng(0)
    q = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.05, 0.95, (200, robot.n_joints))
    rms = np.sqrt(np.mean(urdf_gravity_torques(robot, q) ** 2, axis=0))
    rms[np.asarray(robot.joint_types()) == "prismatic"] = 0.0
    return tuple(sorted(int(j) + 1 for j in np.argsort(rms)[-2:]))


def section_extrapolation(seeds) -> list[dict]:
    """Trained on the inner 60 % of each joint's range, tested beyond it: the selected model
    against the ladder's geometry model (both fitted on the training poses by the default run)."""
    from manipcal.arm.calibration import Calibration

    rows = []
    for name in ("iiwa7", "tiago"):
        robot = load_robot(name)
        for hidden in (False, True):
            for seed, n_train in ((s, n) for s in seeds for n in (37, 200)):
                q_train, q_test = extrapolation_poses(robot, n_train, N_TEST, seed)
                spec = (compliant_spec(robot, n_train + N_TEST, seed, gravity_pair(robot)) if hidden
                        else SimSpec(n_poses=n_train + N_TEST, seed=seed))
                cols, truth = simulate(robot, spec, q=np.vstack([q_train, q_test]))
                train, test = np.arange(n_train), np.arange(n_train, n_train + N_TEST)
                res, wall, err = calibrate(robot, sim_data(cols, train), test_fraction=0)
                row = {"robot": name, "hidden": hidden, "seed": seed, "n_train": n_train, "wall_s": wall}
                if err:
                    row["error"] = err
                else:
                    steps = {st.name: st for st in res.diagnosis.steps}
                    sel = res.diagnosis.selected
                    geo = steps.get("geometry", res.diagnosis.steps[0])
                    for key, st in (("selected", sel), ("geometry", geo)):
                        mean_mm, ratio = held_out(Calibration(st.model, st.x), cols, truth, test)
                        row[f"{key}_mm"], row[f"{key}_ratio"] = mean_mm, ratio
                    row["selected"] = sel.name
                    row["implausible"] = summary(res)["implausible"]
                    row["no_worse"] = row["selected_mm"] <= row["geometry_mm"]
                    # u95 of the calibration beyond the range: the share of measured points within it
                    cal = res.calibration
                    u = cal.u95(cols["q"][test], station=cols["station"][test], temp_c=cols["temp_c"][test],
                                direction=cols["direction"][test])
                    p = cal.predict(cols["q"][test], station=cols["station"][test], temp_c=cols["temp_c"][test],
                                    direction=cols["direction"][test])
                    row["u95_covered_share"] = float(np.mean(np.linalg.norm(p - cols["p"][test], axis=1) <= u))
                rows.append(row)
                print("extrapolation", json.dumps(row, default=str), flush=True)
    return rows


def _say(section: str, row: dict) -> None:
    keys = ("seed", "n_train", "planned", "ratio", "oracle_ratio_at_noise", "oracle_ratio_best_prior", "selected",
            "named", "implausible", "self_check", "wall_s", "error")
    print(section, json.dumps({k: row[k] for k in keys if k in row}, default=str), flush=True)


def parse_seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


SECTIONS = {"compliant100": section_compliant100, "planned20": section_planned20, "family": section_family,
            "extrapolation": section_extrapolation}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("section", choices=sorted(SECTIONS))
    ap.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-4"))
    ap.add_argument("--json", type=Path, default=RESULTS)
    ap.add_argument("--tag", default="", help="a label stored with the rows (e.g. the commit's change)")
    args = ap.parse_args(argv)
    rows = SECTIONS[args.section](args.seeds)
    ratios = [r["ratio"] for r in rows if "ratio" in r]
    if ratios:
        print(f"{args.section}: ratio median {statistics.median(ratios):.3f}, max {max(ratios):.3f}, "
              f"min {min(ratios):.3f} over {len(ratios)} seeds")
    old = json.loads(args.json.read_text()) if args.json.exists() else {}
    key = args.section + (f":{args.tag}" if args.tag else "")
    keep = [r for r in old.get(key, []) if r["seed"] not in set(args.seeds)]
    old[key] = sorted(keep + rows, key=lambda r: r["seed"])
    tmp = args.json.with_suffix(".tmp")
    tmp.write_text(json.dumps(old, indent=1, default=float))
    os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
