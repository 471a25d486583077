"""The Sweeper mobile manipulator of M. Habibnejad Korayem and A. Nakhaei, "Design and performance
tests of a mobile mechanical manipulator": gripper kinematics, path plans and trial statistics.

The Sweeper paper (Korayem & Nakhaei, "Design and performance tests of a mobile mechanical manipulator")
describes a differential base with a one-degree-of-freedom parallelogram arm. This module holds

* the geometry (:class:`SweeperGeometry`, :func:`geometry_from_toml`) and the gripper positions
  of eq. (1)-(6) (:func:`gripper_positions_from_seed`), written independently of the URDF so the
  two can be compared;
* the path plans of eq. (9)-(15): :func:`path_radius`, :func:`left_wheel_radius`,
  :func:`left_wheel_path_length`, :func:`distance_per_pulse`, :func:`circle_pulses`, and the
  square plan :func:`square_pulses`;
* the statistics of Sec. 6-4 and 6-5 on end-point errors repeated at several values of
  ``alpha``: per-alpha means and deviations (eq. 8), the t-test of a zero mean (eq. 16-22), the
  linear error model ``mean = Q + P alpha`` (eq. 23-31, 36-37) and its lack-of-fit F-test
  (eq. 32-34, 38). :func:`analyse_trials` runs them all on a :class:`Trials` table read by
  :func:`read_trials`.

Critical values come from ``scipy.stats`` (the Sweeper paper reads tables: t(0.975, 5) = 2.571,
F(0.95, 4, 30) = 2.69). Every decision is returned as data (``reject`` / ``linear_ok``) and as a
sentence.

Two remarks on the Sweeper paper's formulas, both harmless for its own data:

* eq. (32)-(33) write the replicate count as the literal 6 and the pure-error degrees of freedom
  as ``b (b - 1)``; the textbook lack-of-fit test has ``n_i`` and ``N - b``. They agree because
  the Sweeper paper has ``n_i = b = 6``. :func:`lack_of_fit_test` uses the general form (and fits the line
  to all points, which for equal ``n_i`` is the Sweeper paper's fit to the means, eq. 25-28).
* eq. (14)-(15) with the Sweeper paper's r = 75 mm, beta = 4 and 1.8 deg give 0.589 mm per pulse, hence
  2207 pulses for 1300 mm and 939 per wheel for a 360 deg turn; the Sweeper paper reports 8535 and 7600
  (Sec. 6-1, 6-2). No single pulse length explains both (8535 / 2207 = 3.87, 7600 / 939 = 8.1),
  so the pulse functions follow eq. (14) literally and take the pulse length as an argument.

Units: lengths in metres, angles in radians. The trial files are in millimetres and are
converted by :func:`read_trials`; statistics that carry a length (means, ``Q``, ``P``) come out in
metres, t and F are dimensionless.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.stats

from ...io.csvtable import read_table
from ...errors import CalibrationError
from ..model import BaseSpec, Wheel, read_toml, spec_from_toml

__all__ = [
    "SweeperGeometry", "SWEEPER_GEOMETRY", "geometry_from_toml", "gripper_positions_from_seed",
    "path_radius", "left_wheel_radius", "left_wheel_path_length", "distance_per_pulse",
    "circle_pulses", "square_pulses", "SquarePlan",
    "Trials", "read_trials", "group_statistics", "TTest", "t_test_zero_mean",
    "LinearModel", "fit_linear_model", "LackOfFitTest", "lack_of_fit_test",
    "AxisAnalysis", "TrialAnalysis", "analyse_trials",
]


# --------------------------------------------------------------------------------------------
# Geometry and gripper kinematics, eq. (1)-(6)
# --------------------------------------------------------------------------------------------

def _seed_base() -> BaseSpec:
    """The Sweeper's wheels as the Sweeper paper gives them: r = 75 mm, l = 88 mm, right wheel first."""
    return BaseSpec("sweeper", "diff", (Wheel("right", 0.0, -0.088, 0.0, 0.150, "fixed"),
                                        Wheel("left", 0.0, 0.088, 0.0, 0.150, "fixed")),
                    ticks_per_rad=4.0 / math.radians(1.8))


@dataclass(frozen=True)
class SweeperGeometry:
    """Dimensions of the Sweeper (the Sweeper paper, Fig. 4-5, Table 1, eq. 9 and 14).

    The wheels are a :class:`~manipcal.mobile.model.BaseSpec` (the one spec class of a wheeled
    base); this class adds the drive train and the arm of eq. (1)-(6).

    Attributes
    ----------
    base : BaseSpec
        Two wheels of one diameter at ``y = -l`` (right, first) and ``+l``.
    gear_ratio : float [1]
        ``beta``, motor turns per wheel turn, 4 in the Sweeper paper.
    step_angle : float [rad]
        Motor rotation per pulse, 1.8 deg in the Sweeper paper.
    k : float [m]
        Forward distance from the robot centre to the arm pivot and to gripper 2 (not given by
        the Sweeper paper; 0.120 chosen).
    b : float [m]
        Arm length, pivot to gripper 1 (not given; 0.200 chosen).
    h : float [m]
        Height of the arm pivot above the wheel axle (not given; 0.150 chosen).
    gripper2_z : float [m]
        Height of gripper 2 above the ground, the "cte" of eq. (6) (not given; 0.060 chosen).
    """

    base: BaseSpec = field(default_factory=_seed_base)
    gear_ratio: float = 4.0
    step_angle: float = math.radians(1.8)
    k: float = 0.120
    b: float = 0.200
    h: float = 0.150
    gripper2_z: float = 0.060

    def __post_init__(self):
        d, y = self.base.diameters, self.base.positions[:, 1]
        if (self.base.n_wheels != 2 or not math.isclose(d[0], d[1]) or not math.isclose(y[0], -y[1])):
            raise CalibrationError(f"the Sweeper model needs equal wheel diameters and wheels at "
                                   f"y = +-l; got diameters {d.tolist()}, y {y.tolist()}")

    @property
    def wheel_radius(self) -> float:
        """``r`` [m], 0.075 in the Sweeper paper."""
        return float(self.base.diameters[0] / 2.0)

    @property
    def half_track(self) -> float:
        """``l`` [m], distance from each wheel to the robot centre, 0.088 in the Sweeper paper."""
        return float(abs(self.base.positions[0, 1]))


#: The Sweeper as built (the Sweeper paper's values plus the arm geometry chosen for ``urdf/sweeper.urdf``).
SWEEPER_GEOMETRY = SweeperGeometry()


def geometry_from_toml(path: str | Path) -> SweeperGeometry:
    """Read a Sweeper robot spec (``mobile/robots/sweeper.toml``).

    The wheels go through :func:`manipcal.mobile.model.spec_from_toml` (the reader of every base
    spec); the drive train and the ``[arm]`` table are the Sweeper's own keys.

    Parameters
    ----------
    path : str or Path
        TOML file with ``gear_ratio``, ``step_angle_deg``, two ``[[wheels]]`` (a base spec's
        keys) and an ``[arm]`` table (``k_m``, ``b_m``, ``h_m``, ``gripper2_z_m``).

    Returns
    -------
    SweeperGeometry

    Raises
    ------
    CalibrationError
        Missing key, not two wheels, or wheels that are not symmetric about the centre (the
        paper's model has one ``r`` and one ``l``).
    """
    path = Path(path)
    spec = read_toml(path)

    def need(table, key, where):
        if key not in table:
            raise CalibrationError(f"{path}: missing key {key!r} in {where}")
        return float(table[key])

    wheels = spec.get("wheels", [])
    if len(wheels) != 2:
        raise CalibrationError(f"{path}: expected 2 [[wheels]] for a differential base, "
                               f"got {len(wheels)}")
    base = spec_from_toml(spec, path)
    arm = spec.get("arm")
    if arm is None:
        raise CalibrationError(f"{path}: missing table [arm]")
    kw = dict(gear_ratio=need(spec, "gear_ratio", "the top level"),
              step_angle=math.radians(need(spec, "step_angle_deg", "the top level")),
              k=need(arm, "k_m", "[arm]"), b=need(arm, "b_m", "[arm]"), h=need(arm, "h_m", "[arm]"),
              gripper2_z=need(arm, "gripper2_z_m", "[arm]"))
    try:
        return SweeperGeometry(base=base, **kw)
    except CalibrationError as exc:   # the wheels' symmetry: say which file
        raise CalibrationError(f"{path}: {exc}") from None


def gripper_positions_from_seed(x, y, heading, arm_angle,
                                geometry: SweeperGeometry = SWEEPER_GEOMETRY):
    """World positions of the two grippers, the Sweeper paper, eq. (1)-(6).

    Parameters
    ----------
    x, y : float or ndarray, shape (n,) [m]
        Robot centre (wheel-axle midpoint) on the ground, world frame.
    heading : float or ndarray, shape (n,) [rad]
        ``theta``, angle of the robot's forward axis from world x.
    arm_angle : float or ndarray, shape (n,) [rad]
        ``phi3``, arm elevation above the horizontal.
    geometry : SweeperGeometry

    Returns
    -------
    gripper1_in_world : ndarray, shape (..., 3) [m]
        Eq. (1)-(3): ``x + (k + b cos phi3) cos theta``, ``y + (k + b cos phi3) sin theta``,
        ``r + h + b sin phi3``.
    gripper2_in_world : ndarray, shape (..., 3) [m]
        Eq. (4)-(6): ``x + k cos theta``, ``y + k sin theta``, constant height.
    """
    x, y, heading, arm_angle = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                                     for v in (x, y, heading, arm_angle)))
    g = geometry
    reach = g.k + g.b * np.cos(arm_angle)
    gripper1_in_world = np.stack([x + reach * np.cos(heading),
                                  y + reach * np.sin(heading),
                                  g.wheel_radius + g.h + g.b * np.sin(arm_angle)], axis=-1)
    gripper2_in_world = np.stack([x + g.k * np.cos(heading),
                                  y + g.k * np.sin(heading),
                                  np.full_like(x, g.gripper2_z)], axis=-1)
    return gripper1_in_world, gripper2_in_world


# --------------------------------------------------------------------------------------------
# Path plans, eq. (9)-(15)
# --------------------------------------------------------------------------------------------

def _check_alpha_circle(alpha):
    alpha = np.asarray(alpha, dtype=float)
    if np.any(alpha <= 1.0):
        raise CalibrationError(f"circle needs alpha = omega_right / omega_left > 1 (eq. 9), "
                               f"got {alpha.tolist()}")
    return alpha


def path_radius(alpha, half_track: float = SWEEPER_GEOMETRY.half_track):
    """Radius of the robot centre's circle, eq. (9): ``R = l (alpha + 1) / (alpha - 1)``.

    Parameters
    ----------
    alpha : float or ndarray [1]
        ``omega_1 / omega_2``, right over left wheel speed, > 1 (the robot turns left, CCW).
    half_track : float [m]
        ``l``.

    Returns
    -------
    float or ndarray [m]
    """
    alpha = _check_alpha_circle(alpha)
    return half_track * (alpha + 1.0) / (alpha - 1.0)


def left_wheel_radius(alpha, half_track: float = SWEEPER_GEOMETRY.half_track):
    """Radius of the (inner) left wheel's circle, eq. (10)-(11): ``R_2 = R - l = 2 l / (alpha - 1)``.

    Parameters
    ----------
    alpha : float or ndarray [1]
    half_track : float [m]

    Returns
    -------
    float or ndarray [m]
    """
    return path_radius(alpha, half_track) - half_track


def left_wheel_path_length(alpha, half_track: float = SWEEPER_GEOMETRY.half_track):
    """Distance rolled by the left wheel in one full circle, eq. (12)-(13): ``2 pi R_2``.

    Parameters
    ----------
    alpha : float or ndarray [1]
    half_track : float [m]

    Returns
    -------
    float or ndarray [m]
    """
    return 2.0 * np.pi * left_wheel_radius(alpha, half_track)


def distance_per_pulse(geometry: SweeperGeometry = SWEEPER_GEOMETRY) -> float:
    """Distance a wheel rolls per motor pulse, eq. (14): ``L = r * step / beta``.

    With the Sweeper paper's 1.8 deg steps this is ``r pi / (100 beta)``: 0.589 mm for the Sweeper.

    Parameters
    ----------
    geometry : SweeperGeometry
        Uses ``wheel_radius`` [m], ``step_angle`` [rad] and ``gear_ratio``.

    Returns
    -------
    float [m]
    """
    return geometry.wheel_radius * geometry.step_angle / geometry.gear_ratio


def circle_pulses(alpha, geometry: SweeperGeometry = SWEEPER_GEOMETRY):
    """Left-motor pulses for one full circle, eq. (15): ``N = P_2 / L = 400 l beta / (r (alpha-1))``.

    The right motor runs ``alpha`` times as many pulses in the same time (``omega_1 = alpha
    omega_2``). The result is not rounded: the motor program rounds it.

    Parameters
    ----------
    alpha : float or ndarray [1]
        > 1.
    geometry : SweeperGeometry

    Returns
    -------
    float or ndarray [pulses]
    """
    return left_wheel_path_length(alpha, geometry.half_track) / distance_per_pulse(geometry)


@dataclass(frozen=True)
class SquarePlan:
    """Motor pulses for one square (the Sweeper paper, Sec. 6-5; turns on the spot).

    Attributes
    ----------
    side : ndarray [m]
        Side length, ``300 alpha`` mm in the Sweeper paper.
    side_pulses : ndarray [pulses]
        Pulses per motor (both forward) for one side, ``side / L`` (eq. 14).
    corner_pulses : float [pulses]
        Pulses per motor (in opposite directions) for a 90 deg turn on the spot: each wheel rolls
        ``l pi / 2``.
    total_pulses : ndarray [pulses]
        Per motor for the 4 sides and 4 corners, ``4 (side_pulses + corner_pulses)``.
    """

    side: np.ndarray
    side_pulses: np.ndarray
    corner_pulses: float
    total_pulses: np.ndarray


def square_pulses(alpha, geometry: SweeperGeometry = SWEEPER_GEOMETRY,
                  side_unit: float = 0.300) -> SquarePlan:
    """Pulse plan of the square of side ``side_unit * alpha`` (the Sweeper paper, Sec. 6-5, eq. 14).

    Parameters
    ----------
    alpha : float or ndarray [1]
        > 0; the Sweeper paper uses 1, 2, ..., 6.
    geometry : SweeperGeometry
    side_unit : float [m]
        Side per unit alpha, 0.300 in the Sweeper paper.

    Returns
    -------
    SquarePlan
    """
    alpha = np.asarray(alpha, dtype=float)
    if np.any(alpha <= 0.0):
        raise CalibrationError(f"square needs alpha > 0, got {alpha.tolist()}")
    step = distance_per_pulse(geometry)
    side = side_unit * alpha
    side_pulses = side / step
    corner_pulses = geometry.half_track * (np.pi / 2.0) / step
    return SquarePlan(side, side_pulses, corner_pulses, 4.0 * (side_pulses + corner_pulses))


# --------------------------------------------------------------------------------------------
# Trial tables (Tables 2 and 3)
# --------------------------------------------------------------------------------------------

_REQUIRED = ("alpha", "trial", "x_mm", "y_mm")


@dataclass(frozen=True)
class Trials:
    """End-point errors of repeated runs at several ``alpha``.

    Attributes
    ----------
    alpha : ndarray, shape (N,) [1]
    trial : ndarray of int, shape (N,)
        1-based repetition number within its alpha.
    x, y : ndarray, shape (N,) [m]
        End-point error along the Sweeper paper's X and Y axes.
    source : str
        File the rows were read from ("" if built in memory).
    """

    alpha: np.ndarray
    trial: np.ndarray
    x: np.ndarray
    y: np.ndarray
    source: str = ""


def read_trials(path: str | Path) -> Trials:
    """Read a trial table: CSV with columns ``alpha,trial,x_mm,y_mm`` (more columns ignored).

    Lines starting with ``#`` are comments. Millimetres are converted to metres.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Trials

    Raises
    ------
    CalibrationError
        Missing column, a cell that is not a finite number (message names the 1-based data row
        and the column), a trial number that is not a positive integer, a repeated
        (alpha, trial) pair, or an empty table.
    """
    path = Path(path)
    table = read_table(path, delimiter=",", comment="#", min_rows=0,
                       expected=f"a header row with at least {list(_REQUIRED)}")
    table.require(_REQUIRED, f"at least {list(_REQUIRED)}")
    values = {c: table.numbers(c, "a finite number") for c in _REQUIRED}
    seen = set()
    for row_no, alpha, trial in zip(table.rows, values["alpha"], values["trial"]):
        if trial != int(trial) or trial < 1:
            raise table.error(row_no, "trial", f"expected a positive integer, got {trial!r}")
        key = (alpha, trial)
        if key in seen:
            raise table.error(row_no, None, f"alpha {key[0]:g}, trial {int(trial)} appears twice")
        seen.add(key)
    if not seen:
        raise CalibrationError(f"{path}: no data rows")
    mm = 1e-3
    return Trials(alpha=np.array(values["alpha"]), trial=np.array(values["trial"], dtype=int),
                  x=np.array(values["x_mm"]) * mm, y=np.array(values["y_mm"]) * mm,
                  source=str(path))


# --------------------------------------------------------------------------------------------
# Statistics, eq. (8), (16)-(39)
# --------------------------------------------------------------------------------------------

def group_statistics(alpha, values, ddof: int = 0):
    """Per-alpha count, mean and standard deviation (the Sweeper paper, eq. 8 and the "Ave." rows).

    Parameters
    ----------
    alpha : ndarray, shape (N,) [1]
    values : ndarray, shape (N,) [any unit]
    ddof : int
        Divisor ``n - ddof`` of the deviation; eq. (8) divides by ``n`` (``ddof=0``), use 1 for
        the sample standard deviation.

    Returns
    -------
    levels : ndarray, shape (b,)
        The distinct alpha values, increasing.
    counts : ndarray of int, shape (b,)
    means : ndarray, shape (b,) [unit of values]
    stds : ndarray, shape (b,) [unit of values]
    """
    alpha = np.asarray(alpha, dtype=float)
    values = np.asarray(values, dtype=float)
    levels, inverse, counts = np.unique(alpha, return_inverse=True, return_counts=True)
    means = np.bincount(inverse, weights=values) / counts
    dev2 = np.bincount(inverse, weights=(values - means[inverse]) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        stds = np.sqrt(dev2 / (counts - ddof))
    return levels, counts, means, stds


@dataclass(frozen=True)
class TTest:
    """Two-sided t-test of a zero mean (the Sweeper paper, eq. 16-22).

    Attributes
    ----------
    statistic : float
        ``t*`` of eq. (18).
    dof : int
        ``b - 1``.
    critical : float
        ``t_{(1+level)/2, b-1}``, 2.571 for 95% and b = 6.
    p_value : float
        Two-sided.
    reject : bool
        True when ``|t*| > critical``: the mean error is not zero at this level.
    level : float
    sentence : str
    """

    statistic: float
    dof: int
    critical: float
    p_value: float
    reject: bool
    level: float
    sentence: str


def t_test_zero_mean(means, level: float = 0.95, label: str = "") -> TTest:
    """Test H0: mu = 0 on the per-alpha mean errors, the Sweeper paper, eq. (16)-(21).

    ``t* = mean(m) sqrt(b) / s(m)`` with ``s`` the sample deviation (divisor ``b - 1``) of the
    ``b`` per-alpha means ``m`` (eq. 18-19), ``scipy.stats.ttest_1samp``; H0 is kept when
    ``|t*| <= t_{(1+level)/2, b-1}`` (eq. 20-21).

    Parameters
    ----------
    means : ndarray, shape (b,) [any unit]
        Per-alpha mean errors, b >= 2.
    level : float
        Confidence level, 0.95 in the Sweeper paper.
    label : str
        Axis name used in the sentence ("x", "y").

    Returns
    -------
    TTest
    """
    means = np.asarray(means, dtype=float)
    b = means.size
    if b < 2:
        raise CalibrationError(f"t-test needs at least 2 alpha values, got {b}")
    dof = b - 1
    if np.ptp(means) > 0:
        res = scipy.stats.ttest_1samp(means, 0.0)   # two-sided, eq. (18)-(19)
        statistic, p_value = float(res.statistic), float(res.pvalue)
    else:  # identical means: t* is infinite unless they are all zero
        statistic = math.copysign(math.inf, means.mean()) if means.mean() != 0 else 0.0
        p_value = float(2.0 * scipy.stats.t.sf(abs(statistic), dof))
    quantile = 0.5 + level / 2.0
    critical = float(scipy.stats.t.ppf(quantile, dof))
    reject = bool(abs(statistic) > critical)
    sentence = (f"{_axis(label)}t* = {statistic:.4g}; |t*| {'>' if reject else '<='} "
                f"t({quantile:.3g}, {dof}) = {critical:.4g}, so the hypothesis of a zero mean "
                f"error is {'rejected' if reject else 'accepted'} at the {level:.0%} level "
                f"(p = {p_value:.3g}).")
    return TTest(statistic, dof, critical, p_value, reject, level, sentence)


@dataclass(frozen=True)
class LinearModel:
    """Mean error as a line in alpha, ``mean = Q + P alpha`` (the Sweeper paper, eq. 23-31, 36-37).

    Attributes
    ----------
    P : float [unit of the errors per unit alpha]
    Q : float [unit of the errors]
    """

    P: float
    Q: float

    def __call__(self, alpha):
        """Predicted mean error at ``alpha``."""
        return self.Q + self.P * np.asarray(alpha, dtype=float)


def fit_linear_model(levels, means, counts=None) -> LinearModel:
    """Least-squares line through the per-alpha means, the Sweeper paper, eq. (25)-(28).

    ``P = sum (a_i - a_bar)(m_i - m_bar) / sum (a_i - a_bar)^2``, ``Q = m_bar - P a_bar``.
    With ``counts`` the sums are weighted by the number of trials per alpha, which is the
    ordinary least-squares line through all trials; for equal counts it is exactly the Sweeper paper's.

    Parameters
    ----------
    levels : ndarray, shape (b,) [1]
        Distinct alpha values, at least 2.
    means : ndarray, shape (b,)
    counts : ndarray, shape (b,), optional
        Trials per alpha (weights); equal weights if omitted.

    Returns
    -------
    LinearModel
    """
    a = np.asarray(levels, dtype=float)
    m = np.asarray(means, dtype=float)
    w = np.ones_like(a) if counts is None else np.asarray(counts, dtype=float)
    if a.size < 2:
        raise CalibrationError(f"a line needs at least 2 alpha values, got {a.size}")
    a_bar = np.average(a, weights=w)
    m_bar = np.average(m, weights=w)
    P = float(np.sum(w * (a - a_bar) * (m - m_bar)) / np.sum(w * (a - a_bar) ** 2))
    return LinearModel(P=P, Q=float(m_bar - P * a_bar))


@dataclass(frozen=True)
class LackOfFitTest:
    """Lack-of-fit F-test of the linear error model (the Sweeper paper, eq. 32-34, 38).

    Attributes
    ----------
    statistic : float
        ``F*``.
    dof_lack : int
        ``b - 2``.
    dof_error : int
        ``N - b`` (the Sweeper paper's ``b (b - 1)`` = 30).
    critical : float
        ``F_{level, b-2, N-b}``, 2.69 for 95%, 4 and 30.
    p_value : float
    linear_ok : bool
        True when ``F* < critical``: the line is an acceptable model at this level.
    level : float
    sentence : str
    """

    statistic: float
    dof_lack: int
    dof_error: int
    critical: float
    p_value: float
    linear_ok: bool
    level: float
    sentence: str


def lack_of_fit_test(alpha, values, model: LinearModel | None = None, level: float = 0.95,
                     label: str = "") -> LackOfFitTest:
    """Test H0: mu(alpha) = Q + P alpha, the Sweeper paper, eq. (23)-(24), (32)-(33).

    ``F* = [sum_i n_i (m_i - (Q + P a_i))^2 / (b - 2)] / [sum_ij (v_ij - m_i)^2 / (N - b)]``;
    the line is accepted when ``F* < F_{level, b-2, N-b}``. The Sweeper paper writes ``n_i`` as 6 and
    ``N - b`` as ``b (b - 1)``, which is the same for its 6 x 6 tables.

    Parameters
    ----------
    alpha : ndarray, shape (N,) [1]
    values : ndarray, shape (N,) [any unit]
        Individual trial errors.
    model : LinearModel, optional
        Line to test; by default :func:`fit_linear_model` on these data.
    level : float
        Confidence level, 0.95 in the Sweeper paper.
    label : str
        Axis name used in the sentence.

    Returns
    -------
    LackOfFitTest

    Raises
    ------
    CalibrationError
        Fewer than 3 alpha values, or no replicate (no pure-error degrees of freedom).
    """
    levels, counts, means, pop_stds = group_statistics(alpha, values, ddof=0)
    b, n_total = levels.size, int(counts.sum())
    if b < 3:
        raise CalibrationError(f"lack-of-fit test needs at least 3 alpha values, got {b}")
    if n_total - b < 1:
        raise CalibrationError("lack-of-fit test needs repeated trials at some alpha "
                               f"(N = {n_total}, b = {b})")
    if model is None:
        model = fit_linear_model(levels, means, counts)
    pure_error = float(np.sum(counts * pop_stds ** 2))  # sum_ij (v_ij - m_i)^2
    lack = float(np.sum(counts * (means - model(levels)) ** 2))
    dof_lack, dof_error = b - 2, n_total - b
    statistic = (lack / dof_lack) / (pure_error / dof_error) if pure_error > 0 else math.inf
    critical = float(scipy.stats.f.ppf(level, dof_lack, dof_error))
    p_value = float(scipy.stats.f.sf(statistic, dof_lack, dof_error))
    linear_ok = bool(statistic < critical)
    sentence = (f"{_axis(label)}F* = {statistic:.5g}; F* {'<' if linear_ok else '>='} "
                f"F({level:.3g}, {dof_lack}, {dof_error}) = {critical:.4g}, so the linear error "
                f"model mean = Q + P alpha is {'accepted' if linear_ok else 'rejected'} at the "
                f"{level:.0%} level (p = {p_value:.3g}).")
    return LackOfFitTest(statistic, dof_lack, dof_error, critical, p_value, linear_ok, level,
                         sentence)


def _axis(label: str) -> str:
    return f"{label}: " if label else ""


@dataclass(frozen=True)
class AxisAnalysis:
    """All statistics of one error axis.

    Attributes
    ----------
    levels : ndarray, shape (b,) [1]
    counts : ndarray of int, shape (b,)
    means, stds : ndarray, shape (b,) [m]
        Per-alpha mean and deviation (eq. 8, divisor n).
    t_test : TTest
    model : LinearModel
        ``P`` [m per unit alpha], ``Q`` [m].
    lack_of_fit : LackOfFitTest
    """

    levels: np.ndarray
    counts: np.ndarray
    means: np.ndarray
    stds: np.ndarray
    t_test: TTest
    model: LinearModel
    lack_of_fit: LackOfFitTest

    def as_dict(self, scale: float = 1.0) -> dict:
        """Plain numbers for JSON; lengths multiplied by ``scale`` (1e3 for mm)."""
        t, f = self.t_test, self.lack_of_fit
        return {
            "alpha": self.levels.tolist(), "n": self.counts.tolist(),
            "mean": (self.means * scale).tolist(), "std": (self.stds * scale).tolist(),
            "t": t.statistic, "t_crit": t.critical, "t_p": t.p_value, "t_dof": t.dof,
            "zero_mean_rejected": t.reject,
            "P": self.model.P * scale, "Q": self.model.Q * scale,
            "F": f.statistic, "F_crit": f.critical, "F_p": f.p_value,
            "F_dof": [f.dof_lack, f.dof_error], "linear_accepted": f.linear_ok,
            "decisions": [t.sentence, f.sentence],
        }


@dataclass(frozen=True)
class TrialAnalysis:
    """Statistics of both axes of a trial table (see :func:`analyse_trials`)."""

    x: AxisAnalysis
    y: AxisAnalysis
    level: float

    def as_dict(self, scale: float = 1.0) -> dict:
        """``{"x": {...}, "y": {...}}`` of :meth:`AxisAnalysis.as_dict`."""
        return {"x": self.x.as_dict(scale), "y": self.y.as_dict(scale), "level": self.level}


def analyse_trials(trials: Trials, level: float = 0.95) -> TrialAnalysis:
    """Run the Sweeper paper's statistics (eq. 8, 16-34, 36-38) on both axes of a trial table.

    Parameters
    ----------
    trials : Trials
    level : float
        Confidence level of both tests, 0.95 in the Sweeper paper.

    Returns
    -------
    TrialAnalysis
    """
    def one(values, label):
        levels, counts, means, stds = group_statistics(trials.alpha, values)
        model = fit_linear_model(levels, means, counts)
        return AxisAnalysis(levels, counts, means, stds,
                            t_test_zero_mean(means, level, label), model,
                            lack_of_fit_test(trials.alpha, values, model, level, label))

    return TrialAnalysis(one(trials.x, "x"), one(trials.y, "y"), level)
