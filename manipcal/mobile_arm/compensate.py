"""Compensation for a mobile manipulator: a world target and the base's odometry -> arm commands.

The base is where its calibrated odometry says (the wheel log since the session's start,
integrated through the calibrated wheels; the localisation of the base by its wheels, as in
"Localization of redundant robotic systems with wheeled mobile base: Theory and experiment").
For the arm, the composed chain of :mod:`manipcal.mobile_arm.problem` is inverted in two parts:

1. the target (tracker frame) is taken back through the registration, the platform pose, the
   base tilt (at the arm's gravity moment of the current commands) and the mount into the
   arm's base frame;
2. the arm's compensation (:func:`manipcal.arm.compensate.compensate`, the calibrated arm's
   damped Gauss-Newton, closest to ``q_near``) solves for the commands there.

The tilt depends on the commands through the arm's centre of mass, so 1-2 repeat with the
tilt of the new commands until the target in the arm's frame moves by less than a hundredth
of the tolerance: one repeat moves it by the tilt's change, about ``c dM/dq dq`` times the
lever (1e-4 rad/(N m) x 10 N m/rad x 1 m per rad of command change: 1e-3 of the command's own
effect), so the repeats converge geometrically and fast.

The residual reported is that of the whole calibrated model (:meth:`MobileArmModel.evaluate`)
at the commands found, against the target.

As on an arm (:func:`manipcal.arm.compensate.compensate`): held joints (``fixed``) never move;
full-pose targets (``rotation``) give the tip frame's orientation, taken back through the same
chain's rotations (the mobile calibration measures points: its probe frame is the tip's); targets
in the ``base`` frame are in the robot's base frame, the URDF root (the platform frame on the
floor): no registration and no odometry between them and the arm, only the tilt and the mount.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..arm.calibration import Calibration
from ..arm.compensate import DEFAULT_TOLERANCE_M, compensate
from ..arm.model import ArmModel
from ..effects.effect import Effect
from ..errors import CalibrationError
from .problem import Observations, exp3_batch

__all__ = ["MobileCompensation", "compensate_mobile", "observations_at", "arm_calibration", "MAX_TILT_ROUNDS"]

#: At most this many arm solves (the first and the tilt's repeats, module docstring).
MAX_TILT_ROUNDS = 6


@dataclass(frozen=True)
class MobileCompensation:
    """Result of :func:`compensate_mobile`.

    Attributes
    ----------
    q : ndarray, shape (N, n)
        Arm commands [rad; m prismatic].
    base_pose : ndarray, shape (3,) [m, m, rad]
        The platform's pose in the odometry frame the commands were solved for.
    point : ndarray, shape (N, 3) [m]
        The calibrated model's point at ``q`` (tracker frame).
    residual_m : ndarray, shape (N,)
        Its distance from the target.
    status : ndarray of str, shape (N,)
        The arm solve's ``ok`` / ``limit`` / ``unreachable``, ``ok`` only when ``residual_m`` is
        within the tolerance.
    rounds : int
        Arm solves made (module docstring).
    residual_rad : ndarray, shape (N,) [rad], or None
        The tip orientation's angle from the target's (full-pose targets).
    at_limit : ndarray of bool, shape (N, n), or None
        For status ``limit``: the joints the target needs beyond their limits.
    frame : str or None
        ``base`` when the targets were in the robot's base frame (``point`` too), else None.
    """

    q: np.ndarray
    base_pose: np.ndarray
    point: np.ndarray
    residual_m: np.ndarray
    status: np.ndarray
    rounds: int
    residual_rad: np.ndarray | None = None
    at_limit: np.ndarray | None = None
    frame: str | None = None


def arm_calibration(model, x) -> Calibration:
    """The arm's part of a mobile calibration as an arm's :class:`~manipcal.arm.calibration.Calibration`
    (one station at identity: points in the platform frame; the tool and the arm's effects)."""
    arm_fx = tuple(e for e in model.effects if isinstance(e, Effect))
    return Calibration(ArmModel(model.robot, ("platform",), arm_fx), np.concatenate([np.zeros(6), model.arm_x(x)]))


def observations_at(model, q, dphi):
    """Observations of commands ``q`` (N, n) with the base at the last sample of ``dphi`` (T, W)."""
    N = len(q)
    T = len(dphi)
    return Observations(q, np.full(N, T - 1), dphi, model.mm.gravity_moment(q), np.zeros(N, int), np.zeros((N, 3)))


def _to_arm_frame(model, x, obs, p_t, pose, frame: str = "tracker"):
    """The targets (N, 3) in the arm's base frame: the chain of the problem, inverted; and the
    chain's rotation (N, 3, 3), arm frame -> the targets' frame."""
    R_chain = np.tile(np.eye(3), (obs.n, 1, 1))
    p = p_t
    if frame == "tracker":
        R = pin.exp3(x[3:6])
        p = (p_t - x[:3]) @ R                                   # registration^-1
        c, s = np.cos(pose[2]), np.sin(pose[2])
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        p = (p - np.array([pose[0], pose[1], 0.0])) @ Rz        # platform^-1
        R_chain = R_chain @ (R @ Rz)
    tilt = model.effect("base_tilt")
    if tilt is not None:
        sl = model.effect_slices()[model.effects.index(tilt)]
        a = np.zeros((obs.n, 3))
        a[:, :2] = x[sl] * obs.moment
        sc = np.array([model.mm.support[0], model.mm.support[1], 0.0])
        Rt = exp3_batch(a)
        p = sc + np.einsum("nji,nj->ni", Rt, p - sc)   # tilt^-1 (R^T)
        R_chain = R_chain @ Rt
    mount = model.effect("mount")
    if mount is not None:
        v = x[model.effect_slices()[model.effects.index(mount)]]
        o = model.mm.arm_root
        p = o + (p - v[:3] - o) @ pin.exp3(v[3:])             # mount^-1
        R_chain = R_chain @ pin.exp3(v[3:])
    return p, R_chain


def compensate_mobile(model, x: np.ndarray, targets, dphi, q_near, *, tolerance_m: float = DEFAULT_TOLERANCE_M,
                      fixed: dict | None = None, rotation=None, frame: str = "tracker",
                      max_iter: int = 200) -> MobileCompensation:
    """Arm commands that put the calibrated mobile manipulator's point on each target
    (module docstring).

    Parameters
    ----------
    model : MobileArmModel
    x : ndarray
        Its calibrated parameters.
    targets : ndarray, shape (N, 3) [m]
        Target points in ``frame``.
    dphi : ndarray, shape (T, W) [rad], or None
        Wheel rotation during each sample since the session's start (row 0: zero); the base is
        where the calibrated odometry puts it at the last sample. Unused (None allowed) in the
        ``base`` frame.
    q_near : ndarray, shape (N, n) or (n,)
        Nominal commands to stay closest to (and the tilt's first guess).
    tolerance_m : float [m]
    fixed : dict[int, float], optional
        Held arm joints (1-based) -> value, as :func:`manipcal.arm.compensate.compensate`.
    rotation : ndarray, shape (N, 3, 3), optional
        Target orientations of the tip frame in ``frame`` (full-pose targets).
    frame : {"tracker", "base"}
        The targets' frame: the tracker's, or the robot's base frame (the URDF root, on the
        platform).

    Returns
    -------
    MobileCompensation
    """
    p_t = np.atleast_2d(np.asarray(targets, dtype=float))
    if p_t.ndim != 2 or p_t.shape[1] != 3 or not np.all(np.isfinite(p_t)):
        raise CalibrationError(f"expected finite target points of shape (N, 3) [m], got shape {p_t.shape}")
    if frame not in ("tracker", "base"):
        raise CalibrationError(f"unknown frame {frame!r}; expected 'tracker' or 'base'")
    n = model.mm.n_joints
    q = np.broadcast_to(np.asarray(q_near, dtype=float), (len(p_t), n)).copy()
    if frame == "base":     # the platform at the odometry frame's origin: no wheel moved, no slip
        dphi, x = np.zeros((1, model.mm.n_wheels)), np.concatenate([np.zeros(6), np.asarray(x, float)[6:]])
    dphi = np.asarray(dphi, dtype=float)
    if dphi.ndim != 2 or dphi.shape[1] != model.mm.n_wheels:
        raise CalibrationError(f"expected wheel rotations of shape (T, {model.mm.n_wheels}), got {dphi.shape}")
    cal = arm_calibration(model, x)
    obs = observations_at(model, q, dphi)
    pose = model.base_poses(x, obs)[0][0]
    q_pull = q.copy()
    p_arm, comp, rounds = None, None, 0
    R_t = None if rotation is None else np.asarray(rotation, dtype=float).reshape(-1, 3, 3)
    if R_t is not None and len(R_t) != len(p_t):
        raise CalibrationError(f"expected {len(p_t)} target rotations, got {len(R_t)}")
    for rounds in range(1, MAX_TILT_ROUNDS + 1):
        p_new, R_chain = _to_arm_frame(model, x, obs, p_t, pose, frame)
        if p_arm is not None and np.max(np.linalg.norm(p_new - p_arm, axis=1)) < 0.01 * tolerance_m:
            rounds -= 1
            break
        p_arm = p_new
        R_arm = None if R_t is None else np.einsum("nji,njk->nik", R_chain, R_t)
        comp = compensate(cal, p_arm, q_pull, rotation=R_arm, frame="base", fixed=fixed, tolerance_m=tolerance_m,
                          max_iter=max_iter)
        obs = observations_at(model, comp.q, dphi)
    p, _ = model.evaluate(x, obs, jacobian=False)
    res = np.linalg.norm(p - p_t, axis=1)
    status = np.where((comp.status == "ok") & (res > tolerance_m), "unreachable", comp.status)
    return MobileCompensation(comp.q, pose, p, res, status, rounds, comp.residual_rad, comp.at_limit,
                              None if frame == "tracker" else frame)
