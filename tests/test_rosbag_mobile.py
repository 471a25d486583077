"""A mobile manipulator's ROS 2 bag in (``scripts/import_rosbag.py mobile``, manipcal.io.rosbag).

A simulated TIAGo session with a hidden 0.5 % wheel-diameter error
(manipcal.mobile_arm.simulate.simulate_session) is written as a bag the way the robot records it:
one ``/joint_states`` per log sample holding the wheels and the arm in the driver's own order
with a caster joint added, and one ``/tracker/point`` reading per held pose 3 ms after its
sample. The import must write the session the simulator would have written, and that session
must calibrate to the hidden cause. Bad bags (a missing topic, stamps going back) exit 2 naming
the topic and the message; an existing OUT is replaced only with ``--force``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from helpers import one_error_line, precious_file, script_main  # noqa: E402
from manipcal.mobile_arm.cli import calibrate_session_file  # noqa: E402
from manipcal.mobile_arm.model import load_mobile  # noqa: E402
from manipcal.mobile_arm.session import read_session_csv, write_session_csv  # noqa: E402
from manipcal.mobile_arm.simulate import MobileTruth, simulate_session  # noqa: E402

TS = get_typestore(Stores.ROS2_HUMBLE)
T0_NS = 1_700_000_000 * 10**9   # a wall-clock epoch, as recorded bags carry


def _header(t_ns: int, frame: str = ""):
    sec, nsec = divmod(T0_NS + int(t_ns), 10**9)
    return TS.types["std_msgs/msg/Header"](stamp=TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                           frame_id=frame)


def _joint_state(t_ns, names, q):
    return TS.types["sensor_msgs/msg/JointState"](header=_header(t_ns), name=list(names),
                                                   position=np.asarray(q, float), velocity=np.zeros(0),
                                                   effort=np.zeros(0))


def _point(t_ns, p):
    g = TS.types
    return g["geometry_msgs/msg/PointStamped"](header=_header(t_ns, "tracker"),
                                               point=g["geometry_msgs/msg/Point"](*map(float, p)))


def _write(path: Path, messages) -> Path:
    """A rosbag2 folder; ``messages`` are ``(topic, msg)`` received in the given order (1 us
    apart), whatever their header stamps say."""
    with Writer(path, version=9) as w:
        conns = {}
        for k, (topic, msg) in enumerate(messages):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=TS)
            w.write(conns[topic], T0_NS + 1000 * k, TS.serialize_cdr(msg, msg.__msgtype__))
    return path


def _messages(mm, sim, tracker: bool = True):
    """Every log sample a joint state (caster, arm reversed, wheels right then left), every
    measured row a tracker reading 3 ms later, in time order."""
    wheels = [w.name for w in mm.spec.wheels]
    names = ["caster_back_left_1_joint", *mm.robot.joint_names[::-1], *wheels[::-1]]
    t_ns = np.round(sim.t * 1e9).astype(np.int64)
    out = []
    for k in range(len(sim.t)):
        out.append(("/joint_states", _joint_state(t_ns[k], names, [0.1, *sim.q[k][::-1], *sim.w[k][::-1]])))
        if tracker and np.isfinite(sim.p_meas[k, 0]):
            out.append(("/tracker/point", _point(t_ns[k] + 3_000_000, sim.p_meas[k])))
    return out


@pytest.fixture(scope="module")
def tiago():
    return load_mobile("tiago")


@pytest.fixture(scope="module")
def sim(tiago):
    truth = MobileTruth(wheel_diameter={1: 0.005 * tiago.spec.diameters[0]})
    return simulate_session(tiago, truth, stations=6, poses_per_station=20, seed=3)


@pytest.fixture(scope="module")
def bag(tiago, sim, tmp_path_factory):
    return _write(tmp_path_factory.mktemp("bag") / "tiago", _messages(tiago, sim))


def test_a_mobile_bag_becomes_the_session_and_calibrates(tiago, sim, bag, tmp_path, capsys):
    out = tmp_path / "session.csv"
    assert script_main("import_rosbag")(["mobile", str(bag), str(out), "--urdf", "tiago"]) == 0
    assert "120 measured (0 of 120 tracker messages" in capsys.readouterr().out
    direct = tmp_path / "direct.csv"
    write_session_csv(direct, sim.t, sim.w, sim.q, sim.p_meas)
    # the same file the simulator writes: every cell, at the session format's own precision
    assert out.read_text() == direct.read_text()
    got = read_session_csv(out, tiago.n_wheels, tiago.n_joints)
    assert got.measured.sum() == 120
    res = calibrate_session_file(out, "tiago", tmp_path / "cal", plots=False)
    assert res["named"] == ["wheel_diameter@1"] and res["flagged"] == []


def test_a_missing_topic_exits_2_naming_it(bag, tmp_path, capsys):
    main = script_main("import_rosbag")
    out = tmp_path / "s.csv"
    assert main(["mobile", str(bag), str(out), "--urdf", "tiago", "--tracker-topic", "/vicon/tool"]) == 2
    one_error_line(capsys, "import_rosbag.py mobile: error: ", "no topic '/vicon/tool'", "/tracker/point")
    assert main(["mobile", str(bag), str(out), "--urdf", "tiago", "--wheel-joints", "wheel_l,wheel_r"]) == 2
    one_error_line(capsys, "topic '/joint_states', message 1: joint(s) ['wheel_l', 'wheel_r'] missing")
    assert not out.exists()


def test_stamps_going_back_exit_2_naming_the_topic_and_message(tiago, sim, tmp_path, capsys):
    msgs = [m for m in _messages(tiago, sim) if m[0] == "/joint_states"][:200]
    msgs[50], msgs[51] = msgs[51], msgs[50]   # received in this order: message 51 is stamped after 52
    msgs.append(("/tracker/point", _point(0, [1.0, 2.0, 3.0])))
    bag = _write(tmp_path / "swapped", msgs)
    out = tmp_path / "s.csv"
    assert script_main("import_rosbag")(["mobile", str(bag), str(out), "--urdf", "tiago"]) == 2
    one_error_line(capsys, "topic '/joint_states', message 52: stamp", "expected stamps increasing in bag order")
    assert not out.exists()


def test_an_existing_out_is_replaced_only_with_force(bag, tmp_path, capsys):
    main = script_main("import_rosbag")
    out = tmp_path / "session.csv"
    before = precious_file(out)
    assert main(["mobile", str(bag), str(out), "--urdf", "tiago"]) == 2
    one_error_line(capsys, "import_rosbag.py mobile: error: ", str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main(["mobile", str(bag), str(out), "--urdf", "tiago", "--force"]) == 0
    assert read_session_csv(out, 2, 8).measured.sum() == 120
    capsys.readouterr()
    # never into the bag, even with --force
    assert main(["mobile", str(bag), str(bag / "s.csv"), "--urdf", "tiago", "--force"]) == 2
    one_error_line(capsys, "never writes into an input")
