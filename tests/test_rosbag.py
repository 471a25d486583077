"""ROS 2 bags in (manipcal.io.rosbag): bags written here with ``rosbags`` are imported and calibrated.

Arm: a simulated iiwa with a hidden compliance (manipcal.arm.simulate.hidden_effect_scenario) is
written as a bag the way a cell records it: joint states at 100 Hz while the arm dwells at each
pose and moves between poses, in the driver's own joint order with a gripper joint added, and one
tracker message per pose 3 ms after a joint state. The import must pair each reading with the
joint state of its pose, write the tracker CSV (mm), and the default calibration of that file
must name the hidden compliance.

Base: a simulated OptiOdom square session (tests/helpers.py's, true wheels 83.6 / 84.1 mm and
202.4 mm against a nominal 84 / 84 / 200 mm) is written as one bag per run: wheel joint states
(angles) at 20 Hz and a ground-truth PoseStamped 2 ms after each, some missing. The imported
session, read back with the OptiOdom reader, must hold the same runs and calibrate to the true
geometry.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from manipcal.errors import CalibrationError  # noqa: E402
from manipcal.mobile import model as B  # noqa: E402
from manipcal.mobile import session as SS
from manipcal.io.optiodom import read_session  # noqa: E402
from manipcal.pipeline.run import run_calibrate  # noqa: E402
from manipcal.io.rosbag import arm_from_bag, base_session_from_bags, import_arm_bag, match_nearest  # noqa: E402
from manipcal.arm.simulate import hidden_effect_scenario, simulate  # noqa: E402
from manipcal.io.tracker import read_tracker_csv  # noqa: E402
from helpers import one_error_line, precious_file, script_main  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

from helpers import TPR, true_diff_spec, write_square_session  # noqa: E402

TS = get_typestore(Stores.ROS2_HUMBLE)
T0_NS = 1_700_000_000 * 10**9   # a wall-clock epoch, as recorded bags carry; times below are from it
STORAGE = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}


def _header(t: float, frame: str = ""):
    """A header stamped ``t`` [s] after :data:`T0_NS` (integer nanoseconds: no float of epoch seconds)."""
    sec, nsec = divmod(T0_NS + int(round(t * 1e9)), 10**9)
    return TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame)


def joint_state(t: float, names, q):
    return TS.types["sensor_msgs/msg/JointState"](header=_header(t), name=list(names), position=np.asarray(q, float),
                                                   velocity=np.zeros(0), effort=np.zeros(0))


def point_stamped(t: float, p, frame="tracker"):
    g = TS.types
    return g["geometry_msgs/msg/PointStamped"](header=_header(t, frame), point=g["geometry_msgs/msg/Point"](*map(float, p)))


def pose_stamped(t: float, p, quat, frame="tracker"):
    g = TS.types
    pose = g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](*map(float, p)),
                                       orientation=g["geometry_msgs/msg/Quaternion"](*map(float, quat)))
    return g["geometry_msgs/msg/PoseStamped"](header=_header(t, frame), pose=pose)


def write_bag(path: Path, messages, storage: str = "sqlite3") -> Path:
    """A rosbag2 folder of ``(topic, msg)`` pairs, received at their header stamps."""
    with Writer(path, version=9, storage_plugin=STORAGE[storage]) as w:
        conns = {}
        for topic, msg in sorted(messages, key=lambda m: (m[1].header.stamp.sec, m[1].header.stamp.nanosec)):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=TS)
            t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            w.write(conns[topic], t_ns, TS.serialize_cdr(msg, msg.__msgtype__))
    return path


# --------------------------------------------------------------------------- arm

def arm_bag_messages(robot, cols, with_orientation: bool):
    """Joint states: 21 at each pose (100 Hz over +-0.1 s around its reading), 4 while moving to
    the next; the driver's order reversed, a gripper joint added; one tracker message per pose at
    +3 ms; and one more reading 5 s after the last, with no joint state near it."""
    names = list(robot.joint_names)[::-1] + ["gripper_finger_joint"]
    q, p = cols["q"], cols["p"]
    msgs = []
    for k in range(len(q)):
        tk = 1.0 * k
        for dt in np.arange(-10, 11) * 0.01:
            msgs.append(("/joint_states", joint_state(tk + dt, names, list(q[k][::-1]) + [0.02])))
        if k + 1 < len(q):
            for s in (0.3, 0.4, 0.5, 0.6):   # moving: never within 10 ms of a reading
                msgs.append(("/joint_states", joint_state(tk + s, names, list(((1 - s) * q[k] + s * q[k + 1])[::-1]) + [0.02])))
        if with_orientation:
            quat = Rotation.from_matrix(cols["rot"][k]).as_quat()
            msgs.append(("/tracker/pose", pose_stamped(tk + 0.003, p[k], quat)))
        else:
            msgs.append(("/tracker/pose", point_stamped(tk + 0.003, p[k])))
    last = msgs[-1][1]
    stray = (pose_stamped(len(q) + 5.0, p[0], [0, 0, 0, 1]) if with_orientation
             else point_stamped(len(q) + 5.0, p[0]))
    msgs.append(("/tracker/pose", stray))
    assert last.header.stamp.sec < stray.header.stamp.sec
    return msgs


@pytest.mark.parametrize("storage,orientation", [("sqlite3", False), ("mcap", True)])
def test_arm_bag_imported_and_calibrated(iiwa, tmp_path, storage, orientation):
    joint, spec = hidden_effect_scenario(iiwa, "compliance", 23, joints=(2, 3, 4), n_poses=200)
    cols, _ = simulate(iiwa, spec)
    bag = write_bag(tmp_path / "cell", arm_bag_messages(iiwa, cols, orientation), storage)
    res = import_arm_bag(bag, iiwa, tmp_path / "tracker.csv")
    assert (res.n_tracker, res.n_dropped) == (spec.n_poses + 1, 1)
    assert res.max_dt_s == pytest.approx(0.003, abs=1e-6)   # nanosecond stamps: the 3 ms offset exactly
    data = read_tracker_csv(tmp_path / "tracker.csv", iiwa.n_joints, iiwa.lower, iiwa.upper)
    # the joint state of each reading's own pose, in URDF order; the file is in mm, repr-exact
    np.testing.assert_array_equal(data.q, cols["q"])
    np.testing.assert_allclose(data.p, cols["p"], rtol=0, atol=1e-12)
    assert set(data.station) == {"tracker"}   # the messages' frame_id
    if orientation:
        # a quaternion round trip and the CSV's degrees: 1e-9 rad of rounding
        np.testing.assert_allclose(data.rot, cols["rot"], rtol=0, atol=1e-9)
    else:
        assert data.rot is None
    rep = run_calibrate(iiwa, data, tmp_path / "out", seed=0, plots=False).report
    named = {(f["effect"], f["joint"]) for f in rep["findings"]}
    assert ("compliance", joint) in named, named


def test_match_nearest_drops_what_is_beyond_the_tolerance():
    t_ref = np.array([0.0, 1.0, 2.0, 0.5])          # any order
    k = match_nearest(np.array([0.004, 0.505, 0.74, 2.2, -0.004]), t_ref, 0.01)
    np.testing.assert_array_equal(k, [0, 3, -1, -1, 0])


def test_arm_bag_errors_name_the_topic(iiwa, tmp_path):
    names = list(iiwa.joint_names)
    q = np.zeros(iiwa.n_joints)
    bag = write_bag(tmp_path / "b", [("/joint_states", joint_state(0.0, names[:-1], q[:-1])),
                                     ("/tracker/pose", point_stamped(0.0, [1, 2, 3])),
                                     ("/temperature", joint_state(0.0, names, q))])
    with pytest.raises(CalibrationError, match=r"no topic '/tracker/point' \(the bag has: /joint_states"):
        arm_from_bag(bag, iiwa, tracker_topic="/tracker/point")
    with pytest.raises(CalibrationError, match=r"topic '/tracker/pose' carries geometry_msgs/msg/PointStamped, "
                                               r"expected sensor_msgs/msg/JointState"):
        arm_from_bag(bag, iiwa, joint_topic="/tracker/pose")
    with pytest.raises(CalibrationError, match=rf"topic '/joint_states', message 1: joint\(s\) \['{names[-1]}'\] missing"):
        arm_from_bag(bag, iiwa)
    with pytest.raises(CalibrationError, match="topic '/temperature' carries sensor_msgs/msg/JointState, expected "
                                               "sensor_msgs/msg/Temperature"):
        arm_from_bag(bag, iiwa, temperature_topic="/temperature", joint_names=names[:-1] + [names[0]])
    with pytest.raises(CalibrationError, match="no such bag"):
        arm_from_bag(tmp_path / "nothing", iiwa)


def test_arm_bag_with_no_pair_within_tolerance(iiwa, tmp_path):
    names = list(iiwa.joint_names)
    bag = write_bag(tmp_path / "b", [("/joint_states", joint_state(0.0, names, np.zeros(7))),
                                     ("/tracker/pose", point_stamped(0.5, [1, 2, 3]))])
    with pytest.raises(CalibrationError, match="no message of '/tracker/pose' has a '/joint_states' joint state within 0.01 s"):
        arm_from_bag(bag, iiwa)


# --------------------------------------------------------------------------- base

def base_bag_messages(run, tpr: float, skip=()):
    """Wheel angles (the cumulated ticks) at the run's 20 Hz cycles, names as a ROS driver gives
    them (left first); a ground-truth pose 2 ms after each cycle except at the indices ``skip``."""
    phi = np.cumsum(run.ticks, axis=0) / tpr               # tick columns: right, left
    msgs = []
    for k, t in enumerate(run.t):
        msgs.append(("/wheels/joint_states", joint_state(t, ["wheel_left_joint", "wheel_right_joint"],
                                                         [phi[k, 1], phi[k, 0]])))
        if k not in skip:
            quat = Rotation.from_euler("z", run.pose[k, 2]).as_quat()
            msgs.append(("/mocap/base", pose_stamped(t + 0.002, [run.pose[k, 0], run.pose[k, 1], 0.0], quat, "world")))
    return msgs


def test_base_bags_become_an_optiodom_session(tmp_path):
    original = read_session(write_square_session(tmp_path / "sim", true_diff_spec()))
    nominal = B.spec_from_session(original)
    skip = (5, 6, 40)    # three cycles without ground truth (a mocap dropout)
    bags = [write_bag(tmp_path / f"bag{i}", base_bag_messages(r, TPR, skip if i == 0 else ()), "mcap" if i % 2 else "sqlite3")
            for i, r in enumerate(original.runs)]
    res = base_session_from_bags(bags, tmp_path / "imported" / "991231000000", nominal,
                                 joint_topic="/wheels/joint_states", pose_topic="/mocap/base", side_m=original.side_m)
    assert res.n_dropped == [3, 0, 0, 0]
    session = read_session(res.session_dir)
    assert (session.kind, session.side_m, len(session.runs)) == ("diff", original.side_m, len(original.runs))
    np.testing.assert_allclose(session.wheel_diameters_m, original.wheel_diameters_m, rtol=1e-15)
    assert session.wheelbase_m == pytest.approx(original.wheelbase_m, rel=1e-15)
    assert session.ticks_per_rad == pytest.approx(original.ticks_per_rad, rel=1e-12)
    for r_new, r_old, s in zip(session.runs, original.runs, [skip, (), (), ()]):
        keep = np.setdiff1d(np.arange(len(r_old.t)), s)
        np.testing.assert_allclose(r_new.t, r_old.t[keep] - r_old.t[keep][0], rtol=0, atol=1e-8)  # ns stamps
        # the pose of each cycle (the 2 ms later one: the same sample), heading unwrapped
        np.testing.assert_allclose(r_new.pose, r_old.pose[keep], rtol=0, atol=1e-12)
        # the ticks of a dropped cycle go into the next kept one: every total is kept
        np.testing.assert_allclose(r_new.ticks.sum(axis=0), r_old.ticks.sum(axis=0), rtol=0, atol=1e-6)
    # the imported session calibrates to the true geometry as the original does
    fits = [SS.calibrate_session(s, "trace", diagnose_effects=False) for s in (original, session)]
    np.testing.assert_allclose(fits[1]["wheel_diameters_m"], fits[0]["wheel_diameters_m"], rtol=0, atol=2e-6)
    # the trace fit of the simulated square finds the true 202.4 mm (tick rounding, 1/445 rad: 0.1 mm)
    assert fits[1]["wheelbase_m"] == pytest.approx(0.2024, abs=1e-4)
    np.testing.assert_allclose(sorted(fits[1]["wheel_diameters_m"]), [0.0836, 0.0841], rtol=0, atol=1e-4)


def test_base_bag_refuses_an_existing_folder_and_leaves_nothing(tmp_path):
    original = read_session(write_square_session(tmp_path / "sim", true_diff_spec(), n_runs=2))
    nominal = B.spec_from_session(original)
    good = write_bag(tmp_path / "good", base_bag_messages(original.runs[0], TPR))
    # a session folder it did not write is replaced only with force (tests/test_import_scripts_overwrite.py)
    with pytest.raises(CalibrationError, match="not empty and not a manipcal output folder.*add --force"):
        base_session_from_bags([good], original.path, nominal, joint_topic="/wheels/joint_states", pose_topic="/mocap/base")
    # the second bag lacks the pose topic: an error naming it, and no half session left behind
    with pytest.raises(CalibrationError, match="no topic '/mocap/base'"):
        base_session_from_bags([good, write_bag(tmp_path / "bad", base_bag_messages(original.runs[1], TPR)[::2][:1])],
                               tmp_path / "out" / "s1", nominal, joint_topic="/wheels/joint_states",
                               pose_topic="/mocap/base")
    assert not (tmp_path / "out").exists()      # not even the parent folder it made


def _script():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "import_rosbag.py"
    spec = importlib.util.spec_from_file_location("import_rosbag", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_script_writes_a_session_and_exits_2_naming_the_topic(tmp_path, capsys):
    original = read_session(write_square_session(tmp_path / "sim", true_diff_spec(), n_runs=2))
    bags = [str(write_bag(tmp_path / f"b{i}", base_bag_messages(r, TPR))) for i, r in enumerate(original.runs)]
    spec_toml = Path(__file__).resolve().parents[1] / "mobile" / "robots" / "optiodom_diff.toml"
    main = _script().main
    out = tmp_path / "s" / "990101000001"
    assert main(["base", *bags, "--spec", str(spec_toml), "--out", str(out), "--joint-topic", "/wheels/joint_states",
                 "--pose-topic", "/mocap/base", "--side", "0.75"]) == 0
    assert "2 runs" in capsys.readouterr().out
    assert len(read_session(out).runs) == 2
    assert main(["base", bags[0], "--spec", str(spec_toml), "--out", str(tmp_path / "s" / "x"),
                 "--pose-topic", "/vicon/base"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("import_rosbag.py base: error: ") and "no topic '/joint_states'" in err and err.count("\n") == 1


def test_arm_bag_nan_position_is_an_error(iiwa, tmp_path):
    """A tracker that lost its reflector may publish NaN; it was written out as a NaN pose."""
    names = list(iiwa.joint_names)
    bag = write_bag(tmp_path / "b", [("/joint_states", joint_state(0.0, names, np.zeros(7))),
                                     ("/tracker/pose", point_stamped(0.001, [np.nan, 2, 3]))])
    with pytest.raises(CalibrationError, match=r"topic '/tracker/pose', message 1: position \[nan, 2.0, 3.0\]"):
        arm_from_bag(bag, iiwa)


def test_import_arm_bag_never_overwrites_a_bag_file(iiwa, tmp_path):
    """A ROS 1 bag is one file: ``--out`` naming it must be refused before anything is read."""
    bag = tmp_path / "run.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(CalibrationError, match="this is the bag; manipcal never overwrites an input"):
        import_arm_bag(bag, iiwa, bag)
    assert bag.read_bytes() == b"#ROSBAG V2.0\n"


def test_base_bag_nan_pose_is_an_error_and_leaves_nothing(tmp_path):
    """A ground-truth pose of NaN (a mocap dropout published as NaN) was written into the run."""
    original = read_session(write_square_session(tmp_path / "sim", true_diff_spec(), n_runs=1))
    nominal = B.spec_from_session(original)
    msgs = base_bag_messages(original.runs[0], TPR)
    k = [i for i, (topic, _) in enumerate(msgs) if topic == "/mocap/base"][10]
    t = original.runs[0].t[10] + 0.002
    msgs[k] = ("/mocap/base", pose_stamped(t, [np.nan, 0.0, 0.0], [0, 0, 0, 1], "world"))
    bag = write_bag(tmp_path / "nan", msgs)
    with pytest.raises(CalibrationError, match=r"topic '/mocap/base', message 11: non-finite pose \[nan"):
        base_session_from_bags([bag], tmp_path / "out" / "s1", nominal, joint_topic="/wheels/joint_states",
                               pose_topic="/mocap/base")
    assert not (tmp_path / "out").exists()      # not even the parent folder it made

# --- the script never writes over a file it did not make without --force (issue 26) ----------

def test_import_rosbag_arm_needs_force_to_replace_a_file(iiwa, tmp_path, capsys):
    pytest.importorskip("rosbags")

    from manipcal.arm.simulate import SimSpec, simulate

    cols, _ = simulate(iiwa, SimSpec(n_poses=5, seed=3))
    bag = write_bag(tmp_path / "cell", arm_bag_messages(iiwa, cols, False))
    main = script_main("import_rosbag")
    out = tmp_path / "tracker.csv"
    before = precious_file(out)
    assert main(["arm", str(bag), str(out)]) == 2
    one_error_line(capsys, "import_rosbag.py arm: error: ", str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main(["arm", str(bag), str(out), "--force"]) == 0
    assert out.read_text().count("\n") == 1 + 5
    capsys.readouterr()


def test_import_rosbag_base_replaces_its_own_session_and_another_folder_only_with_force(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from helpers import TPR, true_diff_spec, write_square_session

    from manipcal.io.optiodom import read_session

    original = read_session(write_square_session(tmp_path / "sim", true_diff_spec(), n_runs=2))
    bags = [str(write_bag(tmp_path / f"b{i}", base_bag_messages(r, TPR))) for i, r in enumerate(original.runs)]
    spec_toml = REPO / "mobile" / "robots" / "optiodom_diff.toml"
    main = script_main("import_rosbag")
    out = tmp_path / "s" / "990101000001"
    topics = ["--joint-topic", "/wheels/joint_states", "--pose-topic", "/mocap/base"]
    out.mkdir(parents=True)
    keep = precious_file(out / "notes.txt")                   # a folder the script did not write
    assert main(["base", *bags, "--spec", str(spec_toml), "--out", str(out), *topics]) == 2
    one_error_line(capsys, "import_rosbag.py base: error: ", str(out), "--force")
    assert (out / "notes.txt").read_bytes() == keep and sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert main(["base", *bags, "--spec", str(spec_toml), "--out", str(out), *topics, "--force"]) == 0
    assert not (out / "notes.txt").exists() and len(read_session(out).runs) == 2   # replaced as a whole
    # a session the script wrote is replaced without --force, by the new set alone (one run now)
    assert main(["base", bags[0], "--spec", str(spec_toml), "--out", str(out), *topics]) == 0
    assert len(read_session(out).runs) == 1
    assert not any(p.name.endswith("run-02.csv") for p in out.iterdir())
    # a folder holding the spec, or a bag, holds an input: never replaced, even with --force
    spec_dir = tmp_path / "specs"
    spec_dir.mkdir()
    (spec_dir / "mine.toml").write_bytes(spec_toml.read_bytes())
    assert main(["base", bags[0], "--spec", str(spec_dir / "mine.toml"), "--out", str(spec_dir), *topics,
                 "--force"]) == 2
    one_error_line(capsys, "input --spec", "mine.toml")
    assert (spec_dir / "mine.toml").read_bytes() == spec_toml.read_bytes()
    assert main(["base", bags[0], "--spec", str(spec_toml), "--out", str(Path(bags[0])), *topics, "--force"]) == 2
    one_error_line(capsys, "input", bags[0])
    assert (Path(bags[0]) / "metadata.yaml").is_file()
