"""Universal Robots kinematics files: the factory calibration in, the calibrated geometry out.

The ROS 2 UR driver's ``ur_calibration`` package extracts a UR controller's calibration into a
YAML file that the UR description's URDF macro (``ur_macro.xacro``, parameter
``kinematics_parameters_file``) reads::

    kinematics:
      shoulder:  {x: 0, y: 0, z: 0.1273, roll: 0, pitch: 0, yaw: 0}
      upper_arm: {x: 0, y: 0, z: 0, roll: 1.570796327, pitch: 0, yaw: 0}
      forearm:   {...}
      wrist_1:   {...}
      wrist_2:   {...}
      wrist_3:   {...}
      hash: calib_17227329492635474227

Each entry is the origin of one joint (``shoulder`` of ``shoulder_pan_joint``, ... ``wrist_3``
of ``wrist_3_joint``), x, y, z [m] and three angles [rad], every joint turning about its child
link's z axis. :func:`ur_robot` builds that chain as the UR macro does (``base_link`` ->
``base_link_inertia`` turned by pi about z, the six joints, ``wrist_3_link`` -> ``flange`` ->
``tool0``), so the entries are the nominal model; :func:`write_calibrated_kinematics` writes a
calibration's geometric part back into the six entries.

Angle convention (decided by forward kinematics): ``ur_calibration`` writes each entry's rotation
with Eigen's ``eulerAngles(0, 1, 2)``, whose angles compose as R = Rx(roll) Ry(pitch) Rz(yaw)
(rotations about the moving axes), while URDF reads ``rpy`` as R = Rz(yaw) Ry(pitch) Rx(roll)
(fixed axes). Both agree on the nominal entries (one angle each, or wrist_3's pi/2, pi, pi), and
differ on a calibrated one: an upper_arm of roll ~pi/2 and yaw theta is Rx(pi/2) Rz(theta) (joint
2's zero moved by theta) in the first reading, Rx(pi/2) Ry(theta) (its axis tilted by theta) in
the second. On a UR10 DH chain with controller-like errors of 1 mrad and 1 mm per parameter, the
chain of the entries read as Rx Ry Rz reproduces the controller's DH forward kinematics to
1e-15 m; read as URDF rpy, tool0 is 1.5 mm off (the module's tests measure both). The
files are therefore read, and written, as Rx(roll) Ry(pitch) Rz(yaw), with Eigen's ranges (roll
in [0, pi], pitch and yaw in [-pi, pi]). The UR macro itself puts the three angles into
``<origin rpy>``; :func:`driver_reading_error` says how far that moves tool0 on a given file
(0.3 mm on a ur_calibration-style file of a calibrated UR10). A calibrated file leaves this module
with its link frames turned about their joint axes, which changes no forward kinematics, so that
both readings give the same tool0 (to 1e-8 m there): the driver and manipcal then see one robot.
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import CalibrationError
from .files import write_text_atomic

__all__ = ["UR_ENTRIES", "UR_JOINTS", "URKinematics", "driver_reading_error", "kinematics_report_line", "nominal_robot",
           "matrix_from_ur_angles", "read_ur_kinematics", "shipped_kinematics", "ur_angles_from_matrix",
           "ur_kinematics_from_json", "ur_robot", "ur_urdf_text", "calibrated_ur_kinematics",
           "write_calibrated_kinematics", "write_ur_kinematics"]

log = logging.getLogger(__name__)

#: The six entries of a kinematics file, in chain order.
UR_ENTRIES = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
#: The joint each entry is the origin of (the UR description's names, without a tf prefix).
UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")
#: The links of the chain: parent of joint 1, then the child of each joint.
UR_LINKS = ("base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
            "wrist_2_link", "wrist_3_link")
#: The keys of one entry: translation [m], then the three angles [rad].
ENTRY_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
#: Robots whose published nominal kinematics manipcal ships (``urdf/<name>_default_kinematics.yaml``).
SHIPPED = ("ur3", "ur5", "ur10")
#: Largest gap between an entry's translation component and the robot's nominal [m] before the
#: file is taken for another robot's: a factory calibration moves an entry by a millimetre or so,
#: the closest two UR models (UR3 / UR3e, wrist_1 z) differ by 19 mm.
ENTRY_TOLERANCE_M = 0.010
#: The same for the rotation of an entry [rad]: factory calibrations move them by milliradians.
ENTRY_TOLERANCE_RAD = 0.05
#: Largest tool0 distance from the URDF's nominal [m] over random configurations, for a URDF
#: that matches none of the shipped nominal files (the entry check is then not possible).
FK_TOLERANCE_M = 0.020


# -- angles ---------------------------------------------------------------------------------

def matrix_from_ur_angles(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The rotation of a kinematics entry: R = Rx(roll) Ry(pitch) Rz(yaw) (Eigen's ``eulerAngles(0, 1, 2)``).

    Parameters
    ----------
    roll, pitch, yaw : float [rad]

    Returns
    -------
    ndarray, shape (3, 3)
    """
    return pin.exp3(np.array([roll, 0.0, 0.0])) @ pin.exp3(np.array([0.0, pitch, 0.0])) @ pin.exp3(np.array([0.0, 0.0, yaw]))


def ur_angles_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """Angles (roll, pitch, yaw) [rad] with R = Rx(roll) Ry(pitch) Rz(yaw), in Eigen's ranges.

    Roll is in [0, pi], pitch and yaw in [-pi, pi], as Eigen's ``eulerAngles(0, 1, 2)`` returns
    them (a roll of -pi/2 is written pi/2 with pitch and yaw turned by pi, as ``ur_calibration``
    writes wrist_3). At pitch +-pi/2 the roll is set to 0 and the yaw takes the whole turn.

    Parameters
    ----------
    R : ndarray, shape (3, 3)

    Returns
    -------
    tuple of float [rad]
    """
    R = np.asarray(R, dtype=float)
    cb = np.hypot(R[1, 2], R[2, 2])
    if cb < 1e-12:   # gimbal lock: Rx(r) Ry(+-pi/2) Rz(y) depends on y +- r only
        return 0.0, float(np.arctan2(R[0, 2], cb)), float(np.arctan2(R[1, 0], R[1, 1]))
    a = np.arctan2(-R[1, 2], R[2, 2])
    b = np.arctan2(R[0, 2], cb)
    c = np.arctan2(-R[0, 1], R[0, 0])
    if a < 0:        # the other solution (a + pi, pi - b, c + pi), wrapped into Eigen's ranges
        a += np.pi
        b = np.pi - b if b >= 0 else -np.pi - b
        c = c - np.pi if c > 0 else c + np.pi
    return float(a), float(b), float(c)


def _origin(values) -> np.ndarray:
    """4x4 origin of one entry (x, y, z [m], roll, pitch, yaw [rad])."""
    M = np.eye(4)
    M[:3, 3] = values[:3]
    M[:3, :3] = matrix_from_ur_angles(*values[3:])
    return M


def _values(M: np.ndarray) -> tuple[float, ...]:
    """(x, y, z, roll, pitch, yaw) of a 4x4 origin."""
    return tuple(float(v) for v in M[:3, 3]) + ur_angles_from_matrix(M[:3, :3])


# -- the file --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class URKinematics:
    """The six joint origins of a Universal Robots kinematics file.

    Attributes
    ----------
    values : tuple of 6 tuples of 6 float
        Per entry (:data:`UR_ENTRIES`): x, y, z [m], roll, pitch, yaw [rad], as in the file.
    hash : str or None
        The file's ``hash`` (``ur_calibration`` writes the controller's calibration checksum).
    source : str
        The file it was read from (named in messages).
    """

    values: tuple
    hash: str | None
    source: str

    @property
    def origins(self) -> np.ndarray:
        """The six joint origins, shape (6, 4, 4) [m]."""
        return np.array([_origin(v) for v in self.values])

    def same_values(self, other: "URKinematics") -> bool:
        return self.values == other.values

    def to_json(self) -> dict:
        return {"file": self.source, "hash": self.hash,
                "entries": {e: dict(zip(ENTRY_KEYS, v)) for e, v in zip(UR_ENTRIES, self.values)}}


def ur_kinematics_from_json(d, where: str) -> URKinematics:
    """A :class:`URKinematics` from :meth:`URKinematics.to_json` (``calibration.json``'s robot).

    Raises
    ------
    CalibrationError
        Naming ``where`` and the entry or key that is missing or not a finite number.
    """
    if not isinstance(d, dict) or not isinstance(d.get("entries"), dict):
        raise CalibrationError(f"{where}: expected {{'file', 'hash', 'entries': {{shoulder: {{x, ...}}, ...}}}}")
    values = []
    for e in UR_ENTRIES:
        entry = d["entries"].get(e)
        if not isinstance(entry, dict):
            raise CalibrationError(f"{where}: entries.{e}: missing")
        row = []
        for k in ENTRY_KEYS:
            v = entry.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise CalibrationError(f"{where}: entries.{e}.{k}: expected a finite number, got {v!r}")
            row.append(float(v))
        values.append(tuple(row))
    h = d.get("hash")
    return URKinematics(tuple(values), h if isinstance(h, str) else None, str(d.get("file", where)))


def shipped_kinematics(name: str) -> Path:
    """The shipped file of a robot's published nominal kinematics (``ur3``, ``ur5``, ``ur10``)."""
    from .resources import data_dir

    return data_dir("urdf") / f"{name}_default_kinematics.yaml"


def _scalar(node, where: str, path: Path):
    """A YAML plain scalar as a finite float, else a CalibrationError naming file, key and line."""
    import yaml

    line = f" (line {node.start_mark.line + 1})"
    if not isinstance(node, yaml.ScalarNode):
        raise CalibrationError(f"{path}: {where}{line}: expected a number, got a {type(node).__name__[:-4].lower()}")
    try:
        # a plain scalar: YAML 1.2 (yaml-cpp, which writes these files) reads 1e-07 as a number
        # where PyYAML's YAML 1.1 reads a string; a quoted one is text
        v = float(node.value) if node.style is None else None
    except ValueError:
        v = None
    if v is None or not np.isfinite(v):
        raise CalibrationError(f"{path}: {where}{line}: expected a finite number, got {node.value!r}")
    return v


def _mapping(node, where: str, path: Path) -> dict:
    """A YAML mapping node as {key: value node}, duplicate keys refused."""
    import yaml

    line = f" (line {node.start_mark.line + 1})"
    if not isinstance(node, yaml.MappingNode):
        raise CalibrationError(f"{path}: {where}{line}: expected a mapping of keys, got {node.value!r}"
                               if isinstance(node, yaml.ScalarNode) else
                               f"{path}: {where}{line}: expected a mapping of keys")
    out = {}
    for k, v in node.value:
        if k.value in out:
            raise CalibrationError(f"{path}: {where}.{k.value} (line {k.start_mark.line + 1}): given twice")
        out[k.value] = v
    return out


def read_ur_kinematics(path) -> URKinematics:
    """Read a ``ur_calibration`` kinematics YAML (the layout of the module docstring).

    Parameters
    ----------
    path : str or Path
        The file, or ``ur3``, ``ur5``, ``ur10``: the published nominal shipped with manipcal.

    Returns
    -------
    URKinematics

    Raises
    ------
    CalibrationError
        No such file, not YAML, no ``kinematics`` mapping, an entry or key missing, unknown or
        given twice, a value that is not a finite number or an angle beyond +-2 pi (degrees?),
        naming the file, the key (``kinematics.wrist_1.z``) and its line.
    """
    import yaml

    if str(path) in SHIPPED and not Path(path).exists():
        path = shipped_kinematics(str(path))
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"--kinematics {path}: cannot read the kinematics file ({exc}); expected a "
                               f"ur_calibration YAML file or one of {', '.join(SHIPPED)}") from None
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise CalibrationError(f"{path}: not readable as YAML{where}: {getattr(exc, 'problem', exc)}") from None
    layout = "kinematics: shoulder, upper_arm, forearm, wrist_1, wrist_2, wrist_3 ({x, y, z, roll, pitch, yaw} each), hash"
    if root is None or not isinstance(root, yaml.MappingNode):
        raise CalibrationError(f"{path}: expected the ur_calibration layout ({layout})")
    top = _mapping(root, "file", path)
    if "kinematics" not in top:
        raise CalibrationError(f"{path}: kinematics: missing; expected the ur_calibration layout ({layout})")
    kin = _mapping(top["kinematics"], "kinematics", path)
    for key in kin:
        if key not in UR_ENTRIES and key != "hash":
            raise CalibrationError(f"{path}: kinematics.{key} (line {kin[key].start_mark.line + 1}): not an entry "
                                   f"of a UR kinematics file; expected {', '.join(UR_ENTRIES)} and hash")
    values = []
    for e in UR_ENTRIES:
        if e not in kin:
            raise CalibrationError(f"{path}: kinematics.{e}: missing; expected the six entries "
                                   f"{', '.join(UR_ENTRIES)}, each {{x, y, z [m], roll, pitch, yaw [rad]}}")
        entry = _mapping(kin[e], f"kinematics.{e}", path)
        for key in entry:
            if key not in ENTRY_KEYS:
                raise CalibrationError(f"{path}: kinematics.{e}.{key} (line {entry[key].start_mark.line + 1}): "
                                       f"unknown key; expected {', '.join(ENTRY_KEYS)}")
        row = []
        for key in ENTRY_KEYS:
            if key not in entry:
                raise CalibrationError(f"{path}: kinematics.{e}.{key}: missing; expected x, y, z [m] and roll, "
                                       "pitch, yaw [rad]")
            v = _scalar(entry[key], f"kinematics.{e}.{key}", path)
            if key in ("roll", "pitch", "yaw") and abs(v) > 2 * np.pi + 1e-9:
                raise CalibrationError(f"{path}: kinematics.{e}.{key} (line {entry[key].start_mark.line + 1}): "
                                       f"{v!r} rad is more than a turn; expected radians (degrees?)")
            row.append(v)
        values.append(tuple(row))
    h = None
    if "hash" in kin:
        node = kin["hash"]
        if not isinstance(node, yaml.ScalarNode):
            raise CalibrationError(f"{path}: kinematics.hash (line {node.start_mark.line + 1}): expected a "
                                   "text such as calib_17227329492635474227")
        h = node.value
    return URKinematics(tuple(values), h, str(path))


def _number(v: float) -> str:
    """A float as YAML that PyYAML (YAML 1.1, which xacro uses) and YAML 1.2 both read back as the
    same double: repr, with a ``.0`` where an exponent form has no dot (``1e-05`` is text to PyYAML)."""
    s = repr(float(v) + 0.0)   # + 0.0: -0.0 is written 0.0
    if "e" in s and "." not in s:
        m, e = s.split("e")
        s = f"{m}.0e{e}"
    return s


def write_ur_kinematics(path, kin: URKinematics, comment: str = "") -> None:
    """Write ``kin`` in the ``ur_calibration`` layout, atomically, with ``comment`` as ``#`` lines on top.

    Parameters
    ----------
    path : str or Path
    kin : URKinematics
    comment : str
        Lines put before the data, each prefixed by ``# ``.
    """
    lines = [f"# {c}".rstrip() for c in comment.splitlines()]
    lines.append("kinematics:")
    for e, v in zip(UR_ENTRIES, kin.values):
        lines.append(f"  {e}:")
        lines += [f"    {k}: {_number(x)}" for k, x in zip(ENTRY_KEYS, v)]
    if kin.hash is not None:
        lines.append(f"  hash: {kin.hash}")
    write_text_atomic(path, "\n".join(lines) + "\n")


# -- the chain -------------------------------------------------------------------------------

def ur_urdf_text(kin: URKinematics, limits, prefix: str = "", name: str = "ur") -> str:
    """The UR description's joint chain as a URDF, with the six entries of ``kin`` as joint origins.

    The chain of ``ur_macro.xacro``: ``base_link`` -> ``base_link_inertia`` (pi about z), the six
    revolute joints about their child link's z, ``wrist_3_link`` -> ``flange`` (rpy 0, -pi/2,
    -pi/2) -> ``tool0`` (rpy pi/2, 0, pi/2), and ``base_link`` -> ``base`` (pi about z: the
    controller's base frame). Kinematics only: no meshes, no inertias.

    Parameters
    ----------
    kin : URKinematics
    limits : array_like, shape (6, 2) [rad]
        Lower and upper limit of each joint.
    prefix : str
        The tf prefix of every link and joint name.
    name : str
        The robot's name.

    Returns
    -------
    str
    """
    from xml.sax.saxutils import quoteattr

    def fmt(v):
        return " ".join(repr(float(x)) for x in v)

    def fixed(jname, parent, child, rpy):
        return (f'  <joint name="{prefix}{jname}" type="fixed">\n    <parent link="{prefix}{parent}"/>\n'
                f'    <child link="{prefix}{child}"/>\n    <origin xyz="0 0 0" rpy="{fmt(rpy)}"/>\n  </joint>\n')

    pi = np.pi
    out = ['<?xml version="1.0"?>\n',
           f"<!-- manipcal: the joint chain of the Universal Robots ROS 2 description (ur_macro.xacro), with the "
           f"six joint origins of {kin.source.replace('--', '- -')} (hash {kin.hash}); angles read as "
           "Rx(roll) Ry(pitch) Rz(yaw) (manipcal.io.ur_kinematics). Kinematics only: no meshes, no inertias. -->\n",
           f"<robot name={quoteattr(name)}>\n"]
    for link in ("base_link", "base", *UR_LINKS, "flange", "tool0"):
        out.append(f'  <link name="{prefix}{link}"/>\n')
    out.append(fixed("base_link-base_fixed_joint", "base_link", "base", (0, 0, pi)))
    out.append(fixed("base_link-base_link_inertia", "base_link", "base_link_inertia", (0, 0, pi)))
    for k, (joint, M) in enumerate(zip(UR_JOINTS, kin.origins)):
        lo, hi = (float(v) for v in limits[k])
        out.append(f'  <joint name="{prefix}{joint}" type="revolute">\n'
                   f'    <parent link="{prefix}{UR_LINKS[k]}"/>\n    <child link="{prefix}{UR_LINKS[k + 1]}"/>\n'
                   f'    <origin xyz="{fmt(M[:3, 3])}" rpy="{fmt(pin.rpy.matrixToRpy(M[:3, :3]))}"/>\n'
                   f'    <axis xyz="0 0 1"/>\n'
                   f'    <limit lower="{lo!r}" upper="{hi!r}" effort="0" velocity="0"/>\n  </joint>\n')
    out.append(fixed("wrist_3-flange", "wrist_3_link", "flange", (0, -pi / 2, -pi / 2)))
    out.append(fixed("flange-tool0", "flange", "tool0", (pi / 2, 0, pi / 2)))
    out.append("</robot>\n")
    return "".join(out)


def _ur_joints(text: str, path: Path) -> tuple[str, np.ndarray]:
    """The tf prefix of a URDF's six UR joints and their limits (6, 2) [rad]."""
    from ..arm.robot import CONTINUOUS_RANGE
    from .urdf_xml import parse_urdf

    try:
        root = parse_urdf(text)
    except Exception as exc:  # the XML parser's errors
        raise CalibrationError(f"{path}: cannot read the URDF ({exc})") from None
    joints = {j.get("name"): j for j in root.findall("joint")}   # not <transmission>'s <joint>
    prefixes = [n[: -len(UR_JOINTS[0])] for n in joints if n and n.endswith(UR_JOINTS[0])]
    prefix = next((p for p in prefixes if all(p + j in joints for j in UR_JOINTS)), None)
    if prefix is None:
        raise CalibrationError(f"{path}: not a Universal Robots arm: --kinematics needs the joints "
                               f"{', '.join(UR_JOINTS)} (with any tf prefix); this URDF has "
                               f"{', '.join(n for n in joints if n) or 'none'}")
    limits = np.empty((6, 2))
    for k, name in enumerate(UR_JOINTS):
        j = joints[prefix + name]
        lim = j.find("limit")
        if j.get("type") not in ("revolute", "continuous"):
            raise CalibrationError(f"{path}: joint {prefix + name!r} is {j.get('type')!r}; expected revolute")
        try:
            limits[k] = [float(lim.get("lower")), float(lim.get("upper"))]
        except (AttributeError, TypeError, ValueError):
            if j.get("type") != "continuous":
                raise CalibrationError(f"{path}: joint {prefix + name!r}: expected <limit lower upper> [rad]") from None
            limits[k] = [-CONTINUOUS_RANGE, CONTINUOUS_RANGE]
    return prefix, limits


def _tool_poses(model: pin.Model, base: str, tip: str, joints, Q: np.ndarray) -> np.ndarray | None:
    """tool0 in base_link (N, 4, 4) of a full model at configurations Q (N, 6) of ``joints``, or
    None when the model lacks one of the frames."""
    if not (model.existFrame(base) and model.existFrame(tip)):
        return None
    data = model.createData()
    idx = [model.idx_qs[model.getJointId(j)] for j in joints]
    out = []
    for q6 in Q:
        q = pin.neutral(model)
        q[idx] = q6
        pin.framesForwardKinematics(model, data, q)
        out.append((data.oMf[model.getFrameId(base)].inverse() * data.oMf[model.getFrameId(tip)]).homogeneous)
    return np.array(out)


def _check_same_robot(kin: URKinematics, text: str, path: Path, prefix: str, limits, source_name: str) -> None:
    """Refuse the kinematics of another robot: each entry within :data:`ENTRY_TOLERANCE_M` /
    :data:`ENTRY_TOLERANCE_RAD` of the URDF's nominal (when the URDF is a shipped nominal's robot),
    else tool0 within :data:`FK_TOLERANCE_M` of the URDF's."""
    from ..arm.robot import continuous_as_revolute

    try:
        src = pin.buildModelFromXML(continuous_as_revolute(text) or text)
    except Exception:  # noqa: BLE001 - the URDF was read once already; no comparison then
        return
    joints = [prefix + j for j in UR_JOINTS]
    Q = np.random.default_rng(0).uniform(-np.pi, np.pi, (20, 6))
    T_src = _tool_poses(src, prefix + "base_link", prefix + "tool0", joints, Q)
    if T_src is None:
        log.info("%s: no %sbase_link / %stool0 frames: the kinematics file is not compared with it",
                 path, prefix, prefix)
        return

    def poses(k: URKinematics):
        return _tool_poses(pin.buildModelFromXML(ur_urdf_text(k, limits, prefix)), prefix + "base_link",
                           prefix + "tool0", joints, Q)

    for name in SHIPPED:   # the URDF's nominal, entry by entry, when it is a shipped robot's
        nominal = read_ur_kinematics(shipped_kinematics(name))
        if np.abs(poses(nominal)[:, :3, 3] - T_src[:, :3, 3]).max() > 1e-6:
            continue
        worst = None
        for e, M, M0 in zip(UR_ENTRIES, kin.origins, nominal.origins):
            for c, axis in enumerate("xyz"):
                gap = abs(M[c, 3] - M0[c, 3])
                if gap > ENTRY_TOLERANCE_M and (worst is None or gap > worst[0]):
                    worst = (gap, f"kinematics.{e}.{axis} = {M[c, 3]:.6g} m; the nominal {name.upper()} has "
                                  f"{M0[c, 3]:.6g} m, {gap * 1e3:.1f} mm away")
            ang = np.linalg.norm(pin.log3(M0[:3, :3].T @ M[:3, :3]))
            if ang > ENTRY_TOLERANCE_RAD and worst is None:
                worst = (ang, f"kinematics.{e}: rotated by {np.degrees(ang):.3g} deg from the nominal "
                              f"{name.upper()}'s")
        if worst is not None:
            raise CalibrationError(
                f"{kin.source}: {worst[1]} (a factory calibration moves an entry by millimetres and milliradians, "
                f"at most {ENTRY_TOLERANCE_M * 1e3:.0f} mm / {ENTRY_TOLERANCE_RAD} rad here): the kinematics of "
                f"another robot than {source_name}?")
        return
    gap = np.linalg.norm(poses(kin)[:, :3, 3] - T_src[:, :3, 3], axis=1).max()
    if gap > FK_TOLERANCE_M:
        raise CalibrationError(
            f"{kin.source}: kinematics: tool0 lies up to {gap * 1e3:.1f} mm from {source_name}'s nominal over 20 "
            f"random configurations (expected within {FK_TOLERANCE_M * 1e3:.0f} mm, a factory calibration's "
            "size): the kinematics of another robot?")


def ur_robot(urdf, kinematics, tip: str | None = None):
    """A Universal Robots arm whose nominal joint origins are a kinematics file's entries.

    Parameters
    ----------
    urdf : str or Path
        A UR robot name (``ur3``, ``ur5``, ``ur10``) or a URDF with the six UR joints (any tf
        prefix): it gives the joint limits and the nominal the file is checked against; its
        own joint origins are not used.
    kinematics : str or Path or URKinematics
        The kinematics file (:func:`read_ur_kinematics`).
    tip : str, optional
        Tip frame (default ``tool0``; ``flange``, ``wrist_3_link``... with the tf prefix).

    Returns
    -------
    manipcal.arm.robot.Robot
        Its model is the UR description's chain (:func:`ur_urdf_text`), rooted at ``base_link``;
        ``kinematics`` and ``text`` are set, ``urdf_path`` is the URDF (its collision meshes
        serve ``plan``).

    Raises
    ------
    CalibrationError
        A bad kinematics file, a URDF without the UR joints, or a file of another robot.
    """
    from ..arm.robot import resolve_urdf, robot_from_urdf_text

    path, _ = resolve_urdf(urdf)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the URDF ({exc})") from exc
    kin = kinematics if isinstance(kinematics, URKinematics) else read_ur_kinematics(kinematics)
    prefix, limits = _ur_joints(text, path)
    _check_same_robot(kin, text, path, prefix, limits, str(urdf))
    gen = ur_urdf_text(kin, limits, prefix, name=Path(str(urdf)).stem)
    robot = robot_from_urdf_text(gen, path, tip or prefix + "tool0", str(urdf), kinematics=kin, keep_text=True)
    if robot.joint_names != tuple(prefix + j for j in UR_JOINTS):
        raise CalibrationError(f"--tip {tip}: the chain to it has the joints {list(robot.joint_names)}; with "
                               f"--kinematics the tip is on or after {prefix}wrist_3_link (default {prefix}tool0)")
    return robot


def driver_reading_error(kin: URKinematics, n: int = 200, seed: int = 0) -> tuple[float, float, float]:
    """How far the UR description's reading of ``kin`` puts tool0 from this module's.

    ``ur_macro.xacro`` puts roll, pitch, yaw into ``<origin rpy>`` (R = Rz Ry Rx); this module
    reads R = Rx Ry Rz.

    Returns
    -------
    position : float [m]
        The largest tool0 distance between the two chains over ``n`` random configurations (seeded).
    rotation : float [rad]
        The largest angle between the two tool0 orientations there.
    tilt : float [rad]
        The largest part of that angle about an axis across tool0's z (the rest, about z, turns a
        tool point on tool0's z axis in place). All three are 0 on the nominal files.
    """
    Q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (n, 6))
    limits = np.tile([-2 * np.pi, 2 * np.pi], (6, 1))
    urdf_read = URKinematics(tuple(tuple(v[:3]) + ur_angles_from_matrix(pin.rpy.rpyToMatrix(*v[3:]))
                                   for v in kin.values), kin.hash, kin.source)
    a, b = (_tool_poses(pin.buildModelFromXML(ur_urdf_text(k, limits)), "base_link", "tool0", UR_JOINTS, Q)
            for k in (kin, urdf_read))
    w = np.array([pin.log3(A[:3, :3].T @ B[:3, :3]) for A, B in zip(a, b)])   # in tool0
    return (float(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1).max()), float(np.linalg.norm(w, axis=1).max()),
            float(np.linalg.norm(w[:, :2], axis=1).max()))


# -- the calibrated file ---------------------------------------------------------------------

def calibrated_ur_kinematics(cal) -> tuple[URKinematics, dict]:
    """A calibration's geometric part folded into the six entries of its UR kinematics nominal.

    Error frame i (the twist after joint i) right-multiplies entry i+1, a joint offset of joint j
    is a rotation about z right-multiplied on entry j, as :mod:`manipcal.io.urdf_export` folds them
    into joint origins; the link frames are then turned about their joint axes (no change to the
    forward kinematics) so that the UR macro's URDF-rpy reading of the angles agrees with this
    module's (:func:`_driver_gauge`). What has no entry is returned beside: the error frame after joint 6 (it
    is the flange's, which the UR description fixes), the tool, the registration and every
    non-geometric effect.

    Parameters
    ----------
    cal : Calibration
        Fitted on a robot of :func:`ur_robot` (``cal.model.robot.kinematics`` set).

    Returns
    -------
    kin : URKinematics
        The calibrated entries, with a new hash.
    left_out : dict
        ``last_frame_mm`` and ``last_frame_mrad`` (the error frame after joint 6: translation
        [mm] and rotation [mrad]), ``tool_mm`` (the tool point in the tip frame), ``stations``,
        ``effects`` (names of the fitted effects without an entry), ``learned`` (bool).
    """
    from ..arm.model import geometric_twists

    robot = cal.model.robot
    if robot.kinematics is None:
        raise CalibrationError(f"{robot.source_name}: the nominal model is not a UR kinematics file "
                               "(--kinematics): there are no entries to write the calibration into")
    twists, offsets = geometric_twists(cal.model, cal.x)
    origins = robot.kinematics.origins
    for i in range(6):
        if i > 0:
            origins[i] = origins[i] @ pin.exp6(twists[i - 1]).homogeneous
        if offsets[i]:
            R = np.eye(4)
            R[:3, :3] = pin.exp3(np.array([0.0, 0.0, offsets[i]]))
            origins[i] = origins[i] @ R
    values = tuple(_values(M) for M in _driver_gauge(origins))
    digest = hashlib.sha256(repr((robot.kinematics.hash, values)).encode()).digest()
    kin = URKinematics(values, f"calib_{int.from_bytes(digest[:8], 'big')}", "calibrated_kinematics.yaml")
    last = pin.exp6(twists[5])
    tool = cal.x[cal.model.tool_slice][:3]
    left_out = {"last_frame_mm": float(np.linalg.norm(last.translation) * 1e3),
                "last_frame_mrad": float(np.linalg.norm(pin.log3(last.rotation)) * 1e3),
                "tool_mm": [float(v * 1e3) for v in tool],
                "stations": list(cal.model.stations),
                "effects": [e.label for e in cal.model.effects if not e.geometric],
                "learned": cal.learned is not None}
    return kin, left_out


def _rz(a: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = pin.exp3(np.array([0.0, 0.0, a]))
    return M


def _driver_gauge(origins: np.ndarray, n: int = 60, seed: int = 0) -> np.ndarray:
    """The same chain with its link frames turned about their joint axes so that the UR macro's
    reading of the angles (URDF rpy) gives the same tool0 as this module's.

    Entry i -> Rz(-psi_{i-1}) entry_i Rz(psi_i) (psi_0 = psi_6 = 0) leaves the forward kinematics
    exactly as it is: Rz(psi) commutes with the joint's Rz(q). The two readings of an entry
    differ at first order where its roll is near pi/2 (upper_arm, wrist_2, wrist_3) and its pitch
    or yaw is not zero; the five psi are chosen by least squares on the gap between the two
    readings' tool0 positions over ``n`` seeded configurations. On a calibrated UR10 it falls from
    0.34 mm to 2e-8 m; tool0's orientation keeps a gap of 0.23 mrad
    (wrist_2 and wrist_3 share one psi), nearly all of it about tool0's z axis, the same with or
    without the orientation in the least squares, which then only moves the position gap up to
    0.01 mm.
    """
    from scipy.optimize import least_squares

    Q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (n, 6))

    def chain(psi):
        p = np.concatenate([[0.0], psi, [0.0]])
        return np.array([_rz(-p[i]) @ origins[i] @ _rz(p[i + 1]) for i in range(6)])

    def tool0(entries):
        out = []
        for q in Q:
            T = np.eye(4)
            for M, qi in zip(entries, q):
                T = T @ M @ _rz(qi)
            out.append(T)
        return np.array(out)

    def gap(psi):
        ours = chain(psi)
        urdf = []
        for M in ours:   # the macro's reading of the angles this module would write
            v = _values(M)
            U = np.eye(4)
            U[:3, 3] = v[:3]
            U[:3, :3] = pin.rpy.rpyToMatrix(*v[3:])
            urdf.append(U)
        return (tool0(ours)[:, :3, 3] - tool0(np.array(urdf))[:, :3, 3]).ravel()

    fit = least_squares(gap, np.zeros(5), x_scale=1e-3)
    return chain(fit.x)


def write_calibrated_kinematics(cal, path) -> dict:
    """Write ``calibrated_kinematics.yaml``: the calibrated entries, and in its comment what is not there.

    Parameters
    ----------
    cal : Calibration
        Fitted on a robot of :func:`ur_robot`.
    path : str or Path

    Returns
    -------
    dict
        For ``report.json``: ``file``, ``hash``, ``source``, ``source_hash``, ``driver_reading_mm``
        ``driver_reading_mrad`` and ``driver_reading_tilt_mrad`` (:func:`driver_reading_error` of the
        written file), ``left_out``
        (:func:`calibrated_ur_kinematics`).
    """
    kin, left = calibrated_ur_kinematics(cal)
    src = cal.model.robot.kinematics
    driver_m, driver_rad, driver_tilt = driver_reading_error(kin)
    missing = ["the tool (probe point in tool0: " + ", ".join(f"{v:.3f}" for v in left["tool_mm"]) + " mm)",
               f"the registration of the tracker station(s) {', '.join(left['stations'])}",
               f"the error frame after wrist_3 ({left['last_frame_mm']:.4f} mm, {left['last_frame_mrad']:.4f} mrad: "
               "the flange, which the UR description fixes)"]
    missing += [f"the fitted {e} effect (not geometry)" for e in left["effects"]]
    if left["learned"]:
        missing.append("the learned residual model")
    comment = "\n".join([
        "Calibrated by manipcal: the geometric part of the calibration folded into the six joint origins,",
        f"starting from {src.source} (hash {src.hash}).",
        "Layout of the Universal Robots ROS 2 description's kinematics files (ur_calibration);",
        "angles compose as Rx(roll) Ry(pitch) Rz(yaw), as ur_calibration writes them (Eigen eulerAngles(0, 1, 2)).",
        "The description's URDF macro reads them as URDF rpy (Rz Ry Rx); the link frames are turned about",
        "their joint axes (no change to the kinematics) so that both readings put tool0 at one point:",
        f"the macro's tool0 is within {driver_m * 1e3:.2g} mm of this file's, its orientation within "
        f"{driver_rad * 1e3:.2g} mrad,",
        f"of which {driver_tilt * 1e3:.2g} mrad across tool0's z axis (a TCP on that axis moves by this angle",
        "times its distance; 200 random configurations).",
        "The hash is new: the driver warns that it is not the controller's calibration.",
        "Not in this file (it has no place for them; see calibration.json):",
        *[f"  - {m}" for m in missing]])
    write_ur_kinematics(path, kin, comment)
    return {"file": Path(path).name, "hash": kin.hash, "source": src.source, "source_hash": src.hash,
            "driver_reading_mm": driver_m * 1e3, "driver_reading_mrad": driver_rad * 1e3,
            "driver_reading_tilt_mrad": driver_tilt * 1e3, "left_out": left, "not_in_file": missing}


def kinematics_report_line(info: dict | None) -> str | None:
    """One line for the report on ``calibrated_kinematics.yaml`` (``report.json``'s ``calibrated_kinematics``).

    Parameters
    ----------
    info : dict or None
        What :func:`write_calibrated_kinematics` returned; None when none was written.

    Returns
    -------
    str or None
    """
    if not info:
        return None
    return (f"{info['file']} (hash {info['hash']}, from {info['source']}): the geometric calibration in the six "
            f"joint origins of the UR driver's kinematics file; not in it: {'; '.join(info['not_in_file'])}")


def nominal_robot(urdf, tip: str | None = None, kinematics=None):
    """The nominal robot of ``--urdf`` / ``--tip`` / ``--kinematics``: a URDF (path or name), or a
    Universal Robots arm whose joint origins are a kinematics file's entries (:func:`ur_robot`)."""
    if kinematics is not None:
        return ur_robot(urdf, kinematics, tip)
    from ..arm.robot import load_robot

    return load_robot(urdf, tip)
