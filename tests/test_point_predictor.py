"""The prepared one-pose predictor against Calibration.predict, effect by effect."""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.arm.model import ArmModel
from manipcal.arm.calibration import Calibration
from manipcal.effects import (Backlash, Compliance, ErrorFrames, JointOffset, PoseSet, Thermal,
                              Transmission, error_frame_names)
from manipcal.effects.effect import direction_from_order
from manipcal.errors import CalibrationError
from manipcal.arm.robot import load_robot

#: Both paths run the same chain in another order (baked placements against per-pose products):
#: round-off on ~1 m of chain is ~1e-15 m; 1e-12 m leaves room and still catches any wrong
#: composition (a misplaced 1e-3 rad offset moves the point by ~1e-3 m).
ATOL = 1e-12


def _calibration(robot, effects, seed, stations=("A", "B")):
    rng = np.random.default_rng(seed)
    n = robot.n_joints
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (30, n))
    poses = PoseSet(q=q, station=np.zeros(30, dtype=int), temp_c=20 + rng.uniform(-3, 3, 30),
                    direction=direction_from_order(q))
    effects = tuple(e.prepare(robot, poses) for e in effects)
    model = ArmModel(robot, stations, effects)
    # finite values, far from zero: a wrong placement order or sign shows at the mm level
    x = rng.normal(0.0, 2e-3, len(model.space()))
    x[: 6 * len(stations)] = rng.normal(0.0, 0.5, 6 * len(stations))   # real registrations
    for e, sl in zip(model.effects, model.effect_slices()):
        if e.name == "compliance":
            x[sl] = rng.normal(0.0, 2e-5, sl.stop - sl.start)           # rad/(N m), ~1 mrad sag
    return Calibration(model, x), rng


@pytest.mark.parametrize("urdf", ["iiwa7", "ur10", "panda"])
def test_point_predictor_bakes_geometry_offsets_and_compliance(urdf):
    robot = load_robot(urdf)
    n = robot.n_joints
    cal, rng = _calibration(robot, (ErrorFrames(tuple(error_frame_names(n, "full"))), JointOffset(2),
                                    JointOffset(n), Compliance(2), Compliance(2, "mass"),
                                    Compliance(3)), seed=7)
    q = rng.uniform(robot.lower, robot.upper, (25, n))
    for station in ("A", "B"):
        for frame in ("tracker", "base"):
            pred = cal.point_predictor(station, frame)
            assert pred.fast
            ref = cal.predict(q, station, frame=frame)
            np.testing.assert_allclose([pred(qk) for qk in q], ref, atol=ATOL)


def test_point_predictor_slow_effects_give_the_same_points():
    robot = load_robot("iiwa7")
    cal, rng = _calibration(robot, (ErrorFrames(tuple(error_frame_names(7, "full"))), Transmission(3),
                                    Backlash(5), Compliance(4)), seed=8)
    q = rng.uniform(robot.lower, robot.upper, (10, 7))
    d = direction_from_order(q)
    pred = cal.point_predictor()
    assert not pred.fast                     # transmission and backlash run their own code
    ref = cal.predict(q, direction=d)
    np.testing.assert_allclose([pred(qk, direction=dk) for qk, dk in zip(q, d)], ref, atol=ATOL)


def _independent_point(robot, x, stations, q, offsets=None, growth=None, station=0):
    """The measured point from Pinocchio alone: joint offsets added to q, the links after the
    ``growth`` joints scaled in length, the tip's tool point, the station's registration.

    Parameters are read from ``x`` in the calibration's layout (6 registration values per
    station, then the 3 tool coordinates); ``growth`` maps joint -> relative length change.
    """
    model = pin.Model(robot.model)
    n = robot.n_joints
    for j, g in (growth or {}).items():          # t_j -> t_j (1 + g): the thermal effect's law
        assert j < n                              # (the tip link is not used here)
        M = model.jointPlacements[j + 1]
        model.jointPlacements[j + 1] = pin.SE3(M.rotation, M.translation * (1.0 + g))
    data = model.createData()
    q = np.array(q, dtype=float)
    for j, d in (offsets or {}).items():
        q[j - 1] += d
    pin.forwardKinematics(model, data, q)
    oMtip = data.oMi[n] * robot.model.frames[robot.tip_id].placement
    S = len(stations)
    reg = x[6 * station: 6 * station + 6]
    base_in_tracker = pin.SE3(pin.exp3(reg[3:]), reg[:3])
    return base_in_tracker.act(oMtip.act(x[6 * S: 6 * S + 3]))


def test_point_predictor_thermal_matches_grown_links():
    """Thermal growth goes through the batch path; it is checked against links scaled in a
    Pinocchio model built here (not against Calibration.predict, which the predictor calls)."""
    robot = load_robot("iiwa7")
    cal, rng = _calibration(robot, (Thermal(3), Thermal(5), JointOffset(2)), seed=9, stations=("0",))
    x = np.asarray(cal.x)
    names = cal.model.space().names
    kappa = {j: x[names.index(f"thermal{j}")] for j in (3, 5)}
    t0 = {e.joint: e.t0_c for e in cal.model.effects if e.name == "thermal"}
    offset = x[names.index("offset2")]
    q = rng.uniform(robot.lower, robot.upper, (5, 7))
    temp = 20 + rng.uniform(-3, 3, 5)
    pred = cal.point_predictor()
    assert not pred.fast
    ref = [_independent_point(robot, x, ("0",), qk, {2: offset},
                              {j: kappa[j] * (t - t0[j]) for j in kappa}) for qk, t in zip(q, temp)]
    # growth ~2e-3 /K (x ~ N(0, 2e-3)) over +-3 K moves the point by mm: a wrong law or sign shows far above ATOL
    moved = [_independent_point(robot, x, ("0",), qk, {2: offset}) for qk in q]
    assert np.abs(np.subtract(ref, moved)).max() > 1e-4
    np.testing.assert_allclose([pred(qk, temp_c=t) for qk, t in zip(q, temp)], ref, atol=ATOL)
    with pytest.raises(CalibrationError, match=r"give temp_c"):
        pred(q[0])


def test_point_predictor_bad_input():
    robot = load_robot("iiwa7")
    cal, _ = _calibration(robot, (JointOffset(1),), seed=1, stations=("0",))
    with pytest.raises(CalibrationError, match=r"unknown tracker station 'X'"):
        cal.point_predictor("X")
    with pytest.raises(CalibrationError, match=r"unknown frame 'world'"):
        cal.point_predictor(frame="world")
    with pytest.raises(CalibrationError, match=r"the 7 joint angles of one pose, got shape \(2, 7\)"):
        cal.point_predictor()(np.zeros((2, 7)))
