"""The problem contract that arms and wheeled bases share.

An identification needs four things of a data set and a model, whatever the robot and the
measuring instrument:

* a **parameter space** (:class:`manipcal.core.params.ParamSpace`): names, units, effect blocks;
* a **residual** and its **Jacobian** at a parameter vector ``z``: ``r (m,)``, ``J (m, P)``,
  analytic (checked against finite differences by :func:`jacobian_error`);
* the **CV group** of every residual row: rows of one group are held out together (a pose of
  a tracker, of several markers or of a contact; a run of a wheeled base), so a fold never
  trains on part of what it scores; -1 marks a row of no group (a constraint such as a known
  distance between two sockets), which joins every training fold and no score;
* the **identifiability priority** (``groups``): blocks of parameter indices, the set-up first
  (registration, tool, a plane's pose, a socket's position), the effects after, so that the
  pivoted QR (:func:`manipcal.core.identify.identifiability`) keeps the set-up and eliminates the
  effect component that duplicates it.

:class:`Problem` states it; :func:`fit`, :func:`identify`, :func:`jacobian_error` and :func:`group_norms` work on any
problem. Implementations: :class:`manipcal.arm.fitting.TrackerProblem` (the arm seen by a laser tracker:
one point, optionally an orientation, per pose), :class:`manipcal.measurements.problem.Problem` (markers,
planes, sockets), and the base's trace problem in :mod:`manipcal.mobile.trace`.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .identify import Fit, Identifiability, Prior, compress_rows, identifiability, levenberg_marquardt
from .params import ParamSpace

__all__ = ["Problem", "fit", "identify", "jacobian_error", "group_norms"]


@runtime_checkable
class Problem(Protocol):
    """What an identification needs of a data set and a model (module docstring)."""

    def space(self) -> ParamSpace:
        """The parameter vector's layout, ``len(space) == P``."""

    def evaluate(self, z: np.ndarray, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual ``r`` (m,) [residual unit, m for lengths] and Jacobian ``dr/dz`` (m, P)
        (None without ``jacobian``)."""

    def cv_groups(self) -> np.ndarray:
        """Group index (m,) int of every residual row, 0 .. n_groups - 1 (-1: no group)."""

    def groups(self) -> list[np.ndarray]:
        """Identifiability priority: blocks of parameter indices covering ``range(P)``."""


def fit(problem: Problem, z0: np.ndarray, free: np.ndarray | None = None, *, prior: Prior | None = None,
        max_nfev: int = 50) -> tuple[np.ndarray, Fit]:
    """Levenberg-Marquardt on the ``free`` parameters of ``problem``, the others held at ``z0``.

    Parameters
    ----------
    problem : Problem
        When it offers ``triangle(z, cols, r)`` (the QR triangle of ``[J[:, cols] r]`` built a
        block of rows at a time, :class:`manipcal.arm.fitting.TrackerProblem`), the large fits use it: their
        Jacobian is never held whole (:func:`manipcal.core.identify.levenberg_marquardt`).
    z0 : ndarray, shape (P,)
    free : ndarray of bool, shape (P,), optional
        All by default; pass the identifiable ones (:func:`identify`).
    prior : Prior, optional
        MAP: the rows ``prior.scale * z / prior.sigma`` of the free parameters join the residual
        (:meth:`manipcal.core.identify.Prior.rows`: a mean and a full covariance too).
    max_nfev : int

    Returns
    -------
    z : ndarray, shape (P,)
    fit : Fit
        On the free parameters (``fit.residual`` carries the prior rows last).
    """
    z0 = np.asarray(z0, dtype=float)
    free = np.ones(z0.size, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    A_p, c_p = prior.rows(free, z0) if prior is not None else (np.zeros((0, int(free.sum()))), np.zeros(0))

    def full(zf):
        z = z0.copy()
        z[free] = zf
        return z

    def residual(zf):
        r, _ = problem.evaluate(full(zf), jacobian=False)
        return np.concatenate([r, A_p @ zf - c_p])

    def jacobian(zf):
        _, J = problem.evaluate(full(zf))
        return np.vstack([J[:, free], A_p])

    out = levenberg_marquardt(residual, jacobian, z0[free], max_nfev=max_nfev,
                              triangle=_prior_triangle(problem.triangle, full, free, A_p)
                              if hasattr(problem, "triangle") else None)
    return full(out.x), out


def _prior_triangle(triangle, full, free: np.ndarray, A_p: np.ndarray):
    """``triangle(zf, r)`` for :func:`manipcal.core.identify.levenberg_marquardt`: the problem's
    triangle of ``[J r]`` on the free columns, the prior's rows ``[A_p | A_p z - c_p]`` (the
    last ``len(A_p)`` entries of ``r``) compressed under it."""
    n_prior = len(A_p)

    def on_free(zf, r):
        R = triangle(full(zf), free, r[: r.size - n_prior])
        if n_prior:
            R = compress_rows(np.hstack([A_p, r[r.size - n_prior:, None]]), R)
        return R
    return on_free


def identify(problem: Problem, z: np.ndarray, fixed: np.ndarray | None = None) -> Identifiability:
    """Identifiable parameters of ``problem`` at ``z`` (pivoted QR in the problem's priority).

    ``fixed`` (P,) bool: parameters held at their value whatever the data (their columns are
    left out: they count as eliminated).
    """
    _, J = problem.evaluate(z)
    space = problem.space()
    if fixed is not None and np.any(fixed):
        J = np.where(np.asarray(fixed, dtype=bool)[None, :], 0.0, J)
    return identifiability(J, space, groups=problem.groups())


def jacobian_error(problem: Problem, z: np.ndarray, step: float = 1e-7) -> float:
    """Largest |analytic - central finite difference| of ``problem``'s Jacobian at ``z``,
    relative to the largest analytic entry (the parameters are on a vector space: error-frame
    rotations are first-order coordinates about their current value, so a central difference
    in ``z`` is the difference on the manifold). Truncation error ~ step^2 |r'''|, round-off ~
    eps |r| / step ~ 2e-9 relative at the default step for these metre-sized residuals (measured
    6e-10 to 1e-8 on the base's trace problem over whole OptiOdom sessions)."""
    z = np.asarray(z, dtype=float)
    _, J = problem.evaluate(z)
    fd = np.empty_like(J)
    for k in range(z.size):
        e = np.zeros(z.size)
        e[k] = step
        fd[:, k] = (problem.evaluate(z + e, jacobian=False)[0] - problem.evaluate(z - e, jacobian=False)[0]) / (2 * step)
    return float(np.max(np.abs(J - fd)) / max(np.max(np.abs(J)), 1e-300))


def group_norms(problem: Problem, z: np.ndarray, n_groups: int | None = None) -> np.ndarray:
    """Norm of each CV group's residual rows, shape (n_groups,) [residual unit] (rows of no
    group left out): a pose's distance error when its rows are the point's coordinates.
    ``n_groups`` defaults to the largest group index + 1."""
    r, _ = problem.evaluate(z, jacobian=False)
    g = np.asarray(problem.cv_groups())
    keep = g >= 0
    n = (int(g.max()) + 1 if keep.any() else 0) if n_groups is None else int(n_groups)
    return np.sqrt(np.bincount(g[keep], weights=r[keep] ** 2, minlength=n))
