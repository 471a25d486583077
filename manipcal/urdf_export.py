"""The calibrated URDF: the geometric part of a calibration folded into the joint origins.

Error frame i (the twist after joint i, see :mod:`manipcal.effects.error_frames`) right-multiplies
the origin of joint i+1, and for the last joint the origin of the last fixed joint on the way to
the tip link; a joint offset of joint j becomes a rotation about j's axis right-multiplied on j's
origin (``origin * R(axis, offset) * R(axis, q) = origin * R(axis, q + offset)``). The reflector
is added as a fixed link ``reflector`` on the tip (oriented as the probe when orientations were
fitted). Non-geometric effects (compliance,
transmission, backlash, thermal, learned) have no URDF form and are left out; the registration
belongs to the measurement set-up, not the robot. Written with yourdfpy.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import yourdfpy

from .calibration import Calibration
from .errors import CalibrationError
from .io import atomic_path


def _geometric_twists(cal: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Error twists per frame (n, 6) and joint offsets (n,) of a calibration."""
    model = cal.model
    n = model.robot.n_joints
    twists = np.zeros((n, 6))
    offsets = np.zeros(n)
    for e, sl in zip(model.effects, model.effect_slices()):
        if e.name == "geometry":
            twists += e.constant_frame_map(n) @ cal.x[sl]
        elif e.name == "joint_offset":
            offsets[e.joint - 1] += cal.x[sl][0]
    return twists, offsets


def write_calibrated_urdf(cal: Calibration, path) -> None:
    """Write the calibrated URDF atomically.

    Parameters
    ----------
    cal : Calibration
    path : str or Path

    Raises
    ------
    CalibrationError
        When the last error frame cannot be folded (the tip link is the last joint's child
        itself, with no fixed joint to carry it) while it is non-zero.
    """
    robot = cal.model.robot
    urdf = yourdfpy.URDF.load(str(robot.urdf_path), build_scene_graph=False, load_meshes=False)
    joints = {j.name: j for j in urdf.robot.joints}
    twists, offsets = _geometric_twists(cal)
    n = robot.n_joints
    names = robot.joint_names
    for i, name in enumerate(names):
        j = joints[name]
        M = np.asarray(j.origin if j.origin is not None else np.eye(4), dtype=float)
        if i > 0:
            M = M @ pin.exp6(twists[i - 1]).homogeneous
        if offsets[i]:
            axis = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=float)
            R = np.eye(4)
            R[:3, :3] = pin.exp3(axis / np.linalg.norm(axis) * offsets[i])
            M = M @ R
        j.origin = M
    # last error frame: on the last fixed joint between the last chain joint's child and the tip link
    tip_link = robot.model.frames[robot.tip_id].name
    by_child = {j.child: j for j in urdf.robot.joints}
    last = joints[names[-1]]
    fixed_chain = []
    link = tip_link
    while link in by_child and by_child[link].name != last.name:
        fixed_chain.append(by_child[link])
        link = by_child[link].parent
    if np.any(twists[n - 1]):
        if not fixed_chain:
            raise CalibrationError(
                f"{robot.urdf_path}: the tip {tip_link!r} is the child link of {last.name!r}; the last "
                "error frame has no fixed joint to fold into")
        fj = fixed_chain[0]  # the joint whose child is the tip link
        fj.origin = np.asarray(fj.origin if fj.origin is not None else np.eye(4)) @ pin.exp6(twists[n - 1]).homogeneous
    # reflector
    sl = cal.model.tool_slice
    tool = cal.x[sl]
    if tip_link in {l.name for l in urdf.robot.links}:
        T = np.eye(4)
        T[:3, 3] = tool
        if cal.model.orientation:  # the probe frame's measured orientation
            T[:3, :3] = pin.exp3(cal.x[sl.stop: sl.stop + 3])
        urdf.robot.links.append(yourdfpy.Link(name="reflector"))
        urdf.robot.joints.append(yourdfpy.Joint(name="reflector_joint", type="fixed", parent=tip_link,
                                                child="reflector", origin=T))
    with atomic_path(path) as tmp:
        urdf.write_xml_file(str(tmp))
