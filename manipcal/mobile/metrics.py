"""End-point error statistics of wheeled-base calibrations ("Calibration of wheeled mobile robots
with differential drive mechanisms: an experimental approach", eq. 18-22, "Localization of redundant
robotic systems with wheeled mobile base: Theory and experiment", Table 4).

Radial error (the differential-drive paper, eq. 18, the omni-base paper, eq. 10), the mean error
improvement index (the differential-drive paper eq. 19, the omni-base paper, eq. 11), standard
deviation, skewness (the differential-drive paper, eq. 22) and kurtosis (eq. 21), and the two
normality criteria the papers apply:

* the differential-drive paper (Sec. 7, Fig. 7): the kurtosis and skewness of eq. (21)-(22) both within +-2;
* the omni-base paper (Sec. VI, Table 4, computed "using SPSS"): "Std. Error of Skewness" and "Std. Error
  of Kurtosis" within +-2. Standard errors are positive by construction (0.687 and 1.334 for
  n = 10) while Table 4 prints negative values, so the criterion is read as SPSS's usual one:
  the bias-corrected statistic divided by its standard error (a z score) within +-2.

:func:`validate` compares end points predicted before and after a calibration with the true
ones on runs not used to calibrate (the differential-drive paper, Fig. 8-9: the double square; or
other sessions).
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
import scipy.stats

from ..errors import CalibrationError

__all__ = [
    "radial_error", "improvement_index", "improvement_interval", "skewness", "kurtosis",
    "skewness_se", "kurtosis_se", "ErrorStats", "error_stats", "Validation", "validate",
]

#: scipy >= 1.15 takes the bootstrap's generator as ``rng`` (SPEC 7), older ones as ``random_state``.
_BOOTSTRAP_RNG = "rng" if "rng" in inspect.signature(scipy.stats.bootstrap).parameters else "random_state"

#: Bound of both normality criteria (the differential-drive paper, Fig. 7 caption, the omni-base
#: paper, Sec. VI).
NORMALITY_BOUND = 2.0


def _vector(r, where: str, min_n: int = 1) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    if r.ndim != 1 or len(r) < min_n or not np.all(np.isfinite(r)):
        raise CalibrationError(f"{where}: expected a finite vector of at least {min_n} values, "
                               f"got shape {r.shape}")
    return r


def radial_error(errors) -> np.ndarray:
    """The differential-drive paper, eq. (18): ``dr = sqrt(dx^2 + dy^2)``.

    Parameters
    ----------
    errors : ndarray, shape (n, 2) or (n, 3) [m]
        End-point errors (dx, dy[, dtheta]); a heading column is ignored.

    Returns
    -------
    ndarray, shape (n,) [m]
    """
    e = np.asarray(errors, dtype=float)
    if e.ndim != 2 or e.shape[1] not in (2, 3):
        raise CalibrationError(f"radial_error: expected errors of shape (n, 2) or (n, 3), got {e.shape}")
    return np.hypot(e[:, 0], e[:, 1])


def improvement_index(before, after) -> float:
    """The differential-drive paper, eq. (19): ``100 (mean(dr_BF) - mean(dr_AF)) / mean(dr_BF)`` [%].

    Parameters
    ----------
    before, after : ndarray, shape (n,) and (m,) [m]
        Radial errors before and after calibration (the runs need not be the same ones).
    """
    b = _vector(before, "improvement_index (before)")
    a = _vector(after, "improvement_index (after)")
    mb = b.mean()
    if mb <= 0:
        raise CalibrationError("improvement_index: the mean error before calibration is zero")
    return float(100.0 * (mb - a.mean()) / mb)


def improvement_interval(before, after, *, level: float = 0.95, n_boot: int = 4000,
                         seed: int = 0) -> tuple[float, float]:
    """Paired bootstrap interval of :func:`improvement_index` over runs [%].

    The runs are resampled with replacement, the same draw for *before* and *after* (each run
    keeps its pair), and the percentile interval of eq. (19) is returned
    (``scipy.stats.bootstrap(paired=True, method="percentile")``). On a session of six
    runs it says how much of a gain difference between two calibrations is the draw of runs.

    Parameters
    ----------
    before, after : ndarray, shape (n,) [m]
        Radial errors of the same n >= 2 runs before and after calibration.
    level : float
        Coverage of the interval, in (0, 1).
    n_boot : int
        Bootstrap draws.
    seed : int
        Seed of the draws (the interval is reproducible).

    Returns
    -------
    (low, high) : tuple of float [%]
    """
    b = _vector(before, "improvement_interval (before)", 2)
    a = _vector(after, "improvement_interval (after)", 2)
    if len(a) != len(b):
        raise CalibrationError(f"improvement_interval: paired runs expected, got {len(b)} before "
                               f"and {len(a)} after")
    if not 0.0 < level < 1.0:
        raise CalibrationError(f"improvement_interval: level must be in (0, 1), got {level}")

    def index(bb, aa, axis=-1):   # eq. (19) of each resample, vectorised over draws
        return 100.0 * (1.0 - aa.mean(axis=axis) / bb.mean(axis=axis))

    res = scipy.stats.bootstrap((b, a), index, n_resamples=int(n_boot), paired=True, vectorized=True,
                                confidence_level=level, method="percentile",
                                **{_BOOTSTRAP_RNG: np.random.default_rng(seed)})
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def skewness(r) -> float:
    """The differential-drive paper, eq. (22): ``m3 / m2^1.5`` with population moments (0 for constant data).

    ``scipy.stats.skew(r, bias=True)``.
    """
    r = _vector(r, "skewness", 2)
    return 0.0 if np.ptp(r) == 0 else float(scipy.stats.skew(r, bias=True))


def kurtosis(r) -> float:
    """The differential-drive paper, eq. (21): excess kurtosis ``m4 / m2^2 - 3`` with population
    moments (0 for
    constant data). ``scipy.stats.kurtosis(r, fisher=True, bias=True)``."""
    r = _vector(r, "kurtosis", 2)
    return 0.0 if np.ptp(r) == 0 else float(scipy.stats.kurtosis(r, fisher=True, bias=True))


def skewness_se(n: int) -> float:
    """Standard error of SPSS's skewness, ``sqrt(6 n (n-1) / ((n-2)(n+1)(n+3)))``, n >= 3."""
    if n < 3:
        raise CalibrationError(f"skewness_se: needs n >= 3, got {n}")
    return float(np.sqrt(6.0 * n * (n - 1) / ((n - 2) * (n + 1) * (n + 3))))


def kurtosis_se(n: int) -> float:
    """Standard error of SPSS's kurtosis, ``2 SES sqrt((n^2 - 1) / ((n-3)(n+5)))``, n >= 4."""
    if n < 4:
        raise CalibrationError(f"kurtosis_se: needs n >= 4, got {n}")
    return float(2.0 * skewness_se(n) * np.sqrt((n * n - 1.0) / ((n - 3) * (n + 5))))


def _spss_skew_kurt(r):
    """Bias-corrected G1, G2 (what SPSS prints): scipy's ``bias=False`` skewness and kurtosis
    (0 for constant data, as :func:`skewness`)."""
    if np.ptp(r) == 0:
        return 0.0, 0.0
    return scipy.stats.skew(r, bias=False), scipy.stats.kurtosis(r, fisher=True, bias=False)


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of a group of radial errors (the differential-drive paper, Table III, the
    omni-base paper, Table 4).

    Attributes
    ----------
    n : int
    mean_m, std_m, min_m, max_m : float [m]
        ``std_m`` is the sample standard deviation (n - 1), as SPSS and both papers' tables.
    skewness, kurtosis : float
        The differential-drive paper, eq. (22) and (21) (population moments, excess kurtosis).
    skewness_z, kurtosis_z : float
        SPSS's bias-corrected skewness and kurtosis over their standard errors (NaN when n is
        too small: n < 3 and n < 4).
    normal_moments : bool
        ``|skewness| <= 2 and |kurtosis| <= 2``, the differential-drive paper's criterion
        (JSON key ``normal_moments``).
    normal_z_scores : bool
        ``|skewness_z| <= 2 and |kurtosis_z| <= 2`` (False when they are NaN), the omni-base
        paper's criterion (JSON key ``normal_z_scores``).
    """

    n: int
    mean_m: float
    std_m: float
    min_m: float
    max_m: float
    skewness: float
    kurtosis: float
    skewness_z: float
    kurtosis_z: float
    normal_moments: bool
    normal_z_scores: bool


def error_stats(radial) -> ErrorStats:
    """:class:`ErrorStats` of radial errors, shape (n,) [m], n >= 2."""
    r = _vector(radial, "error_stats", 2)
    n = len(r)
    s, k = skewness(r), kurtosis(r)
    G1, G2 = _spss_skew_kurt(r) if n >= 4 else (np.nan, np.nan)
    zs = G1 / skewness_se(n) if n >= 4 else np.nan
    zk = G2 / kurtosis_se(n) if n >= 4 else np.nan
    b = NORMALITY_BOUND
    return ErrorStats(n, float(r.mean()), float(r.std(ddof=1)), float(r.min()), float(r.max()),
                      s, k, float(zs), float(zk), bool(abs(s) <= b and abs(k) <= b),
                      bool(np.isfinite(zs) and abs(zs) <= b and abs(zk) <= b))


@dataclass(frozen=True)
class Validation:
    """Before/after comparison on held-out runs.

    Attributes
    ----------
    before, after : ErrorStats
        Of the radial end-point errors with the nominal and the calibrated parameters.
    improvement_pct : float
        The differential-drive paper, eq. (19).
    errors_before_m, errors_after_m : ndarray, shape (n, 2) [m]
        true - predicted end points.
    """

    before: ErrorStats
    after: ErrorStats
    improvement_pct: float
    errors_before_m: np.ndarray
    errors_after_m: np.ndarray


def validate(true_end, predicted_before, predicted_after) -> Validation:
    """Validate a calibration on unseen paths from predicted and true end points.

    Parameters
    ----------
    true_end : ndarray, shape (n, 2) or (n, 3) [m]
        True end positions of the held-out runs (e.g. from
        :func:`manipcal.mobile.papers.procedures.end_points`, start frame).
    predicted_before, predicted_after : ndarray, same shape [m]
        End points predicted by odometry with the nominal and with the calibrated parameters.

    Returns
    -------
    Validation
    """
    t = np.asarray(true_end, dtype=float)
    pb = np.asarray(predicted_before, dtype=float)
    pa = np.asarray(predicted_after, dtype=float)
    if t.ndim != 2 or t.shape[1] not in (2, 3) or pb.shape != t.shape or pa.shape != t.shape:
        raise CalibrationError(f"validate: expected three arrays of one shape (n, 2) or (n, 3), got "
                               f"{t.shape}, {pb.shape}, {pa.shape}")
    eb, ea = (t - pb)[:, :2], (t - pa)[:, :2]
    rb, ra = radial_error(eb), radial_error(ea)
    return Validation(error_stats(rb), error_stats(ra), improvement_index(rb, ra), eb, ea)
