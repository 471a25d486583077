"""Identification shared by arms and wheeled bases: identifiability on the data, LM, covariance.

Nothing here knows about robots: it works on a stacked Jacobian ``J`` (residuals x params) whose
columns are named by a :class:`~manipcal.params.ParamSpace`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg
import scipy.optimize

from .errors import CalibrationError
from .params import ParamSpace

#: Relative tolerance on |R_kk| / |R_11| below which a column is redundant. Exact redundancies
#: (seed 004 eq. 10-12) give ratios at round-off level, ~1e-14 on unit-norm columns; genuine but
#: weakly excited parameters on 100+ poses stay above ~1e-5. 1e-8 sits between the two.
RANK_TOL = 1e-8


@dataclass(frozen=True)
class Identifiability:
    """Which parameters the data determine and how the others fold into them.

    Attributes
    ----------
    kept : ndarray of int, shape (r,)
        Indices (into the analysed space) of an identifiable basis, in pivot order.
    eliminated : ndarray of int, shape (n - r,)
        Indices of the parameters that the data cannot separate from the kept ones.
    fold : ndarray, shape (r, n - r)
        ``J[:, eliminated] ~= J[:, kept] @ fold`` (unscaled columns): a change ``d`` of the
        eliminated parameters acts as ``fold @ d`` on the kept ones (R11^-1 R12 of the pivoted QR).
    ratios : ndarray, shape (n,)
        |R_kk| / |R_11| in pivot order, the conditioning evidence.
    space : ParamSpace
        The analysed parameters.
    """

    kept: np.ndarray
    eliminated: np.ndarray
    fold: np.ndarray
    ratios: np.ndarray
    space: ParamSpace

    @property
    def n_identifiable(self) -> int:
        return len(self.kept)

    def eliminated_names(self) -> list[str]:
        return [self.space.params[i].name for i in self.eliminated]

    def folds_into(self, atol: float = 1e-6) -> dict[str, dict[str, float]]:
        """For every eliminated parameter, the kept ones it folds into with their factors.

        Returns ``{"e3_rz": {"e2_rz": 1.0}, ...}``: moving e3_rz by 1 is the same, on this data,
        as moving e2_rz by 1. Factors below ``atol`` are omitted.
        """
        out = {}
        names = self.space.names
        for j, e in enumerate(self.eliminated):
            col = self.fold[:, j]
            out[names[e]] = {names[k]: float(c) for k, c in zip(self.kept, col) if abs(c) > atol}
        return out


def identifiability(J: np.ndarray, space: ParamSpace, tol: float = RANK_TOL) -> Identifiability:
    """Identifiable parameters of a stacked Jacobian by QR with column pivoting.

    Columns are scaled to unit norm first so that the pivoting compares directions, not units
    (metres against radians). The rank is the number of pivots with |R_kk| >= tol |R_11|.

    Parameters
    ----------
    J : ndarray, shape (m, n)
        Stacked identification Jacobian (any units per column).
    space : ParamSpace
        Names of the n columns.
    tol : float
        Relative rank tolerance, see :data:`RANK_TOL`.

    Returns
    -------
    Identifiability
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[1] != len(space):
        raise CalibrationError(f"expected a Jacobian of shape (m, {len(space)}), got {J.shape}")
    norms = np.linalg.norm(J, axis=0)
    zero = norms <= np.finfo(float).tiny
    scale = np.where(zero, 1.0, norms)
    Js = J / scale
    _, R, piv = scipy.linalg.qr(Js, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    ratios = np.zeros(J.shape[1])
    ratios[: len(diag)] = diag / diag[0] if len(diag) and diag[0] > 0 else 0.0
    rank = int(np.sum(ratios >= tol)) if diag.size and diag[0] > 0 else 0
    kept = piv[:rank]
    eliminated = piv[rank:]
    if rank and len(eliminated):
        fold_s = scipy.linalg.solve_triangular(R[:rank, :rank], R[:rank, rank : len(piv)])
        if fold_s.shape[1] < len(eliminated):  # more columns than rows: pad
            fold_s = np.hstack([fold_s, np.zeros((rank, len(eliminated) - fold_s.shape[1]))])
        fold = fold_s * scale[eliminated][None, :] / scale[kept][:, None]
    else:
        fold = np.zeros((rank, len(eliminated)))
    return Identifiability(kept=np.asarray(kept), eliminated=np.asarray(eliminated), fold=fold,
                           ratios=ratios, space=space)


@dataclass(frozen=True)
class Fit:
    """Result of a least-squares identification.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Estimated free parameters.
    cov : ndarray, shape (n, n)
        Covariance of ``x`` from the Gauss-Newton approximation, sigma^2 (J^T J)^-1 with sigma^2
        the residual variance.
    residual : ndarray, shape (m,)
        Residuals at ``x``.
    rss : float
        Residual sum of squares.
    n_iter : int
        Function evaluations used.
    """

    x: np.ndarray
    cov: np.ndarray
    residual: np.ndarray
    rss: float
    n_iter: int

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))


def levenberg_marquardt(
    residual: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    max_nfev: int = 100,
    xtol: float = 1e-12,
    ftol: float = 1e-12,
) -> Fit:
    """Levenberg-Marquardt with an analytic Jacobian (MINPACK through scipy).

    Parameters
    ----------
    residual : callable, x (n,) -> (m,)
    jacobian : callable, x (n,) -> (m, n)
    x0 : ndarray, shape (n,)
        Start; see the callers for how it is made (closed-form registration first).

    Returns
    -------
    Fit
    """
    x0 = np.asarray(x0, dtype=float)
    if x0.size == 0:
        r = residual(x0)
        return Fit(x0, np.zeros((0, 0)), r, float(r @ r), 1)
    m = residual(x0).size
    if m < x0.size:
        raise CalibrationError(
            f"too few measurements: {m} scalar residuals for {x0.size} parameters"
        )
    method = "lm" if m >= x0.size else "trf"
    sol = scipy.optimize.least_squares(residual, x0, jac=jacobian, method=method,
                                       max_nfev=max_nfev, xtol=xtol, ftol=ftol, gtol=1e-14)
    r = sol.fun
    J = sol.jac
    dof = max(m - x0.size, 1)
    sigma2 = float(r @ r) / dof
    cov = sigma2 * np.linalg.pinv(J.T @ J)
    return Fit(sol.x, cov, r, float(r @ r), int(sol.nfev))
