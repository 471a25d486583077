"""Clock alignment of a base run: the ground truth against the ticks, without a geometry.

Ground truth (motion capture) and wheel ticks come from two systems; a lag between their
clocks is a defect of the measurement, not a property of the robot, so a trace fit should not
absorb it into the geometry. :func:`clock_lags` estimates each run's lag **without a geometry**:
for any rigid wheeled base that rolls without slipping the yaw rate is a fixed linear
combination of the wheel rates (a differential drive: ``(r_R dphi_R - r_L dphi_L) / b``; an
omni base: a row of the inverse wheel Jacobian), so the heading is linear in the cumulative
wheel angles,

    theta(t) = theta_0 + sum_i c_i Phi_i(t + a),

whatever the wheel radii and positions are. For each trial lag ``a`` the coefficients ``c``
are a linear least-squares fit; the lag minimises its residual. A wrong geometry cannot
masquerade as a lag here (the coefficients are free), which it can in the position-based
:func:`manipcal.mobile.trace.sync_offsets`: there the odometry of one geometry is shifted in
time, and a path-shape error (slip in one leg, a wrong wheelbase) moves the best shift. On
the December OptiOdom squares 231220200029 the position-based estimate gives 9.7 samples
(487 ms) for run 2 at the fitted geometry and 10 samples at the nominal one; the heading gives
1.2 samples (61 ms). On simulated runs with a known lag and 0.5 % slip the heading estimate
recovers it to 0.021 sample; on simulated runs without a lag, the position-based offset at the
nominal geometry of a robot with hidden wheel errors reads 4-6 samples
(``tests/test_base_clocks.py``).

:func:`align_clocks` re-samples a run's ground truth onto the tick clock (linear
interpolation) when its lag is resolved
beyond the sample period (``|a| > min_lag``, default one sample: below it the lag is within
the quantisation of the resampling onto the tick clock that the recordings already carry).
The moved run keeps only the samples both clocks cover: the runs do not all start at rest (five
of the six runs of 231220200029 and every omni3 run tick from their first sample), and holding
the first ground-truth pose over the samples a leading ground truth never saw put a simulated
run's start pose, and so its whole odometry, 4.7 mm off (``tests/test_base_clocks.py``).
"""
from __future__ import annotations

import numpy as np

from ..errors import CalibrationError
from .trace import RunData

__all__ = ["clock_lags", "align_clocks", "MIN_LAG", "MIN_TURN"]

#: Lags at or below this many samples are left alone (module docstring).
MIN_LAG = 1.0
#: A run whose heading spans less than this [rad] does not resolve a lag (nothing to time).
MIN_TURN = 0.1


_POSE_COLUMNS = ("x", "y", "theta")


def _check_run(run: RunData) -> None:
    """Ticks and ground truth of one run: the same number of rows, every value finite."""
    n, m = len(run.dphi), len(run.pose)
    if n != m:
        raise CalibrationError(f"{run.name}: {n} tick rows and {m} ground-truth rows; a clock lag "
                               "needs one tick row per ground-truth sample")
    for what, a, cols in (("ground truth", run.pose, _POSE_COLUMNS),
                          ("wheel rotation", run.dphi, None)):
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            i, j = bad[0]
            col = cols[j] if cols else f"wheel {j + 1}"
            raise CalibrationError(f"{run.name}: {what} row {i} column {col} is {a[i, j]}; "
                                   "expected a finite number")


def _heading_cost(run: RunData, a: float) -> float:
    n = len(run.pose)
    t = np.arange(n, dtype=float)
    phi = np.cumsum(run.dphi, axis=0)
    tq = np.clip(t + a, 0.0, n - 1.0)
    X = np.column_stack([np.ones(n)] + [np.interp(tq, t, phi[:, j]) for j in range(phi.shape[1])])
    c, *_ = np.linalg.lstsq(X, run.pose[:, 2], rcond=None)
    return float(np.sum((X @ c - run.pose[:, 2]) ** 2))


def clock_lags(runs, *, max_lag: float = 12.0) -> np.ndarray:
    """Per run, the lag of the ticks against the ground truth [samples], from the heading.

    Parameters
    ----------
    runs : list of RunData
        ``dphi`` (T, n) [rad] and ``pose`` (T, 3) [m, m, rad], heading unwrapped, every value
        finite (a run with a NaN or with ``dphi`` and ``pose`` of different lengths is a
        :class:`~manipcal.errors.CalibrationError` naming the run and the row).
    max_lag : float [samples]
        Search range ``[-max_lag, max_lag]``: whole lags first (the cost repeats with the legs
        of a run), then a bounded scalar search within one sample of the best.

    Returns
    -------
    ndarray, shape (n_runs,) [samples]
        ``a > 0``: the ground truth at sample ``k`` shows the pose the ticks reach at ``k + a``
        (the convention of :func:`manipcal.mobile.trace.sync_offsets`). NaN (not resolved, so
        :func:`align_clocks` leaves the run alone) for a run whose heading spans less than
        :data:`MIN_TURN`, and for one whose best lag lies at the edge of the search range (the
        minimum may lie beyond it).
    """
    from scipy.optimize import minimize_scalar

    out = []
    for run in runs:
        _check_run(run)
        if len(run.pose) < 3:
            raise CalibrationError(f"{run.name}: {len(run.pose)} samples, too few for a clock lag "
                                   "(expected at least 3)")
        th = run.pose[:, 2]
        if np.ptp(th) < MIN_TURN:
            out.append(np.nan)
            continue
        whole = np.arange(-np.floor(max_lag), np.floor(max_lag) + 1)
        a0 = whole[int(np.argmin([_heading_cost(run, a) for a in whole]))]
        res = minimize_scalar(lambda a: _heading_cost(run, a), method="bounded",
                              bounds=(max(a0 - 1, -max_lag), min(a0 + 1, max_lag)),
                              options={"xatol": 1e-3})
        # at the edge of the search the minimum may lie beyond it: not resolved
        out.append(np.nan if abs(res.x) > max_lag - 0.01 else float(res.x))
    return np.asarray(out)


def align_clocks(runs, lags=None, *, min_lag: float = MIN_LAG):
    """The runs with their ground truth moved onto the tick clock where the lag is resolved.

    Parameters
    ----------
    runs : list of RunData
        As for :func:`clock_lags`: ``dphi`` (T, n) [rad], ``pose`` (T, 3) [m, m, rad], finite.
    lags : array_like, shape (n_runs,) [samples], optional
        Default :func:`clock_lags`.
    min_lag : float [samples]
        Runs with ``|lag| <= min_lag`` (or a NaN lag) are returned unchanged.

    Returns
    -------
    aligned : list of RunData
        Same names; a moved run keeps the tick samples ``j`` whose ground-truth time ``j - lag``
        was recorded (``0 <= j - lag <= T - 1``: ``ceil(|lag|)`` samples fewer, cut at the start
        when the ground truth leads, ``lag > 0``, at the end when it lags), ``dphi`` their rows
        and ``pose`` the ground truth at ``j - lag`` (linear interpolation).
    lags : ndarray, shape (n_runs,) [samples]
        The lags used (estimated or given).
    """
    lags = clock_lags(runs) if lags is None else np.asarray(lags, dtype=float)
    if lags.shape != (len(runs),):
        raise CalibrationError(f"align_clocks: {lags.size} lags for {len(runs)} runs; expected one "
                               "lag [samples] per run, in the runs' order")
    out = []
    for run, a in zip(runs, lags):
        _check_run(run)
        if not np.isfinite(a) or abs(a) <= min_lag:
            out.append(run)
            continue
        n = len(run.pose)
        t = np.arange(n, dtype=float)
        # tick samples j whose ground-truth time j - a was recorded: 0 <= j - a <= n - 1
        keep = np.arange(max(0, int(np.ceil(a - 1e-9))), min(n, int(np.floor(n - 1 + a + 1e-9)) + 1))
        if keep.size < 2:
            raise CalibrationError(f"{run.name}: a lag of {a:g} samples leaves {keep.size} of its "
                                   f"{n} samples on both clocks; expected |lag| < {n - 1}")
        pose = np.column_stack([np.interp(keep - a, t, run.pose[:, j]) for j in range(3)])
        out.append(RunData(run.name, run.dphi[keep], pose))
    return out, lags
