"""Plausibility of a calibration: is it a small correction of the right robot, or the wrong robot?

A calibration fits small errors of a model that is nearly right: a URDF off by a millimetre
here, a joint sagging by a milliradian there (each effect states its prior,
:meth:`manipcal.effects.Effect.prior_sigma`). Given the wrong robot (a UR5 file calibrated with
``--urdf ur10``) or the wrong units, the same fit still converges: the error frames absorb
the other robot's link lengths (``e2_tz = -0.187 m``) and the report would name them as the
causes the data prove. These checks refuse such a run with what went wrong instead.

A wheeled base gets the same two checks: its runs' ground truth against the wheel ticks at the
nominal geometry (:func:`check_base_session`: a ground truth in millimetres travels a thousand
times the wheels' distance), and the calibrated wheels against their priors
(:func:`check_base_calibration`: a wheelbase of 0.03 m on a 0.2 m base is no correction).
"""
from __future__ import annotations

import numpy as np

from ..errors import CalibrationError
from ..arm.fitting import prior_sigma

__all__ = ["NOMINAL_MAX_MM", "PRIOR_MAX_SIGMAS", "DETERMINED_SIGMAS", "CHECKED_EFFECTS", "implausible_parameters",
           "check_arm_plausibility", "BASE_RATIO_MAX", "base_session_ratios", "check_base_session",
           "check_base_calibration"]

#: Largest nominal error [mm] (CV mean distance after fitting the registration and the tool) an
#: arm's own URDF leaves: industrial and collaborative arms are built to their drawings within a
#: few millimetres (the iiwa example: 0.72 mm; the IPA UR10: 0.45 mm after geometry, ~1 mm
#: before); 50 mm is ten times the worst of them, and less than any two arms of a family differ
#: (UR5 / UR10: 260 mm).
NOMINAL_MAX_MM = 50.0
#: A fitted error-frame or joint-offset parameter beyond this many prior standard deviations is
#: no correction of that parameter (on the iiwa example and the IPA UR10 slice C the largest is
#: 0.73; a UR5 file on the UR10: 187).
PRIOR_MAX_SIGMAS = 10.0
#: ... when the data determine it to this many of its own standard deviations: a parameter the
#: poses barely see may wander under a weak prior without saying anything about the robot.
DETERMINED_SIGMAS = 3.0
#: The effects whose parameters are checked against their priors: the error frames and joint
#: offsets, where another robot's links or a unit slip go, with priors of absolute tolerances
#: (1 mm, 1 mrad). The physical effects' priors scale with URDF quantities (a carried body's first
#: moment about a joint axis it nearly lies on has a prior of a few 1e-6 rad kg m/(N m)): a
#: simulated compliant iiwa fits one at 32 of them, and is the right robot.
CHECKED_EFFECTS = ("geometry", "joint_offset")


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
        ``{"name", "value", "unit", "prior_sigma", "sigmas"}`` for each parameter of the
        :data:`CHECKED_EFFECTS` beyond :data:`PRIOR_MAX_SIGMAS` prior sigmas and determined to
        :data:`DETERMINED_SIGMAS` of its own; registration and tool have no prior and are never
        listed.
    """
    space = model.space()
    sigma = prior_sigma(model)
    x, std = np.asarray(x, float), np.asarray(std, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(sigma) & (sigma > 0), np.abs(x) / sigma, 0.0)
    checked = np.array([p.effect in CHECKED_EFFECTS for p in space.params], dtype=bool)
    bad = checked & (ratio > PRIOR_MAX_SIGMAS) & (std > 0) & (np.abs(x) > DETERMINED_SIGMAS * std)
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


#: Largest factor between a session's ground truth and its odometry at the nominal geometry, in
#: distance travelled or in heading turned: on the OptiOdom slices they agree to 0.96-1.02 (the
#: wheel diameters and the wheelbase are right to a few per cent); a ground truth in mm gives
#: 1000, headings in degrees 57.
BASE_RATIO_MAX = 2.0
#: Every this many samples the paths are measured (0.5 s at the OptiOdom's 20 Hz): the motion
#: capture's jitter between neighbouring samples does not add up to a length.
_STRIDE = 10


def base_session_ratios(session, spec) -> tuple[float, float, float, float]:
    """Distance and heading of a session's ground truth against its odometry at ``spec``.

    Parameters
    ----------
    session : Session
    spec : BaseSpec
        The nominal geometry.

    Returns
    -------
    distance_gt, distance_odo : float [m]
        Path lengths summed over the runs (the positions every :data:`_STRIDE` samples).
    turn_gt, turn_odo : float [rad]
        Absolute heading changes summed the same way.
    """
    from ..mobile import model as B
    from ..mobile.trace import runs_from_session

    x0 = np.zeros(len(B.param_space(spec)))
    d_gt = d_odo = t_gt = t_odo = 0.0
    for r in runs_from_session(session, spec):
        odo = B.odometry(spec, x0, r.dphi, r.pose[0])[::_STRIDE]
        gt = r.pose[::_STRIDE]
        d_gt += float(np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1).sum())
        d_odo += float(np.linalg.norm(np.diff(odo[:, :2], axis=0), axis=1).sum())
        t_gt += float(np.abs(np.diff(gt[:, 2])).sum())
        t_odo += float(np.abs(np.diff(odo[:, 2])).sum())
    return d_gt, d_odo, t_gt, t_odo


def check_base_session(session, spec, where: str | None = None) -> None:
    """Refuse a session whose ground truth and wheel ticks disagree by more than
    :data:`BASE_RATIO_MAX` in distance or heading: the units or the nominal spec are wrong.

    Parameters
    ----------
    session : Session
    spec : BaseSpec
        The nominal geometry the session is calibrated against.
    where : str, optional
        How the message names the session (default its folder).

    Raises
    ------
    CalibrationError
        Naming both figures and the likely cause (mm or deg in the run files, or a wrong
        ``Di``, ``ngear``, ``encRes`` or ``--spec``).
    """
    if spec.n_wheels != session.n_wheels:
        return                  # not this base's spec at all: the calibration names the mismatch
    d_gt, d_odo, t_gt, t_odo = base_session_ratios(session, spec)
    where = where or str(session.path)
    for what, gt, odo, unit, hint, small in (
            ("travels", d_gt, d_odo, "m", "x, y in mm? the run files want metres", 0.05),
            ("turns", t_gt, t_odo, "rad", "theta in degrees? the run files want radians", 0.1)):
        if odo < small and gt < small:
            continue            # no motion of that kind to compare (on-the-spot turns, straight lines)
        ratio = gt / odo if odo > 0 else np.inf
        if not 1.0 / BASE_RATIO_MAX <= ratio <= BASE_RATIO_MAX:
            raise CalibrationError(
                f"{where}: implausible: the ground truth {what} {gt:.4g} {unit}, the wheel ticks at the nominal "
                f"geometry ({spec.name!r}) {odo:.4g} {unit}, {ratio:.3g} times as much (more than a factor "
                f"{BASE_RATIO_MAX:g} apart): {hint}; or the metadata's Di, ngear, encRes (or --spec) are not this "
                "base's; nothing is calibrated")


def check_base_calibration(nominal, cal, where: str) -> None:
    """Refuse a calibrated base whose wheel diameters or wheelbase moved beyond
    :data:`PRIOR_MAX_SIGMAS` of their priors (:class:`manipcal.effects.wheels.WheelDiameter`,
    :class:`~manipcal.effects.wheels.Wheelbase`): no correction of this base.

    Parameters
    ----------
    nominal, cal : BaseSpec
    where : str
        The session and method, for the message.

    Raises
    ------
    CalibrationError
    """
    from ..effects.wheels import WheelDiameter, Wheelbase

    far = [(f"wheel {i} ({w.name}) diameter", c.diameter, w.diameter, WheelDiameter.sigma)
           for i, (w, c) in enumerate(zip(nominal.wheels, cal.wheels), start=1)]
    far.append(("wheelbase", cal.wheelbase, nominal.wheelbase, Wheelbase.sigma))
    far = [(what, c, n, abs(c - n) / s) for what, c, n, s in far if abs(c - n) > PRIOR_MAX_SIGMAS * s]
    if far:
        shown = ", ".join(f"{what} {c:.4g} m for the nominal {n:.4g} m ({k:.0f} prior sigmas)" for what, c, n, k in far)
        raise CalibrationError(f"{where}: implausible: the calibration gives {shown}, beyond the {PRIOR_MAX_SIGMAS:g} "
                               "prior sigmas of a correction: the units of the run files (x, y [m], theta [rad]) or "
                               "the nominal spec are probably wrong; nothing is reported as a finding")
