"""Fitting an :class:`~manipcal.arm.model.ArmModel` to measured points.

The start is closed-form, so the result does not depend on where the tracker stood in the room:
each station's registration comes from a Kabsch fit of the nominal predictions to the measured
points, then registration + tool are refined, then every identifiable parameter of the model.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core import so3
from .model import CHUNK, ArmModel, Maps, kabsch
from ..effects.effect import PoseSet
from ..errors import CalibrationError
from ..core.identify import Fit, Identifiability, Prior, compress_rows, identifiability
from ..core.progress import tick
from ..core.problem import fit
from ..core.params import ParamSpace


def prior_sigma(model: ArmModel) -> np.ndarray:
    """Prior standard deviation of every parameter of ``model``, shape (P,), in its unit.

    Registration and tool have none (``inf``): where the tracker and the reflector stand is
    not known beforehand. Each effect sizes its own (:meth:`manipcal.effects.Effect.prior_sigma`).
    """
    return np.concatenate([np.full(model.head_size, np.inf)] + [e.prior_sigma() for e in model.effects])


def initial_registration(model: ArmModel, poses: PoseSet, p_meas: np.ndarray,
                         x: np.ndarray | None = None, stations=None,
                         p_base: np.ndarray | None = None) -> np.ndarray:
    """Parameter vector with each station's registration from Kabsch on nominal predictions.

    Parameters
    ----------
    model : ArmModel
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
        Measured points in each pose's tracker frame.
    x : ndarray, shape (P,), optional
        Values of the other parameters (zeros by default).
    stations : sequence of int, optional
        Stations to register (all by default).
    p_base : ndarray, shape (N, 3), optional
        Base-frame predictions at ``x`` if already computed.

    Returns
    -------
    ndarray, shape (P,)
    """
    x = np.zeros(len(model.space())) if x is None else np.array(x, dtype=float)
    if p_base is None:
        p_base, _ = model.evaluate(x, poses, jacobian=False, frame="base")
    for s in (range(len(model.stations)) if stations is None else stations):
        m = poses.station == s
        if np.sum(m) < 3:
            raise CalibrationError(f"station {model.stations[s]!r} has {int(np.sum(m))} poses; "
                                   "a registration needs at least 3")
        R, t = kabsch(p_base[m], p_meas[m])
        x[6 * s: 6 * s + 3] = t
        x[6 * s + 3: 6 * s + 6] = pin.log3(R)
    return x


#: Weight of an orientation residual [m/rad]: tracker position noise over probe orientation noise
#: (IPA UR10 data: ~0.01 mm per axis against ~0.003 deg = 5e-5 rad), so both count as one sigma.
ORIENTATION_WEIGHT_M = 0.2


def rotation_residual(R_meas: np.ndarray, R: np.ndarray) -> np.ndarray:
    """log3(R_meas^T R) per pose, shape (N, 3) [rad]."""
    return so3.log3(_relative(R_meas, R))


def _relative(R_meas: np.ndarray, R: np.ndarray) -> np.ndarray:
    return np.matmul(np.transpose(R_meas, (0, 2, 1)), R)


def _weigh_rotation_rows(J: np.ndarray, R_meas: np.ndarray, R: np.ndarray, rot_weight: float) -> np.ndarray:
    """Rows 3-5 of ``J`` (N, 6, P) from local rotation Jacobians to the weighted residual's,
    ``rot_weight * Jlog3(R_meas^T R) @ J[:, 3:]``, in place, a chunk of poses at a time (no
    temporary of J's size)."""
    Jl = rot_weight * so3.jlog3(_relative(R_meas, R))
    for a in range(0, len(J), CHUNK):
        J[a: a + CHUNK, 3:] = Jl[a: a + CHUNK] @ J[a: a + CHUNK, 3:]
    return J


def jacobian_blocks(model: ArmModel, x: np.ndarray, poses: PoseSet, maps: Maps | None = None,
                    rot_meas: np.ndarray | None = None, rot_weight: float = ORIENTATION_WEIGHT_M,
                    block: int = CHUNK):
    """The stacked Jacobian of :func:`stacked` a block of ``block`` poses at a time.

    Yields
    ------
    a, b : int
        The block's poses, ``a:b``.
    J : ndarray, shape (b - a, K, P)
        Their rows: positions, then weighted orientations.
    """
    maps = maps or model.maps(poses)
    for a in range(0, poses.n, block):
        b = min(a + block, poses.n)
        sub, mp = poses.subset(slice(a, b)), maps.rows(a, b)
        if rot_meas is None:
            J = model.evaluate(x, sub, mp)[1]
        else:
            _, R, J = model.evaluate_frames(x, sub, mp)
            J = _weigh_rotation_rows(J, rot_meas[a:b], R, rot_weight)
        yield a, b, J


def jacobian_triangle(model: ArmModel, x: np.ndarray, poses: PoseSet, maps: Maps | None = None,
                      rot_meas: np.ndarray | None = None, rot_weight: float = ORIENTATION_WEIGHT_M,
                      row_weight: np.ndarray | None = None, cols: np.ndarray | None = None,
                      residual: np.ndarray | None = None) -> np.ndarray:
    """The QR triangle of the stacked Jacobian (:func:`stacked`), built :data:`manipcal.arm.CHUNK`
    poses at a time: its Gram matrix is that of all rows, and the (K N, P) Jacobian is never held.

    Memory is one block of poses, whatever N: on 200,000 poses with orientations and 430 columns
    the whole Jacobian would be 4.1 GB.

    Parameters
    ----------
    x : ndarray, shape (P,)
    row_weight : ndarray, shape (N,), optional
        Multiplies every row of pose i.
    cols : ndarray of bool or int, optional
        Columns kept (all by default).
    residual : ndarray, shape (N, K), optional
        Appended as the last column (already weighted): the triangle of ``[J r]``.

    Returns
    -------
    ndarray, shape (<= n + 1, n + 1) or (<= n, n)
        n the number of columns kept.
    """
    R = None
    idx = None if cols is None else np.asarray(cols)
    if idx is not None and idx.dtype == bool:
        idx = np.flatnonzero(idx)
    w = None if row_weight is None else np.asarray(row_weight, dtype=float)
    for a, b, J in jacobian_blocks(model, x, poses, maps, rot_meas, rot_weight):
        # the block's rows [J[:, :, cols] * w, r] written into one array (the values of the
        # gather, product and column_stack they replace, one pass over the block fewer)
        nc = J.shape[2] if idx is None else len(idx)
        if idx is None and residual is None:
            A = J
        else:
            A = np.empty(J.shape[:2] + (nc + (residual is not None),))
            if idx is None:
                A[:, :, :nc] = J
            else:
                np.take(J, idx, axis=2, out=A[:, :, :nc], mode="clip")   # clip: unbuffered, idx in range
        del J
        if w is not None:
            A[:, :, :nc] *= w[a:b, None, None]
        if residual is not None:
            A[:, :, nc] = np.asarray(residual)[a:b]
        R = compress_rows(A.reshape(-1, A.shape[2]), R)
        tick(f"Jacobian, {b} of {poses.n} poses")
    return R


class TrackerProblem:
    """The arm seen by a laser tracker: one measured point (and optionally the probe
    orientation) per pose, grouped by pose; a problem of :mod:`manipcal.core.problem`, which
    :func:`fit_model` fits with the generic :func:`manipcal.core.problem.fit`.

    Parameters
    ----------
    model : ArmModel
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
        Measured points in the tracker frame of each pose's station.
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured probe orientations; rows ``rot_weight * log3(R_meas^T R)`` [m] join each pose.
    rot_weight : float [m/rad]
    maps : Maps, optional
        ``model.maps(poses)``, when already computed.
    row_weight : ndarray, shape (N,), optional
        Multiplies every residual row of pose i (robust weights; 0 leaves the pose out): the
        residual and the Jacobian are the weighted ones.
    """

    def __init__(self, model, poses, p_meas: np.ndarray, rot_meas: np.ndarray | None = None,
                 rot_weight: float | None = None, *, maps=None, row_weight: np.ndarray | None = None):
        self.model, self.poses, self.p_meas, self.rot_meas = model, poses, np.asarray(p_meas, float), rot_meas
        self.rot_weight = ORIENTATION_WEIGHT_M if rot_weight is None else float(rot_weight)
        self.per_pose = 3 if rot_meas is None else 6
        self._maps = model.maps(poses) if maps is None else maps
        self.row_weight = None if row_weight is None else np.asarray(row_weight, dtype=float)

    def space(self) -> ParamSpace:
        return self.model.space()

    def evaluate(self, z: np.ndarray, jacobian: bool = True):
        w = self.row_weight
        if jacobian:
            r, J = stacked(self.model, z, self.poses, self.p_meas, self._maps, rot_meas=self.rot_meas,
                           rot_weight=self.rot_weight)
            if w is not None:
                r, J = r * w[:, None], np.multiply(J, w[:, None, None], out=J)
            return r.ravel(), J.reshape(-1, J.shape[2])
        if self.rot_meas is None:
            p, _ = self.model.evaluate(z, self.poses, self._maps, jacobian=False)
            r = p - self.p_meas
        else:   # points and orientations from one pass of the chain
            p, R = self.model.evaluate_points_rotations(z, self.poses, self._maps)
            r = np.concatenate([p - self.p_meas, self.rot_weight * rotation_residual(self.rot_meas, R)], axis=1)
        return (r if w is None else r * w[:, None]).ravel(), None

    def triangle(self, z: np.ndarray, cols: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The QR triangle of ``[J[:, cols] r]`` (``r`` (m,) the weighted residual), built a block of
        poses at a time (:func:`jacobian_triangle`): no (m, P) Jacobian held."""
        return jacobian_triangle(self.model, z, self.poses, self._maps, self.rot_meas, self.rot_weight,
                                 self.row_weight, cols, r.reshape(self.poses.n, self.per_pose))

    def cv_groups(self) -> np.ndarray:
        return np.repeat(np.arange(self.poses.n), self.per_pose)

    def groups(self) -> list[np.ndarray]:
        return [np.asarray(g, dtype=int) for g in self.model.groups()]


def fit_model(model: ArmModel, poses: PoseSet, p_meas: np.ndarray, x0: np.ndarray,
              free: np.ndarray | None = None, maps: Maps | None = None,
              max_nfev: int = 50, rot_meas: np.ndarray | None = None,
              rot_weight: float = ORIENTATION_WEIGHT_M, row_weight: np.ndarray | None = None,
              prior: Prior | None = None) -> tuple[np.ndarray, Fit]:
    """Levenberg-Marquardt on the free parameters, the others held at ``x0``: the generic fit
    (:func:`manipcal.core.problem.fit`) of the tracker's problem
    (:class:`manipcal.core.problem.TrackerProblem`).

    Parameters
    ----------
    model : ArmModel
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
    x0 : ndarray, shape (P,)
    free : ndarray of bool, shape (P,), optional
        Parameters to estimate (all by default; pass the identifiable ones).
    maps : Maps, optional
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured probe orientations (tracker frame); needs ``model.orientation``. Each pose then
        adds ``rot_weight * log3(R_meas^T R)`` to the residual.
    rot_weight : float [m/rad]
    row_weight : ndarray, shape (N,), optional
        Multiplies every residual row of pose i (robust weights; 0 leaves the pose out).
    prior : Prior, optional
        MAP: the rows ``prior.scale * x / prior.sigma`` of the free parameters join the residual
        (:meth:`manipcal.core.identify.Prior.rows`: a mean and a full covariance too). An
        informative prior's rows count as equations: fewer poses than parameters are then allowed.

    Returns
    -------
    x : ndarray, shape (P,)
        Full parameter vector at the optimum.
    fit : Fit
        On the free parameters; ``fit.residual`` has shape (3 N,) [m] (with orientations
        (6 N,): each pose's position, then its weighted orientation), then the prior rows.
    """
    P = len(model.space())
    free = np.ones(P, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    per_pose = 3 if rot_meas is None else 6
    # an informative prior (a fleet's) is observations of its own: the MAP fit is well posed with
    # fewer poses than parameters (the registration and tool still need the data: checked there)
    n_prior = len(prior.rows(free, x0)[0]) if prior is not None and prior.informative else 0
    if per_pose * poses.n + n_prior < int(free.sum()):
        raise CalibrationError(
            f"{poses.n} poses give {per_pose * poses.n} equations, fewer than the "
            f"{int(free.sum())} parameters to identify; need at least {int(np.ceil(free.sum() / per_pose))} poses")
    problem = TrackerProblem(model, poses, p_meas, rot_meas, rot_weight, maps=maps or model.maps(poses),
                             row_weight=row_weight)
    return fit(problem, np.array(x0, dtype=float), free, prior=prior, max_nfev=max_nfev)


def stacked(model: ArmModel, x: np.ndarray, poses: PoseSet, p_meas: np.ndarray, maps: Maps | None = None,
            rot_meas: np.ndarray | None = None, rot_weight: float = ORIENTATION_WEIGHT_M):
    """Residuals and Jacobian per pose, positions then (weighted) orientations.

    Returns
    -------
    r : ndarray, shape (N, K) [m], K = 3 (positions) or 6 (with orientations)
    J : ndarray, shape (N, K, P)
    """
    maps = maps or model.maps(poses)
    if rot_meas is None:
        p, J = model.evaluate(x, poses, maps)
        return p - p_meas, J
    p, R, J = model.evaluate_frames(x, poses, maps)
    return (np.concatenate([p - p_meas, rot_weight * rotation_residual(rot_meas, R)], axis=1),
            _weigh_rotation_rows(J, rot_meas, R, rot_weight))


def initial_probe_rotation(model: ArmModel, poses: PoseSet, x: np.ndarray, rot_meas: np.ndarray) -> np.ndarray:
    """``x`` with the probe's rotation in the tip frame from the chordal mean (closed form)."""
    x = np.array(x, dtype=float)
    sl = slice(model.tool_slice.stop, model.tool_slice.stop + 3)
    x[sl] = 0.0
    R0, _ = model.evaluate_orientation(x, poses)
    M = np.einsum("nji,njk->ik", R0, rot_meas)  # sum of R0^T R_meas
    x[sl] = pin.log3(so3.closest_rotation(M))
    return x


def calibrate_model(model: ArmModel, poses: PoseSet, p_meas: np.ndarray,
                    x0: np.ndarray | None = None, rot_meas: np.ndarray | None = None,
                    rot_weight: float = ORIENTATION_WEIGHT_M, row_weight: np.ndarray | None = None,
                    prior: Prior | None = None) -> tuple[np.ndarray, Fit, Identifiability]:
    """Registration from Kabsch, then registration + tool, then all identifiable parameters.

    With ``rot_meas`` (and ``model.orientation``) the probe rotation starts from its closed-form
    mean and the orientations join the residual (see :func:`fit_model`) and the identifiability.
    ``row_weight`` (N,) and ``prior`` are passed to the last fit (:func:`fit_model`); poses of
    weight 0 do not count for identifiability either.

    Returns
    -------
    x : ndarray, shape (P,)
        Non-identifiable parameters stay at their start value (zero).
    fit : Fit
    ident : Identifiability
    """
    if rot_meas is not None and not model.orientation:
        raise CalibrationError("orientation measurements need a model built with orientation=True")
    maps = model.maps(poses)
    P = len(model.space())
    head = np.zeros(P, dtype=bool)
    head[: model.head_size] = True
    if x0 is None:
        x = initial_registration(model, poses, p_meas)
        head_pos = head.copy()
        head_pos[model.tool_slice.stop: model.head_size] = False
        x, _ = fit_model(model, poses, p_meas, x, head_pos, maps)
        if rot_meas is not None:
            x = initial_probe_rotation(model, poses, x, rot_meas)
    else:
        x = np.array(x0, dtype=float)
    # identifiability on the triangle of the weighted Jacobian, built a block of poses at a time
    R = jacobian_triangle(model, x, poses, maps, rot_meas, rot_weight, row_weight)
    n_rows = (3 if rot_meas is None else 6) * poses.n
    if prior is not None and prior.informative and prior.scale > 0:
        # an informative prior's rows are observations: a parameter it holds is determined (its
        # rows below the triangle: the QR of [R; rows] is that of [J; rows])
        R = np.vstack([R, prior.scale * np.asarray(prior.root)])
        n_rows += len(prior.root)
    ident = identifiability(R, model.space(), groups=model.groups(), n_rows=n_rows)
    del R
    free = np.zeros(P, dtype=bool)
    free[ident.kept] = True
    x, fit = fit_model(model, poses, p_meas, x, free, maps, rot_meas=rot_meas, rot_weight=rot_weight,
                       row_weight=row_weight, prior=prior)
    return x, fit, ident
