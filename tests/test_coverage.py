"""Know the coverage: the drivers' fitted ranges, the per-pose account of poses outside them, and
flexible effects (transmission harmonics, ripple tables, the learned model) that never extrapolate."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.arm.model import ArmModel
from manipcal.arm.calibration import Calibration, load_calibration
from manipcal.arm.coverage import GRAVITY_SHARE, affected_effects, coverage, outside, urdf_gravity_torques
from manipcal.effects import (Backlash, Compliance, ErrorFrames, JointOffset, PoseSet, Ripple, Thermal,
                              Transmission, error_frame_names)
from manipcal.effects.effect import direction_from_order
from manipcal.arm.learned import ReducedErrorModel, learned_from_json
from manipcal.arm.robot import load_robot

REPO = Path(__file__).resolve().parents[1]


def _poses(q, temp=None):
    return PoseSet(q=q, station=np.zeros(len(q), dtype=int), temp_c=temp,
                   direction=direction_from_order(q))


def _box(robot, n, seed, share=0.5):
    """Poses uniform in the middle ``share`` of every joint's limits."""
    mid, half = (robot.lower + robot.upper) / 2, (robot.upper - robot.lower) / 2 * share
    return np.random.default_rng(seed).uniform(mid - half, mid + half, (n, robot.n_joints))


def _calibration(robot, effects, q, temp=None, seed=0):
    """A calibration of prepared effects with finite values (mm-level, not fitted)."""
    poses = _poses(q, temp)
    model = ArmModel(robot, ("0",), tuple(e.prepare(robot, poses) for e in effects))
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 2e-3, len(model.space()))
    for e, sl in zip(model.effects, model.effect_slices()):
        if e.name == "compliance":
            x[sl] = rng.normal(0.0, 2e-5, sl.stop - sl.start)    # rad/(N m): ~1 mrad sag
        if e.name == "thermal":
            x[sl] = 2e-5                                         # 1/K
    return Calibration(model, x, coverage=coverage(robot, q, temp))


# -- the coverage and the check against it -----------------------------------------------------------
def test_coverage_ranges_and_the_gravity_rule(iiwa):
    q = _box(iiwa, 60, seed=1)
    temp = np.linspace(19.0, 23.0, 60)
    cov = coverage(iiwa, q, temp)
    drv = {d["name"]: d for d in cov["drivers"]}
    for j in range(7):
        assert (drv[f"q{j + 1}"]["min"], drv[f"q{j + 1}"]["max"], drv[f"q{j + 1}"]["unit"]) == \
            (q[:, j].min(), q[:, j].max(), "rad")
    tau = urdf_gravity_torques(iiwa, q)
    rms = np.sqrt(np.mean(tau ** 2, axis=0))
    carries = [f"tau{j + 1}" for j in range(7) if rms[j] >= GRAVITY_SHARE * rms.max()]
    assert [d["name"] for d in cov["drivers"] if d["kind"] == "gravity_torque"] == carries
    assert "tau1" not in carries and "tau2" in carries          # joint 1's axis is vertical
    assert (drv["tau2"]["min"], drv["tau2"]["max"], drv["tau2"]["unit"]) == (tau[:, 1].min(), tau[:, 1].max(), "N m")
    assert (drv["temp_c"]["min"], drv["temp_c"]["max"]) == (19.0, 23.0)
    assert "temp_c" not in {d["name"] for d in coverage(iiwa, q)["drivers"]}
    json.dumps(cov)                                             # JSON-ready as it is


def test_coverage_units_of_a_prismatic_joint():
    tiago = load_robot("tiago")                                 # its arm hangs on a prismatic torso lift
    q = _box(tiago, 30, seed=2)
    drv = {d["name"]: d for d in coverage(tiago, q)["drivers"]}
    assert drv["q1"]["unit"] == "m" and drv["q2"]["unit"] == "rad"
    assert drv["tau1"]["unit"] == "N"                           # the lift carries the arm's weight
    # that force is the same at every pose: recomputed on new poses, round-off is not "outside"
    check = outside(coverage(tiago, q), tiago, _box(tiago, 30, seed=3))
    assert not check.mask[:, [d["name"] for d in check.drivers].index("tau1")].any()


def test_outside_per_pose_and_driver(iiwa):
    q = _box(iiwa, 60, seed=4)
    temp = np.linspace(19.0, 23.0, 60)
    cov = coverage(iiwa, q, temp)
    names = [d["name"] for d in cov["drivers"]]
    lo, hi = q.min(axis=0), q.max(axis=0)
    new = np.tile((lo + hi) / 2, (4, 1))
    new[1, 2] = hi[2] + 0.1                                     # joint 3 above
    new[2, 5] = lo[5] - 0.2                                     # joint 6 below
    tau2 = urdf_gravity_torques(iiwa, q)[:, 1]
    # joint 2 stretched out (arm horizontal): a larger torque than the half-range box ever saw
    new[3, 1] = np.pi / 2
    t = np.array([20.0, 20.0, 25.0, 20.0])                      # pose 3 warmer than any fitted pose
    check = outside(cov, iiwa, new, t)
    assert check.value.shape == check.excess.shape == (4, len(names))
    assert np.abs(urdf_gravity_torques(iiwa, new[3:])[0, 1]) > np.abs(tau2).max()
    got = {(k, names[d]) for k, d in zip(*np.nonzero(check.mask))}
    assert {(1, "q3"), (2, "q6"), (2, "temp_c"), (3, "q2"), (3, "tau2")} <= got
    assert not check.mask[0].any()                              # the middle of the box is inside
    np.testing.assert_allclose(check.excess[1, names.index("q3")], 0.1, rtol=1e-12)   # round-off of hi + 0.1
    np.testing.assert_allclose(check.excess[2, names.index("q6")], -0.2, rtol=1e-12)
    assert check.excess[2, names.index("temp_c")] == 25.0 - 23.0
    rows = check.details(rows=[11, 12, 13, 14])                 # the input's row numbers are quoted
    assert {"row": 12, "driver": "q3", "unit": "rad", "value": new[1, 2], "min": lo[2], "max": hi[2],
            "excess": check.excess[1, names.index("q3")], "effects": []} in rows
    summary = {s["name"]: s for s in check.summary()}
    assert summary["q3"]["n_poses"] == 1 and summary["q6"]["worst"] == check.excess[2, names.index("q6")]
    # without the temperature it is not checked (NaN, never outside)
    assert not outside(cov, iiwa, new).mask[:, names.index("temp_c")].any()


def test_the_effects_each_driver_concerns(iiwa):
    q = _box(iiwa, 60, seed=5)
    poses = _poses(q, np.linspace(19, 23, 60))
    full_turn = np.linspace(-3.2, 3.2, 60)                      # joint 1 over more than a turn
    q_turn = q.copy()
    q_turn[:, 0] = full_turn
    effects = [e.prepare(iiwa, poses) for e in (Transmission(4), Ripple(4), Compliance(2), Compliance(2, "mass"),
                                                Thermal(3), Backlash(4), JointOffset(4))]
    effects.append(Transmission(1).prepare(iiwa, _poses(q_turn)))
    drv = {d["name"]: d for d in coverage(iiwa, q, poses.temp_c)["drivers"]}
    assert affected_effects(drv["q4"], effects, learned=True) == ["transmission@4", "ripple@4", "learned"]
    assert affected_effects(drv["q1"], effects) == []           # a full turn: the harmonics are known everywhere
    assert affected_effects(drv["tau2"], effects) == ["compliance@2", "compliance@2+mass"]
    assert affected_effects(drv["temp_c"], effects) == ["thermal@3"]


# -- calibration.json: the coverage section, old files --------------------------------------------
def test_calibration_round_trip_and_version_1_files(iiwa, tmp_path):
    q = _box(iiwa, 40, seed=6)
    temp = np.linspace(19.0, 23.0, 40)
    cal = _calibration(iiwa, (ErrorFrames(tuple(error_frame_names(7, "rotxyz"))), Transmission(3), Compliance(2),
                              Thermal(3)), q, temp)
    cal.save(tmp_path / "c.json")
    back = load_calibration(tmp_path / "c.json")
    assert back.coverage == cal.coverage
    assert back.model.effects[1].q_range == (q[:, 2].min(), q[:, 2].max())
    new = q.copy()
    new[0, 2] = q[:, 2].max() + 0.3
    np.testing.assert_array_equal(back.predict(new, temp_c=temp), cal.predict(new, temp_c=temp))
    check = back.coverage_report(new, temp)
    assert [(r["row"], r["driver"], r["effects"]) for r in check.details()] == [(1, "q3", ["transmission@3"])]

    # a file of format version 1: no coverage section, no ranges; it loads, unclamped, joint ranges from info
    d = cal.to_json()
    d["version"] = 1
    del d["coverage"]
    for e in d["effects"]:
        e.pop("q_range", None)
    d["info"] = {"joint_range_rad": np.column_stack([q.min(axis=0), q.max(axis=0)]).tolist()}
    (tmp_path / "old.json").write_text(json.dumps(d))
    old = load_calibration(tmp_path / "old.json")
    assert old.coverage is None and old.model.effects[1].q_range is None
    check = old.coverage_report(new, temp)
    assert [dr["kind"] for dr in check.drivers] == ["joint"] * 7
    assert [(r["row"], r["driver"]) for r in check.details()] == [(1, "q3")]
    # unclamped: beyond the range the old file's harmonics extrapolate, the new one's are held
    assert not np.allclose(old.predict(new, temp_c=temp)[0], cal.predict(new, temp_c=temp)[0], atol=1e-9, rtol=0)
    np.testing.assert_array_equal(old.predict(q, temp_c=temp), cal.predict(q, temp_c=temp))   # same inside
    assert Calibration(cal.model, cal.x).coverage_report(new) is None   # nothing known: nothing said


# -- flexible effects never extrapolate ----------------------------------------------------------------
def test_transmission_is_held_at_the_ends_of_its_fitted_range(iiwa):
    q = np.zeros((50, 7))
    q[:, 2] = np.linspace(-0.5, 2.0, 50)
    e = Transmission(3).prepare(iiwa, _poses(q))
    assert e.q_range == (-0.5, 2.0)
    v = np.array([1e-3, -2e-3, 5e-4, 3e-4, -1e-3, 2e-3])
    probe = np.zeros((5, 7))
    probe[:, 2] = [-3.0, -0.5, 0.7, 2.0, 2.9]
    dq = e.joint_change(iiwa, _poses(probe), v)[:, 2]
    assert dq[0] == dq[1] and dq[4] == dq[3]                    # constant continuation, exactly
    free = Transmission(3).joint_change(iiwa, _poses(probe), v)[:, 2]   # unprepared: evaluated anywhere
    np.testing.assert_array_equal(dq[1:4], free[1:4])           # inside the range nothing changes
    assert abs(free[0] - dq[0]) > 1e-4 and abs(free[4] - dq[4]) > 1e-4   # the harmonics do move out there
    # the range survives the file; a range of a full turn or more is not clamped (periodic, known everywhere)
    assert Transmission.from_json(json.loads(json.dumps(e.to_json()))) == e
    q[:, 2] = np.linspace(-3.2, 3.2, 50)
    turn = Transmission(3).prepare(iiwa, _poses(q))
    probe[:, 2] = [-3.0, 3.1, 3.3, 4.0, -4.0]
    np.testing.assert_array_equal(turn.joint_change(iiwa, _poses(probe), v),
                                  Transmission(3).joint_change(iiwa, _poses(probe), v))


def test_point_predictor_equals_predict_beyond_the_transmission_range(iiwa):
    q = _box(iiwa, 40, seed=7, share=0.3)
    cal = _calibration(iiwa, (ErrorFrames(tuple(error_frame_names(7, "full"))), Transmission(3), Transmission(5),
                              Backlash(5), Compliance(2)), q)
    new = np.random.default_rng(8).uniform(iiwa.lower, iiwa.upper, (10, 7))
    assert cal.coverage_report(new).mask[:, [2, 4]].any(axis=0).all()   # joints 3 and 5 leave the range
    d = direction_from_order(new)
    pred = cal.point_predictor()
    # the same chain in another order: round-off ~1e-15 m, 1e-12 as in test_point_predictor.py
    np.testing.assert_allclose([pred(qk, direction=dk) for qk, dk in zip(new, d)], cal.predict(new, direction=d),
                               atol=1e-12)


def test_ripple_fades_to_zero_one_knot_beyond_its_ends(iiwa):
    q = np.zeros((50, 7))
    q[:, 1] = np.linspace(-0.5, 0.5, 50)
    table = Ripple(2).prepare(iiwa, _poses(q))
    k, h = np.asarray(table.knots), table.width
    assert (k[0], k[-1]) == (-0.5, 0.5)
    v = np.random.default_rng(9).normal(0, 1e-4, len(table.space()))
    end = table.values_at_knots(v)[-1]
    start = table.values_at_knots(v)[0]
    s = np.array([0.25, 0.5, 0.75])
    probe = np.concatenate([k[-1] + s * h, k[0] - s * h, [k[-1] + h, k[-1] + 2 * h, k[0] - h, -3.0, 3.0]])
    P = np.zeros((len(probe), 7))
    P[:, 1] = probe
    dq = table.joint_change(iiwa, _poses(P), v)[:, 1]
    # within one knot spacing the table fades linearly from its end value (hat functions:
    # round-off of a few products, 1e-15 relative); from one spacing on it is exactly zero
    np.testing.assert_allclose(dq[:3], end * (1 - s), rtol=1e-12, atol=0)
    np.testing.assert_allclose(dq[3:6], start * (1 - s), rtol=1e-12, atol=0)
    assert np.all(dq[6:] == 0.0)
    # so a calibration predicts there as if the table were not in it
    cal = _calibration(iiwa, (JointOffset(2), Ripple(2)), q)
    x0 = cal.x.copy()
    x0[cal.model.effect_slices()[1]] = 0.0
    far = np.tile(q[0], (3, 1))
    far[:, 1] = [-1.0, 0.9, 1.5]
    np.testing.assert_array_equal(cal.predict(far), Calibration(cal.model, x0).predict(far))


@pytest.fixture(scope="module")
def learned(iiwa):
    # a residual that a degree-3 polynomial of the angles fits: a smooth function of q2 and q4
    q = _box(iiwa, 80, seed=10, share=0.4)
    y = 1e-4 * np.column_stack([np.sin(2 * q[:, 1]), q[:, 3] ** 2, q[:, 1] * q[:, 3]])
    return q, ReducedErrorModel(error_model="rotxyz", degree=3, method="direct").fit(q, y)


def test_learned_inputs_are_clamped_to_the_training_box(iiwa, learned):
    q, m = learned
    np.testing.assert_array_equal(m.q_range_, np.column_stack([q.min(axis=0), q.max(axis=0)]))
    far = np.random.default_rng(11).uniform(iiwa.lower, iiwa.upper, (20, 7))
    clipped = np.clip(far, q.min(axis=0), q.max(axis=0))
    assert np.any(far != clipped)
    # the error functions beyond the box are those at its edge, exactly
    np.testing.assert_array_equal(m.error_parameters(far), m.error_parameters(clipped))
    # and differ from the raw polynomial there (the check would pass with no clamping otherwise)
    raw = (m.intercept_ + m._features(far) @ m.coef_.T) / m.col_scale_
    assert np.max(np.abs(raw - m.error_parameters(far))) > 1e-6
    np.testing.assert_array_equal(m.error_parameters(q), (m.intercept_ + m._features(q) @ m.coef_.T) / m.col_scale_)


def test_learned_range_round_trips_and_version_1_loads_unclamped(iiwa, learned):
    q, m = learned
    far = np.random.default_rng(12).uniform(iiwa.lower, iiwa.upper, (20, 7))
    d = json.loads(json.dumps(m.to_json()))
    assert d["version"] == 2
    np.testing.assert_array_equal(learned_from_json(d, iiwa).predict(far), m.predict(far))
    d["version"] = 1
    del d["q_range"]
    old = learned_from_json(d, iiwa)
    assert old.q_range_ is None
    raw = (m.intercept_ + m._features(far) @ m.coef_.T) / m.col_scale_
    np.testing.assert_array_equal(old.error_parameters(far), raw)


# -- the command line ------------------------------------------------------------------------------
def test_predict_names_the_effects_per_driver(iiwa, tmp_path):
    q = _box(iiwa, 60, seed=13)
    temp = np.linspace(19.0, 23.0, 60)
    cal = _calibration(iiwa, (ErrorFrames(tuple(error_frame_names(7, "rotxyz"))), Transmission(4), Ripple(4),
                              Compliance(2), Thermal(3), Backlash(6)), q, temp)
    cal.save(tmp_path / "calibration.json")
    lo, hi = q.min(axis=0), q.max(axis=0)
    new = np.tile((lo + hi) / 2, (3, 1))
    new[1, 3] = hi[3] + 0.05                                    # joint 4 above its range
    new[2, 1] = np.pi / 2                                       # joint 2 stretched out: a torque beyond
    t = np.array([20.0, 26.0, 20.0])
    csv = tmp_path / "poses.csv"
    csv.write_text("q1,q2,q3,q4,q5,q6,q7,temp_c\n" + "\n".join(
        ",".join(repr(float(v)) for v in list(row) + [tk]) for row, tk in zip(new, t)) + "\n")
    res = subprocess.run([sys.executable, "-m", "manipcal", "predict", tmp_path / "calibration.json", csv,
                          "--out", tmp_path / "pred.csv"], capture_output=True, text=True, check=True, cwd=REPO)
    lines = res.stdout.splitlines()
    # (the backlash's pose-order directions are warned about too, on a line of their own)
    first = next(k for k, ln in enumerate(lines) if ln.startswith("warning: 2 of 3 poses leave the ranges"))
    text = "\n".join(lines[first + 1:])
    assert "joint 4: 1 poses outside" in text and \
        "transmission@4 held at its value at the range end; ripple@4 no correction" in text
    assert "joint 2 gravity torque: 1 poses outside" in text and "compliance@2 extrapolated linearly" in text
    assert "temperature: 1 poses outside 19..23 deg C (up to +3 deg C beyond); thermal@3 extrapolated" in text
    assert "joint 6" not in text                                # backlash does not depend on the range
    pred = np.loadtxt(tmp_path / "pred.csv", delimiter=",", skiprows=1)
    assert pred.shape == (3, 3)                                 # the predictions file keeps x, y, z alone
    side = [r.split(",") for r in (tmp_path / "pred.outside.csv").read_text().splitlines()[1:]]
    got = {(r[0], r[1], r[-1]) for r in side}
    assert {("2", "q4", "transmission@4;ripple@4"), ("2", "temp_c", "thermal@3"), ("3", "tau2", "compliance@2")} <= got
    assert all(r[0] != "1" for r in side)


def test_calibrate_fits_transmission_on_the_range_of_all_poses(iiwa, tmp_path):
    from manipcal.pipeline.run import run_calibrate, split_blocks
    from manipcal.io.tracker import read_tracker_csv

    data = read_tracker_csv(REPO / "examples" / "iiwa7_tracker.csv", 7)
    train, _ = split_blocks(data.n, 0.25, 0)
    # the held-out blocks of this file reach 1.5 deg further on joint 1 than the training poses
    assert data.q[:, 0].max() > data.q[train, 0].max()
    res = run_calibrate(iiwa, data, tmp_path, effects="geometry,transmission@1", plots=False)
    (e,) = [e for e in res.calibration.model.effects if e.name == "transmission"]
    # the report's model clamps at the training range, calibration.json's (fitted on all poses) at all of it
    assert e.q_range == (data.q[:, 0].min(), data.q[:, 0].max())
    assert res.diagnosis.selected.model.effects[-1].q_range[1] == data.q[train, 0].max()
