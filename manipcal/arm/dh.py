"""Analytic redundancy rules of error frames on a Denavit-Hartenberg chain ("Reduced Error Model for
Learning-based Calibration of Serial Manipulators", eq. 10-12).

With A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) and the error twist E_i right-multiplied after A_i
(the convention of :mod:`manipcal.effects.error_frames`), for a revolute joint i >= 2 two error
components of frame i-1 move the end-effector exactly as a combination of frame i's (eq. 10):

    e_{i-1,tz} == s(alpha_i) e_{i,ty} + c(alpha_i) e_{i,tz}
    e_{i-1,rz} == a_i c(alpha_i) e_{i,ty} - a_i s(alpha_i) e_{i,tz} + s(alpha_i) e_{i,ry} +
    c(alpha_i) e_{i,rz}

(a translation along, or a rotation about, joint i's axis commutes with the joint's rotation).
When only the position of frame n's origin is measured, the rotations of E_n do not move it, and
for a revolute last joint with a_n = 0 the point sits on joint n's axis at height d_n, so (eq. 12)

    e_{n-1,rx} == -d_n e_{n-1,ty},    e_{n-1,ry} == d_n e_{n-1,tx}.

The reduced-error-model paper prints these as equalities between parameters; here they are
identities between Jacobian columns, col(eliminated) = sum factor * col(kept), which a test checks
numerically. Prismatic joints (eq. 11) are not handled.
"""
from __future__ import annotations

import numpy as np

from ..effects.error_frames import ERROR_FRAME_COMPONENTS, error_frame_names
from ..errors import CalibrationError


def _name(i: int, c: str) -> str:
    return f"e{i}_{c}"


def dh_redundancies(d, a, alpha, model: str = "full", position_only: bool = True) -> dict[str, dict[str, float]]:
    """Eliminated error parameters of a revolute DH chain and what they fold into.

    Parameters
    ----------
    d, a : array_like, shape (n,) [m]
    alpha : array_like, shape (n,) [rad]
    model : {"full", "rotxyz"}
    position_only : bool
        Only the origin of frame n is measured (no base frame, no tool).

    Returns
    -------
    dict
        ``{eliminated name: {kept name: factor}}``; an empty inner dict means the column is zero.
    """
    d, a, alpha = (np.asarray(v, dtype=float) for v in (d, a, alpha))
    n = len(d)
    if not (len(a) == len(alpha) == n):
        raise CalibrationError("d, a and alpha must have the same length")
    present = {_name(j, ERROR_FRAME_COMPONENTS[c]) for j, c in error_frame_names(n, model)}
    out: dict[str, dict[str, float]] = {}
    zero: set[str] = set()
    if position_only:
        zero |= {_name(n, c) for c in ("rx", "ry", "rz")}
        out.update({z: {} for z in zero if z in present})

    def add(elim: str, combo: dict[str, float]) -> None:
        combo = {k: v for k, v in combo.items() if abs(v) > 1e-12 and k not in zero}
        if elim in present and all(k in present for k in combo):
            out[elim] = combo

    for i in range(2, n + 1):
        s, c = np.sin(alpha[i - 1]), np.cos(alpha[i - 1])
        add(_name(i - 1, "tz"), {_name(i, "ty"): s, _name(i, "tz"): c})
        add(_name(i - 1, "rz"), {_name(i, "ty"): a[i - 1] * c, _name(i, "tz"): -a[i - 1] * s,
                                 _name(i, "ry"): s, _name(i, "rz"): c})
    if position_only and abs(a[n - 1]) < 1e-12:
        add(_name(n - 1, "rx"), {_name(n - 1, "ty"): -d[n - 1]})
        add(_name(n - 1, "ry"), {_name(n - 1, "tx"): d[n - 1]})
    return out
