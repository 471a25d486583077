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

The identification Jacobian is analytic (docs/architecture.md, "The analytic Jacobian"): one forward-kinematics pass per pose with
Pinocchio gives the frames after each joint and the joint Jacobian at the tip; an error twist
right-multiplied on frame F_i moves the point by R_F (dt + dw x r_i), r_i the point in F_i, so
the block is R_F [I, -[r_i]x] Jexp6(e_i); joint-angle effects go through the tip point's joint
Jacobian; registration rotations through Jexp3.
"""
from __future__ import annotations

import threading
import weakref
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..effects.effect import Effect, PoseSet
from ..errors import CalibrationError
from ..core.params import Param, ParamSpace
from .robot import Robot
from ..core.so3 import closest_rotation, skew

_REG_NAMES = ("x", "y", "z", "rx", "ry", "rz")
#: Up to this many poses, prediction loops over Pinocchio's FK on a cached workspace; above it the
#: batched NumPy chain is faster. Measured on the iiwa (geometry): 1 pose 4 us against 114 us
#: batched, 32 poses 78 against 145 us; the batched chain's fixed cost is ~110 us.
_SMALL_BATCH = 32
#: The batched chain runs over chunks of at most this many poses. Its per-joint temporaries of
#: (N, 4, 4) then stay small (256 KiB) and are reused by the allocator instead of being mapped
#: and faulted in anew for every product. Measured on the iiwa (geometry, 10000 poses, fresh
#: process): one chunk 12.8 ms, chunks of 1024 / 2048 / 4096 / 8192: 10.2 / 9.6 / 9.5 / 12.7 ms.
CHUNK = 2048
#: Largest maps :meth:`ArmModel.maps` keeps within :func:`keeping_maps` [bytes] (series A: 17 MB in the search, 22 MB in the
#: final fit; 200,000 poses with its ripple tables: ~380 MB, rebuilt instead, a small share of fits
#: that size).
MAPS_CACHE_BYTES = 64 * 2 ** 20


def registration_space(stations) -> ParamSpace:
    """Parameters of the base-in-tracker registration of each station."""
    return ParamSpace(tuple(
        Param(f"reg_{s}_{c}", "registration", "m" if k < 3 else "rad", None)
        for s in stations for k, c in enumerate(_REG_NAMES)
    ))


TOOL_SPACE = ParamSpace(tuple(Param(f"tool_{c}", "tool", "m", None) for c in "xyz"))
#: The probe frame's rotation in the tip frame (rotation vector), when orientation is measured.
TOOL_ROTATION_SPACE = ParamSpace(tuple(Param(f"tool_r{c}", "tool", "rad", None) for c in "xyz"))


@dataclass(frozen=True)
class Maps:
    """Pose-dependent linear maps of the effects, computed once per pose set.

    Attributes
    ----------
    joint : list of (slice, ndarray, int or None)
        Joint-angle change per unit parameter of each joint effect (its slice of x): an
        effect that moves one joint j (0-based) keeps only that joint's row, (N, p) with j;
        others the whole map, (N, n, p) with None. (A ripple table's dense map on 8931 poses
        is 28 MB, five sixths of it zeros, and every Jacobian multiplied through them.)
    frame_const : list of (slice, ndarray (n, 6, p))
        Error twist per unit parameter of each pose-independent frame effect (geometry).
    frame_pose : list of (slice, ndarray (N, n, 6, p))
        The same for pose-dependent frame effects (thermal growth).
    """

    joint: list
    frame_const: list
    frame_pose: list

    @property
    def nbytes(self) -> int:
        """Bytes of the maps' arrays."""
        return (sum(A.nbytes for _, A, _ in self.joint) + sum(G.nbytes for _, G in self.frame_const)
                + sum(G.nbytes for _, G in self.frame_pose))

    def rows(self, a: int, b: int) -> "Maps":
        """The maps of poses ``a:b`` (views): a Jacobian is then built a block of poses at a time."""
        return Maps([(sl, A[a:b], j) for sl, A, j in self.joint], self.frame_const,
                    [(sl, G[a:b]) for sl, G in self.frame_pose])

    @property
    def constant_frames(self) -> bool:
        """True when every pose has the same error twists: placements are set once."""
        return not self.frame_pose

    def joint_changes(self, x: np.ndarray, N: int, n: int) -> np.ndarray:
        """dq, shape (N, n)."""
        dq = np.zeros((N, n))
        for sl, A, j in self.joint:
            if j is None:
                dq += A @ x[sl]
            else:
                dq[:, j] += A @ x[sl]
        return dq

    def twists(self, x: np.ndarray, N: int, n: int) -> np.ndarray:
        """Error twists, shape (N, n, 6) (a broadcast view when constant)."""
        tw = np.zeros((n, 6))
        for sl, G in self.frame_const:
            tw = tw + G @ x[sl]
        if not self.frame_pose:
            return np.broadcast_to(tw, (N, n, 6))
        out = np.broadcast_to(tw, (N, n, 6)).copy()
        for sl, G in self.frame_pose:
            out += G @ x[sl]
        return out


_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def joint_axis(joint) -> tuple[bool, np.ndarray]:
    """(is_prismatic, unit axis in the joint frame) of a 1-DoF Pinocchio joint model."""
    name = joint.shortname()
    prismatic = name.startswith("JointModelP")
    if name[-1] in _AXES and (name.startswith("JointModelR") or name.startswith("JointModelP")) and len(name) == 12:
        return prismatic, _AXES[name[-1]]
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        # a model's joints list holds the generic JointModel wrapper (no ``axis``): extract it
        a = np.asarray((joint.axis if hasattr(joint, "axis") else joint.extract().axis), dtype=float)
        return prismatic, a / np.linalg.norm(a)
    raise CalibrationError(f"unsupported joint type {name} for batched prediction")


def _motion_batch(prismatic: bool, axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Joint transforms, shape (N, 4, 4), for joint values q (N,): Rodrigues or a translation."""
    N = len(q)
    M = np.zeros((N, 4, 4))
    M[:, 3, 3] = 1.0
    if prismatic:
        M[:, :3, :3] = np.eye(3)
        M[:, :3, 3] = q[:, None] * axis
        return M
    s, c = np.sin(q), np.cos(q)
    k = int(np.flatnonzero(axis)[0]) if np.count_nonzero(axis) == 1 else -1
    if k >= 0 and axis[k] == 1.0:  # a coordinate axis: fill the plane rotation directly
        i, j = (k + 1) % 3, (k + 2) % 3
        M[:, k, k] = 1.0
        M[:, i, i], M[:, i, j], M[:, j, i], M[:, j, j] = c, -s, s, c
        return M
    K = skew(axis)
    M[:, :3, :3] = np.eye(3) + s[:, None, None] * K + (1.0 - c)[:, None, None] * (K @ K)
    return M


#: Per-thread workspaces (Pinocchio's model / data split): an :class:`ArmModel` is immutable and
#: shared; the ``pin.Data`` that forward kinematics and gravity passes write into live here, one
#: set per thread and model, never on the model itself.
_WORKSPACES = threading.local()


def _thread_workspace(owner, kind: str) -> dict:
    """The calling thread's cache ``kind`` for ``owner`` (dropped with the owner)."""
    per_thread = getattr(_WORKSPACES, "by_owner", None)
    if per_thread is None:
        per_thread = _WORKSPACES.by_owner = weakref.WeakKeyDictionary()
    caches = per_thread.get(owner)
    if caches is None:
        caches = per_thread[owner] = {}
    return caches.setdefault(kind, {})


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
    orientation: bool = False

    # -- parameter layout -------------------------------------------------------------------
    def space(self) -> ParamSpace:
        return self._space

    @cached_property
    def _space(self) -> ParamSpace:
        params = registration_space(self.stations).params + TOOL_SPACE.params
        if self.orientation:
            params += TOOL_ROTATION_SPACE.params
        for e in self.effects:
            params += e.space_on(self.robot).params  # m, not rad, on a prismatic joint
        return ParamSpace(params)

    @property
    def head_size(self) -> int:
        """Number of set-up parameters: registrations, tool (and the probe's rotation)."""
        return 6 * len(self.stations) + (6 if self.orientation else 3)

    def registration_slice(self, s: int) -> slice:
        """Slice of station ``s``'s registration (translation, then rotation vector) in the
        parameter vector."""
        return slice(6 * s, 6 * s + 6)

    @property
    def tool_slice(self) -> slice:
        """Slice of ``tool_x, tool_y, tool_z`` in the parameter vector."""
        S = len(self.stations)
        return slice(6 * S, 6 * S + 3)

    def effect_slices(self) -> list[slice]:
        """Slice of each effect's block in the parameter vector."""
        return list(self._slices)

    @cached_property
    def _slices(self) -> tuple[slice, ...]:
        start = self.head_size
        out = []
        for e in self.effects:
            n = len(e.space())
            out.append(slice(start, start + n))
            start += n
        return tuple(out)

    def with_effects(self, effects) -> "ArmModel":
        return ArmModel(self.robot, self.stations, tuple(effects), self.orientation)

    def groups(self) -> list[np.ndarray]:
        """Priority groups for identifiability: registration + tool, then each effect in order."""
        head = np.arange(self.head_size)
        return [head] + [np.arange(s.start, s.stop) for s in self.effect_slices()]

    # -- maps -------------------------------------------------------------------------------
    def maps(self, poses: PoseSet) -> Maps:
        """The effects' linear maps on ``poses`` (:class:`Maps`). Inside :func:`keeping_maps` the
        last maps built in this thread are kept for the same model and pose set (by identity: a
        search refits and linearises one model on one pose set several times in a row; the ripple
        bases and gravity regressors were rebuilt for each); one set in all, dropped on leaving."""
        hit = getattr(_WORKSPACES, "last_maps", None)
        if hit is None:   # not keeping
            return self._build_maps(poses)
        _WORKSPACES.last_maps = ()
        if hit and hit[0]() is self and hit[1]() is poses:
            _WORKSPACES.last_maps = hit
            return hit[2]
        del hit
        maps = self._build_maps(poses)
        if maps.nbytes <= MAPS_CACHE_BYTES:
            _WORKSPACES.last_maps = (weakref.ref(self), weakref.ref(poses), maps)
        return maps

    def _build_maps(self, poses: PoseSet) -> Maps:
        joint, const, pose = [], [], []
        for e, sl in zip(self.effects, self.effect_slices()):
            if e.kind == "joint":
                joint.append((sl, *_compact_joint_map(e.joint_map(self.robot, poses))))
            elif e.constant_frame:
                const.append((sl, e.constant_frame_map(self.robot.n_joints)))
            else:
                pose.append((sl, e.frame_map(self.robot, poses)))
        return Maps(joint, const, pose)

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
        reg = x[: 6 * S].reshape(S, 6)
        tool = x[6 * S: 6 * S + 3]
        N = poses.n
        if not jacobian and maps is None:
            # prediction: each effect's own (possibly faster) evaluation, no Jacobian maps
            dq = np.zeros((N, n))
            tw = np.zeros((N, n, 6))
            constant = True
            sag: dict[int, np.ndarray] = {}  # compliance parts of one joint share one gravity pass
            for e, sl in zip(self.effects, self._slices):
                if e.gravity_sag:
                    j, pi = e.sag_parameters(x[sl])
                    sag[j] = sag.get(j, 0.0) + pi
                elif e.kind == "joint":
                    dq += e.joint_change(robot, poses, x[sl])
                elif e.constant_frame:
                    tw += e.constant_frame_map(n) @ x[sl]
                else:
                    tw += e.frame_map(robot, poses) @ x[sl]
                    constant = False
            for j, pi in sag.items():  # the joint gives way: minus the torque holding it
                dq[:, j - 1] -= self._gravity_torque(poses.q, pi, j)
            p_base = self._positions_batched(poses.q + dq, tw, constant, tool)
            return self.to_frame(p_base, reg, poses.station, frame), None
        maps = maps or self.maps(poses)
        dq = maps.joint_changes(x, N, n)
        tw = maps.twists(x, N, n)
        if not jacobian:
            p_base = self._positions_batched(poses.q + dq, tw, maps.constant_frames, tool)
            return self.to_frame(p_base, reg, poses.station, frame), None

        kin = self._kinematics(poses.q + dq, tw, maps.constant_frames, tool)
        J = np.zeros((N, 3, P))
        return self._point_jacobian(J, kin, reg, poses.station, tw, maps, frame), J

    def evaluate_frames(self, x: np.ndarray, poses: PoseSet, maps: Maps | None = None):
        """Points and probe orientations in each pose's tracker frame, with both Jacobians from
        one kinematic pass (needs ``orientation``).

        Returns
        -------
        p : ndarray, shape (N, 3) [m]
            As :meth:`evaluate`.
        R : ndarray, shape (N, 3, 3)
            As :meth:`evaluate_orientation`.
        J : ndarray, shape (N, 6, P)
            Rows 0-2: d p / d x (:meth:`evaluate`); rows 3-5: the local rotation Jacobian
            (:meth:`evaluate_orientation`).
        """
        if not self.orientation:
            raise CalibrationError("this model has no probe rotation: build it with orientation=True")
        n, S, N = self.robot.n_joints, len(self.stations), poses.n
        x = self._checked(x)
        maps = maps or self.maps(poses)
        reg = x[: 6 * S].reshape(S, 6)
        tw = maps.twists(x, N, n)
        kin = self._kinematics(poses.q + maps.joint_changes(x, N, n), tw, maps.constant_frames, x[self.tool_slice])
        J = np.zeros((N, 6, len(x)))
        p = self._point_jacobian(J[:, :3], kin, reg, poses.station, tw, maps, "tracker")
        R = self._rotation_jacobian(J[:, 3:], kin, x, poses.station, tw, maps)
        return p, R, J

    def evaluate_points_rotations(self, x: np.ndarray, poses: PoseSet, maps: Maps) -> tuple[np.ndarray, np.ndarray]:
        """Points and probe orientations in each pose's tracker frame without Jacobians, from one
        pass of the chain: the values of :meth:`evaluate` and :meth:`evaluate_orientation` with
        ``maps`` and ``jacobian=False`` (the same arrays: one chain where those run it twice).

        Returns
        -------
        p : ndarray, shape (N, 3) [m]
        R : ndarray, shape (N, 3, 3)
        """
        n, S, N = self.robot.n_joints, len(self.stations), poses.n
        x = self._checked(x)
        if not self.orientation or (maps.constant_frames and N <= _SMALL_BATCH):   # their own paths
            return (self.evaluate(x, poses, maps, jacobian=False)[0],
                    self.evaluate_orientation(x, poses, maps, jacobian=False)[0])
        tw = maps.twists(x, N, n)
        T = self._tips_batched(poses.q + maps.joint_changes(x, N, n), tw, maps.constant_frames)
        p_base = np.einsum("nij,j->ni", T[:, :3, :3], x[self.tool_slice]) + T[:, :3, 3]
        reg = x[: 6 * S].reshape(S, 6)
        p = self.to_frame(p_base, reg, poses.station, "tracker")
        return p, self._probe_rotation(T[:, :3, :3], x, poses.station)

    def _checked(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        P = len(self.space())
        if x.shape != (P,):
            raise CalibrationError(f"expected {P} parameters, got {x.shape}")
        return x

    def _point_jacobian(self, J: np.ndarray, kin: dict, reg: np.ndarray, st: np.ndarray, tw: np.ndarray,
                        maps: Maps, frame: str) -> np.ndarray:
        """Fill ``J`` (N, 3, P), zeros on entry, with d p / d x; returns the points in ``frame``."""
        S, N = len(reg), len(st)
        p_base, R_tip, Jq, R_F, r_F = kin["p"], kin["R_tip"], kin["Jq"], kin["R_F"], kin["r_F"]
        R_s = np.array([pin.exp3(w) for w in reg[:, 3:]]) if S else np.zeros((0, 3, 3))
        p_out = self.to_frame(p_base, reg, st, frame)
        Rk = R_s[st] if frame == "tracker" else np.broadcast_to(np.eye(3), (N, 3, 3))
        if frame == "tracker":
            for s in range(S):
                m = st == s
                J[m, :, 6 * s: 6 * s + 3] = np.eye(3)
                Jr = pin.Jexp3(reg[s, 3:])
                J[m, :, 6 * s + 3: 6 * s + 6] = -R_s[s] @ skew(p_base[m]) @ Jr
        J[:, :, 6 * S: 6 * S + 3] = Rk @ R_tip
        # frame effects: R_F [I, -[r]x] Jexp6(e); joint effects: the point's joint Jacobian
        _effect_columns(J, Rk, np.concatenate([R_F, -R_F @ skew(r_F)], axis=3), Jq, tw, maps)
        return p_out

    def _kinematics(self, q: np.ndarray, tw: np.ndarray, constant: bool, tool: np.ndarray,
                    frames: bool = True) -> dict:
        """What the Jacobians are made of (base frame), for all poses at once.

        Returns a dict of ``p`` (N, 3) reflector positions, ``R_tip`` (N, 3, 3), ``Jq`` (N, 3, n)
        the reflector's joint Jacobian, ``Jw`` (N, 3, n) the tip's angular joint Jacobian,
        and with ``frames`` (the identification Jacobian's; compensation needs only the joint
        Jacobians) ``R_F`` (N, n, 3, 3) and ``r_F`` (N, n, 3): each error frame's rotation and
        the reflector expressed in it.

        The batched NumPy chain of :meth:`_positions_batched` (over chunks of ``CHUNK`` poses)
        with each joint's world axis a and origin o taken on the way: a revolute joint moves the
        reflector by a x (p - o) and turns the tip by a, a prismatic one moves it by a. This is
        Pinocchio's joint Jacobian (``computeJointJacobians``, LOCAL_WORLD_ALIGNED, shifted to
        the reflector), which the pose-by-pose loop it replaced read (equal to 1e-15,
        tests/test_linear_cost.py); on the UR10 with 8931 poses 35 ms against 0.72 s.
        """
        n, N = self.robot.n_joints, len(q)
        out = {"p": np.empty((N, 3)), "R_tip": np.empty((N, 3, 3)), "Jq": np.empty((N, 3, n)),
               "Jw": np.empty((N, 3, n))}
        if frames:
            out.update(R_F=np.empty((N, n, 3, 3)), r_F=np.empty((N, n, 3)))
        for a in range(0, N, CHUNK):
            b = min(a + CHUNK, N)
            self._kinematics_chunk(q[a:b], tw[a:b], constant, tool, {k: v[a:b] for k, v in out.items()})
        return out

    def _kinematics_chunk(self, q: np.ndarray, tw: np.ndarray, constant: bool, tool: np.ndarray,
                          out: dict) -> None:
        """:meth:`_kinematics` of a few poses, written into the views ``out``."""
        robot = self.robot
        model = robot.model
        n, N = robot.n_joints, len(q)
        placements = [model.jointPlacements[i].homogeneous for i in range(1, n + 1)]
        placements.append(model.frames[robot.tip_id].placement.homogeneous)
        frames = "R_F" in out
        F = np.empty((N, n if frames else 1, 4, 4))  # error frame i: after joint i + 1, on joint i + 2's placement
        axes, origins = np.empty((N, n, 3)), np.empty((N, n, 3))
        prismatic = np.zeros(n, dtype=bool)
        T = np.broadcast_to(np.eye(4), (N, 4, 4))
        for i in range(n):
            P = placements[i]
            if i >= 1:
                P = self._perturbed(P, tw, i - 1, constant)
            T = T @ P
            if i >= 1 and frames:
                F[:, i - 1] = T
            prismatic[i], axis = joint_axis(model.joints[i + 1])
            # the joint's motion keeps its axis (and, revolute, its origin): read them before it
            axes[:, i] = T[:, :3, :3] @ axis
            origins[:, i] = T[:, :3, 3]
            T = T @ _motion_batch(prismatic[i], axis, q[:, i])
        F[:, -1] = T @ self._perturbed(placements[n], tw, n - 1, constant)
        R_tip, t_tip = F[:, -1, :3, :3], F[:, -1, :3, 3]
        p = R_tip @ tool + t_tip
        out["p"][:] = p
        out["R_tip"][:] = R_tip
        lever = np.cross(axes, p[:, None, :] - origins)  # (N, n, 3)
        out["Jq"][:] = np.where(prismatic[None, :, None], axes, lever).transpose(0, 2, 1)
        out["Jw"][:] = np.where(prismatic[None, :, None], 0.0, axes).transpose(0, 2, 1)
        if not frames:
            return
        R_F = F[:, :, :3, :3]
        out["R_F"][:] = R_F
        # r_F = R_F^T (p - t_F)
        out["r_F"][:] = np.einsum("nkji,nkj->nki", R_F, p[:, None, :] - F[:, :, :3, 3])

    def evaluate_orientation(self, x: np.ndarray, poses: PoseSet, maps: Maps | None = None, jacobian: bool = True):
        """Predicted probe orientation in each pose's tracker frame and its Jacobian.

        The probe frame is ``base_in_tracker * oMtip * exp3(tool_r)`` (needs ``orientation``).
        The Jacobian is that of a local perturbation: R(x + dx) = R(x) exp3(Jrot dx), from the
        same pass as the positions: joint effects through the tip's angular joint Jacobian,
        error frames through R_F [0, I] Jexp6, registration rotations through Jexp3.

        Returns
        -------
        R : ndarray, shape (N, 3, 3)
        Jrot : ndarray, shape (N, 3, P) [rad per unit parameter], or None without ``jacobian``
        """
        if not self.orientation:
            raise CalibrationError("this model has no probe rotation: build it with orientation=True")
        n, N = self.robot.n_joints, poses.n
        x = self._checked(x)
        maps = maps or self.maps(poses)
        dq = maps.joint_changes(x, N, n)
        tw = maps.twists(x, N, n)
        if not jacobian:
            R_tip = self._tips_batched(poses.q + dq, tw, maps.constant_frames)[:, :3, :3]
            return self._probe_rotation(R_tip, x, poses.station), None
        kin = self._kinematics(poses.q + dq, tw, maps.constant_frames, x[self.tool_slice])
        Jrot = np.zeros((N, 3, len(x)))
        return self._rotation_jacobian(Jrot, kin, x, poses.station, tw, maps), Jrot

    def _probe_rotation(self, R_tip: np.ndarray, x: np.ndarray, st: np.ndarray) -> np.ndarray:
        """The probe frame in each pose's tracker frame, ``R_s R_tip exp3(tool_r)``."""
        S = len(self.stations)
        R_s = np.array([pin.exp3(w) for w in x[: 6 * S].reshape(S, 6)[:, 3:]])[st]
        return R_s @ R_tip @ pin.exp3(x[6 * S + 3: 6 * S + 6])

    def _rotation_jacobian(self, Jrot: np.ndarray, kin: dict, x: np.ndarray, st: np.ndarray, tw: np.ndarray,
                           maps: Maps) -> np.ndarray:
        """Fill ``Jrot`` (N, 3, P), zeros on entry, with the local rotation Jacobian; returns R."""
        S = len(self.stations)
        reg = x[: 6 * S].reshape(S, 6)
        w_tool = x[6 * S + 3: 6 * S + 6]
        R_s = np.array([pin.exp3(w) for w in reg[:, 3:]])[st]
        R = R_s @ kin["R_tip"] @ pin.exp3(w_tool)
        Rt = np.transpose(R, (0, 2, 1))  # world (tracker) angular velocity -> local
        for s in range(S):
            m = st == s
            Jrot[m, :, 6 * s + 3: 6 * s + 6] = Rt[m] @ R_s[m] @ pin.Jexp3(reg[s, 3:])
        Jrot[:, :, 6 * S + 3: 6 * S + 6] = pin.Jexp3(w_tool)
        # the angular block of each error twist rotates the probe by R_F dw; joints by their axes
        R_F = kin["R_F"]
        _effect_columns(Jrot, Rt @ R_s, np.concatenate([np.zeros_like(R_F), R_F], axis=3), kin["Jw"], tw, maps)
        return R

    def to_frame(self, p_base: np.ndarray, reg: np.ndarray, station: np.ndarray, frame: str) -> np.ndarray:
        """Base-frame points (N, 3) [m] into each pose's tracker frame (``frame="tracker"``) or as they
        are (``"base"``); ``reg`` (S, 6) are the registration values, ``station`` (N,) indices."""
        if frame == "base":
            return p_base
        if frame != "tracker":
            raise CalibrationError(f"unknown frame {frame!r}; expected 'tracker' or 'base'")
        R_s = np.array([pin.exp3(w) for w in reg[:, 3:]]) if len(reg) else np.zeros((0, 3, 3))
        return np.einsum("nij,nj->ni", R_s[station], p_base) + reg[station, :3]

    def _positions_batched(self, q: np.ndarray, tw: np.ndarray, constant: bool, tool: np.ndarray) -> np.ndarray:
        """Reflector positions in the base frame for all poses at once, shape (N, 3) [m].

        The same chain as Pinocchio's forward kinematics (checked against it to 1e-12 in the
        tests), vectorised over poses: per joint one batched 4x4 product with the (perturbed)
        placement and one with the joint's motion. The identification Jacobian
        (:meth:`_kinematics`) runs the same chain.
        """
        n, N = self.robot.n_joints, len(q)
        if constant and N <= _SMALL_BATCH:
            return self._positions_few(q, tw[0] if len(tw) else np.zeros((n, 6)), tool)
        if N > CHUNK:
            return np.concatenate([self._positions_batched(q[i: i + CHUNK], tw[i: i + CHUNK], constant, tool)
                                   for i in range(0, N, CHUNK)])
        T = self._tips_batched(q, tw, constant)
        return np.einsum("nij,j->ni", T[:, :3, :3], tool) + T[:, :3, 3]

    def _tips_batched(self, q: np.ndarray, tw: np.ndarray, constant: bool) -> np.ndarray:
        """The tip frames in the base frame, shape (N, 4, 4): the chain of :meth:`_positions_batched`."""
        robot = self.robot
        model = robot.model
        n, N = robot.n_joints, len(q)
        if N > CHUNK:
            return np.concatenate([self._tips_batched(q[i: i + CHUNK], tw[i: i + CHUNK], constant)
                                   for i in range(0, N, CHUNK)])
        placements = [model.jointPlacements[i].homogeneous for i in range(1, n + 1)]
        placements.append(model.frames[robot.tip_id].placement.homogeneous)
        T = np.broadcast_to(np.eye(4), (N, 4, 4))
        for i in range(n):
            P = placements[i]
            if i >= 1:  # error frame i-1 sits on this joint's placement
                P = self._perturbed(P, tw, i - 1, constant)
            prismatic, axis = joint_axis(model.joints[i + 1])
            T = (T @ P) @ _motion_batch(prismatic, axis, q[:, i])
        return T @ self._perturbed(placements[n], tw, n - 1, constant)

    def _positions_few(self, q: np.ndarray, tw: np.ndarray, tool: np.ndarray) -> np.ndarray:
        """A few poses: Pinocchio's forward kinematics on a cached perturbed workspace."""
        key = tw.tobytes()
        cache = self._workspaces
        if key not in cache:
            robot = self.robot
            model = pin.Model(robot.model)
            n = robot.n_joints
            for i in range(1, n):
                model.jointPlacements[i + 1] = model.jointPlacements[i + 1] * pin.exp6(tw[i - 1])
            tip = robot.model.frames[robot.tip_id].placement * pin.exp6(tw[n - 1])
            cache.clear()
            cache[key] = (model, model.createData(), tip)
        model, data, tip = cache[key]
        n = self.robot.n_joints
        out = np.empty((len(q), 3))
        for k, qk in enumerate(q):
            pin.forwardKinematics(model, data, qk)
            out[k] = (data.oMi[n] * tip).act(tool)
        return out

    @property
    def _workspaces(self) -> dict:
        """This thread's perturbed models and their ``pin.Data`` (:func:`_thread_workspace`)."""
        return _thread_workspace(self, "kinematics")

    def _gravity_torque(self, q: np.ndarray, pi: np.ndarray, joint: int) -> np.ndarray:
        """:func:`gravity_torque` with the gravity model of ``pi`` cached (a calibration
        predicts with one ``pi`` per compliant joint; a fit changes it every step)."""
        return gravity_torque(self.robot, q, pi, joint, self._gravity_workspace(pi, joint))

    def gravity_torque_rate(self, q: np.ndarray, pi: np.ndarray, joint: int) -> tuple[np.ndarray, np.ndarray]:
        """:func:`gravity_torque_rate` (torque and rate) with the gravity models of ``pi`` cached."""
        cache = self._gravity_workspaces
        key = ("rate", joint, np.asarray(pi, dtype=float).tobytes())
        if key not in cache:
            if len(cache) >= 8:
                cache.clear()
            cache[key] = gravity_rate_models(self.robot.model, pi)
        return gravity_torque_rate(self.robot, q, pi, joint, cache[key])

    def _gravity_workspace(self, pi: np.ndarray, joint: int) -> tuple:
        """(:func:`gravity_model` of ``pi``, its data), cached."""
        cache = self._gravity_workspaces
        key = (joint, np.asarray(pi, dtype=float).tobytes())
        if key not in cache:
            if len(cache) >= 8:
                cache.clear()
            gm = gravity_model(self.robot.model, pi)
            cache[key] = (gm, gm.createData())
        return cache[key]

    @property
    def _gravity_workspaces(self) -> dict:
        """This thread's gravity models and their ``pin.Data`` (:func:`_thread_workspace`)."""
        return _thread_workspace(self, "gravity")

    @staticmethod
    def _perturbed(P: np.ndarray, tw: np.ndarray, i: int, constant: bool) -> np.ndarray:
        """Placement P right-multiplied by exp6 of frame i's error twist: (4, 4) or (N, 4, 4)."""
        if constant or _same_rows(tw[:, i]):
            return P @ pin.exp6(tw[0, i]).homogeneous if len(tw) and np.any(tw[0, i]) else P
        return P @ np.array([pin.exp6(t).homogeneous for t in tw[:, i]])


@contextmanager
def keeping_maps():
    """Within it, :meth:`ArmModel.maps` keeps the last maps it built in this thread (a search's
    many fits of one model on one pose set); on leaving they are dropped, so no model holds its
    maps beyond the search (a calibration's model outlives its fit). Nested use keeps them until
    the outermost exit."""
    outer = getattr(_WORKSPACES, "last_maps", None) is not None
    if not outer:
        _WORKSPACES.last_maps = ()
    try:
        yield
    finally:
        if not outer:
            _WORKSPACES.last_maps = None


def geometric_twists(model: ArmModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The geometric part of a fitted model, the part that folds into joint origins.

    Parameters
    ----------
    model : ArmModel
    x : ndarray, shape (len(model.space()),)
        Its parameters.

    Returns
    -------
    twists : ndarray, shape (n, 6) [m, rad]
        Error twist after each joint (``pin.exp6`` order: linear, angular).
    offsets : ndarray, shape (n,) [rad, or m for a prismatic joint]
        Joint offsets.
    """
    n = model.robot.n_joints
    twists = np.zeros((n, 6))
    offsets = np.zeros(n)
    for e, sl in zip(model.effects, model.effect_slices()):
        if e.geometric and e.kind == "frame":     # error frames
            twists += e.constant_frame_map(n) @ x[sl]
        elif e.geometric and e.kind == "joint":   # joint offsets
            offsets[e.joint - 1] += x[sl][0]
    return twists, offsets


def gravity_model(model: pin.Model, pi: np.ndarray) -> pin.Model:
    """A copy of ``model`` whose body inertias carry the dynamic parameters ``pi``.

    Parameters
    ----------
    model : pin.Model
    pi : ndarray, shape (10 n,)
        Dynamic parameters in Pinocchio's order (m, m c, inertia) per body.

    Returns
    -------
    pin.Model
        Its ``computeGeneralizedGravity`` is the gravity torque of ``pi`` (row by row the
        regressor at rest times ``pi``). Gravity needs only each body's mass and first moment,
        so the rotational inertia is set to zero; negative masses are kept (the compliance
        basis is a free combination); an exact zero mass becomes 1e-12 of the largest one so
        that the lever ``h / m`` exists (its torque: 1e-12 of the heaviest body's).
    """
    out = pin.Model(model)
    rows = np.asarray(pi, dtype=float).reshape(-1, 10)
    tiny = 1e-12 * max(float(np.max(np.abs(rows[:, 0]))), 1.0)
    for k, row in enumerate(rows, start=1):
        m = row[0] if row[0] != 0.0 else tiny
        out.inertias[k] = pin.Inertia(m, row[1:4] / m, np.zeros((3, 3)))
    return out


def gravity_torque(robot: Robot, q: np.ndarray, pi: np.ndarray, joint: int,
                   workspace: tuple | None = None) -> np.ndarray:
    """Gravity torque of one joint for inertial parameters ``pi``, at every pose [N m].

    The same quantity as row ``joint`` of Pinocchio's torque regressor at rest times ``pi``
    (checked in the tests), through ``pin.computeGeneralizedGravity`` on :func:`gravity_model`:
    ~1 us per pose, half the time of the batched NumPy chain it replaced (measured on the iiwa,
    10000 poses: 13 against 28-46 ms).

    Parameters
    ----------
    q : ndarray, shape (N, n) [rad]
    pi : ndarray, shape (10 n,)
    joint : int
        1-based.
    workspace : (pin.Model, pin.Data), optional
        :func:`gravity_model` of ``pi`` and its data, when already built.

    Returns
    -------
    ndarray, shape (N,)
    """
    if workspace is None:
        gm = gravity_model(robot.model, pi)
        workspace = (gm, gm.createData())
    gm, gd = workspace
    g, j = pin.computeGeneralizedGravity, joint - 1
    return np.fromiter((g(gm, gd, qk)[j] for qk in q), dtype=float, count=len(q))


def gravity_rate_models(model: pin.Model, pi: np.ndarray) -> list:
    """The models whose gravity derivatives sum to those of ``pi``: ``[(model, data, sign)]``.

    Pinocchio's ``computeGeneralizedGravityDerivatives`` goes wrong on a body of negative, zero
    or nearly zero mass, whose lever ``h / m`` is huge (a fitted compliance basis is a free
    combination, :func:`gravity_model`: a -2e-5 kg rad/(N m) body gave derivatives of 1e8 where
    central differences gave 1e-3; a fit with the mass columns eliminated has no mass at all).
    Gravity is linear in ``pi``, so then ``pi`` is taken as ``(pi + s) - s`` with ``s`` a point
    mass at each body's origin of ``|m_k| + max(max |m|, max |h| / 1 m)``: both terms have
    positive masses and levers below ~1 m.
    """
    rows = np.asarray(pi, dtype=float).reshape(-1, 10)
    m, h = rows[:, 0], np.linalg.norm(rows[:, 1:4], axis=1)
    scale = max(float(np.max(np.abs(m))), float(np.max(h)) / 1.0, 1e-300)   # [kg]; h / (1 m)
    if np.all(m > 1e-3 * scale) and np.all(h < 10.0 * m):
        gm = gravity_model(model, pi)
        return [(gm, gm.createData(), 1.0)]
    shift = np.zeros_like(rows)
    shift[:, 0] = np.abs(m) + scale
    out = []
    for part, sign in ((rows + shift, 1.0), (shift, -1.0)):
        gm = gravity_model(model, part.ravel())
        out.append((gm, gm.createData(), sign))
    return out


def gravity_torque_rate(robot: Robot, q: np.ndarray, pi: np.ndarray, joint: int,
                        workspace: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gravity torque of one joint and its rate d tau / d q at every pose, in one pass.

    Row ``joint`` of Pinocchio's analytic ``computeGeneralizedGravityDerivatives`` on
    :func:`gravity_rate_models` (~1.6 us per pose and model on the iiwa); the same pass leaves
    the torque itself in the data's ``g`` (equal to :func:`gravity_torque` to round-off, and the
    rate to central differences of it, in the tests). Parameters as :func:`gravity_torque`,
    ``workspace`` being :func:`gravity_rate_models` of ``pi``.

    Returns
    -------
    tau : ndarray, shape (N,) [N m]
    rate : ndarray, shape (N, n) [N m/rad]
    """
    if workspace is None:
        workspace = gravity_rate_models(robot.model, pi)
    d, j = pin.computeGeneralizedGravityDerivatives, joint - 1
    q = np.asarray(q, dtype=float)
    tau, rate = np.zeros(len(q)), np.zeros(q.shape)
    for gm, gd, sign in workspace:
        r = np.empty(q.shape)
        t = np.empty(len(q))
        for k, qk in enumerate(q):
            r[k] = d(gm, gd, qk)[j]
            t[k] = gd.g[j]
        rate += sign * r
        tau += sign * t
    return tau, rate


def _effect_columns(J: np.ndarray, Rk: np.ndarray, B: np.ndarray, Jq: np.ndarray, tw: np.ndarray,
                    maps: Maps) -> None:
    """Fill the effect columns of J (N, 3, P) in place.

    ``B`` (N, n, 3, 6) maps each frame's error twist to the base-frame quantity (point velocity or
    angular velocity), ``Jq`` (N, 3, n) the joint rates to it, ``Rk`` (N, 3, 3) rotates it into the
    output frame; the twists' own Jacobian Jexp6(e) is applied when the twists are not zero.
    """
    N, n = B.shape[0], B.shape[1]
    if maps.frame_const or maps.frame_pose:
        if np.any(tw):
            if maps.constant_frames or _same_rows(tw):
                B = B @ np.array([pin.Jexp6(tw[0, i]) for i in range(n)])
            else:
                B = B @ np.array([[pin.Jexp6(tw[k, i]) for i in range(n)] for k in range(N)])
        # (N, 3, 6 n): pose by pose, the output row against (frame, twist component); the
        # contractions over frames and components are then BLAS products (einsum's were 0.1 s of
        # a 0.15 s Jacobian on 8931 UR10 poses)
        B = (Rk[:, None] @ B).transpose(0, 2, 1, 3).reshape(N, 3, 6 * n)
        for sl, G in maps.frame_const:
            J[:, :, sl] = (B.reshape(3 * N, 6 * n) @ G.reshape(6 * n, -1)).reshape(N, 3, -1)
        for sl, G in maps.frame_pose:
            J[:, :, sl] = B @ G.reshape(N, 6 * n, -1)
    if maps.joint:
        Jq = Rk @ Jq
        for sl, A, j in maps.joint:
            # one joint: the product with the others' zero rows added nothing
            J[:, :, sl] = Jq @ A if j is None else Jq[:, :, j, None] * A[:, None, :]


def _compact_joint_map(A: np.ndarray) -> tuple[np.ndarray, int | None]:
    """A joint map (N, n, p) as :class:`Maps` keeps it: ``(A[:, j], j)`` when only joint j moves."""
    moved = np.flatnonzero(np.any(A != 0.0, axis=(0, 2)))
    if len(moved) > 1:
        return A, None
    j = int(moved[0]) if len(moved) else 0
    return np.ascontiguousarray(A[:, j, :]), j


def _same_rows(tw: np.ndarray) -> bool:
    """True when every pose has the same error twists (pose-dependent effects at zero)."""
    return len(tw) > 0 and bool(np.all(tw == tw[:1]))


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
    R = closest_rotation(H.T)   # maximises tr(R H): the projection of H^T onto SO(3)
    return R, cb - R @ ca
