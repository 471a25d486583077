"""The old way (base from its own runs, arm with a registration per station) against the joint
calibration on the same simulated sessions (issue 28's "side by side"; 5 seeds per case in
benchmarks/mobile_manipulator.py)."""
import numpy as np

from manipcal.mobile import model as B
from manipcal.mobile.trace import calibrate_trace
from manipcal.mobile_arm.compare import base_runs, old_and_new
from manipcal.mobile_arm.model import load_mobile
from manipcal.mobile_arm.scenarios import case_truth
from manipcal.mobile_arm.simulate import simulate_session


def test_old_base_runs_recover_the_session_truth_without_noise():
    # the old way's base half: its runs are driven by the session's true wheels, and the trace
    # fit's parameters are the joint model's (same names, same meaning)
    mm = load_mobile("tiago")
    sim = simulate_session(mm, case_truth("tiago", "wheel_diameter", 0), stations=2, poses_per_station=2, seed=0)
    runs = base_runs(mm, sim.model, sim.x, 0, runs=(2, 3), mocap=(0.0, 0.0))
    space = B.param_space(mm.spec)
    tf = calibrate_trace(runs, mm.spec, space.mask(["wheel_diameter", "wheelbase"]))
    # noise-free runs: the fit meets the truth to its convergence (nm); the hidden error is 985 um
    np.testing.assert_allclose(tf.x_full[space.mask(["wheel_diameter", "wheelbase"])],
                               [0.005 * 0.197, 0.0, 0.0], atol=1e-8)


def test_the_joint_way_wins_where_the_odometry_decides():
    r = old_and_new("tiago", "wheel_diameter", 0)
    # the joint calibration is at the noise floor on the new stations (the 1.10x) ...
    assert r["new"]["held_out_mm"] <= 1.10 * r["floor_mm"]
    # ... the old way is not: its base runs' motion capture (0.5 mm, 0.5 mrad a sample) leaves the
    # wheelbase some 0.05 mm off, a heading drift of mrad over the session's turns (mm at the tool)
    assert r["old"]["held_out_mm"] > 10 * r["new"]["held_out_mm"]
    # and the joint way's wheel parameters are nearer the truth
    assert abs(r["new"]["base_error_mm"]["wheel_diameter1"]) < abs(r["old"]["base_error_mm"]["wheel_diameter1"])
    assert abs(r["new"]["base_error_mm"]["wheelbase"]) < abs(r["old"]["base_error_mm"]["wheelbase"])
