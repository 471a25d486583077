"""The calibrated URDF: the geometric part of a calibration folded into the joint origins.

Error frame i (the twist after joint i, see :mod:`manipcal.effects.error_frames`) right-multiplies
the origin of joint i+1, and for the last joint the origin of the last fixed joint on the way to
the tip link; a joint offset of joint j becomes a rotation about j's axis right-multiplied on j's
origin (``origin * R(axis, offset) * R(axis, q) = origin * R(axis, q + offset)``). The reflector
is added as a fixed link ``reflector`` on the tip (oriented as the probe when orientations were
fitted). Non-geometric effects (compliance,
transmission, backlash, thermal, learned) have no URDF form and are left out; the registration
belongs to the measurement set-up, not the robot.

The source URDF's XML is edited in place (``xml.etree``), not rebuilt: every other element
(geometry, limits, inertias, ``<transmission>``, ``<gazebo>``, comments) is written as the source
has it, and only the origins of the joints the calibration moves change. A yourdfpy round trip
drops ``<transmission>`` and ``<gazebo>`` and writes every mesh as the absolute path it resolved
on this machine. Mesh references (``<mesh filename>``, ``<texture filename>``) stay as written
when they are ``package://`` URIs or relative paths; an absolute path (or ``file://`` URI) is
copied into ``meshes/`` beside the output and referenced relative to it when asked
(``copy_meshes``), else kept with a :class:`~manipcal.errors.CalibrationWarning`.
"""
from __future__ import annotations

import os
import re
import shutil
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pinocchio as pin

from ..arm.model import geometric_twists
from ..arm.calibration import Calibration
from ..errors import CalibrationError, CalibrationWarning
from .files import atomic_path
from .urdf_xml import floats, origin_matrix, parse_urdf, set_origin, urdf_text

#: Folder, beside the calibrated URDF, that receives the meshes copied with ``copy_meshes``.
MESH_DIR = "meshes"


def _mesh_path(filename: str) -> Path | None:
    """The local absolute path a mesh reference names, or None (``package://``, relative, URL)."""
    if filename.startswith("file://"):
        return Path(unquote(urlparse(filename).path))
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", filename):
        return None
    p = Path(filename)
    return p if p.is_absolute() else None


def _rewrite_meshes(root: ET.Element, source: Path, out_dir: Path, copy_meshes: bool) -> dict:
    """Keep or copy every mesh reference of the tree; see the module docstring.

    Returns
    -------
    dict
        ``kept`` (references written as the source has them), ``copied`` (absolute paths now
        relative to ``out_dir``), ``absolute`` (absolute paths kept, warned about) and
        ``copied_files`` (files copied into ``out_dir/meshes``).
    """
    refs = [el for el in root.iter() if el.tag in ("mesh", "texture") and el.get("filename")]
    absolute = {el.get("filename"): _mesh_path(el.get("filename")) for el in refs}
    absolute = {k: v for k, v in absolute.items() if v is not None}
    copyable = {k: v for k, v in absolute.items() if copy_meshes and v.is_file()}
    # the copies keep the layout under the deepest folder common to all copied meshes, so
    # visual/base.dae and collision/base.dae stay apart
    base = Path(os.path.commonpath([str(v.parent) for v in copyable.values()])) if copyable else None
    target = {k: Path(MESH_DIR) / v.relative_to(base) for k, v in copyable.items()}
    for k, rel in target.items():
        dest = out_dir / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(copyable[k], dest)
    summary = {"kept": 0, "copied": 0, "absolute": 0, "copied_files": len(target)}
    for el in refs:
        name = el.get("filename")
        if name in target:
            el.set("filename", target[name].as_posix())
            summary["copied"] += 1
        elif name in absolute:
            summary["absolute"] += 1
        else:
            summary["kept"] += 1
    left = sorted(set(absolute) - set(target))
    if left:
        why = ("these files are missing" if copy_meshes else
               "calibrate with --copy-meshes (copy_meshes=True) to copy them beside it")
        warnings.warn(CalibrationWarning(
            f"{source}: the calibrated URDF keeps {len(left)} absolute mesh path(s) of this machine "
            f"({left[0]}{', ...' if len(left) > 1 else ''}); elsewhere they will not resolve: {why}"),
            stacklevel=3)
    return summary


def write_calibrated_urdf(cal: Calibration, path, copy_meshes: bool = False) -> dict:
    """Write the calibrated URDF atomically: the source URDF with the calibrated joint origins.

    Parameters
    ----------
    cal : Calibration
    path : str or Path
    copy_meshes : bool
        Copy the meshes the source names by absolute path into ``meshes/`` beside ``path`` and
        reference them relative to it (``package://`` and relative references are always kept).

    Returns
    -------
    dict
        Mesh references ``kept`` as written, ``copied`` and left ``absolute``, and the number of
        ``copied_files``.

    Raises
    ------
    CalibrationError
        When the last error frame cannot be folded (the tip link is the last joint's child
        itself, with no fixed joint to carry it) while it is non-zero.

    Warns
    -----
    CalibrationWarning
        When absolute mesh paths are kept (no ``copy_meshes``, or the files are missing).
    """
    robot = cal.model.robot
    path = Path(path)
    text = robot.urdf_text()
    root = parse_urdf(text)
    joints = {j.get("name"): j for j in root.findall("joint")}
    twists, offsets = geometric_twists(cal.model, cal.x)
    _calibrate_joint_origins(joints, robot.joint_names, twists, offsets)
    tip_link = robot.model.frames[robot.tip_id].name
    _fold_last_error_frame(robot, joints, tip_link, twists[robot.n_joints - 1])
    if tip_link in {l.get("name") for l in root.findall("link")}:
        _append_reflector(root, cal, tip_link)
    meshes = _rewrite_meshes(root, Path(robot.urdf_path), path.parent, copy_meshes)
    with atomic_path(path) as tmp:
        tmp.write_text(urdf_text(text, root), encoding="utf-8")
    return meshes


def _calibrate_joint_origins(joints: dict, names, twists: np.ndarray, offsets: np.ndarray) -> None:
    """Fold the error frames and joint offsets into the chain joints' origins (in place).

    Joint ``i``'s origin gets the error frame of the joint before it, then the rotation of its own
    offset about its axis; the joints the calibration leaves alone keep their text.

    Parameters
    ----------
    joints : dict of str to Element
        The URDF's joints by name.
    names : sequence of str
        The chain's joints, base first.
    twists : ndarray, shape (n, 6) [m, rad]
        The error frame after each joint (:func:`manipcal.arm.model.geometric_twists`).
    offsets : ndarray, shape (n,) [rad]
        The joint offsets.
    """
    for i, name in enumerate(names):
        j = joints[name]
        M0 = origin_matrix(j)
        M = M0.copy()
        if i > 0 and np.any(twists[i - 1]):
            M = M @ pin.exp6(twists[i - 1]).homogeneous
        if offsets[i]:
            ax = j.find("axis")
            axis = floats(ax.get("xyz") if ax is not None else None, [1.0, 0.0, 0.0])
            R = np.eye(4)
            R[:3, :3] = pin.exp3(axis / np.linalg.norm(axis) * offsets[i])
            M = M @ R
        if not np.array_equal(M, M0):
            set_origin(j, M)


def _fold_last_error_frame(robot, joints: dict, tip_link: str, twist: np.ndarray) -> None:
    """Fold the last error frame into the fixed joint whose child is the tip link (in place).

    Parameters
    ----------
    robot : Robot
    joints : dict of str to Element
        The URDF's joints by name.
    tip_link : str
    twist : ndarray, shape (6,) [m, rad]
        The error frame after the last chain joint.

    Raises
    ------
    CalibrationError
        ``twist`` is non-zero and the tip link is the last chain joint's child itself.
    """
    by_child = {j.find("child").get("link"): j for j in joints.values() if j.find("child") is not None}
    last = robot.joint_names[-1]
    fixed_chain = []
    link = tip_link
    while link in by_child and by_child[link].get("name") != last:
        fixed_chain.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    if np.any(twist):
        if not fixed_chain:
            raise CalibrationError(
                f"{robot.urdf_path}: the tip {tip_link!r} is the child link of {last!r}; the last "
                "error frame has no fixed joint to fold into")
        fj = fixed_chain[0]  # the joint whose child is the tip link
        set_origin(fj, origin_matrix(fj) @ pin.exp6(twist).homogeneous)


def _append_reflector(root: ET.Element, cal: Calibration, tip_link: str) -> None:
    """Append a ``reflector`` link and its fixed joint on the tip link at the end of the robot
    element: the fitted tool offset [m] (and the probe frame's orientation, when fitted)."""
    sl = cal.model.tool_slice
    T = np.eye(4)
    T[:3, 3] = cal.x[sl]
    if cal.model.orientation:  # the probe frame's measured orientation
        T[:3, :3] = pin.exp3(cal.x[sl.stop: sl.stop + 3])
    indent = (root.text or "\n  ") if len(root) else "\n  "
    if len(root):
        root[-1].tail = indent
    ET.SubElement(root, "link", name="reflector").tail = indent
    joint = ET.SubElement(root, "joint", name="reflector_joint", type="fixed")
    joint.text = indent + "  "
    ET.SubElement(joint, "parent", link=tip_link).tail = indent + "  "
    ET.SubElement(joint, "child", link="reflector").tail = indent + "  "
    set_origin(joint, T)
    joint.find("origin").tail = indent
    joint.tail = "\n"
