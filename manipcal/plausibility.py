"""Plausibility of a calibration: is it a small correction of the right robot, or the wrong robot?

A calibration fits small errors of a model that is nearly right: a URDF off by a millimetre
here, a joint sagging by a milliradian there (each effect states its prior,
:meth:`manipcal.effects.Effect.prior_sigma`). Given the wrong robot (a UR5 file calibrated with
``--urdf ur10``) or the wrong units, the same fit still converges: the error frames absorb
the other robot's link lengths (``e2_tz = -0.187 m``) and the report would name them as the
causes the data prove. These checks refuse such a run with what went wrong instead.
"""
from __future__ import annotations

import numpy as np

from .errors import CalibrationError
from .fitting import prior_sigma

__all__ = ["NOMINAL_MAX_MM", "PRIOR_MAX_SIGMAS", "DETERMINED_SIGMAS", "implausible_parameters",
           "check_arm_plausibility"]

#: Largest nominal error [mm] (CV mean distance after fitting the registration and the tool) an
#: arm's own URDF leaves: industrial and collaborative arms are built to their drawings within a
#: few millimetres (the iiwa example: 0.72 mm; the IPA UR10: 0.45 mm after geometry, ~1 mm
#: before); 50 mm is ten times the worst of them, and less than any two arms of a family differ
#: (UR5 / UR10: 260 mm).
NOMINAL_MAX_MM = 50.0
#: A fitted parameter beyond this many prior standard deviations is no correction of that
#: parameter (on the iiwa example and the IPA UR10 slices the largest is 4.8, a carried mass of the
#: compliance model; a UR5 file on the UR10: 187).
PRIOR_MAX_SIGMAS = 10.0
#: ... when the data determine it to this many of its own standard deviations: a parameter the
#: poses barely see may wander under a weak prior without saying anything about the robot.
DETERMINED_SIGMAS = 3.0


def implausible_parameters(model, x, std) -> list[dict]:
    """The fitted parameters far beyond their prior, worst first.

    Parameters
    ----------
    model : ArmModel
    x : ndarray, shape (P,)
        Fitted values, each in its parameter's unit (m, rad, rad/(N m)...).
    std : ndarray, shape (P,)
        Their standard deviations (0 where a parameter was not fitted: not identifiable).

    Returns
    -------
    list of dict
        ``{"name", "value", "unit", "prior_sigma", "sigmas"}`` for each parameter beyond
        :data:`PRIOR_MAX_SIGMAS` prior sigmas and determined to :data:`DETERMINED_SIGMAS` of its
        own; registration and tool have no prior and are never listed.
    """
    space = model.space()
    sigma = prior_sigma(model)
    x, std = np.asarray(x, float), np.asarray(std, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(sigma) & (sigma > 0), np.abs(x) / sigma, 0.0)
    bad = (ratio > PRIOR_MAX_SIGMAS) & (std > 0) & (np.abs(x) > DETERMINED_SIGMAS * std)
    return [{"name": space.params[i].name, "value": float(x[i]), "unit": space.params[i].unit,
             "prior_sigma": float(sigma[i]), "sigmas": float(ratio[i])}
            for i in sorted(np.flatnonzero(bad), key=lambda i: -ratio[i])]


def check_arm_plausibility(cal, nominal_cv_m: float, source: str) -> None:
    """Refuse a calibration that is no small correction of the robot it was given.

    Parameters
    ----------
    cal : Calibration
        The final fit (its model, parameter values and standard deviations).
    nominal_cv_m : float [m]
        The nominal model's CV mean distance error (registration and tool fitted).
    source : str
        The data file, for the message.

    Raises
    ------
    CalibrationError
        The nominal error is above :data:`NOMINAL_MAX_MM`, or a fitted parameter is beyond
        :data:`PRIOR_MAX_SIGMAS` prior sigmas (:func:`implausible_parameters`): the message
        gives both figures and says that the robot or the units are probably wrong.
    """
    robot = cal.model.robot
    nominal_mm = float(nominal_cv_m) * 1e3
    far = implausible_parameters(cal.model, cal.x, cal.std)
    if nominal_mm <= NOMINAL_MAX_MM and not far:
        return
    why = []
    if nominal_mm > NOMINAL_MAX_MM:
        why.append(f"the nominal model misses the measured points by {nominal_mm:.1f} mm (CV mean, registration "
                   f"and tool fitted; an arm's own URDF is off by a few mm, not more than {NOMINAL_MAX_MM:g})")
    if far:
        shown = ", ".join(f"{p['name']} = {p['value']:+.4g} {p['unit']} ({p['sigmas']:.0f} prior sigmas of "
                          f"{p['prior_sigma']:.3g} {p['unit']})" for p in far[:3]) + (f" and {len(far) - 3} more" if len(far) > 3
                                                                        else "")
        why.append(f"the fit needs {shown}, beyond the {PRIOR_MAX_SIGMAS:g} prior sigmas of a correction")
    raise CalibrationError(
        f"{source}: implausible for the robot {robot.source_name!r} (tip {robot.tip}): {'; '.join(why)}. The robot "
        "(--urdf, --tip) or the units of the file are probably wrong (joints in rad, or q1_deg..; positions in "
        "mm); nothing is reported as a finding and no output is written")
