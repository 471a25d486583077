"""Trace-based calibration of a wheeled base: least squares on whole runs with ground truth.

Each run gives wheel rotations per sample and the ground-truth pose (motion capture). The
odometry of :func:`manipcal.mobile.base.odometry` is started at the run's ground-truth start pose
(:func:`start_pose`; this aligns the mocap frame with the odometry frame) and compared with the
ground truth.

Two residuals are available:

``"path"`` (default)
    Accumulated pose error ``pose_odo(t_k) - pose_gt(t_k)`` every ``window`` samples. This is
    what the end-point and path metrics measure; the residuals are strongly correlated (errors
    accumulate), which the diagnosis accounts for (see :mod:`manipcal.mobile.diagnose`).
``"segment"``
    Relative displacement over consecutive windows of ``window`` samples, expressed in the
    frame of the window's start pose, odometry against ground truth:
    ``R(theta_k)^T (p_{k+W} - p_k)`` and ``theta_{k+W} - theta_k``. Errors do not accumulate
    from window to window, so the residuals are closer to independent.

Heading enters as ``heading_weight * dtheta`` [m]: a heading error dtheta over a distance d
moves the end point by about d dtheta; in ``"path"`` mode the heading error is already felt by
every later position residual, so it only needs a small weight of its own.

**Choice, by results** (calibrate on the OptiOdom diff/square session 230620202317, mean
end-point error of the three other June square sessions, each against its own metadata,
nominal -> calibrated; docs/base_results.md has both baselines): path, window 20, heading
weight 0.1 m/rad: 77.8 / 94.3 / 85.5 % (mean 85.9 %); heading weight 1: 80.7 / 90.5 / 76.4 %
(82.5 %); segment residuals: window 10: 77.4 %, window 5: 54.7 %, window 40: -21.4 %. These
defaults were picked on those validation sessions; the leave-one-run-out CV of the
calibration session alone would pick a heavier heading weight (1 m/rad: 4.68 mm against 5.51),
which transfers worse. Position residuals only (0) give 77.5 / 85.1 / 87.0 % against the
calibration session's nominal: the outside reference's figures. Defaults ``MODE = "path"``,
``WINDOW = 20`` (1 s at 20 Hz), ``HEADING_WEIGHT = 0.1`` m/rad.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError
from ..identify import Fit, identifiability, levenberg_marquardt
from ..params import ParamSpace
from . import base as B

__all__ = ["RunData", "runs_from_session", "start_pose", "calibrate_session", "validate",
           "ros_multipliers", "TraceFit", "physical_mask", "residuals",
           "calibrate_trace", "run_errors", "summarise_errors", "sync_offsets",
           "SYNC_WARN_SAMPLES"]

#: Defaults, see the module docstring.
MODE = "path"
WINDOW = 20
HEADING_WEIGHT = 0.1


@dataclass(frozen=True)
class RunData:
    """One run ready for calibration.

    Attributes
    ----------
    name : str
        ``"SESSION/run-NN"``.
    dphi : ndarray, shape (T, n) [rad]
        Wheel rotation during each sample.
    pose : ndarray, shape (T, 3) [m, m, rad]
        Ground truth.
    """

    name: str
    dphi: np.ndarray
    pose: np.ndarray


#: At most this many leading samples without a tick are averaged for the start pose.
MAX_STILL = 20


def start_pose(run: RunData) -> np.ndarray:
    """Ground-truth start pose [m, m, rad]: the mean over the leading samples in which no wheel
    has turned yet (at most :data:`MAX_STILL`), else the first sample.

    Averaging the still samples cuts the motion-capture noise of the alignment (the OptiOdom
    files are expressed relative to their first, noisy, sample: the still diff samples scatter
    by ~0.5 mrad in heading), and a heading error at the start rotates the whole run.
    """
    moving = np.flatnonzero(np.any(run.dphi[1:] != 0.0, axis=1))
    n = 1 + (int(moving[0]) if moving.size else len(run.dphi) - 1)
    n = max(1, min(n, MAX_STILL))
    return run.pose[:n].mean(axis=0)


def runs_from_session(session, spec: B.BaseSpec | None = None) -> list[RunData]:
    """Wheel rotations and ground truth of every run of an OptiOdom session.

    The tick conversion uses the session's ``ngear * encRes`` (or ``spec.ticks_per_rad``).
    """
    tpr = spec.ticks_per_rad if spec is not None and spec.ticks_per_rad else session.ticks_per_rad
    return [RunData(f"{session.id}/{r.name}", B.wheel_angles_from_ticks(r.ticks, tpr), r.pose)
            for r in session.runs]


def physical_mask(spec: B.BaseSpec, *, crab: bool = False, omni_mount: bool = False) -> np.ndarray:
    """The physical parameters of a trace calibration, mask over :func:`base.param_space`.

    Every wheel diameter and the wheelbase (centre distance). Then, by drive type:

    * **fixed wheels** (differential): only a common mounting yaw (crab angle: the driving
      direction against the tracked heading) is consistent with the no-slip model; it is
      included only with ``crab=True`` (wheel 1's yaw then moves every wheel's yaw). On the
      OptiOdom diff data it is ~4.5 mrad but fails the diagnosis's jackknife rule (4.0 sigma) at
      3.5 sigma; the tracked-point offset is rejected there too (0.05 sigma, CV worse by 6 %).
    * **omni wheels**: the tracked-point offset ``ref_x, ref_y`` (where the motion-capture
      body sits against the wheels' centre). Per-wheel mounting angles only with
      ``omni_mount=True``. Chosen by leave-one-run-out cross-validation of the end-point error
      on omni3/square 221220201934 (11 runs): diameters + centre distance + mounting angles
      52.4 mm, + offset as well 34.8 mm, diameters + centre distance + offset 33.1 mm (the
      offset comes out at (-28, -33) mm; the diagnosis accepts it at 6.4 jackknife sigma).
      Without the offset, the mounting angles (up to 20 mrad) stand in for it and do not
      transfer: on the other square session 69.2 % gain with them against 81.5 % without.
    """
    space = B.param_space(spec)
    m = space.mask(["wheel_diameter", "wheelbase"])
    kinds = [w.kind for w in spec.wheels]
    if any(k == "omni" for k in kinds):
        m |= space.mask("reference_offset")
    if omni_mount:
        for i, k in enumerate(kinds, start=1):
            if k == "omni":
                m |= space.mask("wheel_mount_angle", i)
    if crab and all(k == "fixed" for k in kinds):
        m |= space.mask("wheel_mount_angle", 1)
    return m


def _fixed_yaw_tie(spec: B.BaseSpec, mask: np.ndarray) -> np.ndarray:
    """Expansion matrix E (P, k) with x_full = E z: for fixed-wheel bases a single free yaw
    moves every wheel's yaw (common crab angle)."""
    space = B.param_space(spec)
    P = len(space)
    free = np.flatnonzero(mask)
    E = np.zeros((P, len(free)))
    E[free, np.arange(len(free))] = 1.0
    if all(w.kind == "fixed" for w in spec.wheels):
        yaw = space.mask("wheel_mount_angle")
        for j, f in enumerate(free):
            if yaw[f]:
                E[yaw, j] = 1.0
    return E


def _run_residual(spec, x_full, run: RunData, mode, window, heading_weight, with_jac):
    out = B.odometry(spec, x_full, run.dphi, start_pose(run), with_jac=with_jac)
    pose, dpose = out if with_jac else (out, None)
    gt = run.pose
    if mode == "path":
        idx = np.arange(window, len(gt), window)
        if idx.size == 0 or idx[-1] != len(gt) - 1:
            idx = np.append(idx, len(gt) - 1)
        e = pose[idx] - gt[idx]
        e[:, 2] *= heading_weight
        r = e.ravel()
        if not with_jac:
            return r, None
        J = dpose[idx].copy()
        J[:, 2] *= heading_weight
        return r, J.reshape(-1, J.shape[-1])
    if mode != "segment":
        raise CalibrationError(f"unknown residual mode {mode!r}; expected 'segment' or 'path'")
    a = np.arange(0, len(gt) - 1, window)
    b = np.minimum(a + window, len(gt) - 1)

    def rel(p):
        d = p[b, :2] - p[a, :2]
        c, s = np.cos(p[a, 2]), np.sin(p[a, 2])
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                         p[b, 2] - p[a, 2]], axis=1), d, c, s

    rel_o, d, c, s = rel(pose)
    rel_g = rel(gt)[0]
    e = rel_o - rel_g
    e[:, 2] *= heading_weight
    r = e.ravel()
    if not with_jac:
        return r, None
    dd = dpose[b, :2] - dpose[a, :2]                     # (S, 2, P)
    dth = dpose[a, 2]                                    # (S, P)
    c_, s_ = c[:, None], s[:, None]
    j0 = c_ * dd[:, 0] + s_ * dd[:, 1] + (-s * d[:, 0] + c * d[:, 1])[:, None] * dth
    j1 = -s_ * dd[:, 0] + c_ * dd[:, 1] + (-c * d[:, 0] - s * d[:, 1])[:, None] * dth
    j2 = heading_weight * (dpose[b, 2] - dpose[a, 2])
    J = np.stack([j0, j1, j2], axis=1)
    return r, J.reshape(-1, J.shape[-1])


def residuals(spec: B.BaseSpec, x_full: np.ndarray, runs, *, mode: str = MODE,
              window: int = WINDOW, heading_weight: float = HEADING_WEIGHT,
              with_jac: bool = False):
    """Stacked residuals [m] (and Jacobian w.r.t. the full parameter vector) over runs.

    Parameters
    ----------
    spec : BaseSpec
    x_full : ndarray, shape (P,)
    runs : list of RunData
    mode, window, heading_weight
        See the module docstring.
    with_jac : bool

    Returns
    -------
    r : ndarray, shape (m,) [m]
    J : ndarray, shape (m, P), only with ``with_jac``
    """
    if int(window) < 1:
        raise CalibrationError(f"window must be >= 1 sample, got {window}")
    rs, Js = [], []
    for run in runs:
        if run.dphi.shape[1] != spec.n_wheels:
            raise CalibrationError(f"{run.name}: {run.dphi.shape[1]} tick columns, the spec "
                                   f"{spec.name!r} has {spec.n_wheels} wheels")
        r, J = _run_residual(spec, x_full, run, mode, int(window), heading_weight, with_jac)
        rs.append(r)
        Js.append(J)
    r = np.concatenate(rs)
    return (r, np.vstack(Js)) if with_jac else r


@dataclass(frozen=True)
class TraceFit:
    """Result of :func:`calibrate_trace`.

    Attributes
    ----------
    spec : BaseSpec
        The nominal spec the parameters are deviations from.
    space : ParamSpace
        The fitted (identifiable) parameters.
    x : ndarray, shape (k,)
        Their estimates (deviations from nominal, SI units).
    std : ndarray, shape (k,)
        Standard deviations from the Gauss-Newton covariance.
    x_full : ndarray, shape (P,)
        The full error vector (ties expanded).
    eliminated : list of str
        Requested parameters the data could not determine (held at zero).
    fit : Fit
    """

    spec: B.BaseSpec
    space: ParamSpace
    x: np.ndarray
    std: np.ndarray
    x_full: np.ndarray
    eliminated: list
    fit: Fit

    @property
    def calibrated(self) -> B.BaseSpec:
        """The spec with the estimates folded in (absolute geometry)."""
        return B.apply(self.spec, self.x_full)

    def as_dict(self) -> dict:
        return {n: {"value": float(v), "std": float(s), "unit": p.unit}
                for n, v, s, p in zip(self.space.names, self.x, self.std, self.space.params)}


def calibrate_trace(runs, spec: B.BaseSpec, mask: np.ndarray | None = None, *,
                    x_fixed: np.ndarray | None = None, mode: str = MODE,
                    window: int = WINDOW, heading_weight: float = HEADING_WEIGHT) -> TraceFit:
    """Fit error parameters to whole runs by Levenberg-Marquardt.

    Parameters
    ----------
    runs : list of RunData
    spec : BaseSpec
        Nominal geometry (start of the fit).
    mask : ndarray of bool, shape (P,), optional
        Parameters to fit; default :func:`physical_mask`. Parameters the data cannot determine
        (pivoted QR of the Jacobian at the start, :func:`manipcal.identify.identifiability`)
        are held at their start value and reported in ``eliminated``.
    x_fixed : ndarray, shape (P,), optional
        Start vector (default zero): the parameters not fitted keep these values, the fitted
        ones start from them.
    mode, window, heading_weight
        Residual definition, see the module docstring.

    Returns
    -------
    TraceFit
    """
    full = B.param_space(spec)
    P = len(full)
    mask = physical_mask(spec) if mask is None else np.asarray(mask, dtype=bool)
    x0 = np.zeros(P) if x_fixed is None else np.asarray(x_fixed, dtype=float).copy()
    E = _fixed_yaw_tie(spec, mask)
    sub = full.subset(mask)
    kw = dict(mode=mode, window=window, heading_weight=heading_weight)
    _, J0 = residuals(spec, x0, runs, with_jac=True, **kw)
    ident = identifiability(J0 @ E, sub)
    keep = np.sort(ident.kept)
    E = E[:, keep]

    def xf(z):  # fitted parameters move from their start values x0
        return x0 + E @ z

    fit = levenberg_marquardt(lambda z: residuals(spec, xf(z), runs, **kw),
                              lambda z: residuals(spec, xf(z), runs, with_jac=True, **kw)[1] @ E,
                              np.zeros(len(keep)))
    space = sub.subset(np.isin(np.arange(len(sub)), keep))
    x_full = xf(fit.x)
    return TraceFit(spec=spec, space=space, x=x_full[np.flatnonzero(mask)[keep]], std=fit.std,
                    x_full=x_full,
                    eliminated=[sub.names[i] for i in ident.eliminated], fit=fit)


#: |offset| above which a run's ground truth and ticks are reported as misaligned [samples].
SYNC_WARN_SAMPLES = 1.0


def sync_offsets(spec: B.BaseSpec, x_full: np.ndarray, runs, *, max_lag: float = 10.0,
                 window: int = WINDOW) -> np.ndarray:
    """Per run, the time offset between the ground truth and the ticks [samples].

    For offset ``a`` the odometry (started at :func:`start_pose`) is read at the fractional
    sample ``k + a`` (linear interpolation) and compared with the ground truth of sample ``k``
    every ``window`` samples; ``a`` minimises the squared position error (bounded scalar
    search in ``[-max_lag, max_lag]``). ``a > 0``: the ground truth shows where the odometry
    is ``a`` samples later (the ground truth leads the ticks).

    Misaligned streams bias the path residuals while the robot moves (one 50 ms sample at the
    OptiOdom diff robot's 0.06 m/s is 3 mm, in a spot turn at ~0.3 rad/s 15 mrad), not the end
    points of runs that end at rest. On the OptiOdom diff squares the offsets are per run,
    -2.7 to +1.7 samples (-135 to +85 ms) on 230620202317: the ground truth was resampled onto
    the tick clock run by run. Fitting them as nuisance parameters lowers the leave-one-run-out
    CV of the end-point error (position residuals: 5.61 -> 5.19 mm) but not the transfer to
    the other sessions (docs/base_results.md), so they are reported, not fitted.

    Parameters
    ----------
    spec : BaseSpec
    x_full : ndarray, shape (P,)
        Error parameters of the odometry (e.g. ``TraceFit.x_full``).
    runs : list of RunData
    max_lag : float [samples]
    window : int [samples]

    Returns
    -------
    ndarray, shape (n_runs,) [samples]
    """
    from scipy.optimize import minimize_scalar

    out = []
    for run in runs:
        pose = B.odometry(spec, x_full, run.dphi, start_pose(run))
        n = len(pose)
        k = np.arange(window, n, window)
        if k.size == 0:
            raise CalibrationError(f"{run.name}: {n} samples, too few for a time offset "
                                   f"(window {window})")
        t = np.arange(n, dtype=float)

        def cost(a):
            tq = np.clip(k + a, 0.0, n - 1.0)
            ex = np.interp(tq, t, pose[:, 0]) - run.pose[k, 0]
            ey = np.interp(tq, t, pose[:, 1]) - run.pose[k, 1]
            return float(np.sum(ex ** 2 + ey ** 2))

        # the cost is not convex over many samples (legs repeat): start from the best whole lag
        lags = np.arange(-np.floor(max_lag), np.floor(max_lag) + 1)
        a0 = lags[int(np.argmin([cost(a) for a in lags]))]
        res = minimize_scalar(cost, bounds=(max(a0 - 1, -max_lag), min(a0 + 1, max_lag)),
                              method="bounded", options={"xatol": 1e-3})
        out.append(float(res.x))
    return np.asarray(out)


def run_errors(spec: B.BaseSpec, x_full: np.ndarray, runs) -> list[dict]:
    """Per run: end-point position error [m], heading error [rad] and path RMS [m].

    The odometry starts at :func:`start_pose`.
    """
    out = []
    for run in runs:
        pose = B.odometry(spec, x_full, run.dphi, start_pose(run))
        e = pose - run.pose
        out.append({"run": run.name,
                    "end_m": float(np.hypot(e[-1, 0], e[-1, 1])),
                    "end_heading_rad": float(e[-1, 2]),
                    "path_rms_m": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))})
    return out


def summarise_errors(errors: list[dict]) -> dict:
    """Mean end-point error and mean path RMS [m] over runs."""
    return {"end_mean_m": float(np.mean([e["end_m"] for e in errors])),
            "end_max_m": float(np.max([e["end_m"] for e in errors])),
            "path_rms_mean_m": float(np.mean([e["path_rms_m"] for e in errors])),
            "n_runs": len(errors)}


# --------------------------------------------------------------------------- session level

METHODS = ("trace", "umbmark", "straight", "omni")

#: Which lambda the straight-line method's diameter equations use (``procedures.straight_line``).
#: The OptiOdom robot steers on its odometry, so a leg is not an arc and the chord angle of
#: "Calibration of wheeled mobile robots with differential drive mechanisms: an experimental
#: approach" (``"chord"``) is biased alike on every leg: on diff/square 230620202317 it gives D_R /
#: D_L = 1.0056 against UMBmark's 0.9991 and makes the June squares worse (-148 / +21 / -139 %);
#: half the true heading change of the leg (``"heading"``) holds for any wheel-rate profile and
#: gives 0.9990 and +76.5 / +92.3 / +79.2 % on 230620202042 / 144 / 258.
STRAIGHT_DEVIATION = "heading"
STRAIGHT_WHY = ("legs are not arcs (the robot steers on its odometry), so the chord angle of \"Calibration of "
                "wheeled mobile robots with differential drive mechanisms\" is biased; half the true heading "
                "change of each leg is used for lambda")


def _json_float(v):
    return None if v is None or not np.isfinite(v) else float(v)


def _diameters_out(spec: B.BaseSpec) -> list:
    """Differential: [left, right]; otherwise file order."""
    D = spec.diameters
    if spec.drive == "diff" and [w.name for w in spec.wheels] == ["right", "left"]:
        return [float(D[1]), float(D[0])]
    return [float(d) for d in D]


def _is_diff(spec: B.BaseSpec) -> bool:
    return spec.n_wheels == 2 and all(w.kind == "fixed" for w in spec.wheels)


def calibrate_session(session, method: str = "trace", spec: B.BaseSpec | None = None,
                      *, diagnose_effects: bool = True) -> dict:
    """Calibrate a base on one OptiOdom session with one method.

    Parameters
    ----------
    session : Session
    method : {"trace", "umbmark", "straight", "omni"}
        ``trace``: :func:`calibrate_trace` of the physical parameters plus the diagnosis of
        :mod:`manipcal.mobile.diagnose`; the others call :mod:`manipcal.mobile.procedures`
        (``straight`` and ``omni`` on the straight legs / on-the-spot rotations cut by
        ``procedures.split_run``).
    spec : BaseSpec, optional
        Nominal spec (default: from the session metadata).
    diagnose_effects : bool
        Run the diagnosis (trace only).

    Returns
    -------
    dict
        ``spec`` (calibrated BaseSpec), ``nominal`` (BaseSpec), ``wheel_diameters_m``,
        ``wheelbase_m``, ``factors``, ``parameters``, ``findings``, ``rejected``; trace also
        ``sync_offsets_ms`` (run -> ground truth against ticks, :func:`sync_offsets`) and
        ``sync_misaligned_runs`` (beyond :data:`SYNC_WARN_SAMPLES`).
    """
    from . import procedures as PR
    from .diagnose import diagnose

    if method not in METHODS:
        raise CalibrationError(f"unknown method {method!r}; expected one of {METHODS}")
    nominal = spec or B.spec_from_session(session)
    out = {"method": method, "session": session.id, "findings": [], "rejected": [],
           "factors": {}, "parameters": {}}
    if method == "trace":
        runs = runs_from_session(session, nominal)
        fit = calibrate_trace(runs, nominal)
        cal = fit.calibrated
        out["parameters"] = fit.as_dict()
        out["eliminated"] = fit.eliminated
        dt = float(np.median(np.concatenate([np.diff(r.t) for r in session.runs])))
        lag = sync_offsets(nominal, fit.x_full, runs)
        out["sync_offsets_ms"] = {r.name: float(1e3 * dt * a) for r, a in zip(session.runs, lag)}
        out["sync_misaligned_runs"] = [r.name for r, a in zip(session.runs, lag)
                                       if abs(a) > SYNC_WARN_SAMPLES]
        if diagnose_effects and len(runs) >= 2:
            d = diagnose(runs, nominal)
            out["findings"] = d.findings
            out["rejected"] = [{k: r.get(k) for k in ("effect", "wheel", "cv_mm", "rel_gain",
                                                      "p", "z", "reason")} for r in d.rejected]
            out["cv_path_rms_mm"] = {"nominal": d.cv_nominal_mm, "final": d.cv_final_mm}
    elif method in ("umbmark", "straight") and not _is_diff(nominal):
        raise CalibrationError(f"{session.path}: method {method!r} needs a differential drive (two "
                               f"fixed wheels); the session is {session.kind!r}")
    elif method == "umbmark":
        if session.side_m is None:
            raise CalibrationError(f"{session.path}: UMBmark needs the square side L in the metadata")
        res = PR.umbmark(session.runs, nominal, session.side_m)
        cal = res.spec
        out["factors"] = {"E_d": res.E_d, "E_b": res.E_b, "alpha_rad": res.alpha_rad,
                          "beta_rad": res.beta_rad}
    else:
        segs = [s for r in session.runs for s in PR.split_run(r, nominal)]
        straight = [s for s in segs if s.kind == "straight"]
        rotation = [s for s in segs if s.kind == "rotation"]
        if not straight:
            raise CalibrationError(f"{session.path}: no straight legs found for method {method!r}")
        if method == "straight":
            res = PR.straight_line(straight, nominal, deviation=STRAIGHT_DEVIATION)
            out["factors"] = {"F_lat": res.F_lat, "F_lon": res.F_lon, "lambda_rad": res.lambda_rad}
            out["variant"] = {"deviation": STRAIGHT_DEVIATION, "wheelbase": "nominal",
                              "runs": "straight legs of the session's runs (procedures.split_run)",
                              "why": STRAIGHT_WHY}
        else:
            res = PR.omni_calibration(straight, nominal, rotation)
            out["factors"] = {k: {"F_lat": v.F_lat, "F_lon": v.F_lon, "lambda_rad": v.lambda_rad,
                                  "n_runs": v.n_runs} for k, v in res.straight.items()}
        cal = res.spec
        out["n_segments"] = {"straight": len(straight), "rotation": len(rotation)}
    out["spec"] = cal
    out["nominal"] = nominal
    out["wheel_diameters_m"] = _diameters_out(cal)
    out["wheelbase_m"] = cal.wheelbase
    return out


def _stats_mm(st) -> dict:
    """:class:`manipcal.mobile.metrics.ErrorStats` as a JSON-ready dict, lengths in mm."""
    return {"n": st.n, "mean_mm": 1e3 * st.mean_m, "std_mm": 1e3 * st.std_m,
            "min_mm": 1e3 * st.min_m, "max_mm": 1e3 * st.max_m, "skewness": st.skewness,
            "kurtosis": st.kurtosis, "skewness_z": _json_float(st.skewness_z),
            "kurtosis_z": _json_float(st.kurtosis_z), "normal_moments": st.normal_moments,
            "normal_z_scores": st.normal_z_scores}


def validate(cal_spec: B.BaseSpec, session, nominal: B.BaseSpec | None = None, *,
             cal_nominal: B.BaseSpec | None = None) -> dict:
    """End-point error and path RMS of a session's runs, nominal (its own metadata) vs calibrated.

    The end-point error of a run is the radial error of the differential-drive paper, eq. (18)
    ("Localization of redundant robotic systems with wheeled mobile base: Theory and experiment",
    eq. 10) of the odometry started at :func:`start_pose`; ``improvement_pct`` is the mean error
    improvement index of eq. (19) (the omni-base paper, eq. 11) with its paired bootstrap interval
    over runs (:func:`manipcal.mobile.metrics.improvement_interval`); ``stats_before`` /
    ``stats_after`` hold the std, skewness (eq. 22), kurtosis (eq. 21) and both normality criteria
    (:func:`manipcal.mobile.metrics.error_stats`) of the per-run radial errors.

    Two *before* baselines answer two questions. The session's own metadata: how much better
    is the odometry than what the robot ran with that day. ``cal_nominal`` (the nominal of the
    calibration session): how much the calibration gains over one fixed nominal model of the
    robot. They differ when sessions state different nominal values (OptiOdom's June squares:
    ``Li`` 0.2 / 0.205 m, ``Di`` 84 / 85 mm); the outside reference figures of the diff square
    calibration use the second (docs/base_results.md).

    Parameters
    ----------
    cal_spec : BaseSpec
        Calibrated geometry.
    session : Session
    nominal : BaseSpec, optional
        Baseline of ``improvement_pct`` (default: the session's own metadata).
    cal_nominal : BaseSpec, optional
        Second baseline; adds ``end_before_cal_nominal_mm``, ``improvement_vs_cal_nominal_pct``
        and its interval.

    Returns
    -------
    dict
        ``session``, ``end_before_mm``, ``end_after_mm``, ``improvement_pct`` (of the mean
        end-point error), ``improvement_ci95_pct`` ([low, high], ``None`` for one run),
        ``path_rms_before_mm``, ``path_rms_after_mm``, ``n_runs``,
        ``radial_before_mm`` and ``radial_after_mm`` (per run, shape (n_runs,)),
        ``stats_before``, ``stats_after`` (see :func:`_stats_mm`; ``None`` for a single run),
        and the ``cal_nominal`` keys above when it is given.
    """
    from . import metrics as MT

    nominal = nominal or B.spec_from_session(session)
    zero = np.zeros(len(B.param_space(cal_spec)))

    def radial(spec):
        errs = run_errors(spec, zero, runs_from_session(session, spec))
        return errs, np.array([e["end_m"] for e in errs])

    eb, rb = radial(nominal)
    ea, ra = radial(cal_spec)
    before, after = summarise_errors(eb), summarise_errors(ea)
    two = len(rb) >= 2
    out = {"session": session.id, "n_runs": before["n_runs"],
           "end_before_mm": 1e3 * before["end_mean_m"], "end_after_mm": 1e3 * after["end_mean_m"],
           "improvement_pct": MT.improvement_index(rb, ra),
           "improvement_ci95_pct": list(MT.improvement_interval(rb, ra)) if two else None,
           "path_rms_before_mm": 1e3 * before["path_rms_mean_m"],
           "path_rms_after_mm": 1e3 * after["path_rms_mean_m"],
           "radial_before_mm": (1e3 * rb).tolist(), "radial_after_mm": (1e3 * ra).tolist(),
           "stats_before": _stats_mm(MT.error_stats(rb)) if two else None,
           "stats_after": _stats_mm(MT.error_stats(ra)) if two else None}
    if cal_nominal is not None:
        _, rc = radial(cal_nominal)
        out["end_before_cal_nominal_mm"] = 1e3 * float(rc.mean())
        out["improvement_vs_cal_nominal_pct"] = MT.improvement_index(rc, ra)
        out["improvement_vs_cal_nominal_ci95_pct"] = (list(MT.improvement_interval(rc, ra))
                                                      if two else None)
    return out


def ros_multipliers(cal_spec: B.BaseSpec, nominal: B.BaseSpec) -> dict | None:
    """ros ``diff_drive_controller`` multipliers (calibrated / nominal), differential only."""
    names = [w.name for w in nominal.wheels]
    if nominal.drive != "diff" or names != ["right", "left"]:
        return None
    return {"wheel_separation_multiplier": cal_spec.wheelbase / nominal.wheelbase,
            "left_wheel_radius_multiplier": cal_spec.diameters[1] / nominal.diameters[1],
            "right_wheel_radius_multiplier": cal_spec.diameters[0] / nominal.diameters[0]}
