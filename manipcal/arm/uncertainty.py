"""How far a prediction can be off: the radius ``u95`` that holds the measured point with 95 %.

The error of a predicted point is the sum of three independent parts, each a 3x3 covariance:

1. **The fitted parameters' uncertainty**, propagated through the model's Jacobian at the pose:
   ``J Sigma J^T`` with ``Sigma`` the covariance of the free parameters of the fit (Gauss-Newton
   on the weighted residuals with the MAP prior rows, ``sigma^2 (J^T W J + Lambda)^-1``;
   Seber & Wild, "Nonlinear Regression", 1989, eq. 2.20 with the prior as extra observations).
   It grows by itself where the poses did not constrain the parameters, e.g. a compliance's
   sag extrapolated to torques beyond the fitted range.
2. **The noise of the new point**, ``sigma^2 I``: the per-axis noise the fit's residuals show
   (degrees of freedom corrected, robust weights as in the fit), or, when larger, the one the
   model's cross-validated mean error implies (what the model misses that the training poses
   do not repeat, as on a real robot: the in-sample residual hides it).
3. **What the effects cannot know outside the fitted poses.** A transmission harmonic or a
   ripple table is a shape fitted over the joint range the poses covered, held (or dropped)
   beyond it: there the joint's true error is unknown up to its prior,
   ``s_j^2 a_j a_j^T`` (``a_j`` the point's Jacobian column of joint j, ``s_j`` the effect's prior
   sigma, 0.5 mrad); a learned residual beyond its input range is unknown up to its own
   correction there (its size per axis). Geometry, joint offsets, backlash, compliance and
   thermal growth are physical and carry over: their extrapolation is part 1's.

The radius: the squared distance ``|e|^2`` of a Gaussian error ``e ~ N(0, C)`` is
``sum_i lambda_i z_i^2`` (eigenvalues of C, z standard normal), a chi-square(3) times
``lambda`` when C is isotropic. For any C its 95 % quantile is taken by the Welch-Satterthwaite
moment match (Satterthwaite, "An approximate distribution of estimates of variance components",
1946): a scaled chi-square ``g chi2(nu)`` with the same mean and variance, ``g = sum lambda^2 /
sum lambda``, ``nu = (sum lambda)^2 / sum lambda^2``. It is exact for an isotropic C (nu = 3:
the chi-square(3) quantile, 7.81 sigma^2) and for a rank-one C (nu = 1); in between its coverage
is within 0.3 % of 95 % (tests/test_uncertainty.py checks it by simulation). The bound on the
largest eigenvalue, ``sqrt(7.81 lambda_max)``, would always cover but reach 99.5 % for a flat C.
"""
from __future__ import annotations

import numpy as np
import scipy.stats

from dataclasses import dataclass

from ..effects import JointOffset
from ..effects.effect import PoseSet
from .coverage import LEARNED_LABEL
from ..core.params import Param, ParamSpace

#: Probability the radius holds the measured point with.
U95_LEVEL = 0.95
#: Eigenvalues of the parameter covariance below this share of the largest are dropped from the
#: stored factor (round-off of a pseudo-inverse; they move no point by a measurable amount).
FACTOR_RTOL = 1e-14
#: Mean of the chi distribution with 3 degrees of freedom, 2 sqrt(2 / pi): the mean distance of an
#: isotropic Gaussian 3-D error over its per-axis sigma.
CHI3_MEAN = 2.0 * np.sqrt(2.0 / np.pi)
#: Poses per block of :func:`u95` (its Jacobian and covariances are built a block at a time, so
#: memory does not grow with the poses; 4096 poses x 3 x 60 columns: 6 MB).
U95_BLOCK = 4096


@dataclass(frozen=True)
class _JointProbe(JointOffset, register_as=None):
    """A joint offset under its own name (``probe{j}``): its Jacobian column is the point's joint
    Jacobian column, beside a model that may hold ``joint_offset`` effects already."""

    name = "joint_probe"
    geometric = False   # a probe of the point's joint columns, not a part of the geometry

    def space(self) -> ParamSpace:
        return ParamSpace((Param(f"probe{self.joint}", self.name, "rad", self.joint),))


def radius_quantile(C: np.ndarray, level: float = U95_LEVEL) -> np.ndarray:
    """Radius holding a zero-mean Gaussian 3-D error with probability ``level``.

    Parameters
    ----------
    C : ndarray, shape (N, 3, 3) [m^2]
        Covariance of each error.
    level : float
        Probability the radius holds the error with, in (0, 1) (default :data:`U95_LEVEL`).

    Returns
    -------
    ndarray, shape (N,) [m]
        ``sqrt(g chi2.ppf(level, nu))``, the Welch-Satterthwaite match (module docstring).
    """
    lam = np.clip(np.linalg.eigvalsh(np.asarray(C, dtype=float)), 0.0, None)
    s1, s2 = lam.sum(axis=-1), (lam ** 2).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(s1 > 0, s2 / s1, 0.0)
        nu = np.where(s2 > 0, s1 ** 2 / s2, 3.0)
    return np.sqrt(g * scipy.stats.chi2.ppf(level, nu))


def covariance_factor(cov: np.ndarray) -> np.ndarray:
    """A factor F with ``F F^T = cov`` (symmetric eigen-decomposition, null directions dropped).

    Parameters
    ----------
    cov : ndarray, shape (F, F)
        A symmetric positive semi-definite covariance (of parameters in their own units).

    Returns
    -------
    ndarray, shape (F, r)
        ``r`` the directions whose eigenvalue exceeds :data:`FACTOR_RTOL` of the largest.
    """
    cov = 0.5 * (cov + cov.T)
    w, V = np.linalg.eigh(cov)
    keep = w > FACTOR_RTOL * max(float(w.max(initial=0.0)), 1e-300)
    return V[:, keep] * np.sqrt(w[keep])


def fit_uncertainty(model, x: np.ndarray, poses: PoseSet, p_meas: np.ndarray, free: np.ndarray,
                    prior_scale: float = 0.0, rot_meas: np.ndarray | None = None,
                    cv_mean_m: float | None = None, prior=None) -> dict:
    """What :meth:`manipcal.arm.calibration.Calibration.u95` needs, from a fit.

    Parameters
    ----------
    model : ArmModel
    x : ndarray, shape (P,)
        The fitted parameters.
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
    free : ndarray of bool, shape (P,), or of int
        The parameters the fit estimated.
    prior_scale : float
        The fit's prior weight in noise sigmas (0: least squares): the prior rows are
        ``prior_scale * sigma / prior_sigma`` (:class:`manipcal.core.identify.Prior`).
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured orientations, when the fit used them.
    cv_mean_m : float, optional
        The model's cross-validated mean distance error [m] (the diagnosis's): the noise of the
        new point is taken as the larger of the fit's and the one this mean implies for an
        isotropic Gaussian error (:data:`CHI3_MEAN`). The fit's residuals are in-sample: where
        the model misses structure the poses do not repeat (a real robot), the CV error, scored
        on poses each fold did not see, is the honest figure.
    prior : Prior, optional
        The fit's prior, unscaled (:meth:`manipcal.diagnosis.search.DiagnosisData.prior`: a fleet's
        mean and full covariance); the effects' own by default.

    Returns
    -------
    dict
        ``sigma_m`` [m], the per-axis noise of a new point: the position residuals' under the
        fit's robust weights (outliers left out, degrees of freedom taken), ``sigma_fit_m``, or
        the CV's, ``sigma_cv_m``, if larger; ``free`` (indices into the model's parameters);
        ``factor`` (F, r) of the free parameters' covariance (from the fit's own sigma);
        ``prior_scale``, the prior weight it holds (a fleet takes the prior out again:
        :func:`manipcal.fleet.prior.unit_posterior`).
    """
    from ..diagnosis.search import robust_weights
    from .fitting import jacobian_blocks, prior_sigma

    free = np.asarray(free)
    idx = np.flatnonzero(free) if free.dtype == bool else np.sort(free.astype(int))
    maps = model.maps(poses)
    # the position residuals first (the weights need all of them), then J^T W J a block of poses at
    # a time: the (N, K, P) Jacobian is never held (200,000 poses: 1-4 GB)
    r = model.evaluate(x, poses, maps, jacobian=False)[0] - p_meas
    K = 3 if rot_meas is None else 6
    w, _, _ = robust_weights(np.linalg.norm(r, axis=1), len(idx), K)
    n_ok = int(np.count_nonzero(w))
    dof = max(3 * n_ok - len(idx), 1)
    sigma = float(np.sqrt(np.sum((r * w[:, None]) ** 2) / dof))
    A = np.zeros((len(idx), len(idx)))
    for a, b, J in jacobian_blocks(model, x, poses, maps, rot_meas):
        blk = (J[:, :, idx] * w[a:b, None, None]).reshape(-1, len(idx))
        A += blk.T @ blk
    if prior_scale:
        from dataclasses import replace

        from ..core.identify import Prior

        p = Prior(prior_sigma(model), 0.0) if prior is None else prior
        mask = np.zeros(len(x), dtype=bool)
        mask[idx] = True
        if p.informative:
            # fewer equations than parameters may be fitted under it: the residual's degrees of
            # freedom are m - tr(H), the MAP's effective parameters at the weight the noise sets
            rss = float(np.sum((r[:, :3] * w[:, None]) ** 2))
            sigma = _map_noise(A, replace(p, scale=prior_scale).rows(mask, x)[0], 3 * n_ok, rss, sigma)
        A_p, _ = replace(p, scale=prior_scale * sigma).rows(mask, x)
        A = A + A_p.T @ A_p
    cov = sigma ** 2 * np.linalg.pinv(A)
    sigma_cv = None if cv_mean_m is None or not np.isfinite(cv_mean_m) else float(cv_mean_m) / CHI3_MEAN
    return {"sigma_m": max(sigma, sigma_cv or 0.0), "sigma_fit_m": sigma, "sigma_cv_m": sigma_cv,
            "prior_scale": float(prior_scale),
            "free": idx, "factor": covariance_factor(cov)}


def _map_noise(A: np.ndarray, G: np.ndarray, m: int, rss: float, sigma0: float) -> float:
    """The noise ``s`` [m] with ``s^2 (m - tr(H(s))) = rss``: ``H(s) = (A + s^2 G^T G)^-1 A`` the
    hat matrix's trace of a MAP fit whose prior rows ``G`` (unit weight) are weighed at the noise.
    ``m - tr(H)`` grows with ``s`` (a stronger prior determines more), so the root is bracketed and
    found by bisection on log s (60 halvings: 1e-18 of the bracket)."""
    GG = G.T @ G

    def f(log_s):
        s2 = np.exp(2.0 * log_s)
        H = np.linalg.lstsq(A + s2 * GG, A, rcond=None)[0]
        return s2 * max(m - float(np.trace(H)), 0.0) - rss

    lo, hi = np.log(max(sigma0, 1e-12)) - 20.0, np.log(max(sigma0, 1e-12)) + 20.0
    if f(lo) >= 0 or f(hi) <= 0:
        return sigma0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return float(np.exp(0.5 * (lo + hi)))


def u95(cal, poses: PoseSet, frame: str = "tracker") -> np.ndarray:
    """The 95 % radius of each prediction of a calibration with an uncertainty (module docstring).

    Parameters
    ----------
    cal : Calibration
        With ``cal.uncertainty`` (:func:`fit_uncertainty`).
    poses : PoseSet
    frame : {"tracker", "base"}

    Returns
    -------
    ndarray, shape (N,) [m]
    """
    from .model import ArmModel

    unc = cal.uncertainty
    model, n = cal.model, cal.model.robot.n_joints
    # the point's Jacobian columns of every joint ride along as joint offsets at zero
    probe = ArmModel(model.robot, model.stations, tuple(model.effects) + tuple(_JointProbe(j) for j in range(1, n + 1)),
                     model.orientation)
    x = np.concatenate([cal.x, np.zeros(n)])
    maps = probe.maps(poses)
    out = np.empty(poses.n)
    for a in range(0, poses.n, U95_BLOCK):   # a block of poses at a time: no (N, 3, P) Jacobian held
        sub = poses.subset(slice(a, a + U95_BLOCK))
        _, J = probe.evaluate(x, sub, maps.rows(a, a + U95_BLOCK), frame=frame)
        B = J[:, :, unc["free"]] @ unc["factor"]           # (N, 3, r)
        C = B @ B.transpose(0, 2, 1) + unc["sigma_m"] ** 2 * np.eye(3)
        C = C + outside_covariance(cal, sub, J[:, :, -n:])
        out[a: a + sub.n] = radius_quantile(C)
    return out


def outside_covariance(cal, poses: PoseSet, Jq: np.ndarray) -> np.ndarray:
    """Part 3 of the module docstring: what the effects cannot know beyond their fitted range.

    Parameters
    ----------
    cal : Calibration
    poses : PoseSet
    Jq : ndarray, shape (N, 3, n) [m/rad]
        The point's joint Jacobian (in the frame of the prediction).

    Returns
    -------
    ndarray, shape (N, 3, 3) [m^2]
    """
    N = poses.n
    C = np.zeros((N, 3, 3))
    check = cal.coverage_report(poses.q, poses.temp_c)
    if check is None:
        return C
    by_label = {e.label: e for e in cal.model.effects}
    learned_out = np.zeros(N, dtype=bool)
    for d, drv in enumerate(check.drivers):
        out = check.mask[:, d]
        if not out.any() or drv["kind"] != "joint":
            continue
        for label in check.effects[d]:   # the effects shaped on this joint's range (coverage.affected_effects)
            e = by_label.get(label)
            if e is not None and e.shaped:
                s = float(np.max(e.prior_sigma()))
                a = Jq[out, :, drv["joint"] - 1]
                C[out] += s ** 2 * a[:, :, None] * a[:, None, :]
            elif label == LEARNED_LABEL:
                learned_out |= out
    if learned_out.any():   # once per pose, however many joints leave the range
        corr = cal.learned.predict(poses.q[learned_out])
        C[learned_out] += (np.sum(corr ** 2, axis=1) / 3.0)[:, None, None] * np.eye(3)
    return C


def heldout_u95(cal, poses: PoseSet, p_meas: np.ndarray) -> dict:
    """u95 of a calibration fitted without ``poses`` against its errors on them (for reports).

    Parameters
    ----------
    cal : Calibration
        Fitted on other poses, with its uncertainty.
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m], tracker frame

    Returns
    -------
    dict
        ``n``, ``covered_share`` (share of the points within their u95), ``u95_mm`` and
        ``error_mm`` (median, mean, max of each), ``by_u95`` (the poses in three thirds of u95:
        median u95, median error and the share covered of each), JSON-ready.
    """
    # the calibration's own prediction: its learned residual included, if any (a method call, so
    # this module does not import manipcal.arm.calibration, which imports it)
    p = cal.predict(poses.q, station=np.array(cal.model.stations)[poses.station], temp_c=poses.temp_c,
                    direction=poses.direction)
    return u95_check(np.linalg.norm(p - p_meas, axis=1), u95(cal, poses))


def u95_check(err: np.ndarray, radius: np.ndarray) -> dict:
    """:func:`heldout_u95`'s figures from the errors (N,) [m] of held-out points and their u95
    radii (N,) [m] (any points: a tracker's, each marker of a body)."""
    err, r = np.asarray(err, dtype=float) * 1e3, np.asarray(radius, dtype=float) * 1e3

    def stats(v):
        return {"median": float(np.median(v)), "mean": float(np.mean(v)), "max": float(np.max(v))}

    thirds = []
    for part in np.array_split(np.argsort(r), 3):
        if len(part):
            thirds.append({"n": int(len(part)), "u95_median_mm": float(np.median(r[part])),
                           "error_median_mm": float(np.median(err[part])),
                           "covered_share": float(np.mean(err[part] <= r[part]))})
    return {"n": int(len(err)), "level": U95_LEVEL, "covered_share": float(np.mean(err <= r)),
            "u95_mm": stats(r), "error_mm": stats(err), "by_u95": thirds}
