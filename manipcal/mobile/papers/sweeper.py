"""The Sweeper's experiments (M. Habibnejad Korayem and A. Nakhaei, "Design and performance tests of
a mobile mechanical manipulator", Sec. 6) as procedures: plan the pulses, analyse the ends.

Every experiment has a *plan* (whole motor pulses from the NOMINAL spec, a
:class:`~manipcal.mobile.simulate.Program`) and an *analysis* of the end points of the
runs, which returns the Sweeper paper's figures and corrected physical parameters (an error vector ``x``
of :func:`manipcal.mobile.model.param_space` and the corrected spec):

=================  ==========================  ==============================================
the Sweeper paper           plan                        analysis
=================  ==========================  ==============================================
6-1 straight line  :func:`plan_straight`       :func:`straight_test`: mean lateral error, the
                                               deviation angle and the pre-rotation that
                                               cancels it; diameters by
                                               :func:`procedures.straight_line`
6-2 360 deg turn   :func:`plan_turn`           :func:`turn_test`: mean turn error, the pulse
                                               correction, the effective wheelbase
6-3 square CW/CCW  :func:`plan_square`         :func:`square_test`: UMBmark
                                               (:func:`procedures.umbmark`)
6-4 circles        :func:`plan_circle`         :func:`circle_test`: Table-2 statistics
                   (eq. 9-15)                  (:func:`sweeper_stats.analyse_trials`), slope
                                               test, end-point fit of ratio and wheelbase
6-5 squares 300a   :func:`plan_square`         :func:`square_series_test`: the same on Table 3
=================  ==========================  ==============================================

Pulses and wheel angles
-----------------------
The Sweeper paper's counts do not follow its own eq. (14) (r = 75 mm, 4:1, 1.8 deg: 0.589 mm per pulse,
2207 pulses for 1300 mm; the Sweeper paper commands 8535). We take the Sweeper paper's straight-line
count as the calibration of the pulse: :func:`pulse_spec` with ``mapping="paper"`` sets
``ticks_per_rad = 8535 / (1.3 m / r)`` = 492.4 pulses per wheel radian, 0.1523 mm of travel per
pulse. It is 3.87 times eq. (14): 3094 pulses per wheel turn, close to quarter-stepping (3200; or
half steps with r = 75 mm read as a diameter) on a rolling radius 3.4 % above 75 mm (the elastic
band of Sec. 6-6-1). ``mapping="eq14"`` keeps the spec's own full-step ``ticks_per_rad`` (127.3).

The Sweeper paper's turn count cannot be made consistent with l = 88 mm: a spot turn rolls each wheel
``2 pi l`` = 553 mm, 3630 pulses at 0.1523 mm; the Sweeper paper's 7600 "in each wheel" would need
l = 184 mm (or a pivot turn about one wheel, whose outer wheel rolls ``2 pi 2l``: 7260 pulses,
4.7 % below 7600). Its correction is not self-consistent either: 7.2 deg of 360 is 2 %, 100
pulses of 7600 is 1.3 %. :func:`plan_turn` therefore plans spot turns from the spec (3630
pulses) and :func:`turn_test` reports the correction in pulses and as a fraction; the Sweeper paper's
figures are kept as constants (``PAPER_*``) for reference.

Sign conventions
----------------
Frames as in :mod:`~manipcal.mobile.papers.procedures`: errors in the start (mark) frame, x along the
start heading, y to its left, angles counter-clockwise positive. The Sweeper paper's "40 mm in the left
side" is ``y = +0.040`` and its "1.8 degree CW pre-rotation" ``-1.8 deg``. Seed-style errors
(:func:`seed_errors`) are *measured end minus target* (Tables 2-3: where the robot ended, the
target being the start); :func:`procedures.end_errors` is truth minus odometry, which differs
only by the pulse rounding of the plan.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.stats

from ...errors import CalibrationError
from ...core.identify import levenberg_marquardt
from ...io.files import write_text_atomic
from . import procedures
from ..model import BaseSpec, apply, odometry, odometry_matrix, param_space
from ..simulate import Move, Program
from .sweeper_stats import (TrialAnalysis, Trials, analyse_trials, left_wheel_path_length,
                            path_radius)

__all__ = [
    "PAPER_STRAIGHT_PULSES", "PAPER_STRAIGHT_LENGTH_M", "PAPER_LATERAL_ERROR_M",
    "PAPER_PREROTATION_RAD", "PAPER_TURN_PULSES", "PAPER_TURN_EXTRA_PULSES", "PAPER_TURN_EXTRA_RAD",
    "PAPER_QUARTER_TURN_PULSES", "PAPER_CIRCLE_ALPHAS", "PAPER_SQUARE_ALPHAS", "PAPER_SQUARE_UNIT_M",
    "pulse_spec", "pulse_length", "half_track", "Correction",
    "plan_straight", "plan_turn", "plan_square", "plan_circle",
    "seed_errors", "end_runs", "trials_from_runs", "write_trials_csv",
    "SlopeTest", "slope_test", "circle_end_error", "circle_signature_first_order",
    "EndPointFit", "fit_end_points",
    "StraightTest", "straight_test", "TurnTest", "turn_test", "square_test",
    "SeriesTest", "circle_test", "square_series_test",
]

#: Sec. 6-1: pulses for the 1300 mm straight line, the mean end error (left) and the fix.
PAPER_STRAIGHT_PULSES = 8535
PAPER_STRAIGHT_LENGTH_M = 1.300
PAPER_LATERAL_ERROR_M = 0.040
PAPER_PREROTATION_RAD = -math.radians(1.8)
#: Sec. 6-2: pulses per wheel for a 360 deg turn, the under-turn and the pulse correction.
PAPER_TURN_PULSES = 7600
PAPER_TURN_EXTRA_RAD = math.radians(7.2)
PAPER_TURN_EXTRA_PULSES = 100
#: Sec. 7: pulses of a 90 deg turn.
PAPER_QUARTER_TURN_PULSES = 1925
#: Sec. 6-4 and 6-5: the alpha values and the square side unit.
PAPER_CIRCLE_ALPHAS = (2, 3, 4, 5, 6, 7)
PAPER_SQUARE_ALPHAS = (1, 2, 3, 4, 5, 6)
PAPER_SQUARE_UNIT_M = 0.300


# --------------------------------------------------------------------------- pulses and plans

def _check_diff(spec: BaseSpec, where: str):
    if spec.n_wheels != 2 or any(w.kind != "fixed" for w in spec.wheels):
        raise CalibrationError(f"{where}: the Sweeper procedures need a differential drive, got "
                               f"{spec.n_wheels} wheels {[w.kind for w in spec.wheels]}")


def _right_left(spec: BaseSpec, where: str):
    """Indices (right, left) of a differential drive with ``ticks_per_rad``."""
    _check_diff(spec, where)
    if spec.ticks_per_rad is None:
        raise CalibrationError(f"{where}: the spec {spec.name!r} has no ticks_per_rad")
    y = spec.positions[:, 1]
    return (0, 1) if y[0] < y[1] else (1, 0)


def pulse_spec(spec: BaseSpec, mapping: str = "paper") -> BaseSpec:
    """The spec with the pulse-to-wheel-angle mapping of the module note.

    Parameters
    ----------
    spec : BaseSpec
        Nominal Sweeper (``mobile/robots/sweeper.toml``).
    mapping : {"paper", "eq14"}
        (``"seed"`` is an old spelling of ``"paper"``.) ``"paper"``: ``ticks_per_rad =
        PAPER_STRAIGHT_PULSES r / PAPER_STRAIGHT_LENGTH_M`` with r the mean nominal wheel radius
        (8535 pulses roll 1300 mm); ``"eq14"``: the spec unchanged.

    Returns
    -------
    BaseSpec
    """
    _check_diff(spec, "pulse_spec")
    if mapping == "eq14":
        if spec.ticks_per_rad is None:
            raise CalibrationError(f"pulse_spec: the spec {spec.name!r} has no ticks_per_rad")
        return spec
    if mapping not in ("paper", "seed"):
        raise CalibrationError(f"pulse_spec: mapping must be 'paper' or 'eq14', got {mapping!r}")
    r = 0.5 * float(np.mean(spec.diameters))
    return replace(spec, ticks_per_rad=PAPER_STRAIGHT_PULSES * r / PAPER_STRAIGHT_LENGTH_M)


def pulse_length(spec: BaseSpec) -> float:
    """Wheel travel per pulse [m], eq. (14) ``L = r / ticks_per_rad`` (mean nominal radius)."""
    _right_left(spec, "pulse_length")
    return 0.5 * float(np.mean(spec.diameters)) / spec.ticks_per_rad


def half_track(spec: BaseSpec) -> float:
    """``l`` of eq. (9) [m]: half the nominal wheel separation."""
    return 0.5 * spec.wheelbase


@dataclass(frozen=True)
class Correction:
    """The Sweeper paper's program corrections (Sec. 6-1, 6-2, 6-3 step 2).

    Attributes
    ----------
    lambda_rad : float [rad]
        Deviation angle of a straight leg (CCW positive, :attr:`StraightTest.lambda_rad`); a leg
        is pre-rotated by ``-lambda`` and the following corner turns ``2 lambda`` less, since
        an arc leg ends with a heading gain of ``2 lambda``.
    turn_gain : float [1]
        Spot-turn pulses are multiplied by this (:attr:`TurnTest.turn_gain`).
    """

    lambda_rad: float = 0.0
    turn_gain: float = 1.0


def _spot(spec: BaseSpec, angle: float, gain: float = 1.0, extra: int = 0) -> Move:
    """Spot turn by ``angle`` [rad] (CCW positive): each wheel rolls ``angle l``."""
    right, left = _right_left(spec, "plan")
    n = int(round(abs(angle) * half_track(spec) / pulse_length(spec) * gain)) + int(extra)
    p = [0, 0]
    p[right], p[left] = int(np.sign(angle)) * n, -int(np.sign(angle)) * n
    return Move(tuple(p), "turn")


def _leg(spec: BaseSpec, length: float) -> Move:
    n = int(round(length / pulse_length(spec)))
    return Move((n, n), "straight")


def plan_straight(spec: BaseSpec, length: float = PAPER_STRAIGHT_LENGTH_M,
                  correction: Correction = Correction(), name: str = "straight") -> Program:
    """Sec. 6-1: a straight line of ``length`` [m], optionally pre-rotated by ``-lambda``.

    With the Sweeper paper's mapping (:func:`pulse_spec`) 1300 mm is 8535 pulses per motor.

    Returns
    -------
    Program
        Target ``(length, 0, 0)``: the end of the desired line.
    """
    moves = []
    if correction.lambda_rad != 0.0:
        moves.append(_spot(spec, -correction.lambda_rad, correction.turn_gain))
    moves.append(_leg(spec, length))
    return Program(name, tuple(moves), np.array([length, 0.0, 0.0]),
                   {"length_m": length, "lambda_rad": correction.lambda_rad})


def plan_turn(spec: BaseSpec, angle: float = 2 * np.pi, extra_pulses: int = 0,
              correction: Correction = Correction(), name: str = "turn") -> Program:
    """Sec. 6-2: a spot turn by ``angle`` [rad] (CCW positive), ``extra_pulses`` added per wheel.

    Returns
    -------
    Program
        Target ``(0, 0, angle)``.
    """
    return Program(name, (_spot(spec, angle, correction.turn_gain, extra_pulses),),
                   np.array([0.0, 0.0, angle]), {"angle_rad": angle})


def plan_square(spec: BaseSpec, side: float, direction: int = 1,
                correction: Correction = Correction(), name: str | None = None,
                **meta) -> Program:
    """Sec. 6-3 / 6-5: four legs of ``side`` [m] with 90 deg spot turns after each.

    Parameters
    ----------
    spec : BaseSpec
    side : float [m]
        1.3 for the Sec. 6-3 square, ``0.3 alpha`` for Sec. 6-5.
    direction : {+1, -1}
        +1 counter-clockwise (left turns), -1 clockwise.
    correction : Correction
        Leg pre-rotation and turn gain (Sec. 6-3 step 2); the first leg is pre-rotated by
        ``-lambda``, each corner turns ``direction pi/2 - 2 lambda`` and the last one
        ``direction pi/2 - lambda`` so the run ends on the start heading.
    **meta
        Stored in ``Program.meta`` (e.g. ``alpha=3``).

    Returns
    -------
    Program
        Target ``(0, 0, direction 2 pi)``.
    """
    if direction not in (1, -1):
        raise CalibrationError(f"plan_square: direction must be +1 (CCW) or -1 (CW), got {direction}")
    lam, g = correction.lambda_rad, correction.turn_gain
    moves = [_spot(spec, -lam, g)] if lam else []
    for k in range(4):
        moves.append(_leg(spec, side))
        moves.append(_spot(spec, direction * np.pi / 2 - (lam if k == 3 else 2 * lam), g))
    name = name or f"square_{'ccw' if direction > 0 else 'cw'}_{side:.2f}m"
    return Program(name, tuple(moves), np.array([0.0, 0.0, direction * 2 * np.pi]),
                   {"side_m": side, "direction": direction, **meta})


def plan_circle(spec: BaseSpec, alpha: float, name: str | None = None) -> Program:
    """Sec. 6-4: one full CCW circle with ``omega_right / omega_left = alpha`` (eq. 9-15).

    The left wheel rolls ``P_2 = 2 pi R_2 = 4 pi l / (alpha - 1)`` (eq. 10-13), the right one
    ``alpha P_2``; each count is ``round(distance / L)`` (eq. 15 with L of :func:`pulse_length`).
    With ``mapping="eq14"`` the left count is :func:`sweeper_stats.circle_pulses` rounded.

    Returns
    -------
    Program
        Target ``(0, 0, 2 pi)``; ``meta`` holds ``alpha`` and the path radius ``R_m`` (eq. 9).
    """
    right, left = _right_left(spec, "plan_circle")
    l = half_track(spec)
    p2 = float(left_wheel_path_length(alpha, l))
    L = pulse_length(spec)
    p = [0, 0]
    p[left], p[right] = int(round(p2 / L)), int(round(alpha * p2 / L))
    return Program(name or f"circle_a{alpha:g}", (Move(tuple(p), "circle"),),
                   np.array([0.0, 0.0, 2 * np.pi]),
                   {"alpha": alpha, "R_m": float(path_radius(alpha, l))})


# --------------------------------------------------------------------------- measurements

def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def seed_errors(runs) -> np.ndarray:
    """Measured end minus target, in the mark frame (Tables 2-3), shape (n_runs, 3).

    Parameters
    ----------
    runs : sequence of SimRun (anything with ``tape_end`` (3,) and ``program.target`` (3,))

    Returns
    -------
    ndarray, shape (n_runs, 3) [m, m, rad]
        x, y and the heading error wrapped to (-pi, pi].
    """
    e = np.array([np.asarray(r.tape_end, dtype=float) - r.program.target for r in runs])
    if e.ndim != 2 or e.shape[1] != 3:
        raise CalibrationError(f"seed_errors: expected runs with 3-vector ends, got {e.shape}")
    e[:, 2] = _wrap(e[:, 2])
    return e


def end_runs(runs) -> list[tuple]:
    """The Sweeper paper's view of each run: ``(pose, ticks)`` with two rows, the mark and the measured end.

    ``pose = [[0, 0, 0], tape_end]``, ``ticks = [[0...], total pulses]``: the run-like input of
    :mod:`~manipcal.mobile.papers.procedures` for end-point methods (not for UMBmark, which reads the
    direction from the heading track).
    """
    out = []
    for r in runs:
        pose = np.vstack([np.zeros(3), r.tape_end])
        ticks = np.vstack([np.zeros(len(r.program.total_pulses)), r.program.total_pulses])
        out.append((pose, ticks))
    return out


def trials_from_runs(runs, key: str = "alpha") -> Trials:
    """Seed-style errors as a :class:`~manipcal.mobile.papers.sweeper_stats.Trials` table.

    ``alpha`` from ``program.meta[key]``; trials numbered 1, 2... within each alpha in run order.
    """
    try:
        alpha = np.array([float(r.program.meta[key]) for r in runs])
    except KeyError:
        raise CalibrationError(f"trials_from_runs: a run's program has no meta {key!r}") from None
    trial = np.zeros(len(alpha), dtype=int)
    for a in np.unique(alpha):
        idx = np.flatnonzero(alpha == a)
        trial[idx] = np.arange(1, len(idx) + 1)
    e = seed_errors(runs)
    return Trials(alpha, trial, e[:, 0], e[:, 1], source="simulated")


def write_trials_csv(path, trials: Trials, comment: str = "", extra: dict | None = None) -> None:
    """Write a trial table in the format of ``mobile/trials/sweeper_circle.csv``, atomically.

    Columns ``alpha,trial,x_mm,y_mm`` (mm, 0.01 mm resolution) plus ``extra`` columns
    (name -> array, shape (N,)); ``comment`` becomes ``# ...`` header lines.
    """
    extra = extra or {}
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    lines.append(",".join(["alpha", "trial", "x_mm", "y_mm", *extra]))
    for i in range(len(trials.alpha)):
        row = [f"{trials.alpha[i]:g}", str(int(trials.trial[i])), f"{1e3 * trials.x[i]:.2f}",
               f"{1e3 * trials.y[i]:.2f}", *(f"{np.asarray(v)[i]:g}" for v in extra.values())]
        lines.append(",".join(row))
    write_text_atomic(path, "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- statistics

@dataclass(frozen=True)
class SlopeTest:
    """t-test of the slope P of the linear error model (not in the Sweeper paper, which fits P but
    tests only the fit's adequacy).

    Attributes
    ----------
    P, se : float [unit of the errors per unit alpha]
        Least-squares slope through all trials and its standard error (residual variance,
        ``N - 2`` degrees of freedom).
    t, p_value, critical : float
    dof : int
    significant : bool
        ``|t| > t_{(1+level)/2, N-2}``.
    """

    P: float
    se: float
    t: float
    dof: int
    p_value: float
    critical: float
    significant: bool


def slope_test(alpha, values, level: float = 0.95) -> SlopeTest:
    """Ordinary regression ``v = Q + P alpha`` on all trials and the t-test of ``P = 0``
    (``scipy.stats.linregress``).

    Parameters
    ----------
    alpha : ndarray, shape (N,)
    values : ndarray, shape (N,)
    level : float

    Returns
    -------
    SlopeTest
    """
    a = np.asarray(alpha, dtype=float)
    v = np.asarray(values, dtype=float)
    if a.size < 3 or np.ptp(a) == 0:
        raise CalibrationError("slope_test: needs at least 3 trials at 2 or more alpha values")
    fit = scipy.stats.linregress(a, v)   # two-sided t-test of the slope, N - 2 dof
    P, se, dof = float(fit.slope), float(fit.stderr), a.size - 2
    t = P / se if se > 0 else math.copysign(math.inf, P)
    crit = float(scipy.stats.t.ppf(0.5 + level / 2, dof))
    p = float(fit.pvalue) if se > 0 else 0.0
    return SlopeTest(P, se, float(t), dof, p, crit, bool(abs(t) > crit))


def circle_end_error(alpha, nominal: BaseSpec, actual: BaseSpec) -> np.ndarray:
    """Exact end point of the eq. (9)-(15) circle driven by a robot with ``actual`` geometry.

    The plan (:func:`plan_circle` on ``nominal``) keeps the wheel-speed ratio constant, so the
    centre runs on one arc: wheels roll ``s_i = r_i Phi_i`` (``Phi_i`` the planned pulses over
    ``ticks_per_rad``), the heading turns ``Delta = (s_R - s_L) / b`` (b the actual wheel
    separation), the arc radius is ``rho = (b/2) (s_R + s_L) / (s_R - s_L)`` and the end, in the
    start frame, is ``(rho sin Delta, rho (1 - cos Delta))``. The centre is taken midway between
    the actual wheels and the actual spec must keep the wheels on one axle with yaw 0.

    Parameters
    ----------
    alpha : float or array_like, shape (b,)
    nominal, actual : BaseSpec

    Returns
    -------
    ndarray, shape (b, 3) [m, m, rad]
        x, y and the heading error ``Delta - 2 pi`` (the Sweeper paper-style error of a noise-free run).
    """
    right, left = _right_left(nominal, "circle_end_error")
    r = actual.diameters / 2.0
    b = actual.wheelbase
    out = []
    for a in np.atleast_1d(np.asarray(alpha, dtype=float)):
        N = np.asarray(plan_circle(nominal, a).moves[0].pulses, dtype=float)
        s = r * N / actual.ticks_per_rad
        delta = (s[right] - s[left]) / b
        rho = 0.5 * b * (s[right] + s[left]) / (s[right] - s[left])
        out.append([rho * np.sin(delta), rho * (1 - np.cos(delta)), delta - 2 * np.pi])
    return np.array(out)


def circle_signature_first_order(alpha, half_track_m: float, eps_right: float, eps_left: float,
                                 eta: float) -> np.ndarray:
    """First-order circle end error of relative radius errors and a relative wheelbase error.

    With ``r_R = r (1 + eps_R)``, ``r_L = r (1 + eps_L)``, ``l_true = l (1 + eta)`` and the
    eq. (13)-(15) plan (left wheel ``Phi_L = 4 pi l / (r (alpha - 1))``, right ``alpha Phi_L``)
    the heading turns ``2 pi [1 + (alpha eps_R - eps_L) / (alpha - 1)] / (1 + eta)``, so the
    over-turn is ``delta = 2 pi [(alpha eps_R - eps_L) / (alpha - 1) - eta]`` and the end of an
    arc of radius ``R = l g``, ``g = (alpha + 1) / (alpha - 1)`` (eq. 9), is
    ``(R sin delta, R (1 - cos delta)) ~ (R delta, R delta^2 / 2)``::

        x ~ 2 pi l g [(alpha eps_R - eps_L) / (alpha - 1) - eta],    y ~ x^2 / (2 R).

    For a larger right wheel only (``eps_L = 0``) ``alpha / (alpha - 1) = (g + 1) / 2`` gives
    ``x ~ pi l eps_R g (g + 1) - 2 pi l eta g``: positive, falling with alpha and convex; y is
    second order (below 1 mm for x of a few cm), hence flat.

    Returns
    -------
    ndarray, shape (b, 2) [m]
        x and y.
    """
    a = np.atleast_1d(np.asarray(alpha, dtype=float))
    g = (a + 1) / (a - 1)
    delta = 2 * np.pi * ((a * eps_right - eps_left) / (a - 1) - eta)
    R = half_track_m * g
    x = R * delta
    return np.column_stack([x, x ** 2 / (2 * R)])


# --------------------------------------------------------------------------- end-point fit

@dataclass(frozen=True)
class EndPointFit:
    """Diameter ratio and wheelbase from measured end points (mean diameter kept, as UMBmark).

    Attributes
    ----------
    d_right_m, d_left_m, wheelbase_m : float [m]
        Corrected values.
    std_m : ndarray, shape (2,)
        Standard errors of the diameter half-difference and of the wheelbase [m].
    residual_rms_m : float
    x : ndarray, shape (P,)
    spec : BaseSpec
    """

    d_right_m: float
    d_left_m: float
    wheelbase_m: float
    std_m: np.ndarray
    residual_rms_m: float
    x: np.ndarray = field(repr=False)
    spec: BaseSpec = field(repr=False)


def _fine_dphi(spec: BaseSpec, program: Program, max_turn: float = 0.02) -> np.ndarray:
    """Planned wheel angles cut into equal steps (ratio constant within a move), (T, n) [rad].

    Each move is split so that a step turns the nominal heading by at most ``max_turn``
    [rad]: the midpoint integration of :func:`base.odometry` then errs by ~``s max_turn^2 / 24``
    over a path of length s, 0.03 mm on the largest circle (alpha = 2).
    """
    rows = [np.zeros((1, spec.n_wheels))]
    L = pulse_length(spec)
    for mv in program.moves:
        N = np.asarray(mv.pulses, dtype=float)
        turn = abs(N[0] - N[1]) * L / spec.wheelbase
        k = max(1, int(np.ceil(turn / max_turn)))
        rows.append(np.tile(N / spec.ticks_per_rad / k, (k, 1)))
    return np.vstack(rows)


def fit_end_points(runs, spec: BaseSpec) -> EndPointFit:
    """Least squares of the measured end positions over the diameter ratio and the wheelbase.

    Model: the planned pulses replayed by :func:`base.odometry` from the mark with
    ``D_R = D_R0 + d``, ``D_L = D_L0 - d`` and ``b = b0 + db``; residual: measured end
    (``tape_end``, x and y) minus the model's end. Solved by
    :func:`manipcal.core.identify.levenberg_marquardt` from the nominal.

    Parameters
    ----------
    runs : sequence of SimRun
    spec : BaseSpec
        Nominal spec (the one the programs were planned with).

    Returns
    -------
    EndPointFit
    """
    right, left = _right_left(spec, "fit_end_points")
    space = param_space(spec)
    P = len(space)
    E = np.zeros((P, 2))
    E[space.index(f"wheel_diameter{right + 1}"), 0] = 1.0
    E[space.index(f"wheel_diameter{left + 1}"), 0] = -1.0
    E[space.index("wheelbase"), 1] = 1.0
    plans = [_fine_dphi(spec, r.program) for r in runs]
    meas = np.array([r.tape_end[:2] for r in runs])
    start = np.zeros(3)

    cache = {}

    def evaluate(z):
        key = tuple(z)
        if key not in cache:  # the optimiser asks for residual and Jacobian at the same z
            res, jac = [], []
            matrix = odometry_matrix(spec, E @ z, with_jac=True)   # once for every run
            for dphi, m in zip(plans, meas):
                pose, dpose = odometry(spec, E @ z, dphi, start, with_jac=True, matrix=matrix)
                res.append(m - pose[-1, :2])
                jac.append(-dpose[-1, :2] @ E)
            cache.clear()
            cache[key] = (np.concatenate(res), np.vstack(jac))
        return cache[key]

    fit = levenberg_marquardt(lambda z: evaluate(z)[0], lambda z: evaluate(z)[1], np.zeros(2))
    x = E @ fit.x
    corrected = apply(spec, x)
    return EndPointFit(float(corrected.diameters[right]), float(corrected.diameters[left]),
                       float(corrected.wheelbase), fit.std,
                       float(np.sqrt(fit.rss / max(fit.residual.size, 1))), x, corrected)


# --------------------------------------------------------------------------- the experiments

@dataclass(frozen=True)
class StraightTest:
    """Sec. 6-1 straight-line test.

    Attributes
    ----------
    n_runs : int
    mean_error_m, std_error_m : ndarray, shape (2,)
        Mean and sample deviation of (x, y) = measured end minus the line's end [m]; y > 0 is
        "the left side of the desired path".
    lambda_rad : float
        Direction of the mean end seen from the mark (CCW positive): the deviation angle.
    pre_rotation_rad : float
        ``-lambda``: the Sweeper paper's "1.8 degree CW pre-rotation" is -1.8 deg.
    pre_rotation_pulses : int
        Pulses per wheel of that spot turn (sign: right wheel, CCW positive).
    line : procedures.StraightLineResult or None
        Diameters by the straight-line method of "Calibration of wheeled mobile robots with
        differential drive mechanisms: an experimental approach" on the end points (None when the
        runs are pre-rotated, which that method does not model).
    correction : Correction
    """

    n_runs: int
    mean_error_m: np.ndarray
    std_error_m: np.ndarray
    lambda_rad: float
    pre_rotation_rad: float
    pre_rotation_pulses: int
    line: object
    correction: Correction


def straight_test(runs, spec: BaseSpec) -> StraightTest:
    """Analyse straight-line runs (:func:`plan_straight`): error, deviation, pre-rotation.

    Parameters
    ----------
    runs : sequence of SimRun
    spec : BaseSpec
        Nominal spec of the plan.

    Returns
    -------
    StraightTest
    """
    runs = list(runs)
    if not runs:
        raise CalibrationError("straight_test: no runs")
    e = seed_errors(runs)[:, :2]
    target = np.array([r.program.target[:2] for r in runs])
    end = (target + e).mean(axis=0)
    lam = float(np.arctan2(end[1], end[0]))
    rotated = any(r.program.meta.get("lambda_rad", 0.0) for r in runs)
    line = None if rotated else procedures.straight_line(end_runs(runs), spec)
    pre = _spot(spec, -lam)
    right, _ = _right_left(spec, "straight_test")
    std = e.std(axis=0, ddof=1) if len(runs) > 1 else np.full(2, np.nan)
    return StraightTest(len(runs), e.mean(axis=0), std, lam, -lam, int(pre.pulses[right]), line,
                        Correction(lambda_rad=lam))


@dataclass(frozen=True)
class TurnTest:
    """Sec. 6-2 spot-turn test.

    Attributes
    ----------
    n_runs : int
    target_rad : float
    pulses : int
        Commanded pulses per wheel.
    errors_rad : ndarray, shape (n_runs,)
        Measured turn minus target (negative: the robot must "rotate extra degrees").
    mean_error_rad, std_error_rad : float
    turn_gain : float
        ``target / (target + mean error)``: multiply the turn pulses by it.
    extra_pulses : int
        ``round(pulses * turn_gain) - pulses``, the Sweeper paper's "adding 100 pulses".
    wheelbase_m : float
        Effective wheelbase ``2 N L / turn`` (nominal radii): what the turn says.
    x : ndarray, shape (P,)
    spec : BaseSpec
    """

    n_runs: int
    target_rad: float
    pulses: int
    errors_rad: np.ndarray
    mean_error_rad: float
    std_error_rad: float
    turn_gain: float
    extra_pulses: int
    wheelbase_m: float
    x: np.ndarray = field(repr=False)
    spec: BaseSpec = field(repr=False)


def turn_test(runs, spec: BaseSpec) -> TurnTest:
    """Analyse spot-turn runs (:func:`plan_turn`, all with one program): pulse correction.

    Parameters
    ----------
    runs : sequence of SimRun
    spec : BaseSpec

    Returns
    -------
    TurnTest
    """
    runs = list(runs)
    if not runs:
        raise CalibrationError("turn_test: no runs")
    right, _ = _right_left(spec, "turn_test")
    progs = {tuple(r.program.moves[0].pulses) for r in runs}
    if len(progs) != 1 or any(len(r.program.moves) != 1 for r in runs):
        raise CalibrationError("turn_test: expects runs of one single-move spot-turn program")
    N = abs(int(runs[0].program.moves[0].pulses[right]))
    target = float(runs[0].program.target[2])
    err = seed_errors(runs)[:, 2]
    true_turn = target + err.mean()
    gain = target / true_turn
    nominal_turn = 2 * N * pulse_length(spec) / spec.wheelbase
    b = spec.wheelbase * nominal_turn / abs(true_turn)
    space = param_space(spec)
    x = np.zeros(len(space))
    x[space.index("wheelbase")] = b - spec.wheelbase
    std = float(err.std(ddof=1)) if len(err) > 1 else float("nan")
    return TurnTest(len(runs), target, N, err, float(err.mean()), std, float(gain),
                    int(round(N * gain)) - N, float(b), x, apply(spec, x))


def square_test(runs, spec: BaseSpec, side: float = PAPER_STRAIGHT_LENGTH_M):
    """Sec. 6-3: CW and CCW squares analysed by UMBmark (:func:`procedures.umbmark`).

    UMBmark needs the heading track to tell CW from CCW, so the runs' motion-capture ``pose``
    is used (truth minus odometry in the start frame).

    Returns
    -------
    procedures.UMBmarkResult
    """
    return procedures.umbmark(list(runs), spec, side)


@dataclass(frozen=True)
class SeriesTest:
    """Sec. 6-4 / 6-5: repeated runs at several alpha, the Sweeper paper's statistics and a fit.

    Attributes
    ----------
    trials : Trials
        Seed-style errors (Table 2 / Table 3 layout).
    analysis : TrialAnalysis
        Per-alpha means, t-test (eq. 16-22), linear model (eq. 23-31), lack of fit (eq. 32-34).
    slope_x, slope_y : SlopeTest
    fit : EndPointFit
        Diameter ratio and wheelbase from all end points.
    """

    trials: Trials
    analysis: TrialAnalysis
    slope_x: SlopeTest
    slope_y: SlopeTest
    fit: EndPointFit


def _series(runs, spec, level) -> SeriesTest:
    runs = list(runs)
    trials = trials_from_runs(runs)
    return SeriesTest(trials, analyse_trials(trials, level),
                      slope_test(trials.alpha, trials.x, level),
                      slope_test(trials.alpha, trials.y, level), fit_end_points(runs, spec))


def circle_test(runs, spec: BaseSpec, level: float = 0.95) -> SeriesTest:
    """Analyse circle runs (:func:`plan_circle` at several alpha, repeated) as Sec. 6-4."""
    return _series(runs, spec, level)


def square_series_test(runs, spec: BaseSpec, level: float = 0.95) -> SeriesTest:
    """Analyse squares of side ``0.3 alpha`` m (:func:`plan_square` with ``alpha=``) as Sec. 6-5."""
    return _series(runs, spec, level)
