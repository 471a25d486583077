"""Identification shared by arms and wheeled bases: identifiability on the data, LM, covariance.

Nothing here knows about robots: it works on a stacked Jacobian ``J`` (residuals x params) whose
columns are named by a :class:`~manipcal.core.params.ParamSpace`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.linalg
import scipy.optimize

from ..errors import CalibrationError
from .params import ParamSpace

#: Relative tolerance on |R_kk| / |R_11| below which a column is redundant. Measured on random
#: configurations (100 and 800 poses, full error frames + registration + tool): exact
#: redundancies ("Reduced Error Model for Learning-based Calibration of Serial Manipulators", eq.
#: 10-12) leave at most 1.6e-14 (iiwa) and 1.3e-12 (UR10); the weakest kept column is 0.22 (iiwa)
#: and 0.61 (UR10). 1e-8 sits far from both.
RANK_TOL = 1e-8
#: Columns below this fraction of the largest column norm are exactly zero (round-off).
ZERO_COLUMN = 1e-10


@dataclass(frozen=True)
class Identifiability:
    """Which parameters the data determine and how the others fold into them.

    Attributes
    ----------
    kept : ndarray of int, shape (r,)
        Indices (into the analysed space) of an identifiable basis, in pivot order (group by group).
    eliminated : ndarray of int, shape (n - r,)
        Indices of the parameters that the data cannot separate from the kept ones.
    fold : ndarray, shape (r, n - r)
        ``J[:, eliminated] ~= J[:, kept] @ fold`` (unscaled columns): a change ``d`` of the
        eliminated parameters acts as ``fold @ d`` on the kept ones (least squares of the
        eliminated columns on the kept ones; R11^-1 R12 of the pivoted QR for a single group).
    ratios : ndarray, shape (n,)
        Per column, the norm of its unit-scaled column left unexplained by the columns pivoted
        before it (|R_kk|): the conditioning evidence, ~1e-15 for an exact redundancy.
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


def identifiability(
    J: np.ndarray,
    space: ParamSpace,
    tol: float = RANK_TOL,
    groups: Sequence[Sequence[int]] | None = None,
    n_rows: int | None = None,
) -> Identifiability:
    """Identifiable parameters of a stacked Jacobian by QR with column pivoting.

    Columns are scaled to unit norm first so that the pivoting compares directions, not units
    (metres against radians). ``groups`` gives a priority: the columns of the first group are
    kept whenever the data determine them, the next group is pivoted on what the earlier kept
    columns leave unexplained, and so on (registration before geometry, a named joint offset
    before the error-frame component it duplicates). A column is redundant when its part
    orthogonal to the kept columns has |R_kk| < tol (unit-norm columns, so |R_11| = 1 for the
    first pivot: the relative criterion of the pivoted QR).

    Parameters
    ----------
    J : ndarray, shape (m, n)
        Stacked identification Jacobian (any units per column).
    space : ParamSpace
        Names of the n columns.
    tol : float
        Rank tolerance, see :data:`RANK_TOL`.
    groups : sequence of index sequences, optional
        Priority groups covering the columns; one group of all columns by default.
    n_rows : int, optional
        ``J`` is already a triangle (:func:`compress_rows`) of a Jacobian of this many rows,
        never held whole: the result is the same as on those rows (the rank cut-off of the
        fold's least squares counts them).

    Returns
    -------
    Identifiability
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[1] != len(space):
        raise CalibrationError(f"expected a Jacobian of shape (m, {len(space)}), got {J.shape}")
    m, n = J.shape
    m = m if n_rows is None else int(n_rows)
    # Everything below depends on J only through J^T J (column norms, projections, the pivoted QR's
    # R, least squares), so it runs on the triangle R of J = Q R, min(m, n) rows: the pivoted QR
    # of R is that of J up to signs and round-off, and no (m x n) copy or Q of m rows is formed
    # (on the IPA UR10, 53586 rows x 45-430 columns: 0.1-0.6 s and up to 0.5 GB a call).
    J = compress_rows(J)
    norms = np.linalg.norm(J, axis=0)
    # A column that is zero up to round-off (a rotation about an axis through the measured point:
    # ~1e-17 against columns of ~1) must not be blown up to unit norm: below ZERO_COLUMN of the
    # largest column it is zero. Genuine columns of these problems span < 1e6 in scale.
    # (Householder QR is column-wise backward stable: such a column stays that small in R.)
    zero = norms <= ZERO_COLUMN * (norms.max() if norms.size else 0.0)
    scale = np.where(zero, 1.0, norms)
    Js = np.where(zero, 0.0, J / scale)
    if groups is None:
        groups = [range(n)]
    ratios = np.zeros(n)
    kept: list[int] = []
    Q = np.zeros((J.shape[0], 0))
    for g in groups:
        g = np.asarray(list(g), dtype=int)
        if g.size == 0:
            continue
        Jg = Js[:, g] - Q @ (Q.T @ Js[:, g])
        Qg, R, piv = scipy.linalg.qr(Jg, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        ratios[g[piv[: len(diag)]]] = diag
        rank = int(np.sum(diag >= tol))
        kept.extend(g[piv[:rank]].tolist())
        Q = np.hstack([Q, Qg[:, :rank]])
    kept_a = np.array(kept, dtype=int)
    eliminated = np.array([i for i in range(n) if i not in set(kept)], dtype=int)
    if kept_a.size and eliminated.size:
        # the cut-off that lstsq(rcond=None) takes on the m rows of the uncompressed J
        fold = np.linalg.lstsq(J[:, kept_a], J[:, eliminated], rcond=_EPS * max(m, kept_a.size))[0]
    else:
        fold = np.zeros((kept_a.size, eliminated.size))
    return Identifiability(kept=kept_a, eliminated=eliminated, fold=fold, ratios=ratios, space=space)


_EPS = np.finfo(float).eps
#: Rows of J taken per QR update in :func:`compress_rows` (at least 8 x its columns).
COMPRESS_CHUNK = 4096


def compress_rows(J: np.ndarray, R: np.ndarray | None = None, chunk: int | None = None) -> np.ndarray:
    """A triangle with the Gram matrix of ``J`` (stacked under ``R``): R' with R'^T R' = [R; J]^T [R; J].

    The R factor of QR, built a block of rows at a time (``[R; J_block] = Q R'``), so memory
    stays at one block whatever the number of rows; least squares, column norms, pivoted QR and
    projections on R' are those on the stacked rows (Q orthogonal). Call it on successive row
    blocks to compress a Jacobian that is never held whole.

    Parameters
    ----------
    J : ndarray, shape (m, n)
    R : ndarray, shape (k, n), optional
        A triangle of earlier rows.
    chunk : int, optional
        Rows per QR update; ``max(COMPRESS_CHUNK, 8 n)`` by default (the updates then cost
        <= 1/8 more than one QR of all rows).

    Returns
    -------
    ndarray, shape (min(k + m, n), n)
        Upper triangular (trapezoidal with fewer rows than columns).
    """
    J = np.asarray(J, dtype=float)
    n = J.shape[1]
    chunk = chunk or max(COMPRESS_CHUNK, 8 * n)
    for a in range(0, len(J), chunk):
        rows = J[a: a + chunk]
        k = 0 if R is None else len(R)
        # [R; rows] written once, in the Fortran order LAPACK factorises in place (the same matrix
        # as np.concatenate then r_factor's copy: the same triangle to the bit, one copy fewer)
        block = np.empty((k + len(rows), n), order="F")
        if k:
            block[:k] = R
        block[k:] = rows
        R = r_factor(block, overwrite=True)
    return np.zeros((0, n)) if R is None else R


def r_factor(A: np.ndarray, overwrite: bool = False) -> np.ndarray:
    """The R factor of the QR of ``A`` (m, n): ``np.linalg.qr(A, mode="r")``, the same LAPACK
    Householder QR (dgeqrf, blocked: its optimal workspace) called directly. The same triangle to
    the last bit on the triangles here, 1.4-4x faster on blocks of 4096 rows x 45-250 columns
    (numpy's wrapper costs ~6 ms a call there).

    Parameters
    ----------
    A : ndarray, shape (m, n)
    overwrite : bool
        ``A`` is a float64 Fortran-ordered scratch array of the caller's, factorised in place (its
        contents are then lost); otherwise LAPACK works on a copy.

    Returns
    -------
    ndarray, shape (min(m, n), n)
    """
    m, n = A.shape
    if m == 0 or n == 0:
        return np.linalg.qr(A, mode="r")
    lwork, info = scipy.linalg.lapack.dgeqrf_lwork(m, n)
    scratch = overwrite and A.dtype == np.float64 and A.flags.f_contiguous
    # a copy in Fortran order (as numpy makes one), which LAPACK overwrites: never the caller's
    # array unless it is given as scratch
    work = A if scratch else np.array(A, dtype=float, order="F")
    qr, _, _, info = scipy.linalg.lapack.dgeqrf(work, lwork=int(lwork), overwrite_a=1)
    if info != 0:   # not expected (an argument error): numpy's own call
        return np.linalg.qr(A, mode="r")
    return np.triu(qr[: min(m, n)])


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior on parameters, as extra least-squares rows (MAP).

    Maximum a posteriori with measurement noise of standard deviation ``scale`` and parameter
    standard deviations ``sigma`` is least squares on the residual stacked with the rows
    ``scale * x / sigma`` (docs/architecture.md, "Priors"): ``|r|^2 + scale^2 |x / sigma|^2``, the data's
    residual in metres. ``scale`` is therefore the residual scale the prior is weighed against;
    the diagnosis chooses it by cross-validation (0: plain least squares).

    A prior with a ``mean`` and a full covariance (a fleet's, :mod:`manipcal.fleet`) adds the rows
    ``scale * root @ (x - mean)`` (``root`` of shape (k, P), ``root.T @ root`` the inverse
    covariance on the parameters it covers, zero columns elsewhere; those parameters have
    ``sigma = inf``); the diagonal rows then read ``scale * (x - mean) / sigma``.

    Attributes
    ----------
    sigma : ndarray, shape (P,)
        Prior standard deviation of each parameter in its own unit (m, rad, rad/(N m), 1/K);
        ``inf`` for parameters without a diagonal prior (registration, tool, a fleet's).
    scale : float [m]
    mean : ndarray, shape (P,), optional
        Prior mean of each parameter (zero by default: the nominal model).
    root : ndarray, shape (k, P), optional
        Whitening rows of a full-covariance part [1/unit of each column].
    """

    sigma: np.ndarray
    scale: float
    mean: np.ndarray | None = None
    root: np.ndarray | None = None

    def weights(self, free: np.ndarray | None = None) -> np.ndarray:
        """Row weight ``scale / sigma`` of each (free) parameter, 0 where there is no prior."""
        s = np.asarray(self.sigma, dtype=float)
        if free is not None:
            s = s[np.asarray(free)]
        with np.errstate(divide="ignore"):
            return np.where(np.isfinite(s), self.scale / s, 0.0)

    @property
    def active(self) -> bool:
        return self.scale > 0 and (bool(np.any(np.isfinite(self.sigma))) or self.root is not None)

    @property
    def informative(self) -> bool:
        """A prior of its own (a fleet's): the MAP fit is then well posed with fewer equations
        than parameters (its rows count as observations)."""
        return self.root is not None and len(self.root) > 0

    def system(self) -> tuple[np.ndarray, np.ndarray]:
        """Unscaled rows ``G (k, P)`` and ``h (k,)``: the prior's residual is ``scale * (G x - h)``."""
        s = np.asarray(self.sigma, dtype=float)
        P = s.size
        on = np.flatnonzero(np.isfinite(s))
        G = np.zeros((on.size, P))
        G[np.arange(on.size), on] = 1.0 / s[on]
        if self.root is not None:
            G = np.vstack([G, np.asarray(self.root, dtype=float)])
        h = G @ self.mean if self.mean is not None else np.zeros(len(G))
        return G, h

    def rows(self, free: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The scaled rows on the ``free`` parameters, the others held at ``x0``.

        Returns
        -------
        A : ndarray, shape (k, n_free)
        c : ndarray, shape (k,)
            The prior's residual is ``A @ x[free] - c``; rows that no free parameter moves
            (constant) are left out.
        """
        free = np.asarray(free, dtype=bool)
        if not self.active:
            return np.zeros((0, int(free.sum()))), np.zeros(0)
        G, h = self.system()
        x0 = np.asarray(x0, dtype=float)
        A = self.scale * G[:, free]
        c = self.scale * (h - G[:, ~free] @ x0[~free])
        keep = np.any(A != 0.0, axis=1)
        return A[keep], c[keep]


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


#: Above this many Jacobian entries the fit runs on the QR triangle of [J r] (LAPACK's blocked QR,
#: a block of rows at a time) instead of MINPACK's unblocked one: on 36000 x 450 one
#: factorisation takes 1.3 s against 3.8 s per MINPACK iteration (one BLAS thread).
TRIANGLE_LM_ENTRIES = 2_000_000
#: Relative decrease of the sum of squares below which the triangle LM stops (at least): a step
#: that lowers the RSS by 1e-10 of itself moves the parameters by sqrt(1e-10 m) of their standard
#: uncertainty (m residuals: 0.003 on the 71,466 of the IPA UR10's series A); MINPACK's 1e-12
#: cost one more Jacobian per fit there (4 instead of 3).
TRIANGLE_FTOL = 1e-10


def _lm_on_triangle(residual, jacobian, x0, max_nfev, xtol, ftol, triangle=None, r0=None) -> Fit:
    """Levenberg-Marquardt whose steps are solved on the triangle of [J r].

    Each iteration compresses the Jacobian and the residual to R (``compress_rows``; R^T R is
    their Gram matrix) and solves the damped step ``min |R_J d + R_r|^2 + lam |D d|^2``
    (Marquardt's scaling D^2 = diag(J^T J)) on R's few rows; a step is taken when it lowers the
    sum of squares, else the damping grows. Stops when the relative decrease falls below
    ``ftol`` (at least :data:`TRIANGLE_FTOL`) or the step below ``xtol`` relative to x.
    ``triangle(x, r)``, when given, returns that triangle itself (built a block of rows at a
    time by the caller, so the Jacobian is never held whole); ``jacobian`` is then not called.
    ``r0``, when given, is ``residual(x0)`` already evaluated.
    """
    ftol = max(ftol, TRIANGLE_FTOL)
    x = np.array(x0, dtype=float)
    n = x.size
    r = residual(x) if r0 is None else r0
    cost, nfev, lam, A = float(r @ r), 1, None, None
    while nfev < max_nfev:
        if triangle is not None:
            R = triangle(x, r)
        else:
            J = jacobian(x)
            R = None
            for a in range(0, len(r), COMPRESS_CHUNK):
                R = compress_rows(np.column_stack([J[a: a + COMPRESS_CHUNK], r[a: a + COMPRESS_CHUNK]]), R)
            del J
        RJ, Rr = R[:, :n], R[:, n]
        A = RJ.T @ RJ
        D = np.sqrt(np.clip(np.diag(A), 1e-300, None))
        # the problems here are nearly linear and start close to their minimum (closed-form
        # registration, then the fit of the model before): Gauss-Newton, damped only when a step
        # fails (Marquardt damping from 1e-3 slowed ill-conditioned directions to a factor ~100
        # per iteration: 7-12 iterations instead of 3)
        lam = 1e-9 if lam is None else lam
        done = False
        while True:
            M = np.vstack([RJ, np.sqrt(lam) * np.diag(D)])
            d = scipy.linalg.lstsq(M, np.concatenate([-Rr, np.zeros(n)]), lapack_driver="gelsy",
                                   check_finite=False)[0]
            x_new = x + d
            r_new = residual(x_new)
            nfev += 1
            c_new = float(r_new @ r_new)
            if c_new <= cost:
                rel = (cost - c_new) / max(cost, 1e-300)
                x, r, cost, lam = x_new, r_new, c_new, max(lam / 10.0, 1e-12)
                done = rel <= ftol or np.linalg.norm(d) <= xtol * (xtol + np.linalg.norm(x))
                break
            lam = max(lam * 10.0, 1e-6)
            if lam > 1e16 or nfev >= max_nfev:   # no step lowers the cost: at the minimum
                done = True
                break
        if done:
            break
    dof = max(len(r) - n, 1)
    cov = cost / dof * np.linalg.pinv(A) if A is not None else np.zeros((n, n))
    return Fit(x, cov, r, cost, nfev)


def _start_reused(residual, x0: np.ndarray, r0: np.ndarray):
    """``residual`` whose first call at ``x0`` returns ``r0`` (a copy), computed there already: the
    optimiser's own first evaluation is not repeated (one pass of the model per fit)."""
    start = [np.array(x0, dtype=float), r0]

    def fun(x):
        if start and np.array_equal(x, start[0]):
            r = start.pop()
            start.clear()
            return np.array(r)
        start.clear()
        return residual(x)

    return fun


def levenberg_marquardt(
    residual: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    max_nfev: int = 100,
    xtol: float = 1e-12,
    ftol: float = 1e-12,
    triangle: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> Fit:
    """Levenberg-Marquardt with an analytic Jacobian (MINPACK through scipy).

    Parameters
    ----------
    residual : callable, x (n,) -> (m,)
    jacobian : callable, x (n,) -> (m, n)
    x0 : ndarray, shape (n,)
        Start; see the callers for how it is made (closed-form registration first).
    triangle : callable, x (n,), r (m,) -> (k, n + 1), optional
        The QR triangle of ``[jacobian(x) r]`` (:func:`compress_rows`), for problems above
        :data:`TRIANGLE_LM_ENTRIES`: their fit then never holds the (m, n) Jacobian.

    Returns
    -------
    Fit
    """
    x0 = np.asarray(x0, dtype=float)
    if x0.size == 0:
        r = residual(x0)
        return Fit(x0, np.zeros((0, 0)), r, float(r @ r), 1)
    r0 = residual(x0)
    m = r0.size
    if m < x0.size:
        raise CalibrationError(
            f"too few measurements: {m} scalar residuals for {x0.size} parameters"
        )
    if m * x0.size > TRIANGLE_LM_ENTRIES:
        return _lm_on_triangle(residual, jacobian, x0, max_nfev, xtol, ftol, triangle, r0=r0)
    method = "lm" if m >= x0.size else "trf"
    sol = scipy.optimize.least_squares(_start_reused(residual, x0, r0), x0, jac=jacobian, method=method,
                                       max_nfev=max_nfev, xtol=xtol, ftol=ftol, gtol=1e-14)
    r = sol.fun
    J = sol.jac
    dof = max(m - x0.size, 1)
    sigma2 = float(r @ r) / dof
    cov = sigma2 * np.linalg.pinv(J.T @ J)
    return Fit(sol.x, cov, r, float(r @ r), int(sol.nfev))
