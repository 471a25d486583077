"""A mobile manipulator as one Pinocchio model: planar root, wheels, and the arm of a URDF.

The platform frame is the URDF's root link (``base_footprint`` of the TIAGo and of
``urdf/iiwa7_omni.urdf``, ``base_link`` of the Sweeper): on the floor, x forward, z up. The
wheels are read off the URDF's wheel joints the way the base machinery models them
(:mod:`manipcal.mobile.model`): the centre ``(x_i, y_i)`` and the height ``r_i`` of each wheel
joint at the neutral pose, the rolling direction ``u_i = a_i x z`` of its joint axis ``a_i``
(a positive rotation about ``a_i`` of a wheel touching the floor at ``-r_i z`` rolls the base
along ``u_i``), the wheel kind from the joint's name (``omni`` in it: free rollers). The arm is
the chain from the root to the tip (:func:`manipcal.arm.robot.load_robot`); its joints 1..n are the
``q1..qN`` columns of a session.

:attr:`MobileManipulator.model` is the one Pinocchio model of the whole robot: the planar root
joint (x, y, theta) carrying the wheels where the base machinery puts them
(:func:`manipcal.mobile.model.model_from_geometry`) and the arm appended to the root body
(``pin.appendModel``). The arm's weight that tilts the platform is computed on it
(:meth:`MobileManipulator.gravity_moment`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import CalibrationError
from ..mobile.model import BaseSpec, Wheel, checked_spec, model_from_geometry
from ..effects.wheels import WheelGeometry
from ..io.resources import data_dir
from ..arm.robot import Robot, resolve_urdf, robot_from_urdf_text

__all__ = ["MobileManipulator", "MOBILE_ROBOTS", "load_mobile", "spec_from_urdf", "GRAVITY"]

#: Standard gravity [m/s^2].
GRAVITY = 9.80665

#: Mobile manipulators known by name: (URDF name or file of ``urdf/``, tip frame, wheel joints in
#: the order of the ``w1..wW`` columns). The TIAGo's order is the issue's (left, right); the
#: Sweeper's is its paper's motor order (motor 1 right, motor 2 left; mobile/robots/sweeper.toml).
MOBILE_ROBOTS = {
    "tiago": ("tiago", "arm_tool_link", ("wheel_left_joint", "wheel_right_joint")),
    "iiwa7_omni": ("iiwa7_omni.urdf", "flange", ("omni_wheel_1_joint", "omni_wheel_2_joint", "omni_wheel_3_joint")),
    "sweeper": ("sweeper.urdf", "gripper1", ("wheel_right_joint", "wheel_left_joint")),
}


def _urdf_path(name: str) -> tuple[Path, str | None]:
    if name.endswith(".urdf") and not Path(name).is_file() and (data_dir("urdf") / name).is_file():
        return data_dir("urdf") / name, None
    return resolve_urdf(name)


def spec_from_urdf(full: pin.Model, wheel_joints, name: str, where: str) -> BaseSpec:
    """The wheels of a URDF as a :class:`~manipcal.mobile.model.BaseSpec` (module docstring).

    Parameters
    ----------
    full : pin.Model
        The whole URDF (fixed root), wheels included.
    wheel_joints : sequence of str
        Wheel joint names, in encoder-column order.
    name : str
    where : str
        The file, named in errors.

    Returns
    -------
    BaseSpec
        Positions and diameters [m], yaws [rad]; ``kind`` ``"omni"`` for a joint named ``*omni*``.
    """
    data = full.createData()
    pin.forwardKinematics(full, data, pin.neutral(full))
    wheels = []
    for jn in wheel_joints:
        if not full.existJointName(jn):
            raise CalibrationError(f"{where}: no wheel joint named {jn!r}; joints: {', '.join(full.names[1:])}")
        j = full.getJointId(jn)
        M = data.oMi[j]
        axis = M.rotation @ _joint_axis(full.joints[j])
        u = np.cross(axis, [0.0, 0.0, 1.0])
        if np.linalg.norm(u) < 1e-6:
            raise CalibrationError(f"{where}: wheel joint {jn!r} turns about a vertical axis: not a wheel")
        r = float(M.translation[2])
        if not r > 0:
            raise CalibrationError(f"{where}: wheel joint {jn!r} sits {r} m above the root frame; expected the root "
                                   "link on the floor and the wheel centre above it (its height is the radius)")
        wheels.append(Wheel(jn, float(M.translation[0]), float(M.translation[1]), float(np.arctan2(u[1], u[0])),
                            2.0 * r, "omni" if "omni" in jn.lower() else "fixed"))
    drive = "diff" if len(wheels) == 2 else f"omni{len(wheels)}" if len(wheels) in (3, 4) else "omni"
    return checked_spec(BaseSpec(name, drive, tuple(wheels)), where)


def _joint_axis(joint) -> np.ndarray:
    """The rotation axis of a 1-DoF revolute (or continuous) Pinocchio joint, in its frame."""
    short = joint.shortname()
    aligned = {f"JointModel{kind}{c}": np.eye(3)[k] for k, c in enumerate("XYZ") for kind in ("R", "RUB")}
    if short in aligned:
        return aligned[short]
    if short in ("JointModelRevoluteUnaligned", "JointModelRevoluteUnboundedUnaligned"):
        return np.asarray(joint.axis, dtype=float)
    raise CalibrationError(f"a joint of type {short} is not a wheel (revolute) joint")


@dataclass(frozen=True, eq=False)
class MobileManipulator:
    """An arm on a wheeled platform (module docstring). Immutable.

    Attributes
    ----------
    name : str
    robot : Robot
        The arm chain from the platform frame to the tip.
    spec : BaseSpec
        The wheels, in column order.
    urdf_path : Path
    support : ndarray, shape (2,) [m]
        Centre of the support polygon in the platform frame (the mean of the wheel contact
        points): the point the platform tilts about.
    """

    name: str
    robot: Robot
    spec: BaseSpec
    urdf_path: Path
    support: np.ndarray

    @property
    def n_wheels(self) -> int:
        return self.spec.n_wheels

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    @property
    def arm_root(self) -> np.ndarray:
        """Origin of the arm's first joint in the platform frame, shape (3,) [m]: the point the
        ``mount`` error frame turns about."""
        return np.array(self.robot.model.jointPlacements[1].translation, dtype=float)

    @cached_property
    def arm_mass(self) -> float:
        """Mass of the arm's links (joints 1..n, the URDF's) [kg]."""
        return float(sum(self.robot.model.inertias[j].mass for j in range(1, self.robot.model.njoints)))

    @cached_property
    def model(self) -> pin.Model:
        """The one Pinocchio model: planar root, wheels, arm (module docstring). Configuration
        ``[x, y, cos theta, sin theta, wheel angles..., arm joints...]``."""
        spec = self.spec
        geo = WheelGeometry.nominal(spec)
        base = model_from_geometry(spec, geo)
        root_frame = base.addFrame(pin.Frame("platform", 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        return pin.appendModel(base, self.robot.model, root_frame, pin.SE3.Identity())

    @cached_property
    def arm_q_slice(self) -> slice:
        """Where the arm's joints sit in :attr:`model`'s configuration."""
        start = self.model.joints[self.model.getJointId(self.robot.joint_names[0])].idx_q
        return slice(start, start + self.n_joints)

    def configuration(self, pose: np.ndarray, q_arm: np.ndarray, wheels: np.ndarray | None = None) -> np.ndarray:
        """:attr:`model`'s configuration of one sample: base pose (x, y [m], theta [rad]), arm
        joints (n,) [rad or m], wheel angles (W,) [rad] (zero by default)."""
        q = pin.neutral(self.model)
        q[:4] = [pose[0], pose[1], np.cos(pose[2]), np.sin(pose[2])]
        for i in range(self.n_wheels):
            q[self.model.joints[self.model.getJointId(f"wheel{i + 1}")].idx_q] = 0.0 if wheels is None else wheels[i]
        q[self.arm_q_slice] = q_arm
        return q

    def arm_com(self, q: np.ndarray) -> np.ndarray:
        """Centre of mass of the whole arm in the platform frame, shape (N, 3) [m], computed on
        :attr:`model` (the arm's subtree, the base pose at the origin).

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad or m]
        """
        model = self.model
        data = model.createData()
        j1 = model.getJointId(self.robot.joint_names[0])
        out = np.empty((len(q), 3))
        for k, qa in enumerate(np.atleast_2d(q)):
            pin.centerOfMass(model, data, self.configuration(np.zeros(3), qa), True)
            # data.com[j] is the subtree's centre of mass in joint j's frame (checked against the
            # mass-weighted mean of the links' centres in tests/test_mobile_arm_model.py)
            out[k] = data.oMi[j1].act(data.com[j1])
        return out

    def gravity_moment(self, q: np.ndarray) -> np.ndarray:
        """The arm's gravity moment about the support centre, (roll, pitch) per pose, shape (N, 2)
        [N m]: ``(c - s) x m g`` with g = -:data:`GRAVITY` z, i.e. ``(-m g (c_y - s_y), m g (c_x - s_x))``.
        """
        c = self.arm_com(q)
        mg = self.arm_mass * GRAVITY
        return np.stack([-mg * (c[:, 1] - self.support[1]), mg * (c[:, 0] - self.support[0])], axis=1)


def load_mobile(name: str, tip: str | None = None, wheels=None) -> MobileManipulator:
    """A mobile manipulator by name (:data:`MOBILE_ROBOTS`) or URDF path.

    Parameters
    ----------
    name : str
        ``tiago``, ``iiwa7_omni``, ``sweeper`` or a URDF file whose root link lies on the floor.
    tip : str, optional
        Tip frame (the named robot's by default; required for a path).
    wheels : sequence of str, optional
        Wheel joints in column order (default: the named robot's; for a path, its continuous
        joints named ``*wheel*``, in URDF order).

    Returns
    -------
    MobileManipulator
    """
    if name in MOBILE_ROBOTS:
        urdf, tip0, wheels0 = MOBILE_ROBOTS[name]
        path, _ = _urdf_path(urdf)
        tip, wheels = tip or tip0, wheels or wheels0
    else:
        path, _ = resolve_urdf(name)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the URDF ({exc})") from None
    full = pin.buildModelFromXML(text)
    if wheels is None:
        wheels = [full.names[j] for j in range(1, full.njoints)
                  if "wheel" in full.names[j].lower() and full.joints[j].nq == 2]
        if not wheels:
            raise CalibrationError(f"{path}: no continuous joint named *wheel*: name the wheel joints")
    if tip is None:
        raise CalibrationError(f"{path}: name the tip frame (--tip)")
    robot = robot_from_urdf_text(text, path, tip, name)
    spec = spec_from_urdf(full, wheels, name, str(path))
    return MobileManipulator(name, robot, spec, path, spec.positions.mean(axis=0))
