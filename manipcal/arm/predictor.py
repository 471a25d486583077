"""A calibration prepared for one pose per call: the fitted geometry baked into a Pinocchio model.

:meth:`manipcal.arm.calibration.Calibration.predict` is built for batches: every call validates its
inputs into a :class:`~manipcal.effects.effect.PoseSet`, asks each effect for its joint change
and runs a vectorised chain. For one pose that fixed cost is ~37 us (geometry) to ~49 us
(with compliance) against ~1.7 us for Pinocchio's forward kinematics (benchmarks/README.md,
`prediction` at 7601c0e).
:class:`PointPredictor` moves the fixed cost to its construction:

* the error frames ("Reduced Error Model for Learning-based Calibration of Serial Manipulators", eq.
  3-5, constant twists) right-multiply the joint placements of a copy of the model, as in the
  identification pass;
* constant joint offsets are baked in too: a revolute or prismatic joint's motion satisfies
  ``M(q + d) = M(q) M(d)``, so ``M(d)`` left-multiplies the next placement (the tip frame for
  the last joint);
* the station's registration (tracker from base) left-multiplies the first joint's placement,
  and the reflector is a frame of the last joint at the fitted tool point;
* gravity compliance (``sag_j = -tau_j(q; pi_j)``, :mod:`manipcal.effects.compliance`) is one
  ``pin.computeGeneralizedGravity`` per compliant joint on the nominal model with the fitted
  inertial parameters ``pi_j`` as its inertias (:func:`manipcal.arm.model.gravity_model`).

A call is then ``computeGeneralizedGravity`` per compliant joint, one ``forwardKinematics``
and one frame update. Effects that depend on more than the pose's angles in a way that cannot
be baked in (transmission, backlash, ripple tables: a joint change per call through the
effect's own code; thermal growth or a learned residual model: the whole call through
:meth:`Calibration.predict`) give the same result, without the speed.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .model import gravity_model, joint_axis
from ..effects.effect import PoseSet
from ..errors import CalibrationError

__all__ = ["PointPredictor"]


def _joint_motion(joint, value: float) -> pin.SE3:
    """The motion of a 1-DoF joint by ``value`` [rad or m] as an SE3."""
    prismatic, axis = joint_axis(joint)
    if prismatic:
        return pin.SE3(np.eye(3), axis * value)
    return pin.SE3(pin.exp3(axis * value), np.zeros(3))


class PointPredictor:
    """Predicted measured point of one pose per call, for a fixed station and frame.

    Parameters
    ----------
    calibration : Calibration
    station : str, optional
        Tracker station (default: the calibration's first).
    frame : {"tracker", "base"}
        The frame of the returned point.

    Notes
    -----
    Equal to ``calibration.predict(q[None], station, ..., frame=frame)[0]`` to round-off (the
    tests hold it to 1e-12 m). ``fast`` says whether the call avoids the batch path entirely.
    A predictor owns its Pinocchio data: build one per thread.
    """

    def __init__(self, calibration, station: str | None = None, frame: str = "tracker"):
        if frame not in ("tracker", "base"):
            raise CalibrationError(f"unknown frame {frame!r}; expected 'tracker' or 'base'")
        arm = calibration.model
        stations = list(arm.stations)
        station = stations[0] if station is None else station
        if station not in stations:
            raise CalibrationError(f"unknown tracker station {station!r}; this calibration knows {stations}")
        self._calibration = calibration
        self._station = station
        self._s = stations.index(station)
        self._frame = frame
        robot = arm.robot
        self._n = n = robot.n_joints
        x = np.asarray(calibration.x, dtype=float)
        tw = np.zeros((n, 6))
        offsets = np.zeros(n)
        sag: dict[int, np.ndarray] = {}
        self._slow = []          # (effect, its values): joint changes through the effect's code
        self._fallback = calibration.learned is not None
        for e, sl in zip(arm.effects, arm.effect_slices()):
            v = x[sl]
            if e.geometric and e.kind == "joint":   # a joint offset
                offsets[e.joint - 1] += v[0]
            elif e.gravity_sag:
                j, pi = e.sag_parameters(v)
                sag[j] = sag.get(j, 0.0) + pi
            elif e.kind == "joint":
                self._slow.append((e, v))
            elif e.constant_frame:
                tw += e.constant_frame_map(n) @ v
            else:                # pose-dependent frame effect (thermal growth)
                self._fallback = True
        model = pin.Model(robot.model)
        tip = robot.model.frames[robot.tip_id].placement * pin.exp6(tw[n - 1])
        for i in range(1, n):    # error frame i sits on joint i + 1's placement
            model.jointPlacements[i + 1] = model.jointPlacements[i + 1] * pin.exp6(tw[i - 1])
        for i in range(n):       # M(q + d) = M(q) M(d): the offset moves into what follows
            if offsets[i]:
                motion = _joint_motion(robot.model.joints[i + 1], offsets[i])
                if i + 1 < n:
                    model.jointPlacements[i + 2] = motion * model.jointPlacements[i + 2]
                else:
                    tip = motion * tip
        if frame == "tracker":
            reg = x[6 * self._s: 6 * self._s + 6]
            base_in_tracker = pin.SE3(pin.exp3(reg[3:]), reg[:3])
            model.jointPlacements[1] = base_in_tracker * model.jointPlacements[1]
        S = len(stations)
        point = tip.act(x[6 * S: 6 * S + 3])
        self._fid = model.addFrame(pin.Frame("reflector", n, robot.tip_id, pin.SE3(np.eye(3), point),
                                             pin.FrameType.OP_FRAME))
        self._model, self._data = model, model.createData()
        self._gravity = []
        for j, pi in sorted(sag.items()):
            gm = gravity_model(robot.model, pi)
            self._gravity.append((j - 1, gm, gm.createData()))
        self._point = self._specialised()

    def _specialised(self):
        """The per-call function of a fully baked calibration (None otherwise): a closure over
        the models, so a call is the Pinocchio work plus a few attribute-free statements."""
        if not self.fast:
            return None
        model, data, fid = self._model, self._data, self._fid
        fk, update, gravity = pin.forwardKinematics, pin.updateFramePlacement, pin.computeGeneralizedGravity
        if not self._gravity:
            def point(q):
                fk(model, data, q)
                return update(model, data, fid).translation.copy()   # a view of data: copied
        else:
            grav = self._gravity

            def point(q):
                q_eff = q.copy()
                for j, gm, gd in grav:   # the joint gives way: minus the torque holding it
                    q_eff[j] -= gravity(gm, gd, q)[j]
                fk(model, data, q_eff)
                return update(model, data, fid).translation.copy()
        return point

    @property
    def fast(self) -> bool:
        """True when every effect is baked in (no per-call effect code, no batch path)."""
        return not self._slow and not self._fallback

    def __call__(self, q, temp_c: float | None = None, direction=None) -> np.ndarray:
        """Predicted point of one pose.

        Parameters
        ----------
        q : ndarray, shape (n,) [rad]
        temp_c : float [deg C], optional
            Needed when the calibration has a thermal effect.
        direction : ndarray, shape (n,), optional
            Approach direction of each joint (-1/0/1), for backlash.

        Returns
        -------
        ndarray, shape (3,) [m]
            In the station's tracker frame, or the base frame.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self._n,):
            raise CalibrationError(f"expected the {self._n} joint angles of one pose, got shape {q.shape}")
        if self._point is not None:
            return self._point(q)
        if self._fallback:
            return self._calibration.predict(q[None], self._station, temp_c,
                                              None if direction is None else np.asarray(direction)[None],
                                              frame=self._frame)[0]
        if self._gravity or self._slow:
            q_eff = q.copy()
            for j, gm, gd in self._gravity:   # the joint gives way: minus the torque holding it
                q_eff[j] -= pin.computeGeneralizedGravity(gm, gd, q)[j]
            if self._slow:
                poses = PoseSet(q=q[None], station=np.array([self._s]),
                                temp_c=None if temp_c is None else np.array([float(temp_c)]),
                                direction=None if direction is None else np.asarray(direction, dtype=float)[None])
                robot = self._calibration.model.robot
                for e, v in self._slow:
                    q_eff += e.joint_change(robot, poses, v)[0]
            q = q_eff
        pin.forwardKinematics(self._model, self._data, q)
        return pin.updateFramePlacement(self._model, self._data, self._fid).translation.copy()
