"""Session-level orchestration of a base calibration: one OptiOdom session, one method.

:func:`calibrate_session` runs a method on a session (the trace fit of
:mod:`manipcal.mobile.trace` with the diagnosis of :mod:`manipcal.mobile.diagnose`, or a classic
procedure of :mod:`manipcal.mobile.papers.procedures`), :func:`validate` replays a calibrated geometry on
a session's runs, :func:`ros_multipliers` converts a differential calibration for ros. This
module sits above the fit and the diagnosis, so that neither imports the other's caller.
"""
from __future__ import annotations

import numpy as np

from ..effects.wheels import Wheelbase
from ..errors import CalibrationError
from ..diagnosis.selfcheck import check_base_findings
from . import model as B
from .papers import procedures as PR
from . import tuning as TU
from .clocks import MIN_LAG, align_clocks
from .diagnose import diagnose
from .trace import (SYNC_WARN_SAMPLES, calibrate_trace, run_errors, runs_from_session,
                    summarise_errors, sync_offsets)

__all__ = ["METHODS", "STRAIGHT_DEVIATION", "calibrate_session", "validate", "ros_multipliers", "stats_mm"]

METHODS = ("trace", "umbmark", "straight", "omni")

#: Which lambda the straight-line method's diameter equations use (``procedures.straight_line``).
#: Chosen by principle: "Calibration of wheeled mobile robots with differential drive mechanisms: an
#: experimental approach"'s chord angle (``"chord"``) is half the heading change only on an arc, and
#: the OptiOdom robot steers on its odometry, so its legs are not arcs; half the true heading change
#: of the leg (``"heading"``) holds for any wheel-rate profile (``tests/test_procedures.py`` checks
#: both on arcs). Checked on the calibration session only: on diff/square 230620202317 the chord
#: variant gives D_R / D_L = 1.0056 where UMBmark on the same runs gives 0.9991, the heading variant
#: 0.9990. (The validation sessions were looked at too, in the first session -- the chord variant
#: makes them worse, -148 / +21 / -139 % -- but the choice does not rest on them.)
STRAIGHT_DEVIATION = "heading"
STRAIGHT_WHY = ("legs are not arcs (the robot steers on its odometry), so the chord angle of \"Calibration of "
                "wheeled mobile robots with differential drive mechanisms\" is biased; half the true heading "
                "change of each leg is used for lambda")


def _json_float(v):
    return None if v is None or not np.isfinite(v) else float(v)


def _is_diff(spec: B.BaseSpec) -> bool:
    return spec.n_wheels == 2 and all(w.kind == "fixed" for w in spec.wheels)


def _procedure_findings(findings: list[dict], session, nominal: B.BaseSpec) -> list[dict]:
    """A procedure's findings with their gain on the calibration session's own runs.

    The corrections are added in the listed order; ``gain_mm`` is the drop of the mean end-point
    error (radial, odometry from :func:`~manipcal.mobile.trace.start_pose`) of the session's runs
    when a finding's correction joins the ones before it, ``gain_pct`` the same relative to the
    nominal error. The findings' error vectors ``x`` are consumed.
    """
    runs = runs_from_session(session, nominal)
    x = np.zeros(len(B.param_space(nominal)))

    def end_mm(xv):
        return 1e3 * summarise_errors(run_errors(nominal, xv, runs))["end_mean_m"]

    e0 = prev = end_mm(x)
    out = []
    for f in findings:
        x = x + f["x"]
        cur = end_mm(x)
        g = {k: v for k, v in f.items() if k != "x"}
        g["gain_mm"] = prev - cur
        g["gain_pct"] = 100.0 * (prev - cur) / e0 if e0 > 0 else float("nan")
        g["gain_metric"] = "mean end-point error of the calibration session's runs"
        out.append({k: g[k] for k in ("effect", "wheel", "value", "unit", "gain_mm", "gain_pct",
                                      "gain_metric", "evidence")})
        prev = cur
    return out


def calibrate_session(session, method: str = "trace", spec: B.BaseSpec | None = None,
                      *, diagnose_effects: bool = True, tune: bool = True,
                      align: bool = True) -> dict:
    """Calibrate a base on one OptiOdom session with one method.

    Parameters
    ----------
    session : Session
    method : {"trace", "umbmark", "straight", "omni"}
        ``trace``: :func:`calibrate_trace` of the physical parameters plus the diagnosis of
        :mod:`manipcal.mobile.diagnose`; the others call :mod:`manipcal.mobile.papers.procedures`
        (``straight`` and ``omni`` on the straight legs / on-the-spot rotations cut by
        ``procedures.split_run``).
    spec : BaseSpec, optional
        Nominal spec (default: from the session metadata).
    diagnose_effects : bool
        Run the diagnosis (trace only). The diagnosis explains the path (its own residuals and
        acceptance rule, :mod:`manipcal.mobile.diagnose`); the calibration is the fit of the
        setup below.
    tune : bool
        Trace only: choose the fit's hyper-parameters (heading weight, extra effects; the
        residual stays the path's, :data:`manipcal.mobile.tuning.MODES`) by grouped CV of the end-point error on this session's runs
        (:func:`manipcal.mobile.tuning.select_setup`; reported under ``setup``); without it the
        module defaults of :mod:`manipcal.mobile.trace` are used. The diagnosis runs with the
        same residual (heading weight, end weight, window) as the fit.
    align : bool
        Trace only: move each run's ground truth onto the tick clock where their lag, estimated
        from the heading without a geometry (:func:`manipcal.mobile.clocks.clock_lags`), exceeds
        :data:`manipcal.mobile.clocks.MIN_LAG` samples, before the selection, the fit and the
        diagnosis (a lag of two recording systems is a measurement defect, not a robot
        property). Validated sessions are not aligned (:func:`validate` scores the ground truth
        as recorded, so nothing estimated on a validated session enters its figures); their
        end-point figures barely depend on it, their path RMS does (docs/base_results.md,
        "Which data each choice was made on").

    Returns
    -------
    dict
        ``spec`` (calibrated BaseSpec), ``nominal`` (BaseSpec), ``wheel_diameters_m`` (in the
        spec's wheel order, the encoder columns) and ``wheel_names``, ``wheelbase_m``,
        ``factors``, ``parameters``, ``findings``, ``rejected``; trace also ``runs`` (the
        list of RunData the fit and the diagnosis saw: clocks aligned), ``clock_lags_ms``
        (run -> lag from the heading, :func:`manipcal.mobile.clocks.clock_lags`; ``None`` for a
        run that does not turn), ``clock_aligned_runs`` (the runs moved onto the tick clock),
        ``sync_offsets_ms`` (run -> the position-based offset at the calibrated geometry of the
        aligned runs, :func:`sync_offsets`: it mixes path-shape errors into the lag) and
        ``sync_misaligned_runs`` (beyond :data:`SYNC_WARN_SAMPLES`).
    """
    if method not in METHODS:
        raise CalibrationError(f"unknown method {method!r}; expected one of {METHODS}")
    try:
        return _calibrate_session(session, method, spec, diagnose_effects, tune, align)
    except CalibrationError as exc:     # a procedure's "run 2 turns by ...": say which session
        if str(session.path) in str(exc):
            raise
        raise CalibrationError(f"{session.path}: {exc}") from None


def _calibrate_session(session, method, spec, diagnose_effects, tune, align) -> dict:
    """:func:`calibrate_session` (its errors name the session there)."""
    nominal = spec or B.spec_from_session(session)
    out = {"method": method, "session": session.id, "findings": [], "rejected": [],
           "factors": {}, "parameters": {}}
    if method == "trace":
        cal = _trace_session(session, nominal, out, diagnose_effects, tune, align)
    else:
        cal = _procedure_session(session, method, nominal, out)
    out["spec"] = cal
    out["nominal"] = nominal
    # the spec's wheel order (the encoder columns), named: one order in specs, sessions and JSON
    out["wheel_names"] = [w.name for w in cal.wheels]
    out["wheel_diameters_m"] = [float(d) for d in cal.diameters]
    out["wheelbase_m"] = cal.wheelbase
    return out


def _trace_session(session, nominal: B.BaseSpec, out: dict, diagnose_effects: bool, tune: bool,
                   align: bool) -> B.BaseSpec:
    """The trace calibration of ``session`` (its clocks aligned, its setup tuned, its effects
    diagnosed as asked) into ``out``; returns the calibrated spec."""
    setup_default_why = ("module defaults (manipcal.mobile.trace, picked on the June "
                         "validation squares by the first session), no selection")
    runs = runs_from_session(session, nominal)
    dt = float(np.median(np.concatenate([np.diff(r.t) for r in session.runs])))
    if align:
        runs, clock = align_clocks(runs)
        out["clock_lags_ms"] = {r.name: _json_float(1e3 * dt * a)
                                for r, a in zip(session.runs, clock)}
        out["clock_aligned_runs"] = [r.name for r, a in zip(session.runs, clock)
                                     if np.isfinite(a) and abs(a) > MIN_LAG]
    if tune and len(runs) >= 2:
        sel = TU.select_setup(runs, nominal)
        setup, out["setup"] = sel.setup, sel.as_dict()
    else:
        setup = TU.default_setup(nominal)
        out["setup"] = {"setup": setup.as_dict(), "label": setup.label,
                        "chosen_on": setup_default_why}
    fit = calibrate_trace(runs, nominal, setup.mask(nominal), **setup.fit_kwargs())
    cal = fit.calibrated
    out["runs"] = runs
    out["parameters"] = fit.as_dict()
    out["eliminated"] = fit.eliminated
    lag = sync_offsets(nominal, fit.x_full, runs)
    out["sync_offsets_ms"] = {r.name: float(1e3 * dt * a) for r, a in zip(session.runs, lag)}
    out["sync_misaligned_runs"] = [r.name for r, a in zip(session.runs, lag)
                                   if abs(a) > SYNC_WARN_SAMPLES]
    if diagnose_effects and len(runs) >= 2:
        if tune:
            res_d = TU.diagnosis_residual(runs, nominal)
        else:
            res_d = {**setup.residual_kwargs(), "chosen_on": setup_default_why}
        out["diagnosis_residual"] = res_d
        d = diagnose(runs, nominal, **{k: res_d[k] for k in ("mode", "window",
                                                             "heading_weight", "end_weight")})
        out["findings"] = d.findings
        out["rejected"] = [{k: r.get(k) for k in ("effect", "wheel", "cv_mm", "rel_gain",
                                                  "p", "z", "reason")} for r in d.rejected]
        out["cv_path_rms_mm"] = {"nominal": d.cv_nominal_mm, "final": d.cv_final_mm}
        out["self_check"] = check_base_findings(d.findings, out["cv_path_rms_mm"])   # one number per model
    return cal


def _procedure_session(session, method: str, nominal: B.BaseSpec, out: dict) -> B.BaseSpec:
    """A paper's procedure (``umbmark``, ``straight``, ``omni``) on ``session`` into ``out``;
    returns the calibrated spec."""
    if method in ("umbmark", "straight") and not _is_diff(nominal):
        raise CalibrationError(f"{session.path}: method {method!r} needs a differential drive (two "
                               f"fixed wheels); the session is {session.kind!r}")
    elif method == "omni" and not all(w.kind == "omni" for w in nominal.wheels):
        raise CalibrationError(f"{session.path}: method 'omni' needs an omni base (omni wheels); the session is "
                               f"{session.kind!r} (spec {nominal.name!r}, wheels "
                               f"{', '.join(w.kind for w in nominal.wheels)}): use --method trace"
                               + (", umbmark or straight" if _is_diff(nominal) else ""))
    elif method == "umbmark":
        if session.side_m is None:
            raise CalibrationError(f"{session.path}: UMBmark needs the square side L in the metadata")
        res = PR.umbmark(session.runs, nominal, session.side_m)
        cal = res.spec
        out["factors"] = {"E_d": res.E_d, "E_b": res.E_b, "alpha_rad": res.alpha_rad,
                          "beta_rad": res.beta_rad}
        out["findings"] = _procedure_findings(res.findings(nominal), session, nominal)
    else:
        segs = [s for r in session.runs for s in PR.split_run(r, nominal)]
        straight = [s for s in segs if s.kind == "straight"]
        rotation = [s for s in segs if s.kind == "rotation"]
        if not straight:
            raise CalibrationError(f"{session.path}: no straight legs found for method {method!r}")
        if method == "straight":
            res = PR.straight_line(straight, nominal, deviation=STRAIGHT_DEVIATION)
            out["factors"] = {"F_lat": res.F_lat, "F_lon": res.F_lon, "lambda_rad": res.lambda_rad}
            out["findings"] = _procedure_findings(res.findings(nominal), session, nominal)
            kept = Wheelbase.name   # a straight line does not turn: the procedure leaves it nominal
            out["not_measured"] = [{"effect": kept, "why": "a straight line does not "
                                    "turn; the wheelbase stays nominal"}]
            out["variant"] = {"deviation": STRAIGHT_DEVIATION, kept: "nominal",
                              "runs": "straight legs of the session's runs (procedures.split_run)",
                              "why": STRAIGHT_WHY}
        else:
            res = PR.omni_calibration(straight, nominal, rotation)
            out["factors"] = {k: {"F_lat": v.F_lat, "F_lon": v.F_lon, "lambda_rad": v.lambda_rad,
                                  "n_runs": v.n_runs} for k, v in res.straight.items()}
        cal = res.spec
        out["n_segments"] = {"straight": len(straight), "rotation": len(rotation)}
    return cal


def stats_mm(st) -> dict:
    """:class:`manipcal.mobile.metrics.ErrorStats` as a JSON-ready dict, lengths in mm."""
    return {"n": st.n, "mean_mm": 1e3 * st.mean_m, "std_mm": 1e3 * st.std_m,
            "min_mm": 1e3 * st.min_m, "max_mm": 1e3 * st.max_m, "skewness": st.skewness,
            "kurtosis": st.kurtosis, "skewness_z": _json_float(st.skewness_z),
            "kurtosis_z": _json_float(st.kurtosis_z), "normal_moments": st.normal_moments,
            "normal_z_scores": st.normal_z_scores}


def validate(cal_spec: B.BaseSpec, session, nominal: B.BaseSpec | None = None, *,
             cal_nominal: B.BaseSpec | None = None) -> dict:
    """End-point error and path RMS of a session's runs, nominal (its own metadata) vs calibrated.

    The end-point error of a run is the radial error of eq. (18) of "Calibration of wheeled mobile
    robots with differential drive mechanisms: an experimental approach" (eq. 10 of "Localization
    of redundant robotic systems with wheeled mobile base: Theory and experiment") of the odometry
    started at :func:`~manipcal.mobile.trace.start_pose`; ``improvement_pct`` is the mean error
    improvement index of its eq. (19) (eq. 11 of the omnidirectional one) with its paired
    bootstrap interval over runs
    (:func:`manipcal.mobile.metrics.improvement_interval`); ``stats_before`` / ``stats_after`` hold
    the std, skewness (eq. 22), kurtosis (eq. 21) and both normality criteria
    (:func:`manipcal.mobile.metrics.error_stats`) of the per-run radial errors.

    The ground truth is scored as recorded: no clock alignment
    (:func:`manipcal.mobile.clocks.align_clocks`) is estimated on or applied to the validated
    session. Its runs' end points move little with a lag of a sample or two (they end at rest,
    and the start pose moves only where a run ticks from its first sample); ``path_rms_*`` carries
    the lag (omni3 221220201953: aligning its four runs that lag 1.3-2.0 samples would move the
    nominal path RMS by up to 5.6 mm a run, the calibrated mean end-point error 31.66 -> 31.84 mm).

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
        ``stats_before``, ``stats_after`` (see :func:`stats_mm`; ``None`` for a single run),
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
           "stats_before": stats_mm(MT.error_stats(rb)) if two else None,
           "stats_after": stats_mm(MT.error_stats(ra)) if two else None}
    if cal_nominal is not None:
        _, rc = radial(cal_nominal)
        out["end_before_cal_nominal_mm"] = 1e3 * float(rc.mean())
        out["improvement_vs_cal_nominal_pct"] = MT.improvement_index(rc, ra)
        out["improvement_vs_cal_nominal_ci95_pct"] = (list(MT.improvement_interval(rc, ra))
                                                      if two else None)
    return out


def ros_multipliers(cal_spec: B.BaseSpec, nominal: B.BaseSpec) -> dict | None:
    """ros ``diff_drive_controller`` multipliers (calibrated / nominal), differential only.

    The right and the left wheel are found by their position (right: the smaller y, as the
    procedures find them), not by the spec's wheel order or names.

    Parameters
    ----------
    cal_spec, nominal : BaseSpec
        Calibrated and nominal geometry of the same base.

    Returns
    -------
    dict or None
        ``wheel_separation_multiplier``, ``left_wheel_radius_multiplier``,
        ``right_wheel_radius_multiplier`` [1]; None for a base that is not a differential drive.
    """
    if not _is_diff(nominal):
        return None
    right, left, _ = PR.diff_wheels(nominal, "ros_multipliers")
    return {"wheel_separation_multiplier": cal_spec.wheelbase / nominal.wheelbase,
            "left_wheel_radius_multiplier": cal_spec.diameters[left] / nominal.diameters[left],
            "right_wheel_radius_multiplier": cal_spec.diameters[right] / nominal.diameters[right]}
