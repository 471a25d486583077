"""Robot descriptions: a URDF (by path or by example-robot-data name) reduced to one serial chain.

A :class:`Robot` is immutable: the Pinocchio model reduced to the actuated joints between the
root and the chosen tip frame (every other joint is locked at zero), the tip frame's id and the
joint names and limits in chain order. Algorithms create their own ``pin.Data`` workspaces.
"""
from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import CalibrationError
from ..io.resources import data_dir

#: Range given to a URDF ``continuous`` joint [rad] when the URDF states no limits: one turn
#: each way. Pinocchio models a continuous joint by (cos q, sin q) (two coordinates); the
#: calibration needs one angle per joint, so such joints are read as revolute joints.
CONTINUOUS_RANGE = 2.0 * np.pi

#: example-robot-data names -> (path inside its ``robots`` folder, default tip frame).
_ERD_ROBOTS = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", "tool0"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link7"),
    "z1": ("z1_description/urdf/z1.urdf", "link06"),
    # the arm of the Tiago mobile manipulator, from its prismatic torso lift (the base's wheels
    # are off the chain and locked)
    "tiago": ("tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link"),
}
#: Names of the URDFs of this project -> (file in ``urdf/``, shipped in the package by
#: :func:`manipcal.io.resources.data_dir`, default tip frame).
_PROJECT_ROBOTS = {"iiwa7": ("iiwa7.urdf", "flange")}
#: The robots known by name (``--urdf iiwa7``); anything else is a URDF path.
ROBOT_NAMES = (*_PROJECT_ROBOTS, *_ERD_ROBOTS)


def example_robot_data_dir() -> Path:
    """Folder holding example-robot-data's robot descriptions (``.../robots``).

    Asked of the installed distribution's own file list (its metadata), not guessed from a
    folder layout. example-robot-data's ``getModelPath`` cannot be used: the PyPI wheel of
    example-robot-data (6.0.0) ships the descriptions and no Python module, and the separate
    ``example-robot-data-loaders`` wheel that has ``getModelPath`` pins example-robot-data 5.0.0,
    is built for one Python version, and bakes its build machine's folder into ``path.py``
    (checked 2026-12-22).
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover - install problem
        raise CalibrationError("example-robot-data is not installed: pip install example-robot-data") from exc
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    if not path.is_dir():  # pragma: no cover - layout change upstream
        raise CalibrationError(f"example-robot-data is installed but {path} is missing")
    return path


def resolve_urdf(urdf: str | Path) -> tuple[Path, str | None]:
    """A URDF path and its default tip frame from a path or a known robot name.

    Parameters
    ----------
    urdf : str or Path
        A path to a ``.urdf`` file, a project robot name (``iiwa7``) or an example-robot-data
        name (``ur10``, ``ur5``, ``panda``, ...).

    Returns
    -------
    path : Path
    default_tip : str or None
    """
    key = str(urdf)
    if key in _PROJECT_ROBOTS:
        name, tip = _PROJECT_ROBOTS[key]
        return data_dir("urdf") / name, tip
    if key in _ERD_ROBOTS:
        rel, tip = _ERD_ROBOTS[key]
        return example_robot_data_dir() / rel, tip
    path = Path(urdf)
    if not key.strip():
        raise CalibrationError(f"URDF {key!r}: an empty name, expected a URDF file or a known robot name "
                               f"({', '.join(sorted(_PROJECT_ROBOTS) + sorted(_ERD_ROBOTS))})")
    if not path.is_file():
        known = sorted(_PROJECT_ROBOTS) + sorted(_ERD_ROBOTS)
        raise CalibrationError(f"{urdf}: no such URDF file, and not a known robot name ({', '.join(known)})")
    return path, None


@dataclass(frozen=True, eq=False)
class Robot:
    """One serial chain of a URDF, as a Pinocchio model.

    Attributes
    ----------
    model : pin.Model
        Reduced model: its joints 1..n are exactly the chain's 1-DoF joints, in order.
    tip : str
        Name of the tip frame (the flange or ``tool0``).
    tip_id : int
        Frame id of ``tip`` in ``model``.
    joint_names : tuple of str, length n
    lower, upper : ndarray, shape (n,) [rad or m]
        Joint limits from the URDF.
    urdf_path : Path
        The URDF the model was built from (with ``kinematics``: the URDF that gave the joint
        limits and the collision geometry).
    source_name : str
        What the user asked for (path or robot name), kept for ``calibration.json``.
    kinematics : manipcal.io.ur_kinematics.URKinematics or None
        The Universal Robots kinematics file whose six entries are the joint origins
        (:func:`manipcal.io.ur_kinematics.ur_robot`), None for a model read from ``urdf_path`` alone.
    text : str or None
        The URDF text the model was built from when it is not the file at ``urdf_path``.
    """

    model: pin.Model
    tip: str
    tip_id: int
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    urdf_path: Path
    source_name: str
    kinematics: object = None
    text: str | None = None

    @property
    def n_joints(self) -> int:
        return self.model.nq

    def urdf_text(self) -> str:
        """The URDF text the model was built from (``text``, else the file at ``urdf_path``)."""
        return self.text if self.text is not None else Path(self.urdf_path).read_text(encoding="utf-8")

    def joint_types(self) -> list[str]:
        """``"revolute"`` or ``"prismatic"`` per chain joint."""
        out = []
        for j in self.model.joints[1:]:
            out.append("prismatic" if j.shortname().startswith("JointModelP") else "revolute")
        return out

    def tip_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal poses of the tip frame in the root frame (``oMf`` per configuration).

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad]

        Returns
        -------
        translation : ndarray, shape (N, 3) [m]
        rotation : ndarray, shape (N, 3, 3)
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        data = self.model.createData()
        t, R = np.empty((len(q), 3)), np.empty((len(q), 3, 3))
        for k, qk in enumerate(q):
            pin.framesForwardKinematics(self.model, data, qk)
            oMf = data.oMf[self.tip_id]
            t[k], R[k] = oMf.translation, oMf.rotation
        return t, R

    def tip_positions(self, q: np.ndarray, tool_in_tip: np.ndarray | None = None) -> np.ndarray:
        """Nominal positions of a point of the tip frame in the root frame.

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad]
        tool_in_tip : ndarray, shape (3,) [m], optional
            The point in the tip frame (the reflector); the tip frame's origin by default.

        Returns
        -------
        ndarray, shape (N, 3) [m]
        """
        t, R = self.tip_poses(q)
        tool = np.zeros(3) if tool_in_tip is None else np.asarray(tool_in_tip, dtype=float)
        return t + R @ tool


def continuous_as_revolute(text: str) -> str | None:
    """The URDF with every ``continuous`` joint made ``revolute``, or None when it has none.

    A continuous joint keeps its ``<limit>`` bounds when it states them (example-robot-data's
    Kinova: +-2 pi), else gets +-:data:`CONTINUOUS_RANGE`; ``effort`` and ``velocity`` are kept
    or set to 0 (they do not enter the calibration).
    """
    import xml.etree.ElementTree as ET

    if "continuous" not in text:
        return None
    root = ET.fromstring(text)
    joints = [j for j in root.iter("joint") if j.get("type") == "continuous"]
    if not joints:
        return None
    for joint in joints:
        joint.set("type", "revolute")
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        if limit.get("lower") is None or limit.get("upper") is None:
            limit.set("lower", repr(-CONTINUOUS_RANGE))
            limit.set("upper", repr(CONTINUOUS_RANGE))
        limit.set("effort", limit.get("effort", "0"))
        limit.set("velocity", limit.get("velocity", "0"))
    return ET.tostring(root, encoding="unicode")


def load_robot(urdf: str | Path, tip: str | None = None) -> Robot:
    """Load a URDF into Pinocchio, reduced to the chain from the root to ``tip``.

    Parameters
    ----------
    urdf : str or Path
        URDF path or robot name, see :func:`resolve_urdf`.
    tip : str, optional
        Tip frame name; the robot's default (``flange``, ``tool0``...) when omitted.

    Returns
    -------
    Robot

    Raises
    ------
    CalibrationError
        Unreadable URDF, unknown tip frame, or a chain joint that is not 1-DoF revolute or
        prismatic.

    Notes
    -----
    URDF ``continuous`` joints are read as revolute joints (:func:`continuous_as_revolute`):
    one angle each, limits from the URDF or +-:data:`CONTINUOUS_RANGE`. A Universal Robots arm
    whose joint origins come from its kinematics file: :func:`manipcal.io.ur_kinematics.ur_robot`.
    """
    path, default_tip = resolve_urdf(urdf)
    try:
        text = path.read_bytes().decode("utf-8-sig")     # a BOM is no part of the XML
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: cannot read the URDF (not UTF-8 text, byte {exc.start})") from None
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the URDF ({exc.strerror or exc})") from None
    return robot_from_urdf_text(text, path, tip or default_tip, str(urdf))


def robot_from_urdf_text(text: str, path: Path, tip: str | None, source_name: str, kinematics=None,
                         keep_text: bool = False) -> Robot:
    """The :class:`Robot` of a URDF's text, reduced to the chain from the root to ``tip``.

    Parameters
    ----------
    text : str
        The URDF.
    path : Path
        Where it comes from (named in errors, kept as ``Robot.urdf_path``).
    tip : str or None
        Tip frame name (None: an error listing the frames).
    source_name : str
        What the user asked for, kept as ``Robot.source_name``.
    kinematics : manipcal.io.ur_kinematics.URKinematics, optional
        Kept as ``Robot.kinematics``.
    keep_text : bool
        Keep ``text`` as ``Robot.text`` (it is not the file at ``path``).

    Returns
    -------
    Robot
    """
    try:
        xml = continuous_as_revolute(text)
        full = pin.buildModelFromXML(xml if xml is not None else text)
    except Exception as exc:  # XML parser and Pinocchio errors alike
        raise CalibrationError(f"{path}: cannot read the URDF ({exc})") from exc
    if tip is None:
        raise CalibrationError(f"{path}: name the tip frame (--tip); frames: "
                               + ", ".join(f.name for f in full.frames))
    if not full.existFrame(tip):
        raise CalibrationError(f"{path}: no frame named {tip!r}; frames: "
                               + ", ".join(f.name for f in full.frames))
    parent = full.frames[full.getFrameId(tip)].parentJoint
    chain = [j for j in full.supports[parent] if j != 0]
    if not chain:
        raise CalibrationError(f"{path}: tip frame {tip!r} has no joint between it and the root; expected a "
                               "frame after at least one joint (--tip)")
    for j in chain:
        if full.joints[j].nq != 1 or full.joints[j].nv != 1:
            raise CalibrationError(
                f"{path}: joint {full.names[j]!r} on the chain to {tip!r} is a "
                f"{full.joints[j].shortname()}; only 1-DoF revolute or prismatic joints are supported"
            )
    locked = [j for j in range(1, full.njoints) if j not in chain]
    model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
    names = tuple(model.names[1:])
    return Robot(model=model, tip=tip, tip_id=model.getFrameId(tip), joint_names=names,
                 lower=np.array(model.lowerPositionLimit), upper=np.array(model.upperPositionLimit),
                 urdf_path=path, source_name=source_name, kinematics=kinematics,
                 text=text if keep_text else None)


def model_digest(robot: Robot) -> str:
    """SHA-256 of what a calibration of ``robot`` depends on in its URDF.

    The chain's joints (name, type, axis), their placements, the links' masses, centres of mass
    and inertias (the compliance's gravity torques) and the tip frame's placement, each rounded
    to 1e-9 of its unit (m, rad, kg, kg m^2; Pinocchio's reduction of the fixed joints composes
    placements, whose last bits, such as cos(pi/2) = 6e-17, may differ between versions).
    Meshes, colours, limits and comments do not enter it: editing them changes no fitted
    parameter's meaning.

    Parameters
    ----------
    robot : Robot

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    import hashlib

    m = robot.model

    def numbers(a) -> str:
        return ",".join(f"{v:.9f}" for v in np.round(np.asarray(a, dtype=float).ravel(), 9) + 0.0)   # + 0.0: no -0

    lines = []
    for j in range(1, m.njoints):
        joint = m.joints[j]
        axis = getattr(joint.extract(), "axis", None)
        inertia = m.inertias[j]
        lines.append(f"{m.names[j]};{joint.shortname()};{'' if axis is None else numbers(axis)};"
                     f"{numbers(m.jointPlacements[j].homogeneous[:3])};{numbers([inertia.mass])};"
                     f"{numbers(inertia.lever)};{numbers(inertia.inertia)}")
    lines.append(f"{robot.tip};{numbers(m.frames[robot.tip_id].placement.homogeneous[:3])}")
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()
