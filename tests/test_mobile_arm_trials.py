"""The Sweeper through the joint path (what its data determine) and the issue's speed session."""
import numpy as np

from manipcal.mobile_arm.trials import SWEEPER_ARM, speed_session, sweeper_trials


def test_sweeper_goes_through_the_joint_path_and_says_what_the_data_determine():
    out = sweeper_trials([0])
    t = out["trials"][0]
    # the hidden wheel and mount errors are found, the arm's geometry error too, and a new
    # station is predicted at the noise floor (the issue's 1.10x)
    assert {"wheel_diameter@1", "mount"} <= set(t["named"])
    assert t["held_out_mm"] <= 1.10 * t["floor_mm"]
    dims = out["arm_dimensions"]
    # b (the arm length) turns with the arm joint: the data determine it
    assert dims["b"]["determined"]
    # h: a platform on the floor never changes its height, so the pivot height is one with the
    # room's height in the tracker frame and the gripper's height over the arm (whichever of the
    # two the pivoted QR keeps)
    assert not dims["h"]["determined"] and {"reg_z", "tool_z"} & set(dims["h"]["acts_as"])
    # k: the gripper stays level (q2 = -q1), so the pivot's forward distance is one with the
    # gripper's forward offset in its own frame
    assert not dims["k"]["determined"] and "tool_x" in dims["k"]["acts_as"]
    assert set(dims) == set(SWEEPER_ARM)


def test_speed_session_is_the_issues():
    mm, sim = speed_session()
    assert sim.station.max() + 1 == 10 and np.isfinite(sim.p_meas[:, 0]).sum() == 300
    assert np.allclose(np.diff(sim.t), 0.02)
    # at least the issue's 20 minutes (the arm's return moves add half a minute)
    assert 20.0 <= sim.t[-1] / 60 <= 21.0


def test_sweeper_session_report_says_what_the_data_determine(tmp_path):
    import json

    from manipcal.__main__ import main
    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "sweeper", "--truth", "wheel_diameter@1=0.00075",
                 "--poses", "96", "--n-stations", "6", "--out", str(s)]) == 0
    out = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "sweeper", "--out", str(out), "--no-plots"]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    assert "wheel_diameter@1" in doc["named"]
    ident = doc["identifiability"]
    # a platform on the floor never changes its height: the pivot height (mount_z) is not determined
    assert "mount_z" in ident["not_determined"] and "wheel_diameter1" in ident["determined"]
    report = (out / "report.md").read_text()
    assert "## What the data determine" in report and "- `mount_z`" in report
