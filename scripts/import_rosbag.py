"""Import a ROS 2 bag (sqlite3 or mcap; no ROS install needed) for calibration.

    python scripts/import_rosbag.py arm BAG OUT.csv [--force] [--urdf iiwa7] [--joint-topic /joint_states]
        [--tracker-topic /tracker/pose] [--tolerance 0.01] [--station NAME] [--no-orientation]
        [--temperature-topic TOPIC] [--joint-names a,b,...]
    python scripts/import_rosbag.py base BAG [BAG ...] --spec optiodom_diff|X.toml --out SESSION_DIR [--force]
        [--joint-topic /joint_states] [--pose-topic /ground_truth/pose] [--wheel-joints a,b]
        [--tolerance 0.01] [--side 0.75]
    python scripts/import_rosbag.py mobile BAG OUT.csv --urdf tiago [--force] [--wheel-topic /joint_states]
        [--arm-topic /joint_states] [--tracker-topic /tracker/point] [--tolerance 0.01]
        [--wheel-joints a,b] [--joint-names a,b,...]

``arm``: sensor_msgs/msg/JointState paired with a geometry_msgs/msg/PoseStamped or PointStamped
tracker topic (nearest joint state within the tolerance; readings without one are dropped and
counted) into the canonical tracker CSV (mm), ready for ``manipcal calibrate OUT.csv``.
``base``: one bag per run, wheel joint states and a ground-truth pose topic, into an OptiOdom-layout
session folder, ready for ``manipcal base SESSION_DIR``. ``mobile``: a mobile manipulator's wheel and arm
joint states and its tracker topic into the time-series session CSV, ready for
``manipcal calibrate OUT.csv --urdf tiago``. The logic is in
:mod:`manipcal.io.rosbag`.

Neither writes over an input (a bag, the URDF). ``arm`` writes over an existing OUT.csv only
with ``--force`` (as ``mobile``); ``base`` replaces a session folder it wrote as a whole, another non-empty
folder only with ``--force``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from manipcal.cli.common import Parser, check_overwrite
from manipcal.errors import CalibrationError
from manipcal.io.rosbag import TOLERANCE_S


def _names(text: str | None):
    return None if text is None else [t.strip() for t in text.split(",") if t.strip()]


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="import_rosbag.py", description=__doc__.splitlines()[0],
                                 epilog="See the module docstring of manipcal.io.rosbag for the details.")
    sub = ap.add_subparsers(dest="what", required=True)
    a = sub.add_parser("arm", help="joint states + tracker topic -> tracker CSV")
    a.add_argument("bag", type=Path, help="rosbag2 folder (holding metadata.yaml)")
    a.add_argument("out", type=Path, help="tracker CSV to write (mm, atomically)")
    a.add_argument("--force", action="store_true", help="write over an existing OUT (never over an input)")
    a.add_argument("--urdf", default="iiwa7", help="robot: a bundled name or a URDF path (its joint order is q1..qn)")
    a.add_argument("--tip", default=None, help="tip frame (default: the robot's flange/tool0)")
    a.add_argument("--joint-topic", default="/joint_states", help="sensor_msgs/msg/JointState topic")
    a.add_argument("--tracker-topic", default="/tracker/pose",
                   help="geometry_msgs/msg/PoseStamped or PointStamped topic, tracker frame [m]")
    a.add_argument("--tolerance", type=float, default=TOLERANCE_S,
                   help=f"largest time between a reading and its joint state [s] (default {TOLERANCE_S:g})")
    a.add_argument("--station", default=None, help="tracker station of every pose (default: the messages' frame_id)")
    a.add_argument("--no-orientation", action="store_true",
                   help="drop a PoseStamped's orientation (a reflector or marker whose frame is not measured)")
    a.add_argument("--temperature-topic", default=None, help="sensor_msgs/msg/Temperature topic [deg C]")
    a.add_argument("--joint-names", default=None,
                   help="comma-separated joint-state names of q1..qn, when they differ from the URDF's")
    b = sub.add_parser("base", help="wheel joint states + ground-truth pose -> OptiOdom session folder")
    b.add_argument("bags", type=Path, nargs="+", help="one rosbag2 folder per run, in run order")
    b.add_argument("--spec", required=True,
                   help="nominal base spec: a TOML file or a shipped spec name (optiodom_diff, ...; "
                        "mobile/robots/*.toml): wheels, diameters, ticks per rad")
    b.add_argument("--out", type=Path, required=True, help="session folder to create (its name is the session id)")
    b.add_argument("--force", action="store_true",
                   help="replace an --out folder this script did not write, with everything in it (never a bag)")
    b.add_argument("--joint-topic", default="/joint_states", help="sensor_msgs/msg/JointState with the wheel angles [rad]")
    b.add_argument("--pose-topic", default="/ground_truth/pose",
                   help="ground truth: PoseStamped, PoseWithCovarianceStamped or nav_msgs/msg/Odometry")
    b.add_argument("--wheel-joints", default=None,
                   help="comma-separated joint names of the spec's wheels, in its order (default: matched by wheel name)")
    b.add_argument("--tolerance", type=float, default=TOLERANCE_S,
                   help=f"largest time between a cycle and its ground-truth pose [s] (default {TOLERANCE_S:g})")
    b.add_argument("--side", type=float, default=None, help="square side of a UMBmark session [m]")
    m = sub.add_parser("mobile", help="wheel + arm joint states + tracker topic -> mobile-manipulator session CSV")
    m.add_argument("bag", type=Path, help="rosbag2 folder (holding metadata.yaml)")
    m.add_argument("out", type=Path, help="session CSV to write (t [s], w [rad], q, x, y, z [mm]; atomically)")
    m.add_argument("--force", action="store_true", help="write over an existing OUT (never over an input)")
    m.add_argument("--urdf", required=True,
                   help="mobile manipulator: tiago, iiwa7_omni, sweeper or a URDF path (its wheel and arm joint order)")
    m.add_argument("--tip", default=None, help="tip frame (default: the named robot's)")
    m.add_argument("--wheel-topic", default="/joint_states", help="sensor_msgs/msg/JointState with the wheel angles [rad]")
    m.add_argument("--arm-topic", default="/joint_states", help="sensor_msgs/msg/JointState with the arm joints")
    m.add_argument("--tracker-topic", default="/tracker/point",
                   help="geometry_msgs/msg/PointStamped or PoseStamped topic, tracker frame [m]")
    m.add_argument("--tolerance", type=float, default=TOLERANCE_S,
                   help=f"largest time between a row and its arm state or tracker reading [s] (default {TOLERANCE_S:g})")
    m.add_argument("--wheel-joints", default=None,
                   help="comma-separated joint-state names of w1..wW, when they differ from the URDF's")
    m.add_argument("--joint-names", default=None,
                   help="comma-separated joint-state names of q1..qN, when they differ from the URDF's")
    args = ap.parse_args(argv)
    try:
        if not args.tolerance > 0:
            raise CalibrationError(f"--tolerance: expected a positive number of seconds, got {args.tolerance}")
        if args.what == "arm":
            from manipcal.arm.robot import load_robot
            from manipcal.io.rosbag import import_arm_bag

            robot = load_robot(args.urdf, args.tip)
            check_overwrite("OUT", [args.out], {"BAG": args.bag, "--urdf": robot.urdf_path}, force=args.force)
            res = import_arm_bag(args.bag, robot, args.out, joint_topic=args.joint_topic,
                                 tracker_topic=args.tracker_topic, tolerance_s=args.tolerance, station=args.station,
                                 orientation=not args.no_orientation, temperature_topic=args.temperature_topic,
                                 joint_names=_names(args.joint_names))
            print(f"{args.out}: {res.data.n} poses ({res.n_dropped} of {res.n_tracker} tracker messages without a "
                  f"joint state within {args.tolerance:g} s, dropped; largest gap {1e3 * res.max_dt_s:.2f} ms; "
                  f"times: {res.clock})")
        elif args.what == "mobile":
            from manipcal.io.rosbag import mobile_session_from_bag
            from manipcal.mobile_arm.model import load_mobile

            mm = load_mobile(args.urdf, args.tip)
            check_overwrite("OUT", [args.out], {"BAG": args.bag, "--urdf": mm.urdf_path}, force=args.force)
            res = mobile_session_from_bag(args.bag, mm, args.out, wheel_topic=args.wheel_topic,
                                          arm_topic=args.arm_topic, tracker_topic=args.tracker_topic,
                                          tolerance_s=args.tolerance, wheel_joints=_names(args.wheel_joints),
                                          joint_names=_names(args.joint_names))
            print(f"{args.out}: {res.n_rows} rows, {res.n_tracker - res.n_dropped} measured ({res.n_dropped} of "
                  f"{res.n_tracker} tracker messages without a row within {args.tolerance:g} s, dropped; "
                  f"times: {res.clock})")
        else:
            from manipcal.mobile.model import load_spec
            from manipcal.io.rosbag import base_session_from_bags

            res = base_session_from_bags(args.bags, args.out, load_spec(args.spec), joint_topic=args.joint_topic,
                                         pose_topic=args.pose_topic, wheel_joints=_names(args.wheel_joints),
                                         tolerance_s=args.tolerance, side_m=args.side, force=args.force,
                                         inputs={"--spec": args.spec} if Path(args.spec).is_file() else None)
            print(f"{res.session_dir}: {len(res.n_cycles)} runs, {sum(res.n_cycles)} cycles "
                  f"({sum(res.n_dropped)} without a ground-truth pose within {args.tolerance:g} s, dropped; "
                  f"times: {res.clock})")
    except CalibrationError as exc:
        print(f"import_rosbag.py {args.what}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
