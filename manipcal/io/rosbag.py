"""ROS 2 bags in: the tracker CSV of an arm, or an OptiOdom-layout session of a base.

Reads rosbag2 folders (sqlite3 or mcap storage) with the ``rosbags`` package
(``pip install manipcal[ros]``): no ROS installation is needed. (Its ``AnyReader`` opens ROS 1
``.bag`` files as well; the tests here write rosbag2 only.)

Arm (:func:`arm_from_bag`, :func:`import_arm_bag`)
    ``sensor_msgs/msg/JointState`` (the joint readings) and a tracker or motion-capture topic,
    ``geometry_msgs/msg/PoseStamped`` (a 6-DOF probe: position and orientation) or
    ``geometry_msgs/msg/PointStamped`` (a reflector: position alone). Every tracker message is one
    measured pose, paired with the joint state nearest in time; a tracker message with no joint
    state within ``tolerance_s`` is dropped and counted. The joint-state names are mapped onto the
    URDF's joint order (extra names, e.g. a gripper's, are ignored; a missing one is an error).
    Positions in ROS are metres (REP 103); the tracker CSV holds millimetres, as its format says
    (:func:`manipcal.io.tracker.write_tracker_csv` converts). The tracker station of a pose is the
    ``header.frame_id`` of its message unless one is given.

Base (:func:`base_session_from_bags`)
    Wheel ``sensor_msgs/msg/JointState`` (wheel angles [rad]) and a ground-truth pose topic
    (``PoseStamped``, ``PoseWithCovarianceStamped`` or ``nav_msgs/msg/Odometry``), one bag per
    run. The joint-state samples are the odometry cycles: each is paired with the ground-truth
    pose nearest in time (unpaired cycles dropped and counted; the wheel-angle increments of the
    kept cycles still add up to the whole rotation). The session is written in the layout
    :func:`manipcal.io.optiodom.read_session` reads (Sousa et al. 2022, OptiOdom):
    ``ID_metadata.csv`` from the nominal spec, ``ID_run-NN.csv`` with ``t, x, y, theta, ticks...``
    (ticks: the wheel-angle increment of the cycle times the spec's ticks per radian, written at
    full precision rather than rounded, in the spec's wheel order).

Mobile manipulator (:func:`mobile_session_from_bag`)
    Wheel ``sensor_msgs/msg/JointState`` (the wheel angles [rad], cumulative), the arm's
    ``JointState`` (often the same topic: one ``/joint_states`` with every joint) and the tracker
    topic (``PointStamped`` or ``PoseStamped``, its position alone) into the time-series session
    of :mod:`manipcal.mobile_arm.session`: one row per wheel joint state (``t`` from the first,
    ``w1..wW`` from the first wheel angle, so cumulative since the start), the arm joints of the
    nearest arm joint state within the tolerance (none: an error naming the row), and each
    tracker reading on the row nearest to it (mm; none within the tolerance: dropped and
    counted). A topic whose stamps do not increase in bag order is refused, naming the topic and
    the message: the session's ``t`` must increase, and a log re-ordered by a late publisher
    cannot be told from a clock jump. ``nav_msgs/msg/Odometry`` is not read: its poses are the
    robot's own nominal odometry, which the calibration replaces; give the wheel angles.

Times are the messages' ``header.stamp``; a topic whose stamps are all zero (a publisher that does
not fill them) uses the bag's receive times, and every topic then does, so that the two clocks
are never mixed. Errors (no such topic, a wrong message type, a joint missing from the joint
states, no pairs) are :class:`~manipcal.errors.CalibrationError` naming the bag and the topic.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from .files import output_folder, write_csv_atomic

__all__ = ["ROS_HINT", "JOINT_STATE", "POSE_STAMPED", "POINT_STAMPED", "BagTopic", "read_topic", "bag_topics",
           "match_nearest", "ArmImport", "arm_from_bag", "import_arm_bag", "BaseImport", "base_session_from_bags",
           "MobileImport", "mobile_session_from_bag"]

#: What to install when ``rosbags`` is missing.
ROS_HINT = "reading ROS bags needs the rosbags package: pip install 'manipcal[ros]' (or pip install rosbags)"

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TEMPERATURE = "sensor_msgs/msg/Temperature"

#: Default pairing tolerance [s]: half a cycle of a 50 Hz joint-state publisher (ros2_control's
#: joint_state_broadcaster publishes at the controller manager's rate, 50 Hz and more), so a
#: reading taken while a joint state was published is always paired.
TOLERANCE_S = 0.01
#: Pairing tolerance of the temperature [s]: temperatures change over minutes.
TEMPERATURE_TOLERANCE_S = 60.0


@dataclass(frozen=True)
class BagTopic:
    """The messages of one topic.

    Attributes
    ----------
    topic : str
    msgtype : str
    t : ndarray of int64, shape (M,) [ns]
        Header stamps, in bag order (integer nanoseconds: a float of seconds since 1970 resolves
        only 0.2 us).
    msgs : list
        Deserialised messages (``rosbags`` dataclasses).
    header_zero : bool
        Every header stamp was zero (or the type has no header).
    t_bag : ndarray of int64, shape (M,) [ns]
        Receive times.
    """

    topic: str
    msgtype: str
    t: np.ndarray
    msgs: list
    header_zero: bool
    t_bag: np.ndarray


def _anyreader():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise CalibrationError(f"{ROS_HINT} ({exc})") from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def _open(bag):
    """An open ``AnyReader`` on ``bag`` (a rosbag2 folder, or a ROS 1 ``.bag`` file)."""
    AnyReader, typestore = _anyreader()
    bag = Path(bag)
    if not bag.exists():
        raise CalibrationError(f"{bag}: no such bag")
    if bag.is_file() and bag.suffix in (".db3", ".mcap"):
        raise CalibrationError(f"{bag}: give the rosbag2 folder (the one holding metadata.yaml), not its "
                               f"{bag.suffix} file")
    try:
        reader = AnyReader([bag], default_typestore=typestore)
        reader.open()
    except Exception as exc:   # rosbags raises its own error classes per storage plugin
        raise CalibrationError(f"{bag}: cannot read the bag ({type(exc).__name__}: {exc})") from None
    return reader


def bag_topics(bag) -> dict[str, str]:
    """Topics of a bag and their message types, ``{"/joint_states": "sensor_msgs/msg/JointState"}``."""
    reader = _open(bag)
    try:
        return {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()


def _stamp_ns(msg) -> int:
    """``header.stamp`` in integer nanoseconds (0 without a header)."""
    h = getattr(msg, "header", None)
    if h is None:
        return 0
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


def read_topic(bag, topic: str, msgtypes) -> BagTopic:
    """All messages of ``topic``, checked to be one of ``msgtypes``.

    Parameters
    ----------
    bag : path-like
    topic : str
    msgtypes : sequence of str
        Accepted message types (``"sensor_msgs/msg/JointState"``).

    Returns
    -------
    BagTopic

    Raises
    ------
    CalibrationError
        The topic is absent (the message lists the bag's topics), of another type, or empty.
    """
    msgtypes = tuple(msgtypes)
    reader = _open(bag)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            have = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections) or "none"
            raise CalibrationError(f"{bag}: no topic {topic!r} (the bag has: {have})")
        wrong = sorted({c.msgtype for c in conns} - set(msgtypes))
        if wrong:
            raise CalibrationError(f"{bag}: topic {topic!r} carries {', '.join(wrong)}, expected "
                                   + " or ".join(msgtypes))
        t, t_bag, msgs = [], [], []
        for conn, t_ns, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:   # a truncated or foreign-encoded message
                raise CalibrationError(f"{bag}: topic {topic!r}, message {len(msgs) + 1}: cannot decode "
                                       f"({type(exc).__name__}: {exc})") from None
            msgs.append(msg)
            t.append(_stamp_ns(msg))
            t_bag.append(int(t_ns))
    finally:
        reader.close()
    if not msgs:
        raise CalibrationError(f"{bag}: topic {topic!r} has no messages")
    t, t_bag = np.asarray(t, dtype=np.int64), np.asarray(t_bag, dtype=np.int64)
    return BagTopic(topic, conns[0].msgtype, t, msgs, bool(np.all(t == 0)), t_bag)


def _common_clock(bag, topics: list[BagTopic]) -> tuple[list[np.ndarray], str]:
    """The times [ns] of every topic on one clock: the header stamps, or the receive times of all
    of them when one topic's stamps are all zero."""
    if any(tp.header_zero for tp in topics):
        return [tp.t_bag for tp in topics], "bag receive time (a topic's header stamps are all zero)"
    return [tp.t for tp in topics], "header stamps"


def match_nearest(t_query: np.ndarray, t_ref: np.ndarray, tolerance_s: float) -> np.ndarray:
    """Index of the sample of ``t_ref`` nearest to each ``t_query``, -1 where none is within tolerance.

    Parameters
    ----------
    t_query : ndarray, shape (N,)
    t_ref : ndarray, shape (M,)
        Any order; the unit of ``t_query``.
    tolerance_s : float
        In the unit of the times (the callers here pass nanoseconds and ``1e9 * tolerance_s``).

    Returns
    -------
    ndarray of int, shape (N,)
    """
    t_query = np.asarray(t_query)
    order = np.argsort(t_ref, kind="stable")
    ts = np.asarray(t_ref)[order]
    k = np.clip(np.searchsorted(ts, t_query), 1, len(ts) - 1) if len(ts) > 1 else np.zeros(len(t_query), int)
    if len(ts) > 1:
        k = np.where(np.abs(ts[k - 1] - t_query) <= np.abs(ts[k] - t_query), k - 1, k)
    out = order[k]
    out[np.abs(ts[k] - t_query) > tolerance_s] = -1
    return out


def _joint_positions(bag, topic: BagTopic, names: list[str]) -> np.ndarray:
    """(M, len(names)) positions of the named joints in every JointState message."""
    out = np.empty((len(topic.msgs), len(names)))
    cache: dict[tuple, np.ndarray] = {}
    for k, msg in enumerate(topic.msgs):
        key = tuple(msg.name)
        if key not in cache:
            missing = [n for n in names if n not in key]
            if missing:
                raise CalibrationError(f"{bag}: topic {topic.topic!r}, message {k + 1}: joint(s) {missing} missing "
                                       f"(it names {list(key)})")
            cache[key] = np.array([key.index(n) for n in names])
        pos = np.asarray(msg.position, dtype=float)
        if len(pos) != len(key):
            raise CalibrationError(f"{bag}: topic {topic.topic!r}, message {k + 1}: {len(key)} names but "
                                   f"{len(pos)} positions")
        out[k] = pos[cache[key]]
    bad = ~np.isfinite(out)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise CalibrationError(f"{bag}: topic {topic.topic!r}, message {k + 1}: joint {names[j]!r} position "
                               f"is {out[k, j]}")
    return out


def _pose_of(msg, msgtype: str):
    """Position (3,) [m] and quaternion (x, y, z, w) or None of a pose-like message."""
    if msgtype == POINT_STAMPED:
        p = msg.point
        return np.array([p.x, p.y, p.z]), None
    pose = msg.pose.pose if msgtype in (POSE_COV_STAMPED, ODOMETRY) else msg.pose
    o = pose.orientation
    return np.array([pose.position.x, pose.position.y, pose.position.z]), np.array([o.x, o.y, o.z, o.w])


def _rotations(bag, topic: str, quats: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    norm = np.linalg.norm(quats, axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) < 1e-3))
    if len(bad):
        raise CalibrationError(f"{bag}: topic {topic!r}, message {bad[0] + 1}: orientation quaternion of norm "
                               f"{norm[bad[0]]:.6g}, expected a unit quaternion")
    return Rotation.from_quat(quats).as_matrix()   # scipy's order is ROS's: (x, y, z, w)


# --------------------------------------------------------------------------- arm

@dataclass(frozen=True)
class ArmImport:
    """What :func:`arm_from_bag` read.

    Attributes
    ----------
    data : TrackerData
        The paired poses (tracker frame, metres), in tracker-message order.
    n_tracker : int
        Tracker messages in the bag.
    n_dropped : int
        Tracker messages with no joint state within the tolerance (left out).
    max_dt_s : float [s]
        Largest time between a kept tracker message and its joint state.
    clock : str
        Which times were paired (header stamps or receive times).
    """

    data: object
    n_tracker: int
    n_dropped: int
    max_dt_s: float
    clock: str


def arm_from_bag(bag, robot, *, joint_topic: str = "/joint_states", tracker_topic: str = "/tracker/pose",
                 tolerance_s: float = TOLERANCE_S, station: str | None = None, orientation: bool = True,
                 temperature_topic: str | None = None, joint_names=None) -> ArmImport:
    """Measured poses of an arm from a bag: joint states paired with tracker readings.

    Parameters
    ----------
    bag : path-like
        A rosbag2 folder (sqlite3 or mcap).
    robot : manipcal.Robot
        Its ``joint_names`` give the column order ``q1..qn``.
    joint_topic : str
        ``sensor_msgs/msg/JointState``.
    tracker_topic : str
        ``geometry_msgs/msg/PoseStamped`` or ``PointStamped``, in the tracker frame [m].
    tolerance_s : float [s]
        Largest time between a tracker message and its joint state.
    station : str, optional
        Tracker station of every pose; default the tracker messages' ``header.frame_id``
        (``"0"`` where empty).
    orientation : bool
        Keep a PoseStamped's orientation (``TrackerData.rot``); False for a reflector whose
        orientation the tracker does not measure (a mocap marker's frame is arbitrary).
    temperature_topic : str, optional
        ``sensor_msgs/msg/Temperature`` [deg C], paired within :data:`TEMPERATURE_TOLERANCE_S`.
    joint_names : sequence of str, optional
        The joint-state names of ``q1..qn`` when they differ from the URDF's (a prefix, a driver's
        own names).

    Returns
    -------
    ArmImport

    Raises
    ------
    CalibrationError
        A missing topic or joint, a wrong message type, a bad quaternion, no pose paired.
    """
    from .tracker import TrackerData

    names = list(joint_names) if joint_names is not None else list(robot.joint_names)
    if len(names) != robot.n_joints:
        raise CalibrationError(f"joint names: {len(names)} given, the robot has {robot.n_joints} joints")
    js = read_topic(bag, joint_topic, [JOINT_STATE])
    tr = read_topic(bag, tracker_topic, [POSE_STAMPED, POINT_STAMPED])
    topics = [js, tr]
    temp = read_topic(bag, temperature_topic, [TEMPERATURE]) if temperature_topic else None
    if temp is not None:
        topics.append(temp)
    clocks, clock = _common_clock(bag, topics)
    q_all = _joint_positions(bag, js, names)
    k = match_nearest(clocks[1], clocks[0], 1e9 * tolerance_s)
    keep = np.flatnonzero(k >= 0)
    if not len(keep):
        raise CalibrationError(f"{bag}: no message of {tracker_topic!r} has a {joint_topic!r} joint state within "
                               f"{tolerance_s:g} s ({clock}); check the clocks or raise the tolerance")
    p, quat = zip(*(_pose_of(tr.msgs[i], tr.msgtype) for i in keep))
    bad = np.flatnonzero(~np.all(np.isfinite(np.array(p)), axis=1))
    if len(bad):   # a tracker that lost its reflector may publish NaN: refuse, do not write it out
        raise CalibrationError(f"{bag}: topic {tracker_topic!r}, message {keep[bad[0]] + 1}: position "
                               f"{np.array(p)[bad[0]].tolist()}, expected finite coordinates [m]")
    rot = None
    if orientation and tr.msgtype == POSE_STAMPED:
        rot = _rotations(bag, tracker_topic, np.array(quat))
    if station is None:
        st = np.array([str(tr.msgs[i].header.frame_id) or "0" for i in keep])
    else:
        st = np.full(len(keep), str(station))
    temp_c = None
    if temp is not None:
        kt = match_nearest(clocks[1][keep], clocks[2], 1e9 * TEMPERATURE_TOLERANCE_S)
        if np.any(kt < 0):
            i = keep[np.flatnonzero(kt < 0)[0]]
            raise CalibrationError(f"{bag}: topic {temperature_topic!r}: no temperature within "
                                   f"{TEMPERATURE_TOLERANCE_S:g} s of {tracker_topic!r} message {i + 1}")
        temp_c = np.array([float(temp.msgs[j].temperature) for j in kt])
    dt = 1e-9 * np.abs(clocks[0][k[keep]] - clocks[1][keep])
    data = TrackerData(q=q_all[k[keep]], p=np.array(p), station=st, temp_c=temp_c, rot=rot, direction=None,
                       source=f"{bag}:{tracker_topic}", rows=np.arange(1, len(keep) + 1))
    return ArmImport(data, len(tr.msgs), int(len(tr.msgs) - len(keep)), float(dt.max()), clock)


def import_arm_bag(bag, robot, out_csv, **kw) -> ArmImport:
    """:func:`arm_from_bag`, written as a tracker CSV (:func:`manipcal.io.tracker.write_tracker_csv`,
    millimetres, atomically).

    Parameters
    ----------
    bag : path-like
    robot : manipcal.Robot
    out_csv : path-like
        Must not exist inside the bag folder.
    **kw
        Passed to :func:`arm_from_bag`.

    Returns
    -------
    ArmImport
    """
    from .tracker import write_tracker_csv

    out_csv = Path(out_csv)
    if out_csv.resolve() == Path(bag).resolve():   # a ROS 1 .bag file is a file, not a folder
        raise CalibrationError(f"{out_csv}: this is the bag; manipcal never overwrites an input, write elsewhere")
    if Path(bag).resolve() in out_csv.resolve().parents:
        raise CalibrationError(f"{out_csv}: inside the bag folder {bag}; manipcal never writes into an input, "
                               "write elsewhere")
    res = arm_from_bag(bag, robot, **kw)
    write_tracker_csv(out_csv, res.data)
    return res


# --------------------------------------------------------------------------- base

@dataclass(frozen=True)
class BaseImport:
    """What :func:`base_session_from_bags` wrote.

    Attributes
    ----------
    session_dir : Path
    n_cycles : list of int
        Joint-state cycles kept per run.
    n_dropped : list of int
        Cycles per run without a ground-truth pose within the tolerance (left out; their wheel
        rotation is counted in the next kept cycle).
    clock : str
    """

    session_dir: Path
    n_cycles: list
    n_dropped: list
    clock: str


#: Drives whose geometry the OptiOdom metadata carries (``manipcal.mobile.model.spec_from_session``).
_OPTIODOM_TYPES = {"diff": "diff", "omni3": "omni3"}


def _wheel_names(bag, topic: BagTopic, spec, wheel_joints) -> list[str]:
    """Joint-state names of the spec's wheels (in its order): given, or the names matching each
    wheel's name exactly or, failing that, as the one name containing it."""
    if wheel_joints is not None:
        wheel_joints = list(wheel_joints)
        if len(wheel_joints) != spec.n_wheels:
            raise CalibrationError(f"wheel joints: {len(wheel_joints)} given, the spec {spec.name!r} has "
                                   f"{spec.n_wheels} wheels ({', '.join(w.name for w in spec.wheels)})")
        return wheel_joints
    have = list(topic.msgs[0].name)
    out = []
    for w in spec.wheels:
        hits = [n for n in have if n == w.name] or [n for n in have if w.name in n]
        if len(hits) != 1:
            raise CalibrationError(f"{bag}: topic {topic.topic!r}: cannot tell which joint is wheel {w.name!r} of "
                                   f"{spec.name!r} (names {have}); give the wheel joints in the spec's order")
        out.append(hits[0])
    return out


def _yaw(quat: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(quat).as_euler("ZYX")[:, 0]   # heading about the vertical, first of ZYX


def _metadata_rows(spec, n_runs: int, side_m: float | None) -> list[list[str]]:
    kind = _OPTIODOM_TYPES.get(spec.drive)
    if kind is None:
        raise CalibrationError(f"spec {spec.name!r}: drive {spec.drive!r} has no OptiOdom type "
                               f"(expected one of {sorted(_OPTIODOM_TYPES)})")
    if not spec.ticks_per_rad:
        raise CalibrationError(f"spec {spec.name!r}: ticks_per_rad is needed to write ticks")
    rows = [["type", kind], ["ngear", "1"], ["encRes", repr(float(spec.ticks_per_rad * 2 * np.pi))],
            ["Li", repr(float(spec.wheelbase))], ["Di"] + [repr(float(d)) for d in spec.diameters], ["N", str(n_runs)]]
    if side_m:
        rows.append(["L", repr(float(side_m))])
    return rows


def base_session_from_bags(bags, out_dir, spec, *, joint_topic: str = "/joint_states",
                           pose_topic: str = "/ground_truth/pose", wheel_joints=None,
                           tolerance_s: float = TOLERANCE_S, side_m: float | None = None,
                           force: bool = False, inputs=None) -> BaseImport:
    """Write an OptiOdom-layout session from one bag per run.

    Parameters
    ----------
    bags : sequence of path-like
        One rosbag2 folder per run, in run order.
    out_dir : path-like
        The session folder; its name is the session id. Written as a manipcal output folder
        (:func:`manipcal.io.files.output_folder`): a folder this function wrote before is
        replaced as a whole, a non-empty one it did not write only with ``force``, one that is
        or holds a bag never.
    spec : manipcal.mobile.model.BaseSpec
        The nominal base (wheels in tick-column order; for a differential drive right, then
        left): the metadata's ``type``, ``Di``, ``Li`` and ticks per radian (``ngear`` 1,
        ``encRes`` the ticks per wheel turn).
    joint_topic : str
        ``sensor_msgs/msg/JointState`` with the wheel angles [rad].
    pose_topic : str
        Ground truth: ``geometry_msgs/msg/PoseStamped``, ``PoseWithCovarianceStamped`` or
        ``nav_msgs/msg/Odometry`` (x, y [m] and the heading of the orientation).
    wheel_joints : sequence of str, optional
        Joint-state names of the spec's wheels, in its order (default: matched by wheel name).
    tolerance_s : float [s]
        Largest time between a cycle and its ground-truth pose.
    side_m : float, optional
        Square side of a UMBmark session (``L`` in the metadata).
    force : bool
        Replace an ``out_dir`` that this function did not write (the user's ``--force``).
    inputs : dict of str to path-like, optional
        Other input files by what the help calls them (``{"--spec": path}``), never replaced
        with ``out_dir``, as the bags.

    Returns
    -------
    BaseImport

    Raises
    ------
    CalibrationError
        ``out_dir`` in the way (see ``out_dir``), a missing topic or wheel, a wrong type, a run
        with fewer than two paired cycles. A failure leaves ``out_dir`` as it was.
    """
    bags = [Path(b) for b in bags]
    out_dir = Path(out_dir)
    if not bags:
        raise CalibrationError("no bag given")
    inputs = {**{("BAG" if len(bags) == 1 else f"BAG {r}"): b for r, b in enumerate(bags, start=1)}, **(inputs or {})}
    meta = _metadata_rows(spec, len(bags), side_m)
    sid = out_dir.name
    kept, dropped, clock = [], [], ""
    topics = (joint_topic, pose_topic)
    with output_folder(out_dir, command="import_rosbag base", force=force, inputs=inputs) as tmp:
        for r, bag in enumerate(bags, start=1):
            rows, n_cycles, clock = _run_rows(bag, spec, topics, wheel_joints, tolerance_s)
            _write_rows(tmp / f"{sid}_run-{r:02d}.csv", rows)
            kept.append(int(len(rows)))
            dropped.append(int(n_cycles - len(rows)))
        _write_rows(tmp / f"{sid}_metadata.csv", meta)
    return BaseImport(out_dir, kept, dropped, clock)


def _run_rows(bag: Path, spec, topics: tuple[str, str], wheel_joints, tolerance_s: float):
    """One run's rows in the OptiOdom layout: each joint-state cycle paired with its nearest
    ground-truth pose.

    Parameters
    ----------
    bag : Path
        The run's rosbag2 folder.
    spec : BaseSpec
        The nominal base (its wheels' ticks per radian).
    topics : (str, str)
        The joint-state topic and the ground-truth pose topic.
    wheel_joints : sequence of str or None
        Joint-state names of the spec's wheels (default: matched by wheel name).
    tolerance_s : float [s]
        Largest time between a cycle and its pose.

    Returns
    -------
    rows : ndarray, shape (M, 4 + n_wheels)
        t [s] from the first paired cycle, x, y [m], heading [rad] (unwrapped), ticks per wheel
        since the previous cycle.
    n_cycles : int
        Joint-state cycles in the bag (those without a pose within the tolerance are dropped).
    clock : str
        The clock the topics were matched on.
    """
    joint_topic, pose_topic = topics
    js = read_topic(bag, joint_topic, [JOINT_STATE])
    gt = read_topic(bag, pose_topic, [POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY])
    (t_js, t_gt), clock = _common_clock(bag, [js, gt])
    phi = _joint_positions(bag, js, _wheel_names(bag, js, spec, wheel_joints))
    order = np.argsort(t_js, kind="stable")
    t_js, phi = t_js[order], phi[order]
    k = match_nearest(t_js, t_gt, 1e9 * tolerance_s)
    ok = np.flatnonzero(k >= 0)
    if len(ok) < 2:
        raise CalibrationError(f"{bag}: {len(ok)} of {len(t_js)} {joint_topic!r} cycles have a "
                               f"{pose_topic!r} pose within {tolerance_s:g} s; need at least 2")
    xyz, quat = zip(*(_pose_of(gt.msgs[i], gt.msgtype) for i in k[ok]))
    finite = np.all(np.isfinite(np.array(xyz)), axis=1) & np.all(np.isfinite(np.array(quat)), axis=1)
    if not finite.all():   # a mocap dropout published as NaN: refuse, do not write it out
        i = int(k[ok][np.flatnonzero(~finite)[0]])
        raise CalibrationError(f"{bag}: topic {pose_topic!r}, message {i + 1}: non-finite pose "
                               f"{np.array(xyz)[~finite][0].tolist()}, expected finite x, y [m] and "
                               "orientation")
    xy = np.array(xyz)[:, :2]
    theta = np.unwrap(_yaw(np.array(quat)))
    ticks = np.diff(phi[ok], axis=0, prepend=phi[ok][:1]) * spec.ticks_per_rad
    t = 1e-9 * (t_js[ok] - t_js[ok][0])   # from the run's first cycle, exact to the nanosecond
    if np.any(np.diff(t_js[ok]) <= 0):
        i = int(np.flatnonzero(np.diff(t_js[ok]) <= 0)[0]) + 1
        raise CalibrationError(f"{bag}: topic {joint_topic!r}: two cycles at one time "
                               f"({t_js[ok][i]} ns, messages in time order {i} and {i + 1})")
    return np.column_stack([t, xy, theta, ticks]), len(t_js), clock


# --------------------------------------------------------------------------- mobile manipulator

@dataclass(frozen=True)
class MobileImport:
    """What :func:`mobile_session_from_bag` wrote.

    Attributes
    ----------
    out : Path
        The session file.
    n_rows : int
        Rows (wheel joint states).
    n_tracker : int
        Tracker messages in the bag.
    n_dropped : int
        Tracker messages with no wheel joint state within the tolerance, or a second one on a
        row that already holds a reading (left out).
    clock : str
    """

    out: Path
    n_rows: int
    n_tracker: int
    n_dropped: int
    clock: str


def _increasing(bag, topic: BagTopic, t: np.ndarray) -> None:
    """Refuse a topic whose stamps do not increase in bag order (module docstring)."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise CalibrationError(f"{bag}: topic {topic.topic!r}, message {i + 1}: stamp {1e-9 * t[i]:.9f} s is not after "
                               f"message {i}'s {1e-9 * t[i - 1]:.9f} s; expected stamps increasing in bag order")


def mobile_session_from_bag(bag, mm, out_csv, *, wheel_topic: str = "/joint_states", arm_topic: str = "/joint_states",
                            tracker_topic: str = "/tracker/point", tolerance_s: float = TOLERANCE_S,
                            wheel_joints=None, joint_names=None) -> MobileImport:
    """A mobile manipulator's bag as a session file (module docstring), written atomically.

    Parameters
    ----------
    bag : path-like
        A rosbag2 folder.
    mm : manipcal.mobile_arm.model.MobileManipulator
        Its wheels (``w1..wW``, in its spec's order) and arm joints (``q1..qN``).
    out_csv : path-like
        The session CSV; never the bag or inside it.
    wheel_topic, arm_topic : str
        ``sensor_msgs/msg/JointState`` topics of the wheels [rad] and of the arm [rad; m prismatic].
    tracker_topic : str
        ``geometry_msgs/msg/PointStamped`` or ``PoseStamped`` in the tracker frame [m].
    tolerance_s : float [s]
        Largest time between a row and the arm state or the tracker reading put on it.
    wheel_joints, joint_names : sequence of str, optional
        Joint-state names of the wheels and of the arm joints when they differ from the URDF's.

    Returns
    -------
    MobileImport

    Raises
    ------
    CalibrationError
        A missing topic or joint, a wrong type, stamps not increasing, a row with no arm state
        within the tolerance, no tracker reading paired.
    """
    from ..mobile_arm.session import write_session_csv

    out_csv = Path(out_csv)
    if out_csv.resolve() == Path(bag).resolve() or Path(bag).resolve() in out_csv.resolve().parents:
        raise CalibrationError(f"{out_csv}: the bag or inside it; manipcal never writes into an input, write elsewhere")
    wnames = list(wheel_joints) if wheel_joints is not None else [w.name for w in mm.spec.wheels]
    qnames = list(joint_names) if joint_names is not None else list(mm.robot.joint_names)
    for what, names, n in (("wheel joints", wnames, mm.n_wheels), ("joint names", qnames, mm.n_joints)):
        if len(names) != n:
            raise CalibrationError(f"{what}: {len(names)} given, the robot has {n}")
    wh = read_topic(bag, wheel_topic, [JOINT_STATE])
    arm = wh if arm_topic == wheel_topic else read_topic(bag, arm_topic, [JOINT_STATE])
    tr = read_topic(bag, tracker_topic, [POINT_STAMPED, POSE_STAMPED])
    (t_w, t_a, t_t), clock = _common_clock(bag, [wh, arm, tr])
    for topic, t in ((wh, t_w), (arm, t_a), (tr, t_t)):
        _increasing(bag, topic, t)
    w = _joint_positions(bag, wh, wnames)
    q_all = _joint_positions(bag, arm, qnames)
    ka = match_nearest(t_w, t_a, 1e9 * tolerance_s)
    if np.any(ka < 0):
        i = int(np.flatnonzero(ka < 0)[0])
        raise CalibrationError(f"{bag}: topic {wheel_topic!r}, message {i + 1} (session row {i + 2}): no {arm_topic!r} "
                               f"joint state within {tolerance_s:g} s; expected the arm logged throughout")
    kt = match_nearest(t_t, t_w, 1e9 * tolerance_s)
    p = np.full((len(t_w), 3), np.nan)
    n_drop = 0
    for i, k in enumerate(kt):
        pos, _ = _pose_of(tr.msgs[i], tr.msgtype)
        if not np.all(np.isfinite(pos)):
            raise CalibrationError(f"{bag}: topic {tracker_topic!r}, message {i + 1}: position {pos.tolist()}, "
                                   "expected finite coordinates [m]")
        if k < 0 or np.isfinite(p[k, 0]):
            n_drop += 1
            continue
        p[k] = pos
    if not np.isfinite(p[:, 0]).any():
        raise CalibrationError(f"{bag}: no message of {tracker_topic!r} has a {wheel_topic!r} joint state within "
                               f"{tolerance_s:g} s ({clock}); check the clocks or raise the tolerance")
    write_session_csv(out_csv, 1e-9 * (t_w - t_w[0]), w - w[0], q_all[ka], p)
    return MobileImport(out_csv, len(t_w), len(tr.msgs), n_drop, clock)


def _write_rows(path: Path, rows) -> None:
    """A headerless CSV (the OptiOdom files have none), numbers at full precision."""
    if isinstance(rows, np.ndarray):
        rows = [[repr(float(v)) for v in row] for row in rows]
    write_csv_atomic(path, rows[0], rows[1:])   # its "header" is the first row: the layout has none
