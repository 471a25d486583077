"""The mobile manipulator's one parameter vector, its prediction, its Jacobian and its problem.

``x = [registration (6), tool (3), effect blocks...]``: the registration is the room (the
odometry frame: the platform's pose at the session's first sample) in the tracker frame,
``reg_x, reg_y, reg_z`` [m], ``reg_rx, reg_ry, reg_rz`` [rad]; the tool is the measured point in
the tip frame [m]; the effects are the platform's (:mod:`manipcal.effects.platform`: mount,
odometry blocks, base tilt) and the arm's (:mod:`manipcal.effects`), in any order.

A measured point at a row with arm joints q, base pose ``(x, y, theta)`` (the odometry
integrated from the first sample through the wheel effects, :func:`manipcal.mobile.model.odometry`)
and arm gravity moment ``M`` (:meth:`~manipcal.mobile_arm.model.MobileManipulator.gravity_moment`)
is predicted as::

    p_A = arm point in the platform frame (ArmModel, the arm's effects and the tool)
    p_1 = o + exp3(r_m) (p_A - o) + t_m                  mount, o the arm's root
    p_2 = s + exp3(c_roll M_x, c_pitch M_y, 0) (p_1 - s)  base tilt about the support centre s
    p_3 = Rz(theta) p_2 + (x, y, 0)                        the platform in the room
    p   = exp3(w) p_3 + t                                  registration

The Jacobian is analytic: the arm's from :class:`manipcal.arm.model.ArmModel`, each rotation's
through ``Jexp3``, the odometry's through the derivatives the base machinery carries along the
integration (:func:`manipcal.mobile.model.integrate`). :class:`MobileProblem` states it in the
problem contract (:mod:`manipcal.core.problem`): the CV groups are the stations.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..arm.model import ArmModel
from ..arm.model import TOOL_SPACE
from ..effects.effect import PoseSet
from ..errors import CalibrationError
from ..mobile import model as B
from ..effects.wheels import WheeledModel
from ..core.params import Param, ParamSpace
from ..core.so3 import skew
from ..effects.platform import BaseTilt, Mount, OdometryBlock, PlatformEffect, Slip
from .model import MobileManipulator

__all__ = ["Observations", "MobileArmModel", "MobileProblem", "REGISTRATION_SPACE", "exp3_batch", "jexp3_batch"]

REGISTRATION_SPACE = ParamSpace(tuple(Param(f"reg_{c}", "registration", "m" if k < 3 else "rad", None)
                                      for k, c in enumerate(("x", "y", "z", "rx", "ry", "rz"))))


@dataclass(frozen=True, eq=False)
class Observations:
    """The measured rows of a session and what their prediction needs.

    Attributes
    ----------
    q : ndarray, shape (N, n) [rad or m]
        Arm joints at the measured rows.
    sample : ndarray of int, shape (N,)
        Row of each measurement in the log.
    dphi : ndarray, shape (T, W) [rad]
        Wheel rotation during each sample of the whole log (row 0: zero).
    moment : ndarray, shape (N, 2) [N m]
        The arm's gravity moment (roll, pitch) about the support centre.
    station : ndarray of int, shape (N,)
        Station of each row, 0 .. K-1.
    p_meas : ndarray, shape (N, 3) [m]
        Measured points in the tracker frame.
    """

    q: np.ndarray
    sample: np.ndarray
    dphi: np.ndarray
    moment: np.ndarray
    station: np.ndarray
    p_meas: np.ndarray

    @property
    def n(self) -> int:
        return len(self.q)

    @cached_property
    def poses(self) -> PoseSet:
        """The arm's poses (one station: the arm sees no tracker of its own)."""
        return PoseSet(q=self.q, station=np.zeros(self.n, dtype=int))

    def subset(self, idx) -> "Observations":
        """The rows ``idx`` (index or mask), the whole wheel log kept."""
        return Observations(self.q[idx], self.sample[idx], self.dphi, self.moment[idx], self.station[idx],
                            self.p_meas[idx])


def exp3_batch(w: np.ndarray) -> np.ndarray:
    """``exp3`` of each rotation vector, (N, 3) -> (N, 3, 3) (Rodrigues)."""
    th = np.linalg.norm(w, axis=1)
    K = skew(w)
    small = th < 1e-8
    a = np.where(small, 1.0 - th ** 2 / 6, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5 - th ** 2 / 24, (1 - np.cos(th)) / np.where(small, 1.0, th ** 2))
    return np.eye(3)[None] + a[:, None, None] * K + b[:, None, None] * (K @ K)


def jexp3_batch(w: np.ndarray) -> np.ndarray:
    """Right Jacobian of ``exp3`` (Pinocchio's ``Jexp3``) of each rotation vector, (N, 3, 3)."""
    th = np.linalg.norm(w, axis=1)
    K = skew(w)
    small = th < 1e-6
    t = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th ** 2 / 24, (1 - np.cos(th)) / t ** 2)
    b = np.where(small, 1.0 / 6 - th ** 2 / 120, (th - np.sin(th)) / t ** 3)
    return np.eye(3)[None] - a[:, None, None] * K + b[:, None, None] * (K @ K)


@dataclass(frozen=True, eq=False)
class MobileArmModel:
    """The robot and its effects: the joint parameter vector's layout and its prediction.

    Offers what the diagnosis uses of an :class:`~manipcal.arm.model.ArmModel` (``robot``, ``space``,
    ``groups``, ``effects``, ``effect_slices``, ``with_effects``, ``head_size``).

    Attributes
    ----------
    mm : MobileManipulator
    effects : tuple
        Platform blocks (:class:`~manipcal.effects.platform.PlatformEffect`) and arm effects
        (:class:`manipcal.effects.Effect`, prepared), in parameter order.
    """

    mm: MobileManipulator
    effects: tuple = ()
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    head_size = 9

    @property
    def robot(self):
        return self.mm.robot

    @cached_property
    def _space(self) -> ParamSpace:
        params = REGISTRATION_SPACE.params + TOOL_SPACE.params
        for e in self.effects:
            params += e.space_on(self.robot).params
        return ParamSpace(params)

    def space(self) -> ParamSpace:
        return self._space

    @cached_property
    def _slices(self) -> tuple:
        out, start = [], self.head_size
        for e in self.effects:
            n = len(e.space())
            out.append(slice(start, start + n))
            start += n
        return tuple(out)

    def effect_slices(self) -> list[slice]:
        return list(self._slices)

    def with_effects(self, effects) -> "MobileArmModel":
        return MobileArmModel(self.mm, tuple(effects))

    def groups(self) -> list[np.ndarray]:
        """Identifiability priority: registration + tool, then each effect in order."""
        return [np.arange(self.head_size)] + [np.arange(s.start, s.stop) for s in self._slices]

    def effect(self, name: str):
        """The block of that name or label, or None."""
        return next((e for e in self.effects if e.label == name or e.name == name), None)

    # -- the parts -------------------------------------------------------------------------------
    @cached_property
    def _parts(self):
        arm_fx, arm_cols, odo, mount, tilt = [], [np.arange(6, 9)], [], None, None
        for e, sl in zip(self.effects, self._slices):
            cols = np.arange(sl.start, sl.stop)
            if isinstance(e, Slip):
                continue                      # :attr:`_slips`
            if isinstance(e, Mount):
                mount = cols
            elif isinstance(e, BaseTilt):
                tilt = cols
            elif isinstance(e, OdometryBlock):
                odo.append((e, cols))
            elif isinstance(e, PlatformEffect):
                raise CalibrationError(f"unknown platform effect {e!r}")
            else:
                arm_fx.append(e)
                arm_cols.append(cols)
        arm = ArmModel(self.robot, (), tuple(arm_fx))
        wm = WheeledModel(self.mm.spec, [e.effect for e, _ in odo])
        odo_cols = np.concatenate([c for _, c in odo]) if odo else np.zeros(0, dtype=int)
        return arm, np.concatenate(arm_cols), wm, odo_cols, mount, tilt

    @cached_property
    def _slips(self) -> list:
        """``(start sample, columns)`` of the slip blocks, in time order."""
        out = [(e.start, np.arange(sl.start, sl.stop)) for e, sl in zip(self.effects, self._slices)
               if isinstance(e, Slip)]
        return sorted(out, key=lambda s: s[0])

    def _slipped(self, x, obs, pose, dpose, odo_cols, jacobian: bool):
        """The poses re-anchored by every slip (:class:`~manipcal.effects.platform.Slip`), and
        with ``jacobian`` their derivative (N, 3, P) in all the parameters (odometry and slips)."""
        P = len(self.space())
        G = None
        if jacobian:
            G = np.zeros((obs.n, 3, P))
            G[:, :, odo_cols] = dpose
        pose = pose.copy()
        for start, cols in self._slips:
            m = obs.sample > start
            if not m.any():
                continue
            dx, dy, th = x[cols]
            c, s = np.cos(th), np.sin(th)
            xy = pose[m, :2] @ np.array([[c, s], [-s, c]]) + [dx, dy]
            pose[m, :2], pose[m, 2] = xy, pose[m, 2] + th
            if jacobian:
                A = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                Gm = np.einsum("ij,njp->nip", A, G[m])
                Gm[:, 0, cols] = [1.0, 0.0, 0.0] + np.outer(-(xy[:, 1] - dy), [0.0, 0.0, 1.0])
                Gm[:, 1, cols] = [0.0, 1.0, 0.0] + np.outer(xy[:, 0] - dx, [0.0, 0.0, 1.0])
                Gm[:, 2, cols] = [0.0, 0.0, 1.0]
                G[m] = Gm
        return pose, G

    @property
    def arm(self) -> ArmModel:
        """The arm's part: an :class:`~manipcal.arm.model.ArmModel` without stations (points in the
        platform frame), the tool and the arm's effects."""
        return self._parts[0]

    def arm_x(self, x: np.ndarray) -> np.ndarray:
        """The arm part's parameter vector ``[tool, arm effects]`` from ``x``."""
        return np.asarray(x)[self._parts[1]]

    def base_x(self, x: np.ndarray) -> np.ndarray:
        """The odometry blocks' values, in :class:`~manipcal.effects.wheels.WheeledModel` order."""
        return np.asarray(x)[self._parts[3]]

    def _maps(self, obs: Observations):
        key = id(obs)
        hit = self._cache.get(key)
        if hit is None or hit[0] is not obs:
            hit = (obs, self.arm.maps(obs.poses))
            self._cache.clear()
            self._cache[key] = hit
        return hit[1]

    def base_poses(self, x: np.ndarray, obs: Observations, jacobian: bool = False):
        """Odometry pose (x, y [m], theta [rad]) of every measured row, shape (N, 3), and with
        ``jacobian`` its derivative (N, 3, P_odometry) in the odometry blocks' order."""
        _, _, wm, odo_cols, _, _ = self._parts
        xb = self.base_x(x)
        spec = self.mm.spec
        start = np.zeros(3)
        if jacobian and len(odo_cols):
            M, dM = B.odometry_matrix(spec, xb, with_jac=True, model=wm)
            pose, dpose = B.odometry(spec, xb, obs.dphi, start, with_jac=True, matrix=(M, dM))
            return pose[obs.sample], dpose[obs.sample]
        M = B.odometry_matrix(spec, xb, model=wm)
        pose = B.odometry(spec, xb, obs.dphi, start, matrix=M)
        return pose[obs.sample], (np.zeros((obs.n, 3, 0)) if jacobian else None)

    def _in_room(self, x, obs, p, J, odo_cols):
        """The platform's points ``p`` (N, 3) in the room at the odometry poses (re-anchored by
        the slips); ``J`` (N, 3, P) or None updated in place."""
        N = obs.n
        pose, dpose = self.base_poses(x, obs, J is not None)
        G = None
        if self._slips:
            pose, G = self._slipped(x, obs, pose, dpose, odo_cols, J is not None)
        c, sn = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        Rz = np.zeros((N, 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -sn, sn, c, 1.0
        q2 = np.einsum("nij,nj->ni", Rz, p)
        if J is not None:
            J[:] = Rz @ J
            if len(odo_cols) or G is not None:
                D = np.zeros((N, 3, 3))
                D[:, 0, 0] = D[:, 1, 1] = 1.0
                D[:, 0, 2], D[:, 1, 2] = -q2[:, 1], q2[:, 0]    # d/dtheta: z x (Rz p_2)
                if G is None:
                    J[:, :, odo_cols] = D @ dpose
                else:
                    cols = np.concatenate([odo_cols, *[c_ for _, c_ in self._slips]])
                    J[:, :, cols] = D @ G[:, :, cols]
        return q2 + np.stack([pose[:, 0], pose[:, 1], np.zeros(N)], axis=1)

    # -- prediction ------------------------------------------------------------------------------
    def evaluate(self, x: np.ndarray, obs: Observations, jacobian: bool = True):
        """Predicted points in the tracker frame and their Jacobian (module docstring).

        Parameters
        ----------
        x : ndarray, shape (P,)
        obs : Observations
        jacobian : bool

        Returns
        -------
        p : ndarray, shape (N, 3) [m]
        J : ndarray, shape (N, 3, P), or None
        """
        x = np.asarray(x, dtype=float)
        P = len(self.space())
        if x.shape != (P,):
            raise CalibrationError(f"expected {P} parameters, got {x.shape}")
        arm, arm_cols, _, odo_cols, mount, tilt = self._parts
        N = obs.n
        if jacobian:
            pA, JA = arm.evaluate(self.arm_x(x), obs.poses, self._maps(obs), jacobian=True, frame="base")
        else:
            pA, _ = arm.evaluate(self.arm_x(x), obs.poses, jacobian=False, frame="base")
        J = np.zeros((N, 3, P)) if jacobian else None
        if jacobian:
            J[:, :, arm_cols] = JA
        # mount: about the arm's root
        p = pA
        if mount is not None:
            o = self.mm.arm_root
            t_m, r_m = x[mount[:3]], x[mount[3:]]
            Rm = pin.exp3(r_m)
            d = p - o
            p = o + d @ Rm.T + t_m
            if jacobian:
                J[:] = np.einsum("ij,njp->nip", Rm, J)
                J[:, :, mount[:3]] = np.eye(3)
                J[:, :, mount[3:]] = -np.einsum("ij,njk->nik", Rm, skew(d)) @ pin.Jexp3(r_m)
        # base tilt about the support centre
        if tilt is not None:
            s = np.array([self.mm.support[0], self.mm.support[1], 0.0])
            a = np.zeros((N, 3))
            a[:, 0] = x[tilt[0]] * obs.moment[:, 0]
            a[:, 1] = x[tilt[1]] * obs.moment[:, 1]
            Rt = exp3_batch(a)
            d = p - s
            p = s + np.einsum("nij,nj->ni", Rt, d)
            if jacobian:
                J[:] = Rt @ J
                G = -np.einsum("nij,njk->nik", Rt, skew(d)) @ jexp3_batch(a)   # dp / da (N, 3, 3)
                J[:, :, tilt[0]] = G[:, :, 0] * obs.moment[:, :1]
                J[:, :, tilt[1]] = G[:, :, 1] * obs.moment[:, 1:]
        # the platform in the room
        p = self._in_room(x, obs, p, J, odo_cols)
        # registration
        w, t = x[3:6], x[:3]
        Rr = pin.exp3(w)
        out = p @ Rr.T + t
        if jacobian:
            J[:] = np.einsum("ij,njp->nip", Rr, J)
            J[:, :, :3] = np.eye(3)
            J[:, :, 3:6] = -np.einsum("ij,njk->nik", Rr, skew(p)) @ pin.Jexp3(w)
        return out, J

    def odometry_spec(self, x: np.ndarray) -> B.BaseSpec:
        """The base spec with the odometry blocks' values folded into the wheels."""
        _, _, wm, _, _, _ = self._parts
        geo = wm.geometry(self.base_x(x))
        from dataclasses import replace
        wheels = tuple(replace(w, x=float(geo.p[i, 0]), y=float(geo.p[i, 1]), yaw=float(geo.psi[i]),
                               diameter=float(2 * geo.r[i])) for i, w in enumerate(self.mm.spec.wheels))
        return replace(self.mm.spec, wheels=wheels)


class MobileProblem:
    """A session's measured rows and the joint model, in the problem contract of
    :mod:`manipcal.core.problem`: residual ``p - p_meas`` (3 rows per measured row) [m], its analytic
    Jacobian, the CV group of a row its station (whole stations are held out), the identifiability
    priority the model's groups (registration and tool first, the effects in their order)."""

    def __init__(self, model: MobileArmModel, obs: Observations):
        self.model, self.obs = model, obs

    def space(self) -> ParamSpace:
        return self.model.space()

    def evaluate(self, z: np.ndarray, jacobian: bool = True):
        p, J = self.model.evaluate(z, self.obs, jacobian)
        r = (p - self.obs.p_meas).ravel()
        return r, (J.reshape(-1, J.shape[2]) if jacobian else None)

    def cv_groups(self) -> np.ndarray:
        return np.repeat(self.obs.station, 3)

    def groups(self) -> list[np.ndarray]:
        return self.model.groups()
