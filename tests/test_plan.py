"""``manipcal plan``: planned poses teach a calibration more than random ones, never collide, stay
inside the limits and above the floor, and ``--from`` plans what to measure next (issue 15).

The hidden-effect cases fit one fixed estimator (geometry + the compliance of the joints that
carry gravity, MAP at the stated priors) on planned and on random poses of the same simulated
robot, so the comparison is of the poses alone; the benchmark (benchmarks/plan_u95.py) runs the
default diagnosis on them.
"""
import json

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.effects import PoseSet
from manipcal.arm.fitting import calibrate_model, prior_sigma
from manipcal.core.identify import Prior
from manipcal.pipeline.run import build_effects
from manipcal.arm.plan import (CollisionChecker, candidate_poses, feasible, make_plan, order_path, path_length,
                           tip_heights)
from manipcal.arm.simulate import SimSpec, simulate

N = 20
N_TEST = 300
#: A configuration of the iiwa whose forearm folds back into the base housing (found by sampling,
#: pair iiwa_link_0-iiwa_link_5 of urdf/iiwa7.urdf's collision envelope).
IIWA_COLLIDING_DEG = [1.0, -116.0, -2.0, 113.0, -73.0, 60.0, -20.0]


def held_out_ratio(robot, spec, q_train, labels, seed):
    """Mean held-out error / noise floor of the fixed estimator trained on ``q_train``.

    The N training poses are replaced in one simulation of N + N_TEST poses: the true robot, the
    tracker and the held-out poses are the same whatever the training poses."""
    cols_r, _ = simulate(robot, spec)
    q = cols_r["q"].copy()
    q[:N] = q_train
    cols, truth = simulate(robot, spec, q=q)
    poses = PoseSet(cols["q"], np.zeros(len(q), dtype=int), cols["temp_c"], cols["direction"])
    tr, te = poses.subset(np.arange(N)), poses.subset(np.arange(N, N + N_TEST))
    nominal, x0, eff = build_effects(robot, tr, cols["p"][:N], ("0",), labels)
    model = nominal.with_effects(eff)
    xs = np.concatenate([x0, np.zeros(len(model.space()) - len(x0))])
    # MAP at the stated priors, noise 0.01 mm per axis (SimSpec's tracker noise)
    x, _, _ = calibrate_model(model, tr, cols["p"][:N], xs, prior=Prior(prior_sigma(model), 1e-5))
    p, _ = model.evaluate(x, te, jacobian=False)
    err = np.linalg.norm(p - cols["p"][N:], axis=1).mean()
    floor = np.linalg.norm(truth.p_true[N:] - cols["p"][N:], axis=1).mean()
    return err / floor


@pytest.mark.parametrize("case", ["compliance", "link_length"])
def test_planned_poses_beat_random_ones(iiwa, case):
    """Two hidden effects: compliance of joints 2 and 4 (sags of ~0.3 mm at their lever, as
    benchmarks/real_data_diagnosis.py sizes them), and a 1.2 mm length error of the link after
    joint 3 on top of the random 0.2 mm / 0.2 mrad geometry; q3 held at 0 in the first."""
    if case == "compliance":
        spec = SimSpec(n_poses=N + N_TEST, seed=2, compliance={2: 1.6e-5, 4: 4e-5}, q_fixed={3: 0.0})
        # the estimator is the model the plan plans for (stiffness and mass part of the joints
        # that carry gravity, q3 held: 2 and 4); the true masses are scattered (SimSpec's 15 %)
        fixed, labels = {3: 0.0}, ["geometry", "compliance@2", "compliance@4", "compliance@2+mass",
                                   "compliance@4+mass"]
    else:
        spec = SimSpec(n_poses=N + N_TEST, seed=5, link_length={3: 1.2e-3})
        fixed, labels = None, ["geometry", "compliance@2", "compliance@4"]
    plan = make_plan(iiwa, N, fixed=fixed, seed=spec.seed, candidates=1000)
    planned = held_out_ratio(iiwa, spec, plan.q, labels, spec.seed)
    # five random designs from the simulator's own sampler (the same spec, other seeds' draws): a
    # single random design can be lucky (their ratios spread by +-0.1 here), the plan must beat
    # what random poses give on average
    rand = []
    for s in (11, 12, 13, 14, 15):
        q_r = simulate(iiwa, SimSpec(n_poses=N, seed=s, q_fixed=spec.q_fixed))[0]["q"]
        rand.append(held_out_ratio(iiwa, spec, q_r, labels, spec.seed))
    assert planned < np.mean(rand), (planned, rand)
    # the plan predicted it: its predicted error is below the random designs' on the same model
    pr = plan.summary["predicted"]
    assert pr["plan_heldout_rms_mm"] < pr["random_heldout_rms_mm_range"][0]


def test_a_colliding_pose_is_rejected(iiwa):
    checker = CollisionChecker(iiwa)
    q_bad = np.radians(IIWA_COLLIDING_DEG)
    assert checker.first_collision(q_bad) == "iiwa_link_0_0-iiwa_link_5_0"
    q_home = np.zeros(iiwa.n_joints)                          # straight up: free
    # rejected for the collision alone (no floor): on this envelope the iiwa collides only with
    # its forearm folded into the base, the flange then below z = 0 too (0 of 40000 random poses
    # collide with the flange above 5 cm)
    assert feasible(iiwa, np.vstack([q_bad, q_home]), checker, floor_z=-np.inf).tolist() == [False, True]
    # below the floor: the straight arm tilted 120 deg at joint 2 (flange at 0.34 - 0.926 / 2 m)
    q_low = np.radians([0.0, 120.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert tip_heights(iiwa, q_low[None])[0] == pytest.approx(0.34 - 0.926 / 2)
    assert not checker.colliding(q_low[None])[0] and not feasible(iiwa, q_low[None], checker)[0]
    q, stats = candidate_poses(iiwa, 500, np.random.default_rng(1), checker=checker)
    assert not checker.colliding(q).any() and (tip_heights(iiwa, q) > 0).all()
    assert stats["rejected_floor"] > 0


def test_panda_plan_is_free_of_collision_with_its_meshes_and_srdf():
    from manipcal.arm.robot import load_robot

    panda = load_robot("panda")
    plan = make_plan(panda, 10, candidates=300, seed=4)
    fresh = CollisionChecker(panda)                       # the SRDF's disabled pairs only
    assert fresh.srdf is not None and fresh.srdf.name == "panda.srdf"
    assert fresh.n_pairs > 0 and not fresh.disabled_at_home
    assert not fresh.colliding(plan.q).any()
    margin = np.radians(5.0)
    assert np.all(plan.q >= panda.lower + margin - 1e-12) and np.all(plan.q <= panda.upper - margin + 1e-12)
    assert (tip_heights(panda, plan.q) > 0).all()
    # a folded Panda (the hand into the base) is rejected by the same model
    assert fresh.colliding(np.array([[0.0, 1.7, 0.0, -3.0, 0.0, 0.2, 0.0]]))[0]


def test_from_reduces_the_predicted_error(iiwa):
    q_from = simulate(iiwa, SimSpec(n_poses=15, seed=3))[0]["q"]
    plan = make_plan(iiwa, 10, q_from=q_from, candidates=800, seed=3)
    s = plan.summary
    assert s["n_from"] == 15
    pr = s["predicted"]
    assert pr["plan_heldout_rms_mm"] < s["from_only_heldout_rms_mm"]
    assert pr["plan_heldout_rms_mm"] < pr["random_heldout_rms_mm"]
    alone = make_plan(iiwa, 10, candidates=800, seed=3).summary["predicted"]
    assert pr["plan_heldout_rms_mm"] < alone["plan_heldout_rms_mm"]   # 25 poses know more than 10
    # the path starts next to the last measured pose
    d_first = np.linalg.norm(plan.q[0] - q_from[-1])
    assert d_first <= np.min(np.linalg.norm(plan.q[1:] - q_from[-1], axis=1)) + 1e-12


def test_order_path_is_a_short_permutation():
    q = np.random.default_rng(0).uniform(-2, 2, size=(40, 6))
    order = order_path(q)
    assert sorted(order.tolist()) == list(range(40))
    # 40 random points of a 6-D cube: the file order is 1.84x the planned path (measured)
    assert path_length(q[order]) < 0.6 * path_length(q)
    # 2-opt optimal: no reversal of a stretch after the first pose (the start) shortens the path
    for i in range(1, 40):
        for j in range(i + 1, 40):
            trial = order.copy()
            trial[i: j + 1] = trial[i: j + 1][::-1]
            assert path_length(q[trial]) >= path_length(q[order]) - 1e-9


def test_plan_cli_writes_poses_and_json(tmp_path):
    out = tmp_path / "poses.csv"
    rc = main(["plan", "--urdf", "iiwa7", "--poses", "12", "--fix", "3=0", "--candidates", "400",
               "--out", str(out)])
    assert rc == 0
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join(f"q{j}" for j in range(1, 8)) and len(lines) == 13
    q = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert np.all(q[:, 2] == 0.0)
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["criterion"]["key"] == "L" and side["n_poses"] == 12
    assert {"plan", "random", "prior"} <= set(side["std"][0])
    assert side["predicted"]["plan_heldout_rms_mm"] < side["predicted"]["random_heldout_rms_mm"]
    # --from names the file; then a bad --fix is one clear line, exit 2
    rc = main(["plan", "--poses", "3", "--candidates", "200", "--from", str(out), "--out", str(tmp_path / "n.csv")])
    assert rc == 0
    assert main(["plan", "--poses", "3", "--fix", "3=9", "--out", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()


def test_write_plan_refuses_a_json_poses_file(iiwa, tmp_path):
    """--out poses.json: the summary JSON beside it has the same name and replaced the poses."""
    from manipcal.errors import CalibrationError
    from manipcal.arm.plan import Plan, write_plan

    plan = Plan(np.zeros((2, iiwa.n_joints)), {"n_poses": 2})
    with pytest.raises(CalibrationError, match="other than .json"):
        write_plan(plan, tmp_path / "poses.json", iiwa)
    assert not (tmp_path / "poses.json").exists()
    side = write_plan(plan, tmp_path / "poses.csv", iiwa)
    assert side == tmp_path / "poses.json" and (tmp_path / "poses.csv").read_text().startswith("q1,")
