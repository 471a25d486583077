"""The calibrated URDF of a mobile manipulator: the mount and the arm's geometry in the joint origins.

The arm's geometric part (error frames, joint offsets, the measured point as a fixed
``reflector`` link on the tip) is folded by the arm's writer
(:func:`manipcal.io.urdf_export.write_calibrated_urdf`). The ``mount`` is then folded into the
origin of the arm's first joint: the mount maps a point ``p`` of the arm in the platform frame to
``o + R (p - o) + t`` (``o`` the arm's root, :mod:`manipcal.mobile_arm.problem`), the transform
``T_m = Trans(o + t) R Trans(-o)`` of the platform frame; with ``P`` the pose of that joint's
parent link in the platform frame, its origin ``O`` becomes ``P^-1 T_m P O``.

Left out, as for an arm: the registration (the measurement set-up), the base tilt and the arm's
non-geometric effects (no URDF form); the wheels go to the base spec (``base.toml``,
:func:`manipcal.mobile_arm.cli.calibrate_session_file`).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..arm.calibration import Calibration
from ..arm.model import ArmModel
from ..effects.effect import Effect
from ..io.files import atomic_path
from ..io.urdf_export import write_calibrated_urdf
from ..io.urdf_xml import origin_matrix, parse_urdf, set_origin, urdf_text
from ..effects.platform import Mount

__all__ = ["write_mobile_urdf", "mount_transform"]


def mount_transform(o: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``T_m`` (4, 4) of the module docstring: the arm's root ``o`` (3,) [m], the mount's
    ``(t, r)`` (6,) [m, rad]."""
    T = np.eye(4)
    R = pin.exp3(np.asarray(values[3:], dtype=float))
    T[:3, :3] = R
    T[:3, 3] = o + values[:3] - R @ o
    return T


def write_mobile_urdf(model, x: np.ndarray, path) -> dict:
    """Write the calibrated URDF of a calibrated mobile manipulator atomically (module docstring).

    Parameters
    ----------
    model : MobileArmModel
    x : ndarray
        Its parameters.
    path : path-like

    Returns
    -------
    dict
        ``folded``: what went into the URDF (``mount``, the arm's geometric effects, ``tool``);
        ``left_out``: the effects with no URDF form; the mesh references (as the arm's writer).
    """
    mm = model.mm
    arm_fx = [e for e in model.effects if isinstance(e, Effect)]
    arm = ArmModel(mm.robot, ("room",), tuple(arm_fx))
    xa = np.concatenate([np.zeros(6), model.arm_x(x)])
    with tempfile.TemporaryDirectory() as tmp:
        meshes = write_calibrated_urdf(Calibration(arm, xa), Path(tmp) / "arm.urdf")
        text = (Path(tmp) / "arm.urdf").read_text(encoding="utf-8")
    folded = ["tool"] + [e.label for e in arm_fx if getattr(e, "geometric", False)]
    mount = model.effect("mount")
    if mount is not None:
        sl = model.effect_slices()[model.effects.index(mount)]
        root = parse_urdf(text)
        j1 = next(j for j in root.findall("joint") if j.get("name") == mm.robot.joint_names[0])
        O = origin_matrix(j1)
        P = mm.robot.model.jointPlacements[1].homogeneous @ np.linalg.inv(O)
        set_origin(j1, np.linalg.inv(P) @ mount_transform(mm.arm_root, x[sl]) @ P @ O)
        text = urdf_text(text, root)
        folded.insert(0, "mount")
    with atomic_path(Path(path)) as tmp:
        tmp.write_text(text, encoding="utf-8")
    left = [e.label for e in model.effects if e.label not in folded and not isinstance(e, Mount)]
    return {"folded": folded, "left_out": left, **meshes}
