"""Universal Robots kinematics files both ways (issue 29): ur_calibration's YAML read as the nominal
model, the calibration written back as calibrated_kinematics.yaml, bad files refused.

The end-to-end case is three CLI runs on geometry alone (~3 s each, module fixture).
"""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from manipcal.__main__ import main
from manipcal.arm.robot import load_robot
from manipcal.io.ur_kinematics import (UR_ENTRIES, URKinematics, driver_reading_error, kinematics_report_line,
                                    matrix_from_ur_angles, read_ur_kinematics, shipped_kinematics,
                                    ur_angles_from_matrix, ur_robot, write_ur_kinematics)

REPO = Path(__file__).resolve().parents[1]
#: The UR10's published DH parameters (the issue's figures) [m, rad].
UR10_D = (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922)
UR10_A = (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0)
UR10_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)


def cli(*args):
    return subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], capture_output=True, text=True,
                          check=True, cwd=REPO)


def dh_forward(q, d, a, alpha, theta=np.zeros(6)):
    """Standard DH (the UR controller's): prod Rz(q + theta) Tz(d) Tx(a) Rx(alpha), (4, 4)."""
    T = np.eye(4)
    for i in range(6):
        A = np.eye(4)
        Rz = pin.exp3(np.array([0, 0, q[i] + theta[i]]))
        A[:3, :3] = Rz @ pin.exp3(np.array([alpha[i], 0, 0]))
        A[:3, 3] = Rz @ [a[i], 0.0, d[i]]
        T = T @ A
    return T


def frame_in(robot, q, frame, of="tool0"):
    """Pose (4, 4) of frame ``of`` in ``frame`` of a robot's model at q."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    m = robot.model
    return (data.oMf[m.getFrameId(frame)].inverse() * data.oMf[m.getFrameId(of)]).homogeneous


def test_the_nominal_ur10_file_gives_the_published_dh():
    """The shipped UR10 file, read as the nominal model, is the published DH chain: tool0 in the
    controller's ``base`` frame (base_link turned by pi about z) is DH frame 6, no tool transform."""
    robot = ur_robot("ur10", shipped_kinematics("ur10"))
    assert robot.tip == "tool0" and robot.kinematics.hash.startswith("calib_")
    rz_pi = np.eye(4)
    rz_pi[:3, :3] = pin.exp3(np.array([0, 0, np.pi]))
    np.testing.assert_allclose(frame_in(robot, np.zeros(6), "base_link", "base"), rz_pi, atol=1e-15)
    erd = load_robot("ur10")
    for q in np.random.default_rng(0).uniform(-np.pi, np.pi, (50, 6)):
        # six products of exact entries: a few 1e-16 m of rounding per frame
        np.testing.assert_allclose(frame_in(robot, q, "base"), dh_forward(q, UR10_D, UR10_A, UR10_ALPHA), atol=1e-12)
        # example-robot-data's ur10 (other link frames, pi/2 printed as 1.57079632679: 5e-12 rad
        # over 1.3 m) has the same tool0 in base_link
        t, R = erd.tip_poses(q[None])
        T = frame_in(robot, q, "base_link")
        np.testing.assert_allclose(T[:3, 3], t[0], atol=1e-10)
        np.testing.assert_allclose(T[:3, :3], R[0], atol=1e-10)


def test_angles_are_eigen_xyz_with_its_ranges():
    """R = Rx(roll) Ry(pitch) Rz(yaw), roll in [0, pi] as Eigen's eulerAngles(0, 1, 2) returns it:
    the nominal wrist_3 (alpha -pi/2) is written pi/2, pi, pi as ur_calibration writes it."""
    assert ur_angles_from_matrix(pin.exp3(np.array([-np.pi / 2, 0, 0]))) == pytest.approx((np.pi / 2, np.pi, np.pi))
    rng = np.random.default_rng(1)
    for _ in range(200):
        R = pin.exp3(rng.normal(size=3) * 2)
        r, p, y = ur_angles_from_matrix(R)
        assert 0 <= r <= np.pi and abs(p) <= np.pi and abs(y) <= np.pi
        np.testing.assert_allclose(matrix_from_ur_angles(r, p, y), R, atol=1e-13)   # a few ulp per product


def _controller_file(tmp_path, seed=2, scale=1e-3):
    """A UR10 with controller-like calibration errors (``scale`` m and rad on every DH parameter),
    as ur_calibration lays it out: entry 1 = Rz(theta1) Tz(d1), entry i = Tx(a) Rx(alpha) of
    joint i-1 then Rz(theta) Tz(d) of joint i, angles as Eigen's eulerAngles(0, 1, 2) gives them."""
    rng = np.random.default_rng(seed)
    d, a = np.add(UR10_D, rng.normal(0, scale, 6)), np.add(UR10_A, rng.normal(0, scale, 6))
    alpha, theta = np.add(UR10_ALPHA, rng.normal(0, scale, 6)), rng.normal(0, scale, 6)
    a[5] = alpha[5] = 0.0   # the last a, alpha belong to the flange, which the file has no entry for
    values = []
    for i in range(6):
        A = np.eye(4)
        if i:
            A[:3, :3] = pin.exp3(np.array([alpha[i - 1], 0, 0]))
            A[0, 3] = a[i - 1]
        B = np.eye(4)
        B[:3, :3] = pin.exp3(np.array([0, 0, theta[i]]))
        B[2, 3] = d[i]
        M = A @ B
        values.append(tuple(M[:3, 3]) + ur_angles_from_matrix(M[:3, :3]))
    path = tmp_path / "robot_calibration.yaml"
    write_ur_kinematics(path, URKinematics(tuple(values), "calib_12345", str(path)))
    return path, (d, a, alpha, theta)


def test_the_angle_reading_is_the_one_that_reproduces_the_controller(tmp_path):
    """Decided by forward kinematics: read as Rx Ry Rz, a ur_calibration-style file reproduces the
    controller's DH chain; read as URDF rpy (Rz Ry Rx, what ur_macro.xacro does), tool0 is off."""
    path, (d, a, alpha, theta) = _controller_file(tmp_path)
    robot = ur_robot("ur10", path)
    for q in np.random.default_rng(3).uniform(-np.pi, np.pi, (100, 6)):
        np.testing.assert_allclose(frame_in(robot, q, "base"), dh_forward(q, d, a, alpha, theta),
                                   atol=1e-12)   # the file's repr doubles: rounding only
    position, rotation, _ = driver_reading_error(read_ur_kinematics(path))
    # measured 1.6 mm and 2.3 mrad at 1 mrad / 1 mm errors: the other reading is wrong by a
    # hundred times the calibration's own size at the tool, not by rounding
    assert position > 5e-4 and rotation > 5e-4, (position, rotation)
    nominal = driver_reading_error(read_ur_kinematics(shipped_kinematics("ur10")))
    assert nominal[0] < 1e-12 and nominal[1] < 1e-12   # one angle per entry: both readings agree


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A UR10 with its factory file (controller-like errors) as the nominal, a true robot drawn
    around it, calibrated on geometry; calibrated_kinematics.yaml written."""
    tmp = tmp_path_factory.mktemp("ur")
    factory, _ = _controller_file(tmp)
    cli("simulate", "--urdf", "ur10", "--kinematics", factory, "--poses", 300, "--out", tmp / "u.csv")
    r = cli("calibrate", tmp / "u.csv", "--urdf", "ur10", "--kinematics", factory, "--effects", "geometry",
            "--out", tmp / "out", "--no-plots")
    assert "calibrated_kinematics.yaml" in r.stdout
    return factory, tmp / "out"


def test_round_trip_reproduces_the_calibrated_geometric_model(calibrated):
    """read, calibrate, write, read: calibrated_kinematics.yaml as the nominal, with the tool and the
    error frame after wrist_3 that it has no place for, gives the calibrated geometric model."""
    import manipcal
    from manipcal.effects import PoseSet
    from manipcal.arm.model import geometric_twists

    factory, out = calibrated
    cal = manipcal.load_calibration(out / "calibration.json")
    assert cal.model.robot.kinematics.same_values(read_ur_kinematics(factory))
    back = ur_robot("ur10", out / "calibrated_kinematics.yaml")
    assert back.kinematics.hash not in (None, read_ur_kinematics(factory).hash)
    keep = [(e, sl) for e, sl in zip(cal.model.effects, cal.model.effect_slices())
            if e.name in ("geometry", "joint_offset")]
    x_geo = np.concatenate([cal.x[: cal.model.head_size]] + [cal.x[sl] for _, sl in keep])
    geo = cal.model.with_effects([e for e, _ in keep])
    q = np.random.default_rng(0).uniform(back.lower, back.upper, (30, 6))
    p_model, _ = geo.evaluate(x_geo, PoseSet(q=q, station=np.zeros(30, dtype=int)), jacobian=False, frame="base")
    last = pin.exp6(geometric_twists(cal.model, cal.x)[0][5])
    tool = last.act(cal.x[cal.model.tool_slice][:3])
    # repr-printed entries are exact doubles; the angle conversions and the 9-frame chain add a
    # few 1e-16 m per frame: 1e-9 m is the bound
    np.testing.assert_allclose(back.tip_positions(q, tool), p_model, atol=1e-9)
    # the driver's reading (URDF rpy) of the written file puts tool0 where manipcal's does:
    # measured 9e-8 m (2.1 mm before the link frames are turned about their axes); its tool0
    # orientation keeps 0.91 mrad, about tool0's z but 0.086 mrad (wrist_3's yaw has no second
    # frame to go to)
    position, _, tilt = driver_reading_error(back.kinematics)
    assert position < 1e-6 and tilt < 2e-4, (position, tilt)


def test_the_file_and_the_report_say_what_is_not_in_it(calibrated):
    import json

    _, out = calibrated
    text = (out / "calibrated_kinematics.yaml").read_text()
    head = text.split("kinematics:")[0]
    for what in ("the tool", "the registration", "the error frame after wrist_3", "Rx(roll) Ry(pitch) Rz(yaw)"):
        assert what in head, what
    assert all(f"  {e}:" in text for e in UR_ENTRIES) and "  hash: calib_" in text
    info = json.loads((out / "report.json").read_text())["calibrated_kinematics"]
    line = kinematics_report_line(info)
    assert "calibrated_kinematics.yaml" in line and "the tool" in line and "registration" in line
    assert kinematics_report_line(None) is None
    assert line in (out / "report.md").read_text()   # the report says it where the calibrated URDF is


def test_predict_checks_the_kinematics_it_is_given(calibrated, tmp_path, capsys):
    factory, out = calibrated
    poses = tmp_path / "q.csv"
    poses.write_text("q1,q2,q3,q4,q5,q6\n0,-1,1,0,1,0\n")
    assert main(["predict", str(out / "calibration.json"), str(poses), "--kinematics", str(factory),
                 "--out", str(tmp_path / "p.csv")]) == 0
    capsys.readouterr()
    assert main(["predict", str(out / "calibration.json"), str(poses), "--kinematics", "ur10",
                 "--out", str(tmp_path / "p2.csv")]) == 2
    err = capsys.readouterr().err
    assert "--kinematics ur10" in err and "fitted on other kinematics" in err and not (tmp_path / "p2.csv").exists()


def _bad(tmp_path, edit):
    text = shipped_kinematics("ur10").read_text()
    path = tmp_path / "bad.yaml"
    path.write_text(edit(text))
    return path


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace("  wrist_2:", "  wrist_9:"), "kinematics.wrist_9"),
    (lambda t: t.split("  wrist_3:")[0], "kinematics.wrist_3: missing"),
    (lambda t: t.replace("z: 0.163941", "z: abc"), "kinematics.wrist_1.z (line"),
    (lambda t: t.replace("z: 0.163941", "z: '0.163941'"), "kinematics.wrist_1.z (line"),
    (lambda t: t.replace("x: -0.612", "x: .nan"), "kinematics.forearm.x (line"),
    (lambda t: t.replace("    yaw: 0.0\n  wrist_1:", "  wrist_1:"), "kinematics.forearm.yaw: missing"),
    (lambda t: t.replace("roll: 1.5707963267948966\n    pitch: 0.0\n    yaw: 0.0\n  forearm",
                         "roll: 90\n    pitch: 0.0\n    yaw: 0.0\n  forearm"), "kinematics.upper_arm.roll (line"),
    (lambda t: t.replace("    x: -0.612\n", "    x: -0.612\n    x: -0.6\n"), "kinematics.forearm.x (line"),
    (lambda t: t.replace("kinematics:", "kinematics: [").replace("  hash", "]  hash"), "not readable as YAML"),
    (lambda t: t.replace("kinematics:", "kinematic:"), "kinematics: missing"),
    (lambda t: t.replace("x: -0.612", "x: -0.425"), "kinematics.forearm.x = -0.425 m"),
])
def test_a_bad_kinematics_file_is_exit_2_naming_file_and_key(tmp_path, capsys, edit, key):
    path = _bad(tmp_path, edit)
    assert main(["simulate", "--urdf", "ur10", "--kinematics", str(path), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and key in err, err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x.csv").exists()


def test_another_robots_file_is_refused_by_calibrate(tmp_path, capsys):
    """A UR5's nominal given for a UR10: exit 2 before the data is read."""
    assert main(["calibrate", str(tmp_path / "none.csv"), "--urdf", "ur10", "--kinematics", "ur5",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "ur5_default_kinematics.yaml" in err and "kinematics.forearm.x" in err and "another robot" in err


def test_a_urdf_without_ur_joints_is_refused(capsys, tmp_path):
    assert main(["simulate", "--urdf", "iiwa7", "--kinematics", "ur10", "--out", str(tmp_path / "x.csv")]) == 2
    assert "not a Universal Robots arm" in capsys.readouterr().err


def test_plan_and_compensate_take_the_kinematics(calibrated, tmp_path, capsys):
    """plan starts from the file's chain; compensate, like predict, accepts the calibration's own file only."""
    factory, out = calibrated
    assert main(["plan", "--urdf", "ur10", "--kinematics", str(factory), "--poses", "12", "--candidates", "300",
                 "--out", str(tmp_path / "p.csv")]) == 0
    assert (tmp_path / "p.csv").read_text().count("\n") == 13
    bad = _bad(tmp_path, lambda t: t.replace("  wrist_2:", "  wrist_9:"))
    assert main(["plan", "--urdf", "ur10", "--kinematics", str(bad), "--poses", "12",
                 "--out", str(tmp_path / "p2.csv")]) == 2
    targets = tmp_path / "t.csv"
    targets.write_text("x,y,z\n800,200,400\n")
    capsys.readouterr()
    assert main(["compensate", str(out / "calibration.json"), str(targets), "--frame", "base", "--kinematics",
                 str(factory), "--out", str(tmp_path / "c.csv")]) == 0
    assert main(["compensate", str(out / "calibration.json"), str(targets), "--frame", "base", "--kinematics", "ur10",
                 "--out", str(tmp_path / "c2.csv")]) == 2
    assert "fitted on other kinematics" in capsys.readouterr().err and not (tmp_path / "c2.csv").exists()


def test_a_calibration_without_kinematics_refuses_one(tmp_path, capsys):
    """predict --kinematics on a calibration fitted on the URDF's own nominal: exit 2 saying so."""
    cli("simulate", "--urdf", "ur10", "--poses", 120, "--out", tmp_path / "u.csv")
    cli("calibrate", tmp_path / "u.csv", "--urdf", "ur10", "--effects", "geometry", "--out", tmp_path / "out",
        "--no-plots")
    assert not (tmp_path / "out" / "calibrated_kinematics.yaml").exists()
    assert main(["predict", str(tmp_path / "out" / "calibration.json"), str(tmp_path / "u.csv"), "--kinematics",
                 "ur10", "--out", str(tmp_path / "p.csv")]) == 2
    assert "not on a UR kinematics file" in capsys.readouterr().err


def test_written_numbers_are_numbers_to_pyyaml(tmp_path):
    """xacro reads the file with PyYAML (YAML 1.1), to which 1e-05 is text: every value written
    reads back as the same double there, and in manipcal."""
    import yaml

    values = ((1e-05, -0.0, 1e22, 3.0, -2.5e-300, 0.1273),) + tuple((0.0,) * 6 for _ in range(5))
    path = tmp_path / "k.yaml"
    write_ur_kinematics(path, URKinematics(values, "calib_1", "k"))
    loaded = yaml.safe_load(path.read_text())["kinematics"]["shoulder"]
    assert [loaded[k] for k in ("x", "y", "z", "roll", "pitch", "yaw")] == list(values[0])
    assert all(type(v) is float for v in loaded.values())
    assert read_ur_kinematics(path).values == values
