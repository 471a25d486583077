"""One data set of several measurement kinds over one parameter vector.

``z = [x (the arm's: registration, tool, probe rotation, effects), theta_1, theta_2, ...]``, one
nuisance block per measurement model. The stacked residual and its Jacobian compose each
model's rows (:mod:`manipcal.measurements.model`) with the arm's Jacobian; identifiability is the
pivoted QR of :func:`manipcal.core.identify.identifiability` on that composed Jacobian, fitting the
Levenberg-Marquardt of :func:`manipcal.core.identify.levenberg_marquardt`.

Some parameters are held fixed (:meth:`Problem.fixed`), not left to the QR, because no data of
the set can see them by construction:

* the registration of a station with no tracker-frame data (contacts live in the base frame:
  the plane and socket parameters absorb it);
* the tool point when no model uses it (markers alone: their offsets place them);
* the probe rotation ``tool_r``: the probe orientation is the tip's (markers carry their body's
  orientation through their offsets).

**Scale.** Contacts alone (planes, sockets without a known distance, on an arm without a
prismatic joint) cannot see the overall scale: every length of the arm (the error frames'
translations along the placements), the tool and the planes' offsets and sockets' positions
grown by one factor about the first joint's origin scale every residual by that factor
(:meth:`Problem.scale_direction`). It is worse than unobservable: shrinking everything lowers
the sum of squares, so unconstrained least squares collapses the arm. The direction is removed:
the identifiability counts it out (:class:`Gauged`) and the fit holds the overall scale at the
start (the URDF's) with one row ``v . (z - z0)``, v its unit direction: the minimum-norm choice,
so a single link's length error stays mostly on that link (holding one chosen length fixed
instead would push the error of that link onto all the others). Data with sockets also leave
the turn about joint 1's axis to such a row (:meth:`Problem.gauge`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from ..arm.model import ArmModel, joint_axis
from ..effects import ErrorFrames, JointOffset
from ..errors import CalibrationError
from ..arm.fitting import fit_model, initial_registration
from ..core.identify import Fit, Identifiability, identifiability, levenberg_marquardt
from ..core.params import ParamSpace
from .model import ArmOutput, Measurement


@dataclass(frozen=True)
class Gauged(Identifiability):
    """:class:`~manipcal.core.identify.Identifiability` of data blind to some directions (the scale).

    The kept columns still span those directions (a scale change moves many parameters at
    once); :meth:`Problem.fit` holds them at their start. ``n_identifiable`` counts them out.

    Attributes
    ----------
    gauge : ndarray, shape (k, len z)
        Unit directions in the problem's full parameter vector.
    """

    gauge: np.ndarray = None

    @property
    def n_identifiable(self) -> int:
        return len(self.kept) - len(self.gauge)


@dataclass(frozen=True, eq=False)
class Problem:
    """The arm and the measurement models of one data set.

    Parameters
    ----------
    arm : ArmModel
        Built with ``orientation=True`` when a model needs the probe orientation (markers).
    measurements : tuple of Measurement
    """

    arm: ArmModel
    measurements: tuple

    def __post_init__(self):
        if not self.measurements:
            raise CalibrationError("a calibration needs at least one measurement model")
        if any(m.needs_rotation for m in self.measurements) and not self.arm.orientation:
            raise CalibrationError("markers need the tip orientation: build the ArmModel with orientation=True")
        self.space()   # unique names

    # -- layout -------------------------------------------------------------------------------
    def space(self) -> ParamSpace:
        params = self.arm.space().params
        for m in self.measurements:
            params += m.space().params
        return ParamSpace(params)

    def slices(self) -> list[slice]:
        """Slice of each model's nuisance block in z."""
        start, out = len(self.arm.space()), []
        for m in self.measurements:
            out.append(slice(start, start + len(m.space())))
            start = out[-1].stop
        return out

    def fixed(self) -> np.ndarray:
        """Mask (len z,) of the parameters held at their value (see the module docstring)."""
        fixed = np.zeros(len(self.space()), dtype=bool)
        seen = set().union(*(m.stations for m in self.measurements))
        for s in range(len(self.arm.stations)):
            if s not in seen:
                fixed[self.arm.registration_slice(s)] = True
        if not any(m.uses_tool_point for m in self.measurements):
            fixed[self.arm.tool_slice] = True
        if self.arm.orientation:
            fixed[self.arm.tool_slice.stop: self.arm.head_size] = True
        return fixed

    def groups(self) -> list[np.ndarray]:
        """Identifiability priority: set-up (registration, tool), each nuisance block, each effect.

        The nuisance parameters come before the effects: a plane's offset is kept and a geometric
        error that moves every contact of that plane alike is folded into it."""
        g = self.arm.groups()
        return [g[0]] + [np.arange(s.start, s.stop) for s in self.slices()] + g[1:]

    def with_arm(self, arm: ArmModel) -> "Problem":
        return Problem(arm, self.measurements)

    def extend(self, z: np.ndarray, arm: ArmModel) -> np.ndarray:
        """``z`` of this problem laid out for ``self.with_arm(arm)``: the arm's extra effects at zero.

        ``arm`` must start with this arm's parameters (the same head, effects appended)."""
        P0, P1 = len(self.arm.space()), len(arm.space())
        return np.concatenate([z[:P0], np.zeros(P1 - P0), z[P0:]])

    # -- evaluation ---------------------------------------------------------------------------
    def arm_output(self, m: Measurement, x: np.ndarray, jacobian: bool = True) -> ArmOutput:
        """The arm's prediction for the poses of ``m``."""
        if m.needs_rotation:
            p, R, J = self.arm.evaluate_frames(x, m.poses)
            return ArmOutput(p, J[:, :3], R, J[:, 3:])
        p, J = self.arm.evaluate(x, m.poses, jacobian=jacobian, frame=m.frame)
        return ArmOutput(p, J)

    def evaluate(self, z: np.ndarray, jacobian: bool = True):
        """Stacked residual (m,) [m] and Jacobian (m, len z) (None without ``jacobian``)."""
        z = np.asarray(z, dtype=float)
        P = len(self.arm.space())
        if z.shape != (len(self.space()),):
            raise CalibrationError(f"expected {len(self.space())} parameters, got {z.shape}")
        x = z[:P]
        rs, Js = [], []
        for m, sl in zip(self.measurements, self.slices()):
            r, Jx, Jt = m.rows(self.arm_output(m, x, jacobian), z[sl], jacobian)
            rs.append(r)
            if jacobian:
                J = np.zeros((len(r), len(z)))
                J[:, :P], J[:, sl] = Jx, Jt
                Js.append(J)
        return np.concatenate(rs), (np.vstack(Js) if jacobian else None)

    def cv_groups(self) -> np.ndarray:
        """Group (m,) int of every residual row: one group per pose (a CSV row), the models'
        poses in turn; -1 for rows of no pose (known socket distances), which join every
        training fold and no score (the contract of :mod:`manipcal.core.problem`)."""
        return self._row_groups()[0]

    def observations(self) -> np.ndarray:
        """Observation (m,) int of every residual row, numbered as :meth:`errors` concatenated
        (a marker, a contact); -1 for rows of no pose."""
        return self._row_groups()[1]

    def _row_groups(self):
        groups, obs, n_pose, n_obs = [], [], 0, 0
        for m in self.measurements:
            g, o = m.row_groups()
            groups.append(np.where(g >= 0, g + n_pose, -1))
            obs.append(np.where(o >= 0, o + n_obs, -1))
            n_pose += m.poses.n
            n_obs += int(o.max()) + 1 if (o >= 0).any() else 0
        return np.concatenate(groups).astype(int), np.concatenate(obs).astype(int)

    def poses(self):
        """Every model's poses as one PoseSet, in the order of :meth:`cv_groups`, with the
        temperatures and the approach directions when every model has them (the diagnosis reads
        them: without directions no backlash is a candidate)."""
        from ..effects.effect import PoseSet
        ps = [m.poses for m in self.measurements]

        def joined(attr):
            vals = [getattr(p, attr) for p in ps]
            return None if any(v is None for v in vals) else np.concatenate(vals)

        return PoseSet(q=np.vstack([p.q for p in ps]), station=np.concatenate([p.station for p in ps]),
                       temp_c=joined("temp_c"), direction=joined("direction"))

    def errors(self, z: np.ndarray) -> list[np.ndarray]:
        """Per model, one error per observation [m] (see :meth:`Measurement.errors`)."""
        x = z[: len(self.arm.space())]
        return [m.errors(self.arm_output(m, x, False), z[sl]) for m, sl in zip(self.measurements, self.slices())]

    def on(self, measurements) -> "Problem":
        """This problem's arm on other data of the same kinds (held-out poses), the models
        anchored as this problem's (:meth:`Measurement.anchored_like`): ``z`` carries over."""
        if len(measurements) != len(self.measurements):
            raise CalibrationError(f"expected {len(self.measurements)} measurement models, got {len(measurements)}")
        return Problem(self.arm, tuple(m.anchored_like(f) for m, f in zip(measurements, self.measurements)))

    def subset(self, idx_per_model) -> "Problem":
        """The same problem on other poses of each model (e.g. held-out ones)."""
        return Problem(self.arm, tuple(m.subset(i) for m, i in zip(self.measurements, idx_per_model)))

    # -- scale ----------------------------------------------------------------------------------
    @property
    def scale_observable(self) -> bool:
        """True when the data measure a length: tracker-frame data, a known socket distance or a
        prismatic joint (its readings are lengths)."""
        return (any(m.frame == "tracker" for m in self.measurements)
                or any(getattr(m, "distances", ()) for m in self.measurements)
                or "prismatic" in self.arm.robot.joint_types())

    def scale_direction(self, z: np.ndarray) -> np.ndarray:
        """dz / d lambda of the whole set-up grown by (1 + lambda) about the first joint's origin.

        The error frame after joint j sits on the placement (R, t) of the next joint (the tip
        frame's for the last): growing that link by lambda is the error translation lambda R^T t.
        The tool grows to (1 + lambda) tool; each nuisance block by its
        :meth:`Measurement.scale_direction`. Joint angles, compliance (an angle per torque of the
        URDF's own masses) and registrations (fixed without tracker data) do not move.
        Returns a vector of z's length, unit norm (first order at z).
        """
        arm, robot = self.arm, self.arm.robot
        model, n = robot.model, robot.n_joints
        v = np.zeros(len(z))
        v[arm.tool_slice] = z[arm.tool_slice]
        for e, sl in zip(arm.effects, arm.effect_slices()):
            if not isinstance(e, ErrorFrames):
                continue
            for k, (j, c) in enumerate(e.components):
                if c < 3:
                    M = model.jointPlacements[j + 1] if j < n else model.frames[robot.tip_id].placement
                    v[sl.start + k] = (M.rotation.T @ M.translation)[c]
        origin = model.jointPlacements[1].translation
        for m, sl in zip(self.measurements, self.slices()):
            v[sl] = m.scale_direction(z[sl], origin)
        return v / np.linalg.norm(v)

    def yaw_direction(self, z: np.ndarray) -> np.ndarray | None:
        """dz / d angle of the whole set-up turned about the first joint's axis (unit norm), or None
        when joint 1 is not revolute or has no ``offset1``.

        The arm turns by its joint-1 offset; each nuisance block by
        :meth:`Measurement.rotation_direction`."""
        arm, robot = self.arm, self.arm.robot
        if robot.joint_types()[0] != "revolute":
            return None
        col = [sl.start for e, sl in zip(arm.effects, arm.effect_slices()) if isinstance(e, JointOffset) and e.joint == 1]
        if not col:
            return None
        M1 = robot.model.jointPlacements[1]
        axis = M1.rotation @ joint_axis(robot.model.joints[1])[1]
        v = np.zeros(len(z))
        v[col[0]] = 1.0
        o = M1.translation
        for s in set().union(*(m.stations for m in self.measurements)):
            # the tracker sees nothing move: base_in_tracker turns back, T' = T Rot_o(-angle):
            # R_s exp3(Jexp3(w) dw) with Jexp3(w) dw = -axis, and dt = R_s (axis x o)
            reg = self.arm.registration_slice(s)
            t, r = slice(reg.start, reg.start + 3), slice(reg.start + 3, reg.stop)
            w = z[r]
            v[t] = pin.exp3(w) @ np.cross(axis, o)
            v[r] = -np.linalg.solve(pin.Jexp3(w), axis)
        for m, sl in zip(self.measurements, self.slices()):
            v[sl] = m.rotation_direction(z[sl], axis, o)
        return v / np.linalg.norm(v)

    def gauge(self, z: np.ndarray) -> np.ndarray:
        """Directions (k, len z) no data of the set see and the fit holds at their start.

        * the scale, when it is not observable (:attr:`scale_observable`);
        * with sockets, the turn of everything in the base frame about joint 1's axis (with
          tracker data, their registration turning back): the sockets' residuals turn with it,
          so the cost is unchanged though the residual vector is not (J v = w x r, of the
          noise's size), and the pivoted QR, which looks for J v = 0, would keep it. (Planes'
          residuals are distances and tracker points are registered rigidly: there the QR finds
          it exactly.)
        """
        rows = [] if self.scale_observable else [self.scale_direction(z)]
        if any(m.kind == "socket" for m in self.measurements):
            v = self.yaw_direction(z)
            if v is not None:
                rows.append(v)
        if len(rows) == 2:   # orthonormal rows: the projection and the fit's rows are then one gauge
            rows[1] = rows[1] - (rows[1] @ rows[0]) * rows[0]
            rows[1] /= np.linalg.norm(rows[1])
        return np.array(rows).reshape(len(rows), len(z))

    # -- identification -----------------------------------------------------------------------
    def identify(self, z: np.ndarray, fixed: np.ndarray | None = None) -> tuple[Identifiability, np.ndarray]:
        """Identifiability of the parameters not held fixed, on the composed Jacobian at ``z``
        with the arm's effects at zero, the :meth:`gauge` directions projected out.

        Returns
        -------
        ident : Identifiability
            On the sub-space of the parameters not fixed (``ident.space``).
        idx : ndarray of int
            Their positions in z: ``idx[ident.kept]`` are the identifiable ones.
        """
        fixed = self.fixed() if fixed is None else np.asarray(fixed, dtype=bool)
        idx = np.flatnonzero(~fixed)
        # at the effects' zero: there the error model's redundancies are exact (a tool offset and
        # the tip frame's translation); at fitted errors of ~1e-3 they leave ratios of ~1e-3,
        # above any rank tolerance, and both columns of a pair would be fitted against each other
        z = np.array(z, dtype=float)
        z[self.arm.head_size: len(self.arm.space())] = 0.0
        with threadpool_limits(limits=1, user_api="blas"):   # many small QRs (as in manipcal.diagnosis.search)
            return self._identify(z, fixed, idx)

    def _identify(self, z, fixed, idx):
        _, J = self.evaluate(z)
        pos = {int(i): k for k, i in enumerate(idx)}
        groups = [np.array([pos[int(i)] for i in g if int(i) in pos], dtype=int) for g in self.groups()]
        J = J[:, idx]
        ident = identifiability(J, self.space().subset(~fixed), groups=groups)
        G = self.gauge(z)
        if len(G):
            ident = Gauged(**vars(ident), gauge=G)
        return ident, idx

    def fit(self, z0: np.ndarray, free: np.ndarray, max_nfev: int = 50, row_weight: np.ndarray | None = None,
            prior=None) -> tuple[np.ndarray, Fit]:
        """Levenberg-Marquardt on the ``free`` parameters, the others held at ``z0``; without an
        observable scale, the scale held at ``z0`` by the row ``v . (z - z0)`` (``fit.residual``
        ends with it, then the prior's rows). The row's weight, 1 per metre along the unit
        direction v, is exact for all purposes: the data pull along v only by their own residual
        (J v = r / |v|, shrinking scales r), which moves the scale by |r|^2 / |v|^2 ~ 1e-8 of
        itself.

        ``row_weight`` (m,) multiplies each residual row (robust weights); ``prior``
        (:class:`manipcal.core.identify.Prior` over z) adds the MAP rows ``scale * z / sigma`` of the
        free parameters (the nuisance parameters have none: sigma = inf)."""
        z_full = np.array(z0, dtype=float)
        free = np.asarray(free, dtype=bool)
        zf0 = z_full[free]
        G = self.gauge(z_full)[:, free]
        w = np.ones(0) if row_weight is None else np.asarray(row_weight, dtype=float)
        d = prior.weights(free) if prior is not None and prior.active else np.zeros(int(free.sum()))
        on = np.flatnonzero(d)
        Dp = np.zeros((on.size, int(free.sum())))
        Dp[np.arange(on.size), on] = d[on]

        def full(zf):
            z = z_full.copy()
            z[free] = zf
            return z

        def residual(zf):
            r = self.evaluate(full(zf), False)[0]
            return np.concatenate([r * w if w.size else r, G @ (zf - zf0), d[on] * zf[on]])

        def jacobian(zf):
            J = self.evaluate(full(zf))[1][:, free]
            return np.vstack([J * w[:, None] if w.size else J, G, Dp])

        fit = levenberg_marquardt(residual, jacobian, zf0, max_nfev=max_nfev)
        return full(fit.x), fit

    def initial(self, tool0=None) -> tuple["Problem", np.ndarray]:
        """A start in closed form, the models anchored on it, then registration, tool and nuisance
        refined with the arm's effects at zero.

        Each station with tracker data is registered by Kabsch on a point the arm predicts (the
        tracker points, else the most seen marker with a fitted offset); contacts start from
        ``tool0`` [m] in the tip frame (the probe's drawing; zeros by default), planes and
        sockets from the points the nominal arm predicts.
        """
        arm = self.arm
        P = len(arm.space())
        x = np.zeros(P)
        if tool0 is not None:
            x[arm.tool_slice] = tool0
        for s in sorted(set().union(*(m.stations for m in self.measurements))):
            poses, pts = self._reference(s)
            xs = initial_registration(arm, poses, pts, x, stations=[s])
            free = np.zeros(P, dtype=bool)
            reg = arm.registration_slice(s)
            free[reg] = True
            if not any(m.kind == "point" for m in self.measurements):
                free[arm.tool_slice] = True   # the marker's offset, dropped below
            xs, _ = fit_model(arm, poses, pts, xs, free)
            x[reg] = xs[reg]
            if any(m.kind == "point" for m in self.measurements):
                x[arm.tool_slice] = xs[arm.tool_slice]
        models, thetas = [], []
        for m in self.measurements:
            m2, th = m.initial(self.arm_output(m, x, False))
            models.append(m2)
            thetas.append(th)
        prob = Problem(arm, tuple(models))
        z = np.concatenate([x] + thetas)
        head = np.zeros(len(z), dtype=bool)
        head[: arm.head_size] = True
        for sl in prob.slices():
            head[sl] = True
        head &= ~prob.fixed()
        z, _ = prob.fit(z, head)
        return prob, z

    def _reference(self, s: int):
        """(PoseSet, points) of station ``s`` for its closed-form registration."""
        for kind in ("point", "markers"):
            for m in self.measurements:
                if m.kind != kind or s not in m.stations:
                    continue
                idx = np.flatnonzero(m.poses.station == s)
                if kind == "point":
                    return m.poses.subset(idx), m.p_meas[idx]
                ref_idx, pts = m.reference()
                keep = np.isin(ref_idx, idx)
                return m.poses.subset(ref_idx[keep]), pts[keep]
        raise CalibrationError(f"station {self.arm.stations[s]!r} has no tracker points to register")
