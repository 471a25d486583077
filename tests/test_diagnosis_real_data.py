"""The diagnosis where real measurements differ from clean simulations (issue 13): few poses,
gross outliers, an effect whose driver barely varies in the training poses.

Each test hides the fault in simulated data (or uses the committed IPA UR10 slices) and fails
without the change it covers (leave-one-out folds and priors at few poses, robust weights and
outlier flags, the unproven compliance kept for extrapolation, and not kept where the robot has
none), but for the 30-pose guard.
"""
import dataclasses
from pathlib import Path

import numpy as np

from manipcal.arm.coverage import urdf_gravity_torques
from manipcal.diagnosis.search import diagnose
from manipcal.effects import PoseSet
from manipcal.pipeline.run import run_calibrate
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import IIWA_HIDDEN_JOINTS, SimSpec, hidden_effect_scenario, lever_and_torque, simulate
from manipcal.io.tracker import TrackerData, read_tracker_csv

HERE = Path(__file__).resolve().parent


def poses_of(cols, idx=None):
    n = len(cols["q"])
    ps = PoseSet(q=cols["q"], station=np.zeros(n, dtype=int), temp_c=cols["temp_c"], direction=cols["direction"])
    return ps if idx is None else ps.subset(idx)


def ratio_to_floor(model, x, cols, truth, test):
    """Held-out mean distance error over the noise floor (the true robot on the same measurements)."""
    p, _ = model.evaluate(x, poses_of(cols, test), jacobian=False)
    err = np.linalg.norm(p - cols["p"][test], axis=1).mean()
    return err / np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean()


def two_compliant_joints(robot, seed, n_poses):
    """The iiwa of issue 13's few-pose case: compliance of joints 2 and 4, each moving the
    reflector ~0.3 mm at its lever (as manipcal.arm.simulate.hidden_effect_scenario sizes it)."""
    rng = np.random.default_rng(1000 + seed)
    comp = {}
    for j in (2, 4):
        lever, tau = lever_and_torque(robot, j, rng)
        comp[j] = 3e-4 / (tau * lever)
    return SimSpec(n_poses=n_poses, seed=seed, compliance=comp)


def test_twenty_poses_positions_only_keep_the_geometry(iiwa):
    """20 poses, positions only (60 equations for ~45 parameters): with blocks of 10 poses the
    CV trained on 10 poses, rejected the geometry and put compliance@2 on the nominal model
    (57x the noise floor); leave-one-out folds and MAP priors keep the geometry under every
    physical effect."""
    cols, truth = simulate(iiwa, two_compliant_joints(iiwa, 0, 620))
    train, test = np.arange(20), np.arange(20, 620)
    diag = diagnose(iiwa, poses_of(cols, train), cols["p"][train], ("0",), seed=0)
    assert all("geometry" in st.name for st in diag.steps[1:]), [st.name for st in diag.steps]
    assert {d["effect"]: d["status"] for d in diag.decisions}["geometry"] != "left out"
    assert diag.folds.startswith("leave-one-out")
    sel = diag.selected
    # measured 1.93 (seeds 0, 1: 1.93, 2.50; 20 poses with orientations: 1.31-1.87, the 2x):
    # 3x is far below the 57x of the 10-pose folds and above the seed-to-seed spread
    assert ratio_to_floor(sel.model, sel.x, cols, truth, test) < 3.0


def test_thirty_poses_with_orientations_near_the_floor(iiwa):
    """30 poses of a geometric-only robot with probe orientations: the issue's 1.3x (measured
    1.16-1.28 over seeds 0-4, the variance of ~34 parameters fitted from 180 equations). A guard
    against the priors and robust weights costing accuracy: the code before met it too (1.23)."""
    cols, truth = simulate(iiwa, SimSpec(n_poses=630, seed=0))
    train, test = np.arange(30), np.arange(30, 630)
    diag = diagnose(iiwa, poses_of(cols, train), cols["p"][train], ("0",), seed=0, rot_meas=cols["rot"][train])
    sel = diag.selected
    assert not [f for f in diag.findings if f["effect"] not in ("geometry", "joint_offset")]
    assert ratio_to_floor(sel.model, sel.x, cols, truth, test) < 1.3


def test_gross_outliers_are_flagged_by_row_and_do_not_drive_the_fit(iiwa, tmp_path):
    """12 of 400 rows (3 %) moved 5 mm (a tracker glitch, a reflector swap): the robust fit
    flags them in report.json by their 1-based input row and predicts new poses as if they were
    not there (least squares: 5.6-8.3x the noise floor, nothing flagged)."""
    joint, spec = hidden_effect_scenario(iiwa, "compliance", 0, joints=IIWA_HIDDEN_JOINTS["compliance"])
    cols, truth = simulate(iiwa, dataclasses.replace(spec, n_poses=1000))
    rng = np.random.default_rng(100)
    bad = np.sort(rng.choice(400, 12, replace=False))
    v = rng.normal(size=(12, 3))
    p = cols["p"][:400].copy()
    p[bad] += 5e-3 * v / np.linalg.norm(v, axis=1)[:, None]
    data = TrackerData(q=cols["q"][:400], p=p, station=np.array(["0"] * 400), temp_c=cols["temp_c"][:400],
                       rot=cols["rot"][:400], direction=cols["direction"][:400], source="sim.csv",
                       rows=np.arange(1, 401))
    res = run_calibrate(iiwa, data, tmp_path / "out", plots=False)
    flagged = {o["row"] for o in res.report["outliers"]}
    bad_rows = set((bad + 1).tolist())
    assert len(flagged & bad_rows) >= 0.8 * len(bad_rows)       # the 80 % (measured: all 12)
    assert len(flagged - bad_rows) <= 2                          # the bound (measured: none)
    assert "Gross outliers" in (tmp_path / "out" / "report.md").read_text()
    cal = res.calibration
    test = np.arange(400, 1000)
    pred = cal.predict(cols["q"][test], station="0", temp_c=cols["temp_c"][test], direction=cols["direction"][test])
    err = np.linalg.norm(pred - cols["p"][test], axis=1).mean()
    floor = np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean()
    assert err < 1.15 * floor                                    # the bound (measured 1.04)


def test_an_unproven_shoulder_compliance_is_kept_for_extrapolation(iiwa):
    """Training poses whose joint-2 gravity torque spans only 46..53 N m (the IPA UR10's series C
    loads joint 2 with 38..97 N m, series B with -99..+32): a small sag (0.02 mm at the lever) is
    a near-constant offset there that geometry absorbs, so no CV inside the training poses proves
    it, yet at -53..-6 N m it is not. The shoulder's compliance is kept unproven (it worsens
    neither CV error) and the prediction there gains."""
    rng = np.random.default_rng(1000)
    lever, tau = lever_and_torque(iiwa, 2, rng)
    cols, truth = simulate(iiwa, SimSpec(n_poses=1500, seed=0, compliance={2: 2e-5 / (tau * lever)}))
    t2 = urdf_gravity_torques(iiwa, cols["q"])[:, 1]
    lo, hi = np.quantile(t2, [0.5, 0.9])
    train, test = np.flatnonzero(t2 >= hi)[:300], np.flatnonzero(t2 <= lo)[:600]
    diag = diagnose(iiwa, poses_of(cols, train), cols["p"][train], ("0",), seed=0, rot_meas=cols["rot"][train])
    status = {d["effect"]: d["status"] for d in diag.decisions}
    assert status["compliance@2"] == "kept unproven"
    # a tie on the CV error: kept by the tie rule (its sag, 0.044 mrad at the RMS torque, is of
    # plausible size), not by a gain
    assert next(d for d in diag.decisions if d["effect"] == "compliance@2")["tie"]
    assert not [f for f in diag.findings if f["effect"] == "compliance"]   # not named: not proven
    geo = next(st for st in diag.steps if st.name == "geometry")
    sel = diag.selected
    # measured 3.35x the floor with geometry alone, 1.56x with the kept compliance
    assert ratio_to_floor(sel.model, sel.x, cols, truth, test) < 0.6 * ratio_to_floor(geo.model, geo.x, cols, truth, test)


def inner_range_poses(robot, n_train, n_test, seed, inner=0.6):
    """``n_train`` joint values inside the middle ``inner`` of every joint's range (of the 90 %
    the simulator samples) and ``n_test`` of the whole 90 % with a joint beyond it [rad]."""
    rng = np.random.default_rng(7000 + seed)
    mid, half = (robot.lower + robot.upper) / 2, 0.45 * (robot.upper - robot.lower)
    q_train = mid + half * inner * rng.uniform(-1, 1, (n_train, robot.n_joints))
    q = mid + half * rng.uniform(-1, 1, (8 * n_test, robot.n_joints))
    return q_train, q[np.any(np.abs(q - mid) > inner * half, axis=1)][:n_test]


def test_a_tie_does_not_keep_a_compliance_the_robot_does_not_have(iiwa):
    """An iiwa without compliance, 37 poses inside the middle 60 % of each joint's range: the
    shoulder's compliance fits to +0.007 mrad of sag at its RMS gravity torque (the noise's share
    of an offset the geometry holds), a tie on both CV errors. A tie keeps only a sag of
    plausible size (with the load, at least the 0.01 mrad of the stiffest arm joints), so it is
    left out, and the model predicts beyond the training range as geometry alone does; kept, it
    predicted 5.6 % worse there (the extrapolation check of benchmarks/stability.py, seed 3)."""
    q_train, q_test = inner_range_poses(iiwa, 37, 600, 3)
    cols, truth = simulate(iiwa, SimSpec(n_poses=637, seed=3), q=np.vstack([q_train, q_test]))
    train, test = np.arange(37), np.arange(37, 637)
    diag = diagnose(iiwa, poses_of(cols, train), cols["p"][train], ("0",), seed=0)
    dec = {d["effect"]: d for d in diag.decisions}
    assert dec["compliance@2"]["status"] == "left out"
    assert "plausible size" in dec["compliance@2"]["why"]
    assert dec["compliance@2"]["tie"]                     # a tie: the rule, not the CV, left it out
    geo = next(st for st in diag.steps if st.name == "geometry")
    sel = diag.selected
    # no worse than geometry beyond the training range (the same model here: exactly equal)
    assert ratio_to_floor(sel.model, sel.x, cols, truth, test) <= ratio_to_floor(geo.model, geo.x, cols, truth, test)


def test_default_on_the_ur10_slice_keeps_the_shoulder_compliance(tmp_path):
    """The committed IPA UR10 slices (150 poses of series C, 80 of series B, one tracker station):
    the default run keeps compliance@2 in the model and predicts B (another region of the
    workspace) better than geometry alone."""
    ur10 = load_robot("ur10", "tool0")
    C = read_tracker_csv(HERE / "data" / "ipa_slice_C.csv", 6, ur10.lower, ur10.upper)
    B = read_tracker_csv(HERE / "data" / "ipa_slice_B.csv", 6, ur10.lower, ur10.upper)
    res = run_calibrate(ur10, C, tmp_path / "d", plots=False)
    assert any(e.label == "compliance@2" for e in res.calibration.model.effects)
    geo = run_calibrate(ur10, C, tmp_path / "g", effects="geometry", plots=False).calibration

    def b_error(cal):
        return float(np.linalg.norm(cal.predict(B.q, station=B.station) - B.p, axis=1).mean())

    # measured 0.73 mm against 1.36 mm for geometry alone (joint 2 carries other torques in B)
    assert b_error(res.calibration) < 0.8 * b_error(geo)
