"""Fitting an :class:`~manipcal.arm.ArmModel` to measured points.

The start is closed-form, so the result does not depend on where the tracker stood in the room:
each station's registration comes from a Kabsch fit of the nominal predictions to the measured
points, then registration + tool are refined, then every identifiable parameter of the model.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .arm import ArmModel, Maps, kabsch
from .effects.base import PoseSet
from .errors import CalibrationError
from .identify import Fit, Identifiability, identifiability, levenberg_marquardt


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


def model_identifiability(model: ArmModel, poses: PoseSet, x: np.ndarray,
                          maps: Maps | None = None) -> Identifiability:
    """Identifiable parameters of ``model`` on these poses, registration and tool first."""
    _, J = model.evaluate(x, poses, maps)
    return identifiability(J.reshape(-1, J.shape[2]), model.space(), groups=model.groups())


def fit_model(model: ArmModel, poses: PoseSet, p_meas: np.ndarray, x0: np.ndarray,
              free: np.ndarray | None = None, maps: Maps | None = None,
              max_nfev: int = 50) -> tuple[np.ndarray, Fit]:
    """Levenberg-Marquardt on the free parameters, the others held at ``x0``.

    Parameters
    ----------
    model : ArmModel
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
    x0 : ndarray, shape (P,)
    free : ndarray of bool, shape (P,), optional
        Parameters to estimate (all by default; pass the identifiable ones).
    maps : Maps, optional

    Returns
    -------
    x : ndarray, shape (P,)
        Full parameter vector at the optimum.
    fit : Fit
        On the free parameters; ``fit.residual`` has shape (3 N,) [m].
    """
    maps = maps or model.maps(poses)
    P = len(model.space())
    free = np.ones(P, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    if 3 * poses.n < int(free.sum()):
        raise CalibrationError(
            f"{poses.n} poses give {3 * poses.n} position equations, fewer than the "
            f"{int(free.sum())} parameters to identify; need at least {int(np.ceil(free.sum() / 3))} poses")
    x_full = np.array(x0, dtype=float)

    def full(xf):
        x = x_full.copy()
        x[free] = xf
        return x

    def residual(xf):
        p, _ = model.evaluate(full(xf), poses, maps, jacobian=False)
        return (p - p_meas).ravel()

    def jacobian(xf):
        _, J = model.evaluate(full(xf), poses, maps)
        return J[:, :, free].reshape(3 * poses.n, -1)

    fit = levenberg_marquardt(residual, jacobian, x_full[free], max_nfev=max_nfev)
    return full(fit.x), fit


def calibrate_model(model: ArmModel, poses: PoseSet, p_meas: np.ndarray,
                    x0: np.ndarray | None = None) -> tuple[np.ndarray, Fit, Identifiability]:
    """Registration from Kabsch, then registration + tool, then all identifiable parameters.

    Returns
    -------
    x : ndarray, shape (P,)
        Non-identifiable parameters stay at their start value (zero).
    fit : Fit
    ident : Identifiability
    """
    maps = model.maps(poses)
    P = len(model.space())
    head = np.zeros(P, dtype=bool)
    head[: 6 * len(model.stations) + 3] = True
    if x0 is None:
        x = initial_registration(model, poses, p_meas)
        x, _ = fit_model(model, poses, p_meas, x, head, maps)
    else:
        x = np.array(x0, dtype=float)
    ident = model_identifiability(model, poses, x, maps)
    free = np.zeros(P, dtype=bool)
    free[ident.kept] = True
    x[~free] = 0.0 if x0 is None else x[~free]
    x, fit = fit_model(model, poses, p_meas, x, free, maps)
    return x, fit, ident
