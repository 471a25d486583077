"""SO(3) helpers used across manipcal: the skew matrix, the projection onto SO(3), and
Pinocchio's ``log3`` and ``Jlog3`` over many rotations at once.

The orientation residual of every pose, ``log3(R_meas^T R)``, and its Jacobian went through
``pin.log3`` / ``pin.Jlog3`` pose by pose: 2 x 30 ms per evaluation on 8931 UR10 poses, against
~1 ms here. The formulas and branches are Pinocchio 4's (``spatial/log.hxx``: renormalised
matrix, acos with its Taylor guards, theta / sin(theta) with its series), so the results agree
with Pinocchio's to round-off (tests/test_arm_jacobian.py: 1e-15 rad). Rotations within 1e-5 of
a half turn, where Pinocchio takes its singular branch, are handed to Pinocchio itself.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["skew", "closest_rotation", "log3_theta", "log3", "jlog3"]

_EPS = np.finfo(float).eps
#: Pinocchio's TaylorSeriesExpansion<double>::precision<k>() = eps^(1 / (k + 1)).
_PREC2 = _EPS ** (1.0 / 3.0)
_PREC3 = _EPS ** (1.0 / 4.0)


#: ``[v]x`` is linear in v: ``sum_k v_k [e_k]x``; row k holds ``pin.skew(e_k)`` flattened.
_SKEW_BASIS = np.stack([pin.skew(e).ravel() for e in np.eye(3)])


def skew(v) -> np.ndarray:
    """Skew matrices ``[v]x`` (``[v]x w = v x w``), shape (3,) -> (3, 3) or (..., 3) -> (..., 3, 3).

    One vector: ``pin.skew``. Many at once: one product with the basis ``pin.skew(e_k)``, the
    same numbers as ``pin.skew`` per vector (one nonzero term per entry: exact, tested) and
    ~2x faster than filling six slices (0.41 against 0.83 ms on (2048, 8, 3), one of the
    Jacobian's chunks).
    """
    v = np.asarray(v, dtype=float)
    if v.shape == (3,):
        return pin.skew(v)
    return (v @ _SKEW_BASIS).reshape(v.shape[:-1] + (3, 3))


def closest_rotation(M) -> np.ndarray:
    """The rotation closest to ``M`` in the Frobenius norm (the projection onto SO(3)).

    ``M = U S V^T`` -> ``R = U diag(1, 1, det(U V^T)) V^T``: the det(U V^T) factor (Horn, Hilden
    and Negahdaripour, "Closed-form solution of absolute orientation using orthonormal
    matrices", 1988) keeps R proper when det(M) < 0, where ``U V^T`` alone is a reflection.
    It is the rotation of the Kabsch registration (of ``H^T`` for the cross-covariance H), the
    chordal mean of rotations (of their sum) and the rigid error frame of a learned reduced
    error model (of ``I + [w]x``).

    Parameters
    ----------
    M : ndarray, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Proper rotations (det +1).
    """
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(U.shape[:-2] + (3,))
    D[..., 2] = d
    return (U * D[..., None, :]) @ Vt


def _renormalize(R: np.ndarray) -> np.ndarray:
    c0 = R[:, :, 0] / np.linalg.norm(R[:, :, 0], axis=1)[:, None]
    c1 = R[:, :, 1] / np.linalg.norm(R[:, :, 1], axis=1)[:, None]
    c2 = np.cross(c0, c1)
    c0 = np.cross(c1, c2)
    return np.stack([c0, c1, c2], axis=2)


def log3_theta(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pin.log3`` of each rotation and its angle.

    Parameters
    ----------
    R : ndarray, shape (N, 3, 3)

    Returns
    -------
    w : ndarray, shape (N, 3) [rad]
    theta : ndarray, shape (N,) [rad]
    """
    R = np.asarray(R, dtype=float)
    Rn = _renormalize(R)
    tr = Rn[:, 0, 0] + Rn[:, 1, 1] + Rn[:, 2, 2]
    cos_value = (tr - 1.0) / 2.0
    acos_expansion = np.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
    with np.errstate(invalid="ignore"):
        acos = np.arccos(cos_value)
    theta = np.where(tr <= 3.0 - _PREC2,
                     np.where(tr >= -1.0 + _PREC2, acos, np.pi - acos_expansion),
                     acos_expansion)
    a = 0.5 * np.stack([Rn[:, 2, 1] - Rn[:, 1, 2], Rn[:, 0, 2] - Rn[:, 2, 0], Rn[:, 1, 0] - Rn[:, 0, 1]], axis=1)
    n2 = np.sum(a * a, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(theta >= _PREC2, theta / np.sin(theta), 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0)
    w = t[:, None] * a
    near_pi = np.flatnonzero(cos_value < -1.0 + 1e-5)  # Pinocchio's singular branch and its surroundings
    for k in near_pi:
        w[k] = pin.log3(R[k])
        theta[k] = np.linalg.norm(w[k])
    return w, theta


def log3(R: np.ndarray) -> np.ndarray:
    """``pin.log3`` of each rotation, shape (N, 3, 3) -> (N, 3) [rad]."""
    return log3_theta(R)[0]


def jlog3(R: np.ndarray) -> np.ndarray:
    """``pin.Jlog3`` of each rotation, shape (N, 3, 3) -> (N, 3, 3)."""
    w, theta = log3_theta(R)
    st, ct = np.sin(theta), np.cos(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        st_1mct = st / (1.0 - ct)
        small = theta < _PREC3
        alpha = np.where(small, 1.0 / 12.0 + theta * theta / 720.0, 1.0 / (theta * theta) - st_1mct / (2.0 * theta))
        diag = np.where(small, 0.5 * (2.0 - theta * theta / 6.0), 0.5 * (theta * st_1mct))
    J = alpha[:, None, None] * (w[:, :, None] * w[:, None, :])
    J[:, [0, 1, 2], [0, 1, 2]] += diag[:, None]
    h = 0.5 * w
    J[:, 0, 1] -= h[:, 2]
    J[:, 0, 2] += h[:, 1]
    J[:, 1, 0] += h[:, 2]
    J[:, 1, 2] -= h[:, 0]
    J[:, 2, 0] -= h[:, 1]
    J[:, 2, 1] += h[:, 0]
    return J
