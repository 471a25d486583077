"""The classic wheeled-base calibration procedures, from the end points of dedicated runs.

* **UMBmark** (J. Borenstein and L. Feng, "Measurement and correction of systematic odometry
  errors in mobile robots", IEEE Trans. Robotics and Automation 12(6), 1996; as restated in
  "Calibration of wheeled mobile robots with differential drive mechanisms: an experimental
  approach", eq. 4-9): CW and CCW squares, the turn error alpha and the leg curvature beta,
  then the wheelbase factor E_b and the diameter ratio E_d.
* **Straight line** ("Calibration of wheeled mobile robots with differential drive mechanisms:
  an experimental approach", eq. 10-14): the deviation angle lambda, the lateral and
  longitudinal corrective factors F_lat and F_lon, the corrected Jacobians (eq. 16-17).
* **Omni** ("Localization of redundant robotic systems with wheeled mobile base: Theory and
  experiment"): forward straight tests on the k12, k13, k23, k123 paths (F_lat eq. 5-7,
  F_lon = L / L') and the 90-degree rotation test with its Jacobian (eq. 8-9).

References: [DDM] "Calibration of wheeled mobile robots with differential drive mechanisms: an
experimental approach"; [LRW] "Localization of redundant robotic systems with wheeled mobile
base: Theory and experiment"; [UMB] Borenstein and Feng 1996 above.

Every procedure names its **findings** (:meth:`UMBmarkResult.findings`,
:meth:`StraightLineResult.findings`) in the vocabulary of the trace diagnosis
(:mod:`manipcal.mobile.diagnose`): E_d is a ``wheel_diameter`` mismatch of one wheel against
the other, E_b a ``wheelbase`` error, F_lat a ``wheel_diameter`` mismatch and F_lon a common
``scale`` of both diameters.

Every procedure returns a small frozen dataclass with its own factors *and* the corrected
physical parameters (wheel diameters, wheelbase or centre distance) as a corrected
:class:`~manipcal.mobile.model.BaseSpec` and as the error vector ``x`` of
:func:`manipcal.mobile.model.param_space`, so that :func:`manipcal.mobile.model.odometry` can
replay any run with the correction.

Inputs
------
A *run* is anything with ``.pose`` (T, 3) ground truth ``x, y [m], theta [rad]`` and ``.ticks``
(T, n) encoder ticks per cycle (row 0: before the start, ignored) in the spec's wheel order --
an OptiOdom :class:`~manipcal.io.optiodom.Run`, a :class:`Segment` cut by
:func:`split_run`, or a plain ``(pose, ticks)`` tuple. The nominal robot is a
:class:`~manipcal.mobile.model.BaseSpec` (``load_spec`` for ``mobile/robots/*.toml``,
``spec_from_session`` for OptiOdom metadata) with ``ticks_per_rad`` set.

Conventions
-----------
* End-point errors are **truth minus odometry**, ``eps = p_true - p_odo`` (Borenstein's
  ``x_abs - x_calc``; OptiOdom's ``XGt - XOdo``), with the odometry started at the true start
  pose, both expressed in the **start frame**: x along the initial heading, y to its left.
  Using the odometric end rather than "the start point" keeps the method right when the
  robot's own controller does not close the square exactly.
* Angles are counter-clockwise positive. In this frame Borenstein's relations hold as printed
  in [DDM] eq. (6)-(7) with alpha the *under*-turn of each 90-degree corner (the robot turns
  ``pi/2 - alpha``; consistent with eq. 8, ``E_b = (pi/2) / (pi/2 - alpha)``) and beta the
  counter-clockwise heading change of each leg caused by unequal wheels.
* A run's direction (CW/CCW) is the sign of its accumulated true heading change, never its
  number.

Known slip in eq. (9) of "Calibration of wheeled mobile robots with differential drive mechanisms:
an experimental approach"
----------------------------------------------------
The differential-drive paper prints ``E_d = (D_R L + l sin(beta/2)) / (D_L L - l sin(beta/2))``, which adds a
length to an area. Borenstein's original is ``E_d = (R + b/2) / (R - b/2)`` with the leg's arc
radius ``R = (L/2) / sin(beta/2)``: the outer and inner wheels roll on radii ``R +- b/2`` while
turning the same angle (the nominal model commands equal wheel angles on a leg), so their
diameter ratio is the ratio of the radii. :func:`umbmark` implements the original, written
without the singularity at beta = 0 as ``(L + b sin(beta/2)) / (L - b sin(beta/2))``; b is the
E_b-corrected wheelbase (as OptiOdom's implementation does; the difference is second order).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import CalibrationError
from ...core.identify import identifiability, levenberg_marquardt
from ..model import BaseSpec, apply, odometry, odometry_matrix, param_space, wheel_angles_from_ticks

__all__ = [
    "Segment", "split_run", "turn_direction", "end_points", "end_errors", "diff_wheels",
    "UMBmarkResult", "umbmark",
    "StraightLineResult", "straight_line", "jacobian_umbmark", "jacobian_straight_line",
    "StraightFactors", "RotationFactors", "OmniResult", "omni_path_class", "omni_calibration",
]


# --------------------------------------------------------------------------- runs and frames

def _pose_ticks(run, where: str = "run"):
    """``(pose (T, 3), ticks (T, n))`` of a run-like object, validated."""
    if isinstance(run, tuple) and len(run) == 2:
        pose, ticks = run
    else:
        try:
            pose, ticks = run.pose, run.ticks
        except AttributeError:
            raise CalibrationError(f"{where}: expected an object with .pose and .ticks or a "
                                   f"(pose, ticks) tuple, got {type(run).__name__}") from None
    pose = np.asarray(pose, dtype=float)
    ticks = np.asarray(ticks, dtype=float)
    if pose.ndim != 2 or pose.shape[1] != 3 or len(pose) < 2:
        raise CalibrationError(f"{where}: expected pose of shape (T >= 2, 3), got {pose.shape}")
    if ticks.ndim != 2 or len(ticks) != len(pose):
        raise CalibrationError(f"{where}: expected ticks of shape ({len(pose)}, n), got {ticks.shape}")
    return pose, ticks


def _check_spec(spec: BaseSpec, runs_ticks, where: str):
    if spec.ticks_per_rad is None:
        raise CalibrationError(f"{where}: the spec {spec.name!r} has no ticks_per_rad")
    for i, ticks in enumerate(runs_ticks, start=1):
        if ticks.shape[1] != spec.n_wheels:
            raise CalibrationError(f"{where}: run {i} has {ticks.shape[1]} tick columns, the spec "
                                   f"{spec.name!r} has {spec.n_wheels} wheels")


def _in_start_frame(start_pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points ``xy`` (..., 2) of the world expressed in the frame of ``start_pose``."""
    c, s = np.cos(start_pose[2]), np.sin(start_pose[2])
    d = np.asarray(xy, dtype=float) - start_pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def _zero_x(spec: BaseSpec) -> np.ndarray:
    return np.zeros(len(param_space(spec)))


def _odo(spec: BaseSpec, x, pose, ticks, with_jac=False, matrix=None):
    dphi = wheel_angles_from_ticks(ticks, spec.ticks_per_rad)
    return odometry(spec, _zero_x(spec) if x is None else x, dphi, pose[0], with_jac=with_jac,
                    matrix=matrix)


def turn_direction(run) -> int:
    """+1 for a counter-clockwise run, -1 for a clockwise one: sign of the true heading change.

    The heading is differenced sample to sample and each step wrapped to (-pi, pi], so it works
    on wrapped or unwrapped theta.
    """
    pose, _ = _pose_ticks(run)
    return 1 if _total_turn(pose) >= 0 else -1


def _total_turn(pose: np.ndarray) -> float:
    d = np.diff(pose[:, 2])
    return float(np.sum(np.arctan2(np.sin(d), np.cos(d))))


def end_points(runs, spec: BaseSpec, x: np.ndarray | None = None):
    """True and odometric end poses of each run, in the run's start frame.

    Parameters
    ----------
    runs : sequence of run-like
    spec : BaseSpec
    x : ndarray, shape (P,), optional
        Error parameters (:func:`~manipcal.mobile.model.param_space`) for the odometry; nominal
        when omitted.

    Returns
    -------
    true_end : ndarray, shape (n_runs, 3) [m, m, rad]
        x, y of the true end in the start frame and the true heading change.
    odo_end : ndarray, shape (n_runs, 3) [m, m, rad]
        The same for the odometry (started at the true start pose).
    """
    true_end, odo_end = [], []
    M = None
    for i, run in enumerate(runs, start=1):
        pose, ticks = _pose_ticks(run, f"run {i}")
        _check_spec(spec, [ticks], f"run {i}")
        if M is None:   # once for every run
            M = odometry_matrix(spec, _zero_x(spec) if x is None else x)
        odo = _odo(spec, x, pose, ticks, matrix=M)
        turn = _total_turn(pose)
        true_end.append([*_in_start_frame(pose[0], pose[-1, :2]), turn])
        odo_end.append([*_in_start_frame(pose[0], odo[-1, :2]), odo[-1, 2] - odo[0, 2]])
    return np.asarray(true_end).reshape(-1, 3), np.asarray(odo_end).reshape(-1, 3)


def end_errors(runs, spec: BaseSpec, x: np.ndarray | None = None) -> np.ndarray:
    """End-point errors truth minus odometry in the start frame, shape (n_runs, 3) [m, m, rad]."""
    t, o = end_points(runs, spec, x)
    return t - o


# --------------------------------------------------------------------------- segmentation

@dataclass(frozen=True)
class Segment:
    """A piece of a run: a straight leg or an on-the-spot rotation.

    Attributes
    ----------
    pose : ndarray, shape (T, 3)
        Ground truth from the sample before the first moving one to the last one.
    ticks : ndarray, shape (T, n)
        Ticks per cycle, row 0 set to zero (it belongs to the previous motion).
    kind : str
        ``"straight"`` or ``"rotation"``.
    start, stop : int
        Sample indices in the parent run (``pose = run.pose[start:stop]``).
    """

    pose: np.ndarray
    ticks: np.ndarray
    kind: str
    start: int
    stop: int


def split_run(run, spec: BaseSpec, *, min_length_m: float = 0.2,
              min_angle_rad: float = np.pi / 4, straight_ratio: float = 0.2,
              rotation_ratio: float = 0.5, still_m: float = 2e-4, window: int = 5) -> list[Segment]:
    """Cut a run into straight legs and on-the-spot rotations (from the nominal odometry).

    The nominal body displacements, summed over a centred window of ``window`` samples (one
    tick of quantisation on a 20 Hz cycle swings a single sample's heading by as much as its
    translation; the window averages that out), give a translation ``s = |(dx, dy)|`` and a
    rotation arc ``a = |dtheta| L0`` (L0 the spec's wheelbase / centre distance). A sample is
    *straight* when ``a <= straight_ratio s``, a *rotation* when ``s <= rotation_ratio a``,
    still when its own ``s + a < still_m`` [m], mixed otherwise. The rotation bound is looser
    because real turns drift: the OptiOdom omni robot translates at up to ~30 % of its turning
    arc, and a bound of 0.2 keeps only 56-63 of its 90 degrees (0.5: ~82). Consecutive samples
    of one kind form a segment; straight legs shorter than ``min_length_m`` and rotations smaller than
    ``min_angle_rad`` (both by nominal odometry) are dropped. Still samples never split a
    segment but are trimmed from its ends.

    Returns
    -------
    list of Segment, in time order
    """
    pose, ticks = _pose_ticks(run)
    _check_spec(spec, [ticks], "split_run")
    dphi = wheel_angles_from_ticks(ticks, spec.ticks_per_rad)
    delta = dphi @ odometry_matrix(spec, _zero_x(spec)).T
    delta[0] = 0.0
    s = np.hypot(delta[:, 0], delta[:, 1])
    kernel = np.ones(max(int(window), 1))
    sm = np.stack([np.convolve(delta[:, j], kernel, mode="same") for j in range(3)], axis=1)
    s_w = np.hypot(sm[:, 0], sm[:, 1])
    a_w = np.abs(sm[:, 2]) * spec.wheelbase
    label = np.full(len(pose), "", dtype=object)
    label[a_w <= straight_ratio * s_w] = "straight"
    label[s_w <= rotation_ratio * a_w] = "rotation"
    label[s + np.abs(delta[:, 2]) * spec.wheelbase < still_m] = "still"
    label[0] = "still"
    segments, cur, first, last = [], None, None, None

    def close():
        if cur is None:
            return
        ext = (np.sum(s[first:last + 1]) if cur == "straight"
               else abs(np.sum(delta[first:last + 1, 2])))
        if ext >= (min_length_m if cur == "straight" else min_angle_rad):
            tk = ticks[first - 1:last + 1].copy()
            tk[0] = 0.0
            segments.append(Segment(pose[first - 1:last + 1].copy(), tk, cur, first - 1, last + 1))

    for k, lab in enumerate(label):
        if lab == "still":
            continue
        if lab != cur:
            close()
            cur, first = (lab, k) if lab else (None, None)
        if cur is not None:
            last = k
    close()
    return segments


# --------------------------------------------------------------------------- differential drive

def diff_wheels(spec: BaseSpec, where: str) -> tuple[int, int, float]:
    """Indices (right, left) of a differential drive's wheels and its wheelbase.

    Parameters
    ----------
    spec : BaseSpec
        The base; it must have two fixed wheels.
    where : str
        What needs the differential drive, named in the error.

    Returns
    -------
    right, left : int
        Indices into ``spec.wheels`` of the right wheel (lower y) and of the left one.
    wheelbase : float [m]
        ``spec.wheelbase``.

    Raises
    ------
    CalibrationError
        When ``spec`` is not a differential drive.
    """
    if spec.n_wheels != 2 or any(w.kind != "fixed" for w in spec.wheels):
        raise CalibrationError(f"{where}: needs a differential drive (two fixed wheels), got "
                               f"{spec.n_wheels} wheels of kinds {[w.kind for w in spec.wheels]}")
    y = spec.positions[:, 1]
    right, left = (0, 1) if y[0] < y[1] else (1, 0)
    return right, left, spec.wheelbase


def _corrected(spec: BaseSpec, diameters: np.ndarray, wheelbase: float):
    """Error vector x (P,) and corrected spec for new diameters (n,) and wheelbase."""
    n = spec.n_wheels
    x = _zero_x(spec)
    x[:n] = np.asarray(diameters, dtype=float) - spec.diameters
    x[n] = wheelbase - spec.wheelbase
    return x, apply(spec, x)


def _spec_order(spec: BaseSpec, d_right: float, d_left: float, where: str) -> np.ndarray:
    """Right and left diameters of a differential drive in the spec's wheel order, shape (2,)."""
    right, left, _ = diff_wheels(spec, where)
    D = np.empty(2)
    D[right], D[left] = d_right, d_left
    return D


def _mismatch_finding(spec: BaseSpec, diameters: np.ndarray, evidence: dict) -> dict:
    """A ``wheel_diameter`` finding from corrected diameters of a differential drive.

    The mismatch keeps the nominal mean diameter: the named ``wheel`` (1-based, spec order) is
    the one that comes out smaller, ``value`` its diameter minus the other's [m] (what the trace
    diagnosis reports when it holds the other wheel at nominal), ``x`` the error vector of the
    mismatch alone (nominal mean kept).
    """
    D = np.asarray(diameters, dtype=float)
    D0 = spec.diameters
    Dm = D * D0.mean() / D.mean()
    small = int(np.argmin(Dm))
    x = _zero_x(spec)
    x[:2] = Dm - D0
    return {"effect": "wheel_diameter", "wheel": small + 1, "value": float(Dm[small] - Dm[1 - small]),
            "unit": "m", "x": x, "evidence": {**evidence, "ratio_to_other": float(Dm[small] / Dm[1 - small])}}


@dataclass(frozen=True)
class UMBmarkResult:
    """UMBmark ([DDM] eq. 4-9) factors and corrected parameters.

    Attributes
    ----------
    alpha_rad, beta_rad : float
        Mean of the estimates from x and from y (eq. 6-7), in radians (the paper prints degrees).
    alpha_from_x_rad, alpha_from_y_rad, beta_from_x_rad, beta_from_y_rad : float
        The two sides of eq. (6) and (7); they agree when the model (wheelbase and diameter
        ratio only) explains the data.
    alpha_disagreement_rad, beta_disagreement_rad : float
        ``from_x - from_y``.
    E_b : float
        Eq. (8), actual / nominal wheelbase.
    E_d : float
        Borenstein's D_R / D_L (see the module note on eq. 9).
    R_m : float
        Arc radius of a leg, ``(L/2) / sin(beta/2)`` (inf when beta = 0).
    cw_mean_error_m, ccw_mean_error_m : ndarray, shape (2,)
        Eq. (4)-(5): mean (dx, dy) end errors of the CW and CCW runs [m].
    errors_m : ndarray, shape (n_runs, 2)
        Per-run end errors (truth - odometry, start frame) [m].
    directions : ndarray of int, shape (n_runs,)
        +1 CCW, -1 CW.
    d_right_m, d_left_m, wheelbase_m : float
        Corrected parameters (mean diameter kept, as Borenstein prescribes).
    x : ndarray, shape (P,)
        The correction as base error parameters.
    spec : BaseSpec
        The corrected spec.
    """

    alpha_rad: float
    beta_rad: float
    alpha_from_x_rad: float
    alpha_from_y_rad: float
    beta_from_x_rad: float
    beta_from_y_rad: float
    E_b: float
    E_d: float
    R_m: float
    cw_mean_error_m: np.ndarray
    ccw_mean_error_m: np.ndarray
    errors_m: np.ndarray
    directions: np.ndarray
    d_right_m: float
    d_left_m: float
    wheelbase_m: float
    x: np.ndarray = field(repr=False)
    spec: BaseSpec = field(repr=False)

    @property
    def alpha_disagreement_rad(self) -> float:
        return self.alpha_from_x_rad - self.alpha_from_y_rad

    @property
    def beta_disagreement_rad(self) -> float:
        return self.beta_from_x_rad - self.beta_from_y_rad

    def findings(self, nominal: BaseSpec) -> list[dict]:
        """E_b as a ``wheelbase`` finding, then E_d as a ``wheel_diameter`` mismatch.

        Parameters
        ----------
        nominal : BaseSpec
            The spec the procedure ran on.

        Returns
        -------
        list of dict
            ``{"effect", "wheel", "value", "unit", "x", "evidence"}``: ``value`` the actual
            minus nominal wheelbase [m] (E_b, [UMB] eq. 8 / [DDM] eq. 8) and the smaller wheel's
            diameter minus the other's [m] (E_d, Borenstein's form); ``x`` (P,) the error vector
            of that correction alone (the two add up to :attr:`x`).
        """
        xb = _zero_x(nominal)
        xb[nominal.n_wheels] = self.x[nominal.n_wheels]
        D = _spec_order(nominal, self.d_right_m, self.d_left_m, "umbmark findings")
        return [{"effect": "wheelbase", "wheel": None, "value": float(self.wheelbase_m - nominal.wheelbase),
                 "unit": "m", "x": xb, "evidence": {"E_b": self.E_b, "alpha_rad": self.alpha_rad}},
                _mismatch_finding(nominal, D, {"E_d": self.E_d, "beta_rad": self.beta_rad})]


def umbmark(runs, spec: BaseSpec, side_m: float, *, min_turn_rad: float = 1.5 * np.pi) -> UMBmarkResult:
    """UMBmark: CW and CCW square runs -> alpha, beta, E_b, E_d, corrected diameters and wheelbase.

    Implements [DDM] eq. (4)-(5) (mean end errors per direction), (6)-(7) (alpha and beta
    from x and from y), (8) (``E_b = (pi/2) / (pi/2 - alpha)``) and Borenstein's
    ``E_d = (R + b/2) / (R - b/2)``, ``R = (L/2) / sin(beta/2)`` in place of the misprinted
    eq. (9). Corrected values: ``b = E_b b0``; ``D_R = 2 D_a / (1 + 1/E_d)``,
    ``D_L = 2 D_a / (1 + E_d)`` with the nominal mean diameter ``D_a`` kept ([DDM] Sec. 3,
    eq. A3).

    Parameters
    ----------
    runs : sequence of run-like
        Square runs, each starting along its first leg; CW and CCW mixed in any order (the
        direction is read from the true heading change).
    spec : BaseSpec
        Nominal differential drive.
    side_m : float [m]
        Side L of the square.
    min_turn_rad : float [rad]
        A run whose true heading changes by less than this is rejected (not a square).

    Returns
    -------
    UMBmarkResult

    Raises
    ------
    CalibrationError
        Not a differential drive, a run that is not a closed square, or no run in one of the
        two directions.
    """
    right, left, b0 = diff_wheels(spec, "umbmark")
    if not side_m > 0:
        raise CalibrationError(f"umbmark: side_m must be positive, got {side_m}")
    runs = list(runs)
    true_end, odo_end = end_points(runs, spec)
    for i, turn in enumerate(true_end[:, 2], start=1):
        if abs(turn) < min_turn_rad:
            raise CalibrationError(f"umbmark: run {i} turns by {np.degrees(turn):.1f} deg in total; "
                                   f"a UMBmark square turns by +-360 deg")
    err = (true_end - odo_end)[:, :2]
    directions = np.where(true_end[:, 2] >= 0, 1, -1)
    if not (directions < 0).any() or not (directions > 0).any():
        raise CalibrationError(f"umbmark: needs both CW and CCW runs, got {int((directions < 0).sum())} "
                               f"CW and {int((directions > 0).sum())} CCW")
    cw = err[directions < 0].mean(axis=0)        # eq. (4)-(5)
    ccw = err[directions > 0].mean(axis=0)
    L = float(side_m)
    a_x = (cw[0] + ccw[0]) / (-4 * L)            # eq. (6), radians
    a_y = (cw[1] - ccw[1]) / (-4 * L)
    b_x = (cw[0] - ccw[0]) / (-4 * L)            # eq. (7)
    b_y = (cw[1] + ccw[1]) / (-4 * L)
    alpha, beta = 0.5 * (a_x + a_y), 0.5 * (b_x + b_y)
    E_b = (np.pi / 2) / (np.pi / 2 - alpha)      # eq. (8)
    b = E_b * b0
    sb = np.sin(beta / 2)
    R = np.inf if sb == 0 else (L / 2) / sb
    E_d = (L + b * sb) / (L - b * sb)            # Borenstein: (R + b/2) / (R - b/2)
    D0 = spec.diameters
    D_a = 0.5 * (D0[right] + D0[left])
    D = np.empty(2)
    D[right] = 2 * D_a / (1 + 1 / E_d)
    D[left] = 2 * D_a / (1 + E_d)
    x, corrected = _corrected(spec, D, b)
    return UMBmarkResult(float(alpha), float(beta), float(a_x), float(a_y), float(b_x), float(b_y),
                         float(E_b), float(E_d), float(R), cw, ccw, err, directions,
                         float(D[right]), float(D[left]), float(b), x, corrected)


@dataclass(frozen=True)
class StraightLineResult:
    """Straight-line method ([DDM] eq. 10-14) factors and corrected parameters.

    Attributes
    ----------
    lambda_rad : float
        Eq. (13): mean deviation angle of the true end from the odometric (desired) line,
        counter-clockwise positive.
    F_lat : float
        Eq. (12) with lambda counter-clockwise positive: the factor on the left wheel's rate in
        eq. (17)/(A5); to first order the effective diameter ratio D_R / D_L.
    F_lon : float
        Eq. (14), odometric over true travelled distance.
    mean_error_m : ndarray, shape (2,)
        Mean (dx, dy): longitudinal shortfall ``L - x_true`` and lateral error ``y_true - y_odo``
        measured along and across the odometric line, as in [DDM] Fig. 4 [m].
    length_m : float
        Mean odometric length L of the runs [m].
    ratio : float
        Exact D_R / D_L of the corrected parameters.
    d_right_m, d_left_m, wheelbase_m : float
        Corrected diameters; the wheelbase is the nominal one (a straight line does not turn,
        so it carries no information on it).
    x : ndarray, shape (P,)
    spec : BaseSpec
    """

    lambda_rad: float
    F_lat: float
    F_lon: float
    mean_error_m: np.ndarray
    length_m: float
    ratio: float
    d_right_m: float
    d_left_m: float
    wheelbase_m: float
    x: np.ndarray = field(repr=False)
    spec: BaseSpec = field(repr=False)

    def findings(self, nominal: BaseSpec) -> list[dict]:
        """F_lat as a ``wheel_diameter`` mismatch, then F_lon as a common ``scale``.

        The corrected diameters are split into their mismatch with the nominal mean diameter
        kept (the lateral factor, eq. 12) and the common change of the mean (the longitudinal
        factor, eq. 14). The wheelbase is not a finding: a straight line does not turn.

        Parameters
        ----------
        nominal : BaseSpec
            The spec the procedure ran on.

        Returns
        -------
        list of dict
            As :meth:`UMBmarkResult.findings`; the ``scale`` value is the relative change of the
            mean diameter [1].
        """
        D = _spec_order(nominal, self.d_right_m, self.d_left_m, "straight_line findings")
        mis = _mismatch_finding(nominal, D, {"F_lat": self.F_lat, "lambda_rad": self.lambda_rad})
        xs = self.x - mis["x"]
        return [mis, {"effect": "scale", "wheel": None,
                      "value": float(D.mean() / nominal.diameters.mean() - 1.0), "unit": "1",
                      "x": xs, "evidence": {"F_lon": self.F_lon}}]


def _straight_geometry(runs, spec: BaseSpec, where: str, max_turn_rad: float):
    """Per run: odometric length, lambda (eq. 13), dx, dy (Fig. 4), true chord and its angle,
    total wheel angles. Arrays of shape (n,), wheel angles (n, n_wheels)."""
    runs = list(runs)
    if not runs:
        raise CalibrationError(f"{where}: no runs")
    true_end, odo_end = end_points(runs, spec)
    for i, (t, o) in enumerate(zip(true_end, odo_end), start=1):
        if abs(o[2]) > max_turn_rad:
            raise CalibrationError(f"{where}: run {i} turns by {np.degrees(o[2]):.1f} deg by odometry; "
                                   f"a straight-line test should not turn")
    L = np.hypot(odo_end[:, 0], odo_end[:, 1])
    if np.any(L <= 0):
        raise CalibrationError(f"{where}: run {int(np.argmin(L)) + 1} does not move")
    phi_o = np.arctan2(odo_end[:, 1], odo_end[:, 0])
    lam_abs = np.arctan2(true_end[:, 1], true_end[:, 0])
    lam = np.arctan2(np.sin(lam_abs - phi_o), np.cos(lam_abs - phi_o))     # eq. (13)
    chord = np.hypot(true_end[:, 0], true_end[:, 1])
    dx = L - chord * np.cos(lam)
    dy = chord * np.sin(lam)
    theta = np.array([wheel_angles_from_ticks(_pose_ticks(r)[1][1:], spec.ticks_per_rad).sum(axis=0)
                      for r in runs])
    return L, lam, dx, dy, chord, lam_abs, theta


def straight_line(runs, spec: BaseSpec, *, max_turn_rad: float = 0.2,
                  deviation: str = "chord") -> StraightLineResult:
    """The straight-line method of [DDM]: lambda, F_lat, F_lon and corrected diameters.

    Factors as the differential-drive paper defines them: eq. (13) lambda (mean over runs), eq. (12)
    ``F_lat = D_L/D_R + 4 l lambda / (D_R theta_L)`` and eq. (14)
    ``F_lon = L / sqrt((L - dx)^2 + dy^2)`` from the mean errors.

    Corrected diameters, exactly and without the first-order step of eq. (12): on a run of
    constant wheel-rate ratio the path is an arc whose chord leaves at half the heading change,
    so eq. (10) reads ``D_R theta_R - D_L theta_L = 4 l lambda_true`` and the arc length
    ``s = chord lambda / sin(lambda)`` gives ``D_R theta_R + D_L theta_L = 4 s``. Both
    equations over all runs are solved by least squares for (D_R, D_L); the wheelbase stays
    nominal.

    Parameters
    ----------
    runs : sequence of run-like
        Straight runs (whole runs or :class:`Segment` legs).
    spec : BaseSpec
        Nominal differential drive.
    max_turn_rad : float [rad]
        Runs whose odometric heading changes by more are rejected.
    deviation : {"chord", "heading"}
        Where the true lambda of the diameter equations comes from. ``"chord"`` (the paper's):
        the direction of the true end point, half the heading change on an arc. ``"heading"``:
        half the measured true heading change, which holds for any wheel-rate profile (a
        robot steering on its odometry does not drive arcs) and is blind to a yaw offset
        between the motion-capture body frame and the robot's forward axis, which biases the
        chord angle of every run alike. The reported eq. (12)-(14) factors always use the
        end point, as the paper does.

    Returns
    -------
    StraightLineResult
    """
    right, left, l = diff_wheels(spec, "straight_line")
    if deviation not in ("chord", "heading"):
        raise CalibrationError(f"straight_line: deviation must be 'chord' or 'heading', got {deviation!r}")
    runs = list(runs)
    L, lam, dx, dy, chord, lam_abs, theta = _straight_geometry(runs, spec, "straight_line",
                                                               max_turn_rad)
    if deviation == "heading":
        lam_abs = 0.5 * end_points(runs, spec)[0][:, 2]
    D0 = spec.diameters
    th_R, th_L = theta[:, right], theta[:, left]
    lam_m, dx_m, dy_m, L_m = lam.mean(), dx.mean(), dy.mean(), L.mean()
    F_lat = D0[left] / D0[right] + 4 * l * lam_m / (D0[right] * th_L.mean())       # eq. (12)
    F_lon = L_m / np.hypot(L_m - dx_m, dy_m)                                        # eq. (14)
    arc = chord * np.where(np.abs(lam_abs) > 1e-12, lam_abs / np.sin(np.where(lam_abs == 0, 1, lam_abs)), 1.0)
    A = np.vstack([np.column_stack([th_R, -th_L]), np.column_stack([th_R, th_L])])
    rhs = np.concatenate([4 * l * lam_abs, 4 * arc])
    DR, DL = np.linalg.lstsq(A, rhs, rcond=None)[0]
    D = np.empty(2)
    D[right], D[left] = DR, DL
    x, corrected = _corrected(spec, D, l)
    return StraightLineResult(float(lam_m), float(F_lat), float(F_lon), np.array([dx_m, dy_m]),
                              float(L_m), float(DR / DL), float(DR), float(DL), float(l), x, corrected)


def jacobian_umbmark(E_d: float, E_b: float, d_mean_m: float, wheelbase_m: float,
                     theta_rad: float) -> np.ndarray:
    """The differential-drive paper, eq. (16) (= A4): (x_dot, y_dot, theta_dot) -> (theta_L_dot, theta_R_dot).

    Parameters
    ----------
    E_d, E_b : float
        UMBmark factors.
    d_mean_m : float [m]
        Mean wheel diameter D_a (kept by the correction).
    wheelbase_m : float [m]
        Nominal wheelbase l.
    theta_rad : float [rad]
        Heading.

    Returns
    -------
    ndarray, shape (2, 3)
        Rows (left, right) wheel rates [rad/s] per (m/s, m/s, rad/s).
    """
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    k = (E_d + 1) / d_mean_m
    bl = E_b * wheelbase_m
    return np.array([[k * c, k * s, -k * bl / 2],
                     [k / E_d * c, k / E_d * s, k / E_d * bl / 2]])


def jacobian_straight_line(F_lat: float, F_lon: float, d_left_m: float, d_right_m: float,
                           wheelbase_m: float, theta_rad: float) -> np.ndarray:
    """The differential-drive paper, eq. (17) (= A7): the nominal eq. (15) with F_lon on both rows,
    F_lat on the left.

    Returns
    -------
    ndarray, shape (2, 3)
        Rows (left, right) wheel rates [rad/s] per (m/s, m/s, rad/s).
    """
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    kl = F_lon * F_lat / d_left_m
    kr = F_lon / d_right_m
    return np.array([[2 * kl * c, 2 * kl * s, -kl * wheelbase_m],
                     [2 * kr * c, 2 * kr * s, kr * wheelbase_m]])


# --------------------------------------------------------------------------- omni ([LRW])

def omni_path_class(run, spec: BaseSpec, *, driven_fraction: float = 0.25) -> str:
    """"Localization of redundant robotic systems with wheeled mobile base: Theory and experiment"
    path class of a run: ``"k"`` + the 1-based driven wheels (``"k12"``, ``"k123"``).

    A wheel is driven when its total rolled distance (nominal) exceeds ``driven_fraction`` of
    the largest one; the others are idle ([LRW] Table 2: "caster").
    """
    _, ticks = _pose_ticks(run)
    _check_spec(spec, [ticks], "omni_path_class")
    rolled = np.abs(wheel_angles_from_ticks(ticks[1:], spec.ticks_per_rad).sum(axis=0)) * spec.diameters / 2
    driven = np.flatnonzero(rolled > driven_fraction * rolled.max())
    return "k" + "".join(str(i + 1) for i in driven)


@dataclass(frozen=True)
class StraightFactors:
    """The omni-base paper forward straight test of one path class.

    Attributes
    ----------
    path : str
        ``"k12"``, ``"k13"``, ``"k23"``, ``"k123"``...
    n_runs : int
    lambda_rad : float
        Mean deviation of the true end from the odometric line (CCW positive), [LRW] Fig. 4.
    F_lat : float
        Eq. (7), ``1 + 2 l lambda / (r theta)`` with theta the slower driven wheel's rotation
        (eq. 4) -- the omni-base paper's differential-drive analogy, reported as that paper defines it.
    F_lon : float
        ``L / L'``, odometric over true length.
    length_m : float
        Mean odometric length L [m].
    """

    path: str
    n_runs: int
    lambda_rad: float
    F_lat: float
    F_lon: float
    length_m: float


@dataclass(frozen=True)
class RotationFactors:
    """The omni-base paper 90-degree rotation test.

    Attributes
    ----------
    n_runs : int
    mean_turn_rad : float
        Mean true heading change.
    x_c_m, y_c_m, theta_c_rad : float
        Mean end error (truth - odometry) of the centre in the start frame and of the heading,
        [LRW] Fig. 7.
    wheel_correction_rad : ndarray, shape (n_wheels,)
        Eq. (9): the wheel rotations that undo (x_c, y_c, theta_c), from the nominal rolling
        constraints (eq. 8) at the end heading.
    """

    n_runs: int
    mean_turn_rad: float
    x_c_m: float
    y_c_m: float
    theta_c_rad: float
    wheel_correction_rad: np.ndarray


@dataclass(frozen=True)
class OmniResult:
    """The omni-base paper procedure: per-path factors, rotation test and corrected physical parameters.

    Attributes
    ----------
    straight : dict of str to StraightFactors
        One entry per path class found in the straight runs.
    rotation : RotationFactors or None
    diameters_m : ndarray, shape (n_wheels,)
        Corrected diameters (nominal for the wheels the straight runs do not determine).
    diameters_std_m : ndarray, shape (n_wheels,)
        Their standard errors from the fit (0 where not estimated).
    centre_distance_m : float
        Corrected centre distance (nominal without rotation runs).
    undetermined : list of str
        Base parameters the data could not determine (kept nominal).
    x : ndarray, shape (P,)
    spec : BaseSpec
    """

    straight: dict
    rotation: RotationFactors | None
    diameters_m: np.ndarray
    diameters_std_m: np.ndarray
    centre_distance_m: float
    undetermined: list
    x: np.ndarray = field(repr=False)
    spec: BaseSpec = field(repr=False)


def _end_residual(runs_pt, spec: BaseSpec, columns: np.ndarray, rows: slice):
    """Residual and Jacobian makers for ``truth - odometry(x)`` end points in the start frame.

    ``columns`` are the indices of the free parameters in the full vector, ``rows`` which of
    (x, y, theta) enter the residual.
    """
    P = len(param_space(spec))

    def full(p):
        x = np.zeros(P)
        x[columns] = p
        return x

    def evaluate(p):
        res, jac = [], []
        matrix = odometry_matrix(spec, full(p), with_jac=True)   # once for every run
        for pose, ticks in runs_pt:
            odo, dodo = _odo(spec, full(p), pose, ticks, with_jac=True, matrix=matrix)
            c, s = np.cos(pose[0, 2]), np.sin(pose[0, 2])
            Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
            d = pose[-1] - odo[-1]
            d[2] = np.arctan2(np.sin(d[2]), np.cos(d[2]))
            res.append((Rt @ d)[rows])
            jac.append(-(Rt @ dodo[-1])[rows][:, columns])
        return np.concatenate(res), np.vstack(jac)

    return (lambda p: evaluate(p)[0]), (lambda p: evaluate(p)[1])


#: Relative end-point sensitivity below which a wheel diameter counts as not determined by the
#: straight runs. An idle wheel of a k_ij path still turns a little (a tick of jitter, or its
#: speed controller holding zero), so its Jacobian column is small but not zero, and the
#: pivoted QR of identify.identifiability, which scales columns to unit norm, would keep it and
#: fit noise; 1e-3 keeps only diameters whose column norm is within a factor 1000 of the largest.
OMNI_RANK_TOL = 1e-3


def omni_calibration(straight_runs, spec: BaseSpec, rotation_runs=(), *,
                     max_turn_rad: float = 0.2, rank_tol: float = OMNI_RANK_TOL,
                     max_iter: int = 20) -> OmniResult:
    """The omni-base paper calibration of an omnidirectional base from straight and rotation tests.

    1. **Forward straight tests** (Sec. V-B): each run is classed by its driven wheels
       (:func:`omni_path_class`) and each class gets the omni-base paper's lambda, F_lat (eq. 5-7) and
       F_lon = L / L'. The corrected diameters are then fitted to the same end points
       (truth - odometry, x and y in the start frame) by Levenberg-Marquardt on the rolling-
       constraint odometry (:func:`manipcal.mobile.model.odometry`, [LRW] eq. 8); a k_ij path
       alone fixes D_i and D_j (ratio through lambda, scale through F_lon) but says nothing on
       the idle wheel, so diameters the data do not determine (pivoted QR,
       :func:`manipcal.core.identify.identifiability`) stay nominal and are listed.
    2. **90-degree rotation test** (Sec. V-C): the mean end error (x_c, y_c, theta_c), the
       eq. (9) wheel corrections, and the centre distance fitted to the true heading changes
       with the corrected diameters.

    Parameters
    ----------
    straight_runs : sequence of run-like
    spec : BaseSpec
        Nominal omnidirectional base.
    rotation_runs : sequence of run-like, optional
        On-the-spot rotations (any angle; the omni-base paper uses 90 degrees).
    max_turn_rad : float [rad]
        Straight runs whose odometric heading changes by more are rejected.
    rank_tol : float
        See :data:`OMNI_RANK_TOL`.
    max_iter : int
        Rounds of the straight / rotation alternation.

    Returns
    -------
    OmniResult
    """
    if not all(w.kind == "omni" for w in spec.wheels):
        raise CalibrationError(f"omni_calibration: needs omni wheels, the spec {spec.name!r} has "
                               f"{[w.kind for w in spec.wheels]}")
    straight_runs = list(straight_runs)
    rotation_runs = list(rotation_runs)
    factors = _straight_factors(straight_runs, spec, max_turn_rad)
    runs_pt = [_pose_ticks(r) for r in straight_runs]
    rot_pt = [_pose_ticks(r) for r in rotation_runs]
    kept, undetermined = _determined_diameters(runs_pt, spec, rank_tol)
    x, std = _alternate_diameters_and_centre(runs_pt, rot_pt, spec, kept, max_iter)
    rotation = _rotation_factors(rotation_runs, spec) if rotation_runs else None
    corrected = apply(spec, x)
    return OmniResult(factors, rotation, corrected.diameters, std, float(corrected.wheelbase),
                      undetermined, x, corrected)


def _straight_factors(straight_runs: list, spec: BaseSpec, max_turn_rad: float) -> dict:
    """The forward straight test's factors per path class (the omni-base paper, Sec. V-B, eq. 5-7).

    Parameters
    ----------
    straight_runs : list of run-like
    spec : BaseSpec
        Nominal omnidirectional base.
    max_turn_rad : float [rad]
        Straight runs whose odometric heading changes by more are rejected.

    Returns
    -------
    dict of str to StraightFactors
        Path classes by number of driven wheels, then name.
    """
    L, lam, _, _, chord, _, theta = _straight_geometry(straight_runs, spec, "omni_calibration",
                                                       max_turn_rad)
    classes = [omni_path_class(r, spec) for r in straight_runs]
    factors = {}
    r_nom = spec.diameters / 2
    for path in sorted(set(classes), key=lambda k: (len(k), k)):
        idx = np.array([c == path for c in classes])
        driven = [int(ch) - 1 for ch in path[1:]]
        slow = np.argmin(np.abs(theta[idx][:, driven]).mean(axis=0))
        w = driven[slow]
        th_slow = np.abs(theta[idx][:, w]).mean()
        lam_m = lam[idx].mean()
        factors[path] = StraightFactors(path, int(idx.sum()), float(lam_m),
                                        float(1 + 2 * spec.wheelbase * lam_m / (r_nom[w] * th_slow)),
                                        float(L[idx].mean() / chord[idx].mean()), float(L[idx].mean()))
    return factors


def _determined_diameters(runs_pt: list, spec: BaseSpec, rank_tol: float) -> tuple[np.ndarray, list]:
    """Which wheel diameters the straight runs determine.

    Weakly excited columns (an idle wheel) are dropped by their size (:data:`OMNI_RANK_TOL`), then
    collinear ones by the pivoted QR (which compares unit-norm columns).

    Parameters
    ----------
    runs_pt : list of (ndarray, ndarray)
        Poses and ticks of each straight run (:func:`_pose_ticks`).
    spec : BaseSpec
    rank_tol : float

    Returns
    -------
    kept : ndarray of int
        Indices of the determined diameters.
    undetermined : list of str
        Names of the others (kept nominal).
    """
    n = spec.n_wheels
    space = param_space(spec)
    cols = np.arange(n)
    J0 = _end_residual(runs_pt, spec, cols, slice(0, 2))[1](np.zeros(n))
    norms = np.linalg.norm(J0, axis=0)
    strong = np.flatnonzero(norms >= rank_tol * norms.max())
    ident = identifiability(J0[:, strong], space.subset(np.isin(np.arange(len(space)), strong)))
    kept = strong[np.sort(ident.kept)]
    return kept, [space.params[i].name for i in range(n) if i not in kept]


def _alternate_diameters_and_centre(runs_pt: list, rot_pt: list, spec: BaseSpec, kept: np.ndarray,
                                    max_iter: int) -> tuple[np.ndarray, np.ndarray]:
    """Fit the determined diameters to the straight runs and the centre distance to the rotation runs.

    Straight runs fix the diameters at the current centre distance, rotation runs the centre
    distance at the current diameters; a diameter difference also turns the base (at a rate set
    by the centre distance), so the two alternate until neither moves (at most ``max_iter`` rounds).

    Parameters
    ----------
    runs_pt, rot_pt : list of (ndarray, ndarray)
        Poses and ticks of the straight and of the rotation runs.
    spec : BaseSpec
    kept : ndarray of int
        The diameters fitted (:func:`_determined_diameters`).
    max_iter : int

    Returns
    -------
    x : ndarray, shape (P,)
        The base parameters (diameter changes [m], then the centre distance's [m]).
    std : ndarray, shape (n_wheels,) [m]
        Standard errors of the diameters (0 where not fitted).
    """
    n = spec.n_wheels
    x = _zero_x(spec)
    std = np.zeros(n)
    for _ in range(max_iter):
        previous = x.copy()
        if len(kept):
            x_L = _zero_x(spec)
            x_L[n] = x[n]
            res_k, jac_k = _end_residual(runs_pt, apply(spec, x_L), kept, slice(0, 2))
            fit = levenberg_marquardt(res_k, jac_k, x[kept])
            x[kept] = fit.x
            std[kept] = fit.std
        if not rot_pt:
            break
        x_D = _zero_x(spec)
        x_D[:n] = x[:n]
        res_r, jac_r = _end_residual(rot_pt, apply(spec, x_D), np.array([n]), slice(2, 3))
        x[n] = levenberg_marquardt(res_r, jac_r, x[n:n + 1]).x[0]
        if np.max(np.abs(x - previous)) < 1e-12:
            break
    return x, std


def _rotation_factors(rotation_runs: list, spec: BaseSpec) -> RotationFactors:
    """The rotation test's own factors (the omni-base paper, Sec. V-C).

    The end errors of the uncorrected robot ([LRW] Fig. 7) and the eq. (9) wheel rotations [rad]
    that move the base by -(x_c, y_c, theta_c), expressed in the body frame at the mean end
    heading, through the nominal rolling rows of eq. (8).

    Parameters
    ----------
    rotation_runs : list of run-like
        At least one on-the-spot rotation.
    spec : BaseSpec
        The nominal base.
    """
    true_end, odo_end = end_points(rotation_runs, spec)
    xc, yc, thc = (true_end - odo_end).mean(axis=0)
    psi = odo_end[:, 2].mean()
    c, s = np.cos(psi), np.sin(psi)
    body = np.array([-(c * xc + s * yc), -(-s * xc + c * yc), -thc])
    wheel_corr = np.linalg.lstsq(odometry_matrix(spec, _zero_x(spec)), body, rcond=None)[0]
    return RotationFactors(len(rotation_runs), float(true_end[:, 2].mean()), float(xc),
                           float(yc), float(thc), wheel_corr)
