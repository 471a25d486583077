"""The final fit: the selected model on every pose, one function for every kind of data.

The diagnosis selects a model on the training poses; ``calibration.json`` holds that model
fitted on *all* poses (rows), robust and MAP as the diagnosis fitted it, with the gross
outliers of that fit flagged (and left out of the held-out figures) and the parameters'
uncertainty (what ``predict --uncertainty`` reads). :func:`final_fit` does it on a
:class:`FinalTarget`: the tracker's poses (:class:`TrackerTarget`) or a measurement problem's
rows (:class:`MeasureTarget`).

The weights and the prior weight of the final fit come from one of two policies, which the two
pipelines still differ by (docs/architecture.md, known debt): :func:`step_weights` keeps the
selected step's own state (a tracker file), :func:`reread_weights` reads the noise again from
every row at the training fit (a measurement file).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from ..arm.fitting import calibrate_model
from ..arm.uncertainty import CHI3_MEAN, covariance_factor, fit_uncertainty
from ..core.identify import Prior
from ..core.problem import group_norms
from ..diagnosis.search import robust_weights

__all__ = ["FinalFit", "FinalTarget", "MeasureTarget", "TrackerTarget", "final_fit", "reread_weights",
           "step_prior", "step_weights"]


class FinalTarget(Protocol):
    """What :func:`final_fit` needs of the data: N poses (CV groups) and a fit on all of them."""

    #: Residual rows per pose (the robust weights' degrees of freedom) when all have as many.
    per_pose: int
    #: Residual rows of each pose (N,) when they differ, else None.
    dims: np.ndarray | None

    def distances(self, x: np.ndarray) -> np.ndarray:
        """Error of each pose at ``x``, shape (N,) [m]."""

    def fit(self, x0: np.ndarray, row_weight: np.ndarray | None, prior: Prior | None) -> tuple:
        """``(x, kept, detail)``: the fit from ``x0`` with pose weights ``row_weight`` (N,) and
        ``prior``, the indices of the parameters it estimated (sorted), what else it gives."""

    def uncertainty(self, fit: "FinalFit") -> tuple[dict, np.ndarray]:
        """``(unc, std)``: :func:`manipcal.arm.uncertainty.fit_uncertainty`'s dict, and the
        standard uncertainty of the arm's parameters (P,) (0 where held)."""


@dataclass(frozen=True)
class FinalFit:
    """The selected model fitted on every pose.

    Attributes
    ----------
    x : ndarray
        The fitted vector, in the target's layout.
    kept : ndarray of int
        The parameters fitted (sorted).
    row_weight : ndarray, shape (N,), or None
        The weight of each pose's rows in the fit.
    prior : Prior or None
        The fit's MAP prior (scaled).
    distance : ndarray, shape (N,) [m]
        Each pose's error at ``x``.
    outlier : ndarray of bool, shape (N,)
        The poses gross at ``x`` (:func:`manipcal.diagnosis.search.robust_weights`).
    detail : object
        What the target's fit gives besides (the tracker's ``(Fit, Identifiability)``).
    uncertainty : dict or None
        :func:`manipcal.arm.uncertainty.fit_uncertainty`'s dict.
    std : ndarray or None
        Standard uncertainty of the arm's parameters, in their unit.
    """

    x: np.ndarray
    kept: np.ndarray
    row_weight: np.ndarray | None
    prior: Prior | None
    distance: np.ndarray
    outlier: np.ndarray
    detail: Any = None
    uncertainty: dict | None = None
    std: np.ndarray | None = None


def final_fit(target: FinalTarget, x0: np.ndarray, row_weight: np.ndarray | None, prior: Prior | None) -> FinalFit:
    """The selected model on every pose of ``target``, from ``x0`` (the training fit), its gross
    poses at the result and its uncertainty.

    Parameters
    ----------
    target : FinalTarget
    x0 : ndarray
        The diagnosis's fit of the selected model on the training poses.
    row_weight : ndarray, shape (N,), or None
        Robust weight of each pose (:func:`step_weights` or :func:`reread_weights`).
    prior : Prior or None
        The MAP prior, scaled (:func:`step_prior`).

    Returns
    -------
    FinalFit
    """
    x, kept, detail = target.fit(x0, row_weight, prior)
    d = target.distances(x)
    outlier = robust_weights(d, len(kept), target.per_pose, dims=target.dims)[1]
    out = FinalFit(x, kept, row_weight, prior, d, outlier, detail)
    unc, std = target.uncertainty(out)
    return replace(out, uncertainty=unc, std=std)


def step_weights(d0: np.ndarray, state, train: np.ndarray) -> np.ndarray | None:
    """The final fit's weights under the selected step's own state
    (:class:`manipcal.diagnosis.search.SearchState`): the training poses keep their robust
    weights, the others get the Huber weights of their distance ``d0`` (N,) [m] at the step's fit
    relative to the step's noise (0 beyond :data:`manipcal.diagnosis.search.OUTLIER_K` of it).

    The noise is not re-read from these residuals: the held-out poses' residuals at a fit that
    did not see them are prediction errors, not noise, and the weights and the prior weight
    would follow them. With every pose in training the fit starts at its optimum and stays there:
    calibration.json is the model the report scores (20 planned poses of a simulated compliant
    iiwa, seed 4: the refit with the noise re-read scored 1.43x the noise floor, the step's own
    fit 1.38x). None when the step had no robust weights.
    """
    if state.row_weight is None:
        return None
    w = robust_weights(d0, sigma=state.sigma_m)[0]
    w[train] = state.row_weight
    return w


def step_prior(sigma: np.ndarray, state, base_prior: Prior | None = None) -> Prior | None:
    """The step's MAP prior: ``base_prior`` (a fleet's, unscaled) or the effects' stated
    ``sigma`` (P,), at the step's weight ``state.scale`` (None when it had none)."""
    if state.scale <= 0:
        return None
    return replace(Prior(sigma, 0.0) if base_prior is None else base_prior, scale=state.scale)


def reread_weights(d0: np.ndarray, n_params: int, dims: np.ndarray | None = None,
                   per_pose: int = 3) -> tuple[np.ndarray, float]:
    """The measurement pipeline's weights: the Huber weights of every pose's distance ``d0`` (N,)
    [m] at the training fit, the noise read again from them all (held-out rows included), and
    that noise per axis [m] (the prior's weight is ``prior_scale`` times it)."""
    w, _, sigma = robust_weights(d0, n_params, per_pose, dims=dims)
    return w, sigma


class TrackerTarget:
    """Tracker points (and probe orientations) of every pose, for :func:`final_fit`: the fit
    re-runs the identifiability on all poses (:func:`manipcal.arm.fitting.calibrate_model` from
    ``x0``), the uncertainty is :func:`manipcal.arm.uncertainty.fit_uncertainty`'s.

    Parameters
    ----------
    model : ArmModel
        The selected model prepared on all poses.
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
    rot_meas : ndarray, shape (N, 3, 3), optional
    prior_scale : float
        The diagnosis's prior weight in noise sigmas (the uncertainty's prior rows).
    cv_m : float
        The selected model's CV error [m] (the noise of a new point, at least).
    base_prior : Prior, optional
        The diagnosis's prior, unscaled (a fleet's).
    """

    dims = None

    def __init__(self, model, poses, p_meas, rot_meas=None, *, prior_scale: float = 0.0, cv_m: float | None = None,
                 base_prior: Prior | None = None):
        self.model, self.poses, self.p_meas, self.rot_meas = model, poses, p_meas, rot_meas
        self.prior_scale, self.cv_m, self.base_prior = prior_scale, cv_m, base_prior
        self.per_pose = 3 if rot_meas is None else 6

    def distances(self, x):
        p, _ = self.model.evaluate(x, self.poses, jacobian=False)
        return np.linalg.norm(p - self.p_meas, axis=1)

    def fit(self, x0, row_weight, prior):
        x, fit, ident = calibrate_model(self.model, self.poses, self.p_meas, x0, rot_meas=self.rot_meas,
                                        row_weight=row_weight, prior=prior)
        return x, np.sort(ident.kept), (fit, ident)

    def uncertainty(self, fit: FinalFit):
        std = np.zeros(len(fit.x))
        std[fit.kept] = fit.detail[0].std   # the fit's order is the free mask's: sorted
        unc = fit_uncertainty(self.model, fit.x, self.poses, self.p_meas, fit.kept, self.prior_scale, self.rot_meas,
                              self.cv_m, prior=self.base_prior)
        return unc, std


class MeasureTarget:
    """A measurement problem's rows (:class:`manipcal.measurements.problem.Problem`), for
    :func:`final_fit`: the poses are its CV groups, the fit is :meth:`Problem.fit` of the
    selected step's free parameters (no new identifiability), the uncertainty
    :func:`problem_uncertainty`'s.

    Parameters
    ----------
    problem : Problem
    free_z : ndarray of bool
        The parameters fitted, over the problem's z.
    cv_m : float
        The selected model's CV error [m].
    """

    def __init__(self, problem, free_z: np.ndarray, cv_m: float):
        self.problem, self.free_z, self.cv_m = problem, np.asarray(free_z, dtype=bool), cv_m
        self.groups = problem.cv_groups()
        self.dims = np.bincount(self.groups[self.groups >= 0])
        self.per_pose = 3

    def row_weights(self, w_pose: np.ndarray) -> np.ndarray:
        """Each residual row's weight (m,): its pose's, 1 on rows of no pose (constraints)."""
        return np.where(self.groups >= 0, w_pose[np.maximum(self.groups, 0)], 1.0)

    def distances(self, z):
        return group_norms(self.problem, z)

    def fit(self, z0, row_weight, prior):
        w = None if row_weight is None else self.row_weights(row_weight)
        z, fit = self.problem.fit(z0, self.free_z, row_weight=w, prior=prior)
        return z, np.flatnonzero(self.free_z), fit

    def uncertainty(self, fit: FinalFit):
        w = np.ones(len(self.groups)) if fit.row_weight is None else self.row_weights(fit.row_weight)
        return problem_uncertainty(self.problem, fit.x, self.free_z, w, fit.prior, self.cv_m)


def problem_uncertainty(prob, z: np.ndarray, free_z: np.ndarray, w: np.ndarray, prior, cv_m: float):
    """What ``predict --uncertainty`` needs (:func:`manipcal.arm.uncertainty.fit_uncertainty`'s dict)
    from a measurement problem: the covariance of the free parameters, sigma^2 (J^T W J +
    G^T G + Lambda)^-1 with the gauge rows G the fit holds and the prior's rows Lambda, the
    nuisance parameters marginalised out (the arm's block of it). The noise of a new point: the
    weighted residuals' per row, or the one the CV error implies when every observation is a
    3-D point (markers, sockets, tracker points; a plane contact is one distance).

    Parameters
    ----------
    prob : Problem
    z : ndarray
        The fit, over the problem's z.
    free_z : ndarray of bool
    w : ndarray, shape (m,)
        Each residual row's weight.
    prior : Prior or None
    cv_m : float [m]

    Returns
    -------
    unc : dict
        ``sigma_m``, ``sigma_fit_m``, ``sigma_cv_m``, ``free`` (indices into the arm's x),
        ``factor``.
    std : ndarray, shape (P,)
        Standard uncertainty of the arm's parameters (0 where held).
    """
    P = len(prob.arm.space())
    idx = np.flatnonzero(free_z)
    r, J = prob.evaluate(z)
    ok = w > 0
    A = (J[:, idx] * w[:, None]).T @ (J[:, idx] * w[:, None])
    G = prob.gauge(z)[:, idx]
    A += G.T @ G
    if prior is not None and prior.active:
        A += np.diag(prior.weights(free_z) ** 2)
    dof = max(int(ok.sum()) - len(idx), 1)
    sigma = float(np.sqrt(np.sum((r * w) ** 2) / dof))
    cov = sigma ** 2 * np.linalg.pinv(A)
    arm = idx < P
    cov_arm = cov[np.ix_(arm, arm)]
    points = all(m.kind != "plane" for m in prob.measurements)
    sigma_cv = float(cv_m) / CHI3_MEAN if points and np.isfinite(cv_m) else None
    std = np.zeros(P)
    std[idx[arm]] = np.sqrt(np.maximum(np.diag(cov_arm), 0.0))
    return ({"sigma_m": max(sigma, sigma_cv or 0.0), "sigma_fit_m": sigma, "sigma_cv_m": sigma_cv,
             "free": idx[arm], "factor": covariance_factor(cov_arm)}, std)

