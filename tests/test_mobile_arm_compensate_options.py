"""``compensate`` on a mobile calibration with the arm's options (issue 28): held joints
(``--fix``), full-pose targets, targets in the robot's base frame (``--frame base``), the base at
a station of the calibration's session (``--station``), and ``--mode cartesian`` with ``--tcp``.

The truths below carry every platform effect (odometry, mount, tilt), so each option is checked
through the whole chain: the expected poses are computed here by hand from the simulated truth
(the actual base pose, the registration, the tilt at the arm's gravity moment, the mount), not
by the code under test.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from manipcal.__main__ import main
from manipcal.mobile_arm.compensate import compensate_mobile
from manipcal.mobile_arm.model import load_mobile
from manipcal.mobile_arm.simulate import MobileTruth, simulate_session

#: The arm solver's tolerance (1 um) and its orientation counterpart: the solves reach 1e-10.
TOL_M = 1e-6
TOL_RAD = 1e-6


@pytest.fixture(scope="module")
def case():
    mm = load_mobile("tiago")
    truth = MobileTruth(wheel_diameter={1: 0.005 * mm.spec.diameters[0]},
                        mount=np.array([2e-3, -1e-3, 1e-3, 2e-3, -2e-3, 1e-3]), base_tilt=(1e-4, 1e-4))
    sim = simulate_session(mm, truth, stations=3, poses_per_station=5, seed=3)
    rows = np.flatnonzero((sim.station == 2) & np.isfinite(sim.p_true[:, 0]))
    dphi = np.vstack([np.zeros((1, mm.n_wheels)), np.diff(sim.w[: rows[0] + 1], axis=0)])
    return mm, sim, rows, dphi


def _tip_in_tracker(mm, sim, q, pose):
    """The tip's point and rotation in the tracker frame by hand: registration, platform pose,
    tilt about the support centre at the arm's gravity moment, mount about the arm's root."""
    x = sim.x
    t_tip, R_tip = mm.robot.tip_poses(q)
    tool = x[6:9]
    mount, tilt = np.array(sim.truth.mount), np.array(sim.truth.base_tilt)
    Rm, o = pin.exp3(mount[3:]), mm.arm_root
    s = np.array([*mm.support, 0.0])
    M = mm.gravity_moment(q)
    c, sn = np.cos(pose[2]), np.sin(pose[2])
    Rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
    Rr = pin.exp3(x[3:6])
    p_out, R_out = [], []
    for k in range(len(q)):
        p = t_tip[k] + R_tip[k] @ tool
        p = o + Rm @ (p - o) + mount[:3]
        Rt = pin.exp3(np.array([tilt[0] * M[k, 0], tilt[1] * M[k, 1], 0.0]))
        p = s + Rt @ (p - s)
        p = Rz @ p + [pose[0], pose[1], 0.0]
        p_out.append(Rr @ p + x[:3])
        R_out.append(Rr @ Rz @ Rt @ Rm @ R_tip[k])
    return np.array(p_out), np.array(R_out)


def test_held_joints_never_move_and_the_point_is_reached(case):
    mm, sim, rows, dphi = case
    q_near = sim.q[rows] + 0.03
    for k, r in enumerate(rows):
        # the torso 20 mm off the pose's own (the arm makes up for it) and the wrist's last joint held
        fixed = {1: float(np.clip(sim.q[r, 0] + 0.02, mm.robot.lower[0], mm.robot.upper[0])), 8: 0.5}
        comp = compensate_mobile(sim.model, sim.x, sim.p_true[r][None], dphi, q_near[k], fixed=fixed)
        assert comp.status[0] == "ok" and comp.residual_m[0] < TOL_M, (k, comp.status, comp.residual_m)
        assert comp.q[0, 0] == fixed[1] and comp.q[0, 7] == 0.5 and abs(comp.q[0, 0] - sim.q[r, 0]) > 0.01
        p, _ = _tip_in_tracker(mm, sim, comp.q, sim.pose[rows[0]])
        assert np.abs(p - sim.p_true[r]).max() < TOL_M


def test_full_pose_targets_are_reached_through_the_whole_chain(case):
    mm, sim, rows, dphi = case
    p_t, R_t = _tip_in_tracker(mm, sim, sim.q[rows], sim.pose[rows[0]])
    assert np.abs(p_t - sim.p_true[rows]).max() < 1e-9       # the hand-made chain is the truth's
    comp = compensate_mobile(sim.model, sim.x, p_t, dphi, sim.q[rows] + 0.02, rotation=R_t)
    assert np.all(comp.status == "ok") and comp.residual_rad.max() < TOL_RAD
    p, R = _tip_in_tracker(mm, sim, comp.q, sim.pose[rows[0]])
    assert np.abs(p - p_t).max() < TOL_M
    ang = np.linalg.norm([pin.log3(a.T @ b) for a, b in zip(R, R_t)], axis=1)
    assert ang.max() < TOL_RAD, ang.max()


def test_targets_in_the_base_frame_need_no_odometry(case):
    mm, sim, rows, _ = case
    pose = sim.pose[rows[0]]
    c, sn = np.cos(pose[2]), np.sin(pose[2])
    Rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
    # the measured points taken back through the registration and the actual base pose
    p_base = ((sim.p_true[rows] - sim.x[:3]) @ pin.exp3(sim.x[3:6]) - [pose[0], pose[1], 0.0]) @ Rz
    comp = compensate_mobile(sim.model, sim.x, p_base, None, sim.q[rows] + 0.03, frame="base")
    assert np.all(comp.status == "ok") and comp.residual_m.max() < TOL_M
    np.testing.assert_allclose(comp.point, p_base, atol=TOL_M)
    p, _ = _tip_in_tracker(mm, sim, comp.q, pose)
    assert np.abs(p - sim.p_true[rows]).max() < 2 * TOL_M


def test_the_command_takes_station_fix_orientations_and_cartesian_mode(tmp_path, capsys):
    from manipcal.io.tracker import euler_xyz_deg_from_rotation
    from manipcal.mobile_arm.session import find_stations, read_session_csv

    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--truth", "wheel_diameter@1=0.000985",
                 "--poses", "60", "--n-stations", "4", "--out", str(s)]) == 0
    cal = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(cal), "--no-plots"]) == 0
    log = read_session_csv(s, 2, 8)
    st = find_stations(log)
    k = st.sample[st.station == 2][:3]                      # three measured rows at station 3
    lines = s.read_text().splitlines()
    head = lines[0].split(",")
    tg = ["x,y,z," + ",".join(f"q{j}" for j in range(1, 9))]
    for r in k:
        c = lines[r + 1].split(",")
        tg.append(",".join([c[head.index(a)] for a in "xyz"] + [c[head.index(f"q{j}")] for j in range(1, 9)]))
    (tmp_path / "t.csv").write_text("\n".join(tg) + "\n")
    out = tmp_path / "cmd.csv"
    q1 = float(lines[k[0] + 1].split(",")[head.index("q1")])
    assert main(["compensate", str(cal / "calibration.json"), str(tmp_path / "t.csv"), "--station", "3",
                 "--fix", f"1={q1!r}", "--out", str(out), "--mode", "cartesian", "--tcp", "0,0,10"]) == 0
    assert "(station 3)" in capsys.readouterr().out
    res = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert list(res["status"]) == ["ok"] * 3
    assert np.all(res["q1"] == q1)
    q = np.column_stack([res[f"q{j}"] for j in range(1, 9)])
    # cartesian: the nominal tip pose of the commands with the TCP 10 mm along the tip's z
    load = load_mobile("tiago")
    t_tip, R_tip = load.robot.tip_poses(q)
    np.testing.assert_allclose(np.column_stack([res[a] for a in "xyz"]), (t_tip + R_tip[:, :, 2] * 0.01) * 1e3,
                               atol=1e-9)
    np.testing.assert_allclose(np.column_stack([res[a] for a in ("rx", "ry", "rz")]),
                               euler_xyz_deg_from_rotation(R_tip), atol=1e-9)
    # the station is the base at the start of that station's rest: the same commands as the wheel
    # log up to there
    (tmp_path / "w.csv").write_text("\n".join(lines[: st.spans[2][0] + 2]) + "\n")
    out2 = tmp_path / "cmd2.csv"
    assert main(["compensate", str(cal / "calibration.json"), str(tmp_path / "t.csv"), "--wheels",
                 str(tmp_path / "w.csv"), "--fix", f"1={q1!r}", "--out", str(out2)]) == 0
    res2 = np.genfromtxt(out2, delimiter=",", names=True, dtype=None, encoding="utf-8")
    np.testing.assert_allclose(np.column_stack([res2[f"q{j}"] for j in range(1, 9)]), q, atol=1e-9)
    # orientation targets: the tip rotation of those commands in the tracker frame (the calibrated
    # registration and base heading at station 3; nothing of the arm, mount or tilt was named)
    from manipcal.mobile_arm.cli import load_mobile_calibration
    from manipcal.mobile_arm.compensate import observations_at
    model, x = load_mobile_calibration(cal / "calibration.json")
    assert [e.label for e in model.effects] == ["wheel_diameter@1"]
    pose = model.base_poses(x, observations_at(model, q, log.dphi[: st.spans[2][0] + 1]))[0][0]
    c, sn = np.cos(pose[2]), np.sin(pose[2])
    Rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
    rot = euler_xyz_deg_from_rotation(pin.exp3(x[3:6]) @ Rz @ R_tip)
    tg2 = ["x,y,z,rx,ry,rz," + ",".join(f"q{j}" for j in range(1, 9))]
    for i, row in enumerate(tg[1:]):
        c = row.split(",")
        tg2.append(",".join(c[:3] + [f"{v:.9f}" for v in rot[i]] + c[3:]))
    (tmp_path / "t2.csv").write_text("\n".join(tg2) + "\n")
    out3 = tmp_path / "cmd3.csv"
    assert main(["compensate", str(cal / "calibration.json"), str(tmp_path / "t2.csv"), "--station", "3",
                 "--out", str(out3)]) == 0
    res3 = np.genfromtxt(out3, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert list(res3["status"]) == ["ok"] * 3
    # the rotation's text at 1e-9 deg and the solver's tolerance: reached to 1e-6 deg
    assert np.all(res3["residual_deg"] < 1e-6) and np.all(res3["residual_mm"] < 1e-3)
    # by hand: the nominal tip rotation of the new commands, taken to the tracker frame
    q3 = np.column_stack([res3[f"q{j}"] for j in range(1, 9)])
    R3 = pin.exp3(x[3:6]) @ Rz @ load.robot.tip_poses(q3)[1]
    np.testing.assert_allclose(euler_xyz_deg_from_rotation(R3), rot, atol=1e-5)
    capsys.readouterr()


def test_the_command_refuses_what_has_no_meaning_here(tmp_path, capsys):
    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--poses", "30", "--n-stations", "3",
                 "--out", str(s)]) == 0
    cal = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(cal), "--no-plots"]) == 0
    (tmp_path / "t.csv").write_text("x,y,z\n3000,0,0\n")
    capsys.readouterr()
    base = ["compensate", str(cal / "calibration.json"), str(tmp_path / "t.csv"), "--out", str(tmp_path / "o.csv")]
    assert main(base + ["--station", "9"]) == 2
    assert "stations 1..3" in capsys.readouterr().err
    assert main(base + ["--station", "3", "--tcp", "0,0,1"]) == 2
    assert "--mode cartesian" in capsys.readouterr().err
    assert main(base) == 2
    assert "--wheels" in capsys.readouterr().err and not (tmp_path / "o.csv").exists()
