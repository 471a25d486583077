"""Compensation: calibrate a simulated robot with a hidden effect, compensate targets, drive the
TRUE simulated robot (the simulator's own code path, `Truth.robot`) to the commands and measure
where it goes. Also: out-of-reach and beyond-limit targets reported, held joints held, the
closest solution to q_near, the analytic q-Jacobian against finite differences, the CLI.

Simulated robots (`manipcal.arm.simulate`): 0.2 mm / 0.2 mrad random geometry per placement, true
masses +-15 % off the URDF's, 2 urad joint jitter, 0.01 mm tracker noise per axis; 100 poses
with joint 3 held at 0 (the seed paper's set-up), calibrated with the effects given explicitly.
"""
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from manipcal.arm.model import ArmModel
from manipcal.arm.calibration import Calibration, load_calibration
from manipcal.arm.compensate import ORIENTATION_LENGTH_M, _CalibratedArm, cartesian_targets
from manipcal.effects import (Backlash, Compliance, ErrorFrames, JointOffset, PoseSet, Ripple, Thermal,
                              Transmission, error_frame_names)
from manipcal.errors import CalibrationError
from manipcal.pipeline.run import run_calibrate
from manipcal.arm.simulate import SimSpec, simulate
from manipcal.arm.simulate import random_commands as sample_commands
from manipcal.io.tracker import TrackerData, write_tracker_csv

REPO = Path(__file__).resolve().parents[1]

SCENARIOS = {
    # hidden effect -> (SimSpec keywords, effects fitted)
    "compliance": ({"compliance": {2: 2e-5}}, "geometry,compliance@2+all"),
    "transmission": ({"transmission": {4: 2e-4}}, "geometry,transmission@4"),
    "geometry": ({"link_length": {3: 1e-3}}, "geometry"),
}


def random_commands(robot, n, seed, fixed=None):
    """Commands drawn as the simulator draws them (90 % of each joint's range)."""
    return sample_commands(robot, n, np.random.default_rng(seed), 0.9, fixed)


def nominal_program(robot, truth, n, seed):
    """A program taught on the nominal model: commands (q3 = 0) and where the nominal model puts
    the reflector, in the tracker frame (the workcell knows where the robot stands: the true
    base in the tracker, the true reflector offset)."""
    q_nom = random_commands(robot, n, seed, {3: 0.0})
    M = truth.base_in_tracker["0"]
    return q_nom, robot.tip_positions(q_nom, truth.tool_in_tip) @ M.rotation.T + M.translation


def calibrate_sim(robot, tmp_path, seed, effects, **kw):
    spec = SimSpec(n_poses=100, seed=seed, q_fixed={3: 0.0}, **kw)
    cols, truth = simulate(robot, spec)
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                       direction=None, source="sim", rows=np.arange(1, 101))
    cal = run_calibrate(robot, data, tmp_path, effects=effects, plots=False, test_fraction=0).calibration
    return cal, truth


@pytest.fixture(scope="module", params=list(SCENARIOS))
def scenario(request, iiwa, tmp_path_factory):
    kw, effects = SCENARIOS[request.param]
    cal, truth = calibrate_sim(iiwa, tmp_path_factory.mktemp(request.param), 7, effects, **kw)
    return request.param, cal, truth


def test_true_robot_reaches_the_targets_at_the_models_accuracy(iiwa, scenario):
    name, cal, truth = scenario
    q_nom, targets = nominal_program(iiwa, truth, 200, 11)
    comp = cal.compensate(targets, q_nom, fixed={3: 0.0})
    assert np.all(comp.status == "ok"), np.unique(comp.status, return_counts=True)
    assert np.all(comp.q[:, 2] == 0.0)                       # the held joint never moved
    assert np.all((comp.q >= iiwa.lower) & (comp.q <= iiwa.upper))
    # the residual is the calibration's own prediction (same model as predict)
    np.testing.assert_allclose(cal.predict(comp.q), comp.point, atol=1e-12)
    assert comp.residual_m.max() < 1e-9                      # the solver's convergence, far below noise

    reached = np.linalg.norm(truth.robot.points(comp.q) - targets, axis=1)
    missed = np.linalg.norm(truth.robot.points(q_nom) - targets, axis=1)
    # the calibrated model's own accuracy: its error on 200 other random poses
    q_other = random_commands(iiwa, 200, 12, {3: 0.0})
    own = np.linalg.norm(cal.predict(q_other) - truth.robot.points(q_other), axis=1)
    # both are the model's error at random poses of one distribution: 200 draws of a mean
    # scatter by ~10 %, so 1.3x the other sample's mean (and 2x its max) is the same accuracy
    assert reached.mean() <= 1.3 * own.mean(), (name, reached.mean(), own.mean())
    assert reached.max() <= 2.0 * max(own.max(), 3 * own.mean()), (name, reached.max(), own.max())
    # and the figures of issue 18 for 100 poses: mean <= 0.02 mm, max <= 0.06 mm (the noise
    # floor of one measurement is 0.016 mm; a fit on 300 coordinates averages it down)
    assert reached.mean() <= 2e-5 and reached.max() <= 6e-5, (name, reached.mean(), reached.max())
    assert missed.mean() > 20 * reached.mean()              # the nominal program misses by ~1 mm


def test_a_learned_residual_converges_without_its_jacobian(iiwa, tmp_path):
    """The learned residual is in the residual, not in the Jacobian (quasi-Newton): it must still
    converge to the solver's tolerance, in a few more iterations at most."""
    cal, truth = calibrate_sim(iiwa, tmp_path, 10, "geometry,compliance@2,learned", compliance={2: 2e-5})
    assert cal.learned is not None
    q_nom, targets = nominal_program(iiwa, truth, 50, 21)
    comp = cal.compensate(targets, q_nom, fixed={3: 0.0})
    assert np.all(comp.ok)
    np.testing.assert_allclose(cal.predict(comp.q), targets, rtol=0, atol=1e-9)
    plain = Calibration(cal.model, cal.x).compensate(targets, q_nom, fixed={3: 0.0})
    # a contraction ratio of ~1e-4 per step costs at most a step or two over Newton's
    assert np.median(comp.iterations) <= np.median(plain.iterations) + 2


def test_out_of_reach_targets_are_reported(iiwa, scenario):
    _, cal, truth = scenario
    q_nom, targets = nominal_program(iiwa, truth, 5, 13)
    far = truth.base_in_tracker["0"].act(np.array([2.5, 0.0, 0.3]))   # the iiwa reaches ~1.3 m
    comp = cal.compensate(np.vstack([targets, far]), np.vstack([q_nom, q_nom[:1]]), fixed={3: 0.0})
    assert list(comp.status[:5]) == ["ok"] * 5
    assert comp.status[5] == "unreachable"
    # the distance left is what the stretched arm cannot cover: >= 2.5 m - its reach (1.4 m)
    assert comp.residual_m[5] > 1.0
    assert np.all((comp.q >= iiwa.lower) & (comp.q <= iiwa.upper)) and comp.q[5, 2] == 0.0


def test_a_target_beyond_a_joint_limit_says_limit(iiwa, scenario):
    _, cal, _ = scenario
    # all joints but 4 held: the target needs joint 4 (range +-120 deg, so no other turn of it
    # reaches the point) 0.3 rad past its upper limit
    q = random_commands(iiwa, 1, 14)
    q_past = q.copy()
    q_past[0, 3] = iiwa.upper[3] + 0.3
    target = cal.predict(q_past)
    comp = cal.compensate(target, q, fixed={j: q[0, j - 1] for j in (1, 2, 3, 5, 6, 7)})
    assert comp.status[0] == "limit"
    assert comp.at_limit[0].tolist() == [False] * 3 + [True] + [False] * 3
    assert comp.q[0, 3] == iiwa.upper[3]
    np.testing.assert_array_equal(np.delete(comp.q[0], 3), np.delete(q[0], 3))


@pytest.fixture(scope="module")
def every_effect(iiwa):
    """A calibration with every kind of effect at realistic sizes (no fit needed): geometry, joint
    offset, compliance with its mass part, transmission, ripple, backlash, thermal growth and the
    probe's rotation."""
    rng = np.random.default_rng(3)
    q = random_commands(iiwa, 300, 15)
    poses = PoseSet(q=q, station=np.zeros(300, dtype=int), temp_c=rng.uniform(20, 30, 300),
                    direction=rng.choice([-1.0, 1.0], (300, 7)))
    effects = [ErrorFrames(tuple(error_frame_names(7, "full"))), JointOffset(4), Compliance(2, "all"),
               Transmission(4), Ripple(5), Backlash(3), Thermal(3)]
    effects = tuple(e.prepare(iiwa, poses) for e in effects)
    model = ArmModel(iiwa, ("0",), effects, orientation=True)
    x = np.zeros(len(model.space()))
    x[:6] = [1.0, 2.0, 0.5, 0.1, -0.2, 0.3]
    x[6:12] = [0.01, -0.02, 0.06, 0.3, 0.1, -0.2]
    for e, sl in zip(effects, model.effect_slices()):
        size = {"geometry": 2e-4, "compliance": 2e-5, "thermal": 2e-5}.get(e.name, 2e-4)
        x[sl] = rng.normal(0.0, size, sl.stop - sl.start)
        if e.name == "compliance":
            x[sl][0] = 2e-5                                  # rad/(N m); the mass part: c x mass errors
            x[sl][1:] *= 5e-2
    return Calibration(model, x)


def test_q_jacobian_matches_finite_differences(iiwa, every_effect):
    cal = every_effect
    q = random_commands(iiwa, 20, 16)
    rng = np.random.default_rng(4)
    temp = rng.uniform(20, 30, 20)
    direction = rng.choice([-1.0, 1.0], (20, 7))
    poses = cal.poses(q, temp_c=temp, direction=direction)
    model = _CalibratedArm(cal, poses)
    idx = np.arange(20)
    p, R, Jp, Jw = model(q, idx)
    # the prediction is predict's, base frame
    np.testing.assert_allclose(p, cal.predict(q, temp_c=temp, direction=direction, frame="base"), atol=1e-12)
    # central differences of the model (predict's code) with step h: error ~h^2/6 |p'''| (~1e-11
    # m/rad at h = 1e-5 on a 1 m arm) + round-off eps/h (~1e-11); the table's knots are 4 deg
    # apart, so a step of 1e-5 rad straddles one at few poses (a slope change of ~1e-3)
    h = 1e-5
    Jp_fd, Jw_fd = np.zeros_like(Jp), np.zeros_like(Jw)
    for j in range(7):
        e = np.zeros(7)
        e[j] = h
        pu, Ru, _, _ = model(q + e, idx)
        pd, Rd, _, _ = model(q - e, idx)
        Jp_fd[:, :, j] = (pu - pd) / (2 * h)
        Jw_fd[:, :, j] = np.array([pin.log3(a @ b.T) for a, b in zip(Ru, Rd)]) / (2 * h)
    ripple_knot = np.abs(Jp - Jp_fd).max(axis=(1, 2)) > 1e-6
    assert ripple_knot.sum() <= 2                            # only a pose beside a ripple knot
    np.testing.assert_allclose(Jp[~ripple_knot], Jp_fd[~ripple_knot], atol=1e-8)
    np.testing.assert_allclose(Jw[~ripple_knot], Jw_fd[~ripple_knot], atol=1e-8)


@pytest.mark.parametrize("masses", ["urdf", "negative", "zero"])
def test_gravity_torque_rate_matches_differences(iiwa, masses):
    """Torque and rate from one derivative pass, for the free combinations a compliance fit
    gives (a body of negative mass; no mass at all, only first moments), against the torque
    regressor (Pinocchio's, linear in pi) and its central differences."""
    from manipcal.arm.model import gravity_torque_rate
    from manipcal.effects.compliance import gravity_regressor_rows, urdf_inertial_parameters

    pi = urdf_inertial_parameters(iiwa).reshape(-1, 10) * 2e-5      # c x pi: rad/(N m) x kg
    if masses == "negative":
        pi[6, 0] = -2e-5
    elif masses == "zero":
        pi[:, 0] = 0.0
    pi = pi.ravel()
    q = random_commands(iiwa, 30, 20)

    def torque(qq):
        return gravity_regressor_rows(iiwa, qq, 2) @ pi

    tau, rate = gravity_torque_rate(iiwa, q, pi, 2)
    np.testing.assert_allclose(tau, torque(q), rtol=0, atol=1e-15)   # |tau| ~4e-4 rad: round-off
    # central differences, step 1e-6 rad: truncation ~h^2/6 times the third derivative (~1e-16
    # here), round-off ~eps |tau| / h (~1e-13)
    h = 1e-6
    fd = np.column_stack([(torque(q + h * e) - torque(q - h * e)) / (2 * h) for e in np.eye(7)])
    np.testing.assert_allclose(rate, fd, rtol=0, atol=1e-10)


def test_full_pose_targets_and_the_closest_solution(iiwa, every_effect):
    cal = every_effect
    rng = np.random.default_rng(5)
    # reachable by construction: the calibrated pose of commands q_ref; q_near 0.05 rad off
    q_ref = random_commands(iiwa, 50, 17, {})
    q_ref = np.clip(q_ref, iiwa.lower + 0.1, iiwa.upper - 0.1)
    # away from the shoulder, elbow and wrist singularities (q2, q4, q6 = 0), where the set of
    # solutions curves sharply and a nearer local minimum of the distance may not be the global
    for j in (1, 3, 5):
        q_ref[:, j] = np.where(q_ref[:, j] >= 0, 1, -1) * np.maximum(np.abs(q_ref[:, j]), 0.3)
    temp, direction = np.full(50, 25.0), np.ones((50, 7))
    p_ref = cal.predict(q_ref, temp_c=temp, direction=direction)
    R_ref, _ = cal.model.evaluate_orientation(cal.x, cal.poses(q_ref, temp_c=temp, direction=direction),
                                              jacobian=False)
    q_near = q_ref + rng.normal(0.0, 0.05, q_ref.shape)
    for rotation in (None, R_ref):
        comp = cal.compensate(p_ref, q_near, rotation=rotation, temp_c=temp, direction=direction)
        assert np.all(comp.status == "ok")
        assert comp.residual_m.max() < 1e-9
        # q_ref is a solution: the one found is at least as close to q_near (to 1e-9 rad of the
        # solver's convergence); 7 joints for 3 (or 6) coordinates leave 4 (or 1) free
        dist = np.linalg.norm(comp.q - q_near, axis=1)
        assert np.all(dist <= np.linalg.norm(q_ref - q_near, axis=1) + 1e-9)
        # first-order optimality: q - q_near has no component in the null space of the
        # task Jacobian (to the 1e-10 rad step tolerance of the solver)
        _, _, Jp, Jw = _CalibratedArm(cal, cal.poses(comp.q, temp_c=temp, direction=direction))(
            comp.q, np.arange(50))
        J = Jp if rotation is None else np.concatenate([Jp, Jw], axis=1)
        _, _, Vt = np.linalg.svd(J)
        null = Vt[:, J.shape[1]:, :]                          # (N, 7 - m, 7)
        assert np.abs(np.einsum("kij,kj->ki", null, comp.q - q_near)).max() < 1e-8
        if rotation is not None:
            assert comp.residual_rad.max() < 1e-9 / ORIENTATION_LENGTH_M
            R, _ = cal.model.evaluate_orientation(cal.x, cal.poses(comp.q, temp_c=temp, direction=direction),
                                                  jacobian=False)
            ang = [np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(R, R_ref)]
            assert max(ang) < 1e-8


def test_base_frame_targets_give_the_same_commands(iiwa, scenario):
    _, cal, truth = scenario
    q_nom, targets = nominal_program(iiwa, truth, 20, 22)
    in_tracker = cal.compensate(targets, q_nom, fixed={3: 0.0})
    reg = cal.x[:6]                               # the calibration's base in the tracker
    R = pin.exp3(reg[3:])
    in_base = cal.compensate((targets - reg[:3]) @ R, q_nom, fixed={3: 0.0}, frame="base")
    # the same problem in another frame: the same commands to the solver's convergence
    # (residuals < 1e-9 m over levers of ~1 m)
    np.testing.assert_allclose(in_base.q, in_tracker.q, atol=1e-8)
    np.testing.assert_allclose(in_base.point, cal.predict(in_base.q, frame="base"), atol=1e-12)


def test_without_q_near_restarts_find_a_solution(iiwa, every_effect):
    cal = every_effect
    q_ref = random_commands(iiwa, 30, 18)
    p = cal.predict(q_ref, temp_c=25.0, direction=np.zeros((30, 7)))
    comp = cal.compensate(p, temp_c=25.0, direction=np.zeros((30, 7)))
    assert comp.q_near is None and comp.dq is None
    assert np.all(comp.status == "ok"), comp.residual_m


def test_bad_requests_are_one_line_errors(iiwa, every_effect):
    cal = every_effect
    p = np.zeros((2, 3))
    with pytest.raises(CalibrationError, match="fixed joint 9"):
        cal.compensate(p, fixed={9: 0.0}, temp_c=25.0)
    with pytest.raises(CalibrationError, match="outside its limits"):
        cal.compensate(p, fixed={2: 5.0}, temp_c=25.0)
    with pytest.raises(CalibrationError, match="thermal"):
        cal.compensate(p)
    with pytest.raises(CalibrationError, match="q_near of shape"):
        cal.compensate(p, np.zeros((3, 7)), temp_c=25.0)
    q_nan = np.zeros((2, 7))
    q_nan[1, 3] = np.nan          # was reported as a calibration that cannot be inverted
    with pytest.raises(CalibrationError, match="q_near is not finite at target"):
        cal.compensate(p, q_nan, temp_c=25.0)
    with pytest.raises(CalibrationError, match="finite target orientations"):
        cal.compensate(p, rotation=np.full((2, 3, 3), np.nan), temp_c=25.0)


def cli(*args, check=False):
    return subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], capture_output=True, text=True,
                          check=check, cwd=REPO)


def test_cli_compensate_joint_and_cartesian(iiwa, tmp_path):
    cal_dir = tmp_path / "cal"
    cal, truth = calibrate_sim(iiwa, cal_dir, 8, "geometry,compliance@2", compliance={2: 2e-5})
    q_nom, p = nominal_program(iiwa, truth, 10, 19)
    p = np.vstack([p, truth.base_in_tracker["0"].act(np.array([3.0, 0.0, 0.0]))])   # out of reach
    q = np.vstack([q_nom, q_nom[:1]])
    targets = tmp_path / "targets.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        write_tracker_csv(targets, TrackerData(q=q, p=p, station=np.full(11, "0"), temp_c=None, rot=None,
                                               direction=None, source="", rows=np.arange(1, 12)))
    before = targets.read_bytes()
    out = tmp_path / "commands.csv"
    res = cli("compensate", cal_dir / "calibration.json", targets, "--fix", "3=0", "--out", out)
    assert res.returncode == 0, res.stderr
    assert targets.read_bytes() == before                    # the input is never modified
    assert "10 ok, 0 limit, 1 unreachable" in res.stdout and "row 11 (unreachable" in res.stdout
    rows = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert list(rows["status"]) == ["ok"] * 10 + ["unreachable"]
    q_cli = np.column_stack([rows[f"q{j}"] for j in range(1, 8)])
    np.testing.assert_array_equal(q_cli[:, 2], 0.0)
    # the file says what the library computes (repr round trip)
    comp = load_calibration(cal_dir / "calibration.json").compensate(p, q, fixed={3: 0.0})
    np.testing.assert_allclose(q_cli, comp.q, atol=1e-12)
    np.testing.assert_allclose(np.column_stack([rows[f"dq{j}"] for j in range(1, 8)]), comp.dq, atol=1e-12)
    np.testing.assert_allclose(rows["residual_mm"], comp.residual_m * 1e3, rtol=1e-9, atol=1e-12)
    reached = np.linalg.norm(truth.robot.points(q_cli[:10]) - p[:10], axis=1)
    assert reached.max() < 6e-5                               # issue 18's max, as above

    cart = tmp_path / "cartesian.csv"
    res = cli("compensate", cal_dir / "calibration.json", targets, "--fix", "3=0", "--mode", "cartesian",
              "--out", cart)
    assert res.returncode == 0, res.stderr
    rows = np.genfromtxt(cart, delimiter=",", names=True, dtype=None, encoding="utf-8")
    # the nominal forward kinematics of the compensated joints, base frame, calibrated tool point
    p_nom, _ = cartesian_targets(cal, comp.q)
    np.testing.assert_allclose(np.column_stack([rows[c] for c in "xyz"]), p_nom * 1e3, atol=1e-9)
    np.testing.assert_allclose(p_nom, iiwa.tip_positions(comp.q, cal.x[6:9]), atol=1e-12)


def test_cli_bad_targets_name_file_row_column(iiwa, tmp_path):
    cal_dir = tmp_path / "cal"
    calibrate_sim(iiwa, cal_dir, 9, "geometry")
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n100,200,300\n100,abc,300\n")
    res = cli("compensate", cal_dir / "calibration.json", bad, "--out", tmp_path / "c.csv")
    assert res.returncode == 2
    assert "bad.csv: row 2, column 'y': 'abc' is not a number" in res.stderr
    assert not (tmp_path / "c.csv").exists()                  # a failed run leaves no file
    bad.write_text("x,y\n100,200\n")
    res = cli("compensate", cal_dir / "calibration.json", bad, "--out", tmp_path / "c.csv")
    assert res.returncode == 2 and "column 'z': missing column(s) z" in res.stderr
    bad.write_text("x,y,z,q1,q2\n100,200,300,0,0\n")
    res = cli("compensate", cal_dir / "calibration.json", bad, "--out", tmp_path / "c.csv")
    assert res.returncode == 2 and "missing column(s) q3" in res.stderr
    res = cli("compensate", cal_dir / "calibration.json", bad, "--fix", "3", "--out", tmp_path / "c.csv")
    assert res.returncode == 2 and "--fix '3': expected JOINT=VALUE" in res.stderr


def test_cli_summary_gives_prismatic_joint_changes_in_mm(tmp_path, capsys):
    """Tiago's joint 1 (torso lift) is prismatic: its change is a length [mm], the others' angles [deg]
    (the summary took one max over rad and m together and printed it in deg)."""
    from manipcal.__main__ import main

    sim, cal_dir, out = tmp_path / "t.csv", tmp_path / "cal", tmp_path / "c.csv"
    assert main(["simulate", "--urdf", "tiago", "--poses", "40", "--effect", "joint_offset@1=2e-3",
                 "--out", str(sim)]) == 0
    assert main(["calibrate", str(sim), "--urdf", "tiago", "--effects", "geometry", "--no-plots",
                 "--out", str(cal_dir)]) == 0
    capsys.readouterr()
    assert main(["compensate", str(cal_dir / "calibration.json"), str(sim), "--out", str(out)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("change from"))
    rows = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    dq = np.column_stack([rows[f"dq{j}"] for j in range(1, 9)])
    lift_mm = np.abs(dq[:, 0]) * 1e3
    arm_deg = np.degrees(np.abs(dq[:, 1:]).max(axis=1))
    # the line's 4 decimals, read back
    assert f"revolute joints median {np.median(arm_deg):.4f} deg, max {arm_deg.max():.4f} deg" in line, line
    assert f"prismatic joints median {np.median(lift_mm):.4f} mm, max {lift_mm.max():.4f} mm" in line, line
