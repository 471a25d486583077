"""The calibrated arm: nominal Pinocchio model + effects, its prediction and its Jacobian.

An :class:`ArmModel` is an immutable description: the robot, the tracker stations and the
effects. Its parameter vector is

    [registration of each station (6), tool (3), effect blocks...]

* registration ``reg_{s}_x, _y, _z`` [m], ``reg_{s}_rx, _ry, _rz`` [rad]: the robot base in the
  tracker frame of station s, ``base_in_tracker = (exp3(w), t)``;
* tool ``tool_x, tool_y, tool_z`` [m]: the reflector in the tip frame;
* effects (see :mod:`manipcal.effects`): joint-angle changes ``dq = A x`` and error twists
  ``e_i = G_i x`` on the frame after each joint.

A measured point is predicted as
``p_tracker = base_in_tracker(s) * oMtip(q + dq; placements * exp6(e)) * tool``.

The identification Jacobian is analytic (DESIGN.md): one forward-kinematics pass per pose with
Pinocchio gives the frames after each joint and the joint Jacobian at the tip; an error twist
right-multiplied on frame F_i moves the point by R_F (dt + dw x r_i), r_i the point in F_i, so
the block is R_F [I, -[r_i]x] Jexp6(e_i); joint-angle effects go through the tip point's joint
Jacobian; registration rotations through Jexp3.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .effects.base import Effect, PoseSet
from .errors import CalibrationError
from .params import Param, ParamSpace
from .robot import Robot

_REG_NAMES = ("x", "y", "z", "rx", "ry", "rz")


def skew(v: np.ndarray) -> np.ndarray:
    """Skew matrices [v]x of vectors v, shape (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def registration_space(stations) -> ParamSpace:
    """Parameters of the base-in-tracker registration of each station."""
    return ParamSpace(tuple(
        Param(f"reg_{s}_{c}", "registration", "m" if k < 3 else "rad", None)
        for s in stations for k, c in enumerate(_REG_NAMES)
    ))


TOOL_SPACE = ParamSpace(tuple(Param(f"tool_{c}", "tool", "m", None) for c in "xyz"))


@dataclass(frozen=True)
class Maps:
    """Pose-dependent linear maps of the effects, computed once per pose set.

    Attributes
    ----------
    A : ndarray, shape (N, n, pj)
        Joint-angle change per unit joint-effect parameter.
    G : ndarray, shape (N, n, 6, pf)
        Error twist per unit frame-effect parameter.
    constant_frames : bool
        True when G is the same for every pose (no thermal effect): placements are set once.
    """

    A: np.ndarray
    G: np.ndarray
    constant_frames: bool


@dataclass(frozen=True, eq=False)
class ArmModel:
    """Nominal robot + tracker stations + effects; see the module docstring.

    Attributes
    ----------
    robot : Robot
    stations : tuple of str
        Tracker station names, in the order of the registration blocks.
    effects : tuple of Effect
        Configured effects (after ``prepare``), in parameter order.
    """

    robot: Robot
    stations: tuple[str, ...]
    effects: tuple[Effect, ...] = field(default_factory=tuple)

    # -- parameter layout -------------------------------------------------------------------
    def space(self) -> ParamSpace:
        sp = registration_space(self.stations) + TOOL_SPACE
        for e in self.effects:
            sp = sp + e.space()
        return sp

    def effect_slices(self) -> list[slice]:
        """Slice of each effect's block in the parameter vector."""
        start = 6 * len(self.stations) + 3
        out = []
        for e in self.effects:
            n = len(e.space())
            out.append(slice(start, start + n))
            start += n
        return out

    def with_effects(self, effects) -> "ArmModel":
        return ArmModel(self.robot, self.stations, tuple(effects))

    def groups(self) -> list[np.ndarray]:
        """Priority groups for identifiability: registration + tool, then each effect in order."""
        head = np.arange(6 * len(self.stations) + 3)
        return [head] + [np.arange(s.start, s.stop) for s in self.effect_slices()]

    # -- maps -------------------------------------------------------------------------------
    def maps(self, poses: PoseSet) -> Maps:
        n = self.robot.n_joints
        As, Gs = [], []
        constant = True
        for e in self.effects:
            p = len(e.space())
            if e.kind == "joint":
                As.append(e.joint_map(self.robot, poses))
                Gs.append(np.zeros((poses.n, n, 6, p)))
            else:
                As.append(np.zeros((poses.n, n, p)))
                Gs.append(e.frame_map(self.robot, poses))
                constant &= e.name == "geometry"
        A = np.concatenate(As, axis=2) if As else np.zeros((poses.n, n, 0))
        G = np.concatenate(Gs, axis=3) if Gs else np.zeros((poses.n, n, 6, 0))
        return Maps(A, G, constant)

    # -- evaluation -------------------------------------------------------------------------
    def evaluate(self, x: np.ndarray, poses: PoseSet, maps: Maps | None = None,
                 jacobian: bool = True, frame: str = "tracker"):
        """Predicted points and, optionally, their Jacobian.

        Parameters
        ----------
        x : ndarray, shape (P,)
            Full parameter vector (see :meth:`space`).
        poses : PoseSet
        maps : Maps, optional
            From :meth:`maps` (recomputed when omitted).
        jacobian : bool
        frame : {"tracker", "base"}
            Points in each pose's tracker frame, or in the robot base frame.

        Returns
        -------
        p : ndarray, shape (N, 3) [m]
        J : ndarray, shape (N, 3, P), or None
            d p / d x.
        """
        robot = self.robot
        n = robot.n_joints
        S = len(self.stations)
        x = np.asarray(x, dtype=float)
        P = len(self.space())
        if x.shape != (P,):
            raise CalibrationError(f"expected {P} parameters, got {x.shape}")
        maps = maps or self.maps(poses)
        reg = x[: 6 * S].reshape(S, 6)
        tool = x[6 * S: 6 * S + 3]
        xe = x[6 * S + 3:]
        dq = np.einsum("nip,p->ni", maps.A, xe)
        tw = np.einsum("nicp,p->nic", maps.G, xe)
        N = poses.n

        model = pin.Model(robot.model)  # workspace copy: the caller's model is never touched
        data = model.createData()
        nominal = [model.jointPlacements[i + 1].copy() for i in range(1, n)]
        nominal.append(model.frames[robot.tip_id].placement.copy())

        def set_placements(twists):
            pert = []
            for i in range(n):
                M = nominal[i] * pin.exp6(twists[i])
                if i < n - 1:
                    model.jointPlacements[i + 2] = M
                pert.append(M)
            return pert

        pert = set_placements(tw[0]) if N else []
        p_base = np.empty((N, 3))
        R_tip = np.empty((N, 3, 3))
        if jacobian:
            Jq = np.empty((N, 3, n))
            R_F = np.empty((N, n, 3, 3))
            r_F = np.empty((N, n, 3))
        q = poses.q + dq
        for k in range(N):
            if not maps.constant_frames and k:
                pert = set_placements(tw[k])
            if jacobian:
                pin.computeJointJacobians(model, data, q[k])
            else:
                pin.forwardKinematics(model, data, q[k])
            oMn = data.oMi[n]
            oMtip = oMn * pert[n - 1]
            R_tip[k] = oMtip.rotation
            p = oMtip.translation + oMtip.rotation @ tool
            p_base[k] = p
            if jacobian:
                Jn = pin.getJointJacobian(model, data, n, pin.LOCAL_WORLD_ALIGNED)
                Jq[k] = Jn[:3] - skew(p - oMn.translation) @ Jn[3:]
                for i in range(n):
                    oF = data.oMi[i + 1] * pert[i]
                    R_F[k, i] = oF.rotation
                    r_F[k, i] = oF.rotation.T @ (p - oF.translation)

        R_s = np.array([pin.exp3(w) for w in reg[:, 3:]]) if S else np.zeros((0, 3, 3))
        st = poses.station
        if frame == "tracker":
            Rk = R_s[st]
            p_out = np.einsum("nij,nj->ni", Rk, p_base) + reg[st, :3]
        elif frame == "base":
            Rk = np.broadcast_to(np.eye(3), (N, 3, 3))
            p_out = p_base
        else:
            raise CalibrationError(f"unknown frame {frame!r}; expected 'tracker' or 'base'")
        if not jacobian:
            return p_out, None

        J = np.zeros((N, 3, P))
        if frame == "tracker":
            for s in range(S):
                m = st == s
                J[m, :, 6 * s: 6 * s + 3] = np.eye(3)
                Jr = pin.Jexp3(reg[s, 3:])
                J[m, :, 6 * s + 3: 6 * s + 6] = -R_s[s] @ skew(p_base[m]) @ Jr
        J[:, :, 6 * S: 6 * S + 3] = np.einsum("nij,njk->nik", Rk, R_tip)
        if xe.size:
            # frame effects: R_F [I, -[r]x] Jexp6(e)
            B = np.concatenate([R_F, -R_F @ skew(r_F)], axis=3)  # (N, n, 3, 6)
            if np.any(tw):
                Jexp = np.array([[pin.Jexp6(tw[k, i]) for i in range(n)] for k in range(N)])
                B = B @ Jexp
            Jf = np.einsum("nijc,nicp->njp", B, maps.G)
            Jj = np.einsum("nji,nip->njp", Jq, maps.A)
            J[:, :, 6 * S + 3:] = np.einsum("nij,njp->nip", Rk, Jf + Jj)
        return p_out, J


def kabsch(points_from: np.ndarray, points_to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form rigid registration: R, t minimising sum |R a + t - b|^2 (Kabsch/Umeyama).

    Parameters
    ----------
    points_from, points_to : ndarray, shape (N, 3)

    Returns
    -------
    R : ndarray, shape (3, 3)
        A proper rotation (the reflection case is corrected with det(U V^T)).
    t : ndarray, shape (3,)
    """
    a = np.asarray(points_from, dtype=float)
    b = np.asarray(points_to, dtype=float)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca
