"""``calibrate`` on a measurement-layer CSV: read, diagnose on the training rows (or fit the
effects ``--effects`` asks for, without a search, scored by the same CV), score the held-out rows
per kind, write ``calibration.json``, ``report.json``, ``report.md`` and, unless ``--no-plots``,
the plots (:mod:`manipcal.report.measure_plots`: the error plots, the learning curve, the evidence
of every finding) and ``report.html``, which shows them, as a tracker run does.

The search is the arm's diagnosis (:mod:`manipcal.diagnosis.search`) through the measurement layer's data
seam (:mod:`manipcal.measurements.diagnosis`): the report carries the same ``models``, ``findings``,
``decisions``, ``selected``, ``outliers``, ``prior`` and ``identifiability`` as a tracker run
(:func:`manipcal.pipeline.run.run_calibrate`), written by the same report writers, and per kind the
held-out errors and what each kind identifies alone and together (:func:`identifiable_by_kind`).
As there, ``outliers`` are the rows the final fit on all rows flags as gross (train or held out),
and the held-out figures leave them out.

The calibration file is the usual one (:class:`manipcal.arm.calibration.Calibration`: the arm, its
effects and parameters, fitted on all rows as a tracker calibration is, with the uncertainty
``predict --uncertainty`` reads); the nuisance parameters (marker offsets, planes, sockets) and
the figures are in its ``info["measure"]``, which :func:`predict_markers` reads.
"""
from __future__ import annotations

import logging
import json
import warnings
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..arm.model import ArmModel
from ..arm.calibration import Calibration
from ..arm.coverage import LEARNED_LABEL, coverage
from ..diagnosis.search import ALPHA, MIN_REL_GAIN, TIE_RULE, robust_weights
from ..effects import ErrorFrames, JointOffset, error_frame_names
from ..effects.effect import PoseSet
from ..errors import CalibrationError, CalibrationWarning
from ..arm.fitting import prior_sigma
from ..core.identify import Prior
from ..io.files import check_output_set, json_default, output_folder
from ..core.problem import group_norms
from ..diagnosis.design import design_note_warning, still_joint_notes
from ..diagnosis.selfcheck import check_report
from .run import (compare_with_nominal, explicit_model_name, parse_effects, per_joint_effects, split_blocks,
                  suggested_effects, with_ranges_of)
from ..io.tracker import check_distinct_poses
from ..arm.uncertainty import CHI3_MEAN, covariance_factor, u95_check
from ..io.measurement_csv import read_measurement_csv
from ..measurements.diagnosis import DiagnosisModel, diagnose_problem, explicit_problem
from ..measurements.problem import Problem

log = logging.getLogger(__name__)

#: Below this many rows no share is held out (as ``calibrate`` on tracker data).
HOLDOUT_MIN_ROWS = 100
#: The nuisance parameters of each kind, for the report's text.
_NUISANCE_TEXT = {"markers": "marker offsets", "plane": "plane poses", "socket": "socket positions"}


def geometry_arm(arm, error_model: str = "full"):
    """The arm with a joint offset per joint and one error-frame effect per joint, tip first (the
    complete geometric error model of :func:`identifiable_by_kind`)."""
    n = arm.robot.n_joints
    comps = error_frame_names(n, error_model)
    frames = [ErrorFrames(tuple(c for c in comps if c[0] == j)) for j in range(n, 0, -1)]
    return arm.with_effects(list(arm.effects) + [JointOffset(j) for j in range(1, n + 1)]
                            + [f for f in frames if f.components])


#: K of the diagnosis's grouped K-fold CV (the tracker path's default, ``manipcal calibrate``).
FOLDS = 5

def run_measure_calibrate(robot, data_path, out, *, seed: int = 0, test_fraction: float | None = None,
                          socket_distances=(), tool0=None, limit_tol=None,
                          ripple: bool = True, force: bool = False, effects: str | None = None,
                          error_model: str = "full", plots: bool = True) -> dict:
    """Calibrate from a measurement-layer CSV (see :mod:`manipcal.io.measurement_csv`).

    Parameters
    ----------
    robot : Robot
    data_path, out : path-like
        The CSV; the output folder (``calibration.json``, ``report.json``, ``report.md``,
        ``report.html``), which the set replaces as a whole (:func:`manipcal.io.files.output_folder`:
        a failed run leaves none of them; one holding an input is refused).
    seed : int
        Seeds the held-out split and the diagnosis's folds.
    test_fraction : float, optional
        Share of the rows held out, in blocks of 10 consecutive rows (0.25; none below
        :data:`HOLDOUT_MIN_ROWS` rows).
    socket_distances : sequence of str
        ``"A,B,MM"`` known socket distances.
    tool0 : ndarray, shape (3,) [m], optional
        Start of the probe tip in the tip frame, for contacts.
    ripple : bool
        Try the ripple tables (the diagnosis's step 6).
    force : bool
        Replace an ``out`` that is not a manipcal output, or holds files its run did not write.
    effects : str, optional
        Comma-separated effects (``"geometry,compliance@2"``, as ``calibrate --effects`` on tracker
        data: :func:`manipcal.pipeline.run.parse_effects`), fitted without a search and scored
        by the same CV (:func:`manipcal.measurements.diagnosis.explicit_problem`); the diagnosis
        when omitted. ``learned`` is refused (it learns tracker points' residuals).
    error_model : {"full", "rotxyz"}
        The error-frame components of the geometry (the diagnosis's, or ``geometry`` in ``effects``).
    plots : bool
        Write the plots (:func:`manipcal.report.measure_plots.write_measure_plots`) and
        ``report.html``, which shows them (none without, as on tracker data).

    Returns
    -------
    dict
        The report (also written as ``report.json``).
    """
    inputs = {"DATA": data_path, "--urdf": robot.urdf_path}
    check_output_set(out, force=force, inputs=inputs)       # now, not after the fits
    labels = _effect_labels(effects, robot, data_path)
    data = read_measurement_csv(data_path, robot, socket_distances, limit_tol)
    # a degenerate design (one pose repeated, two alternating) is refused now, as on tracker data
    check_distinct_poses(data.source, np.concatenate([m.poses.q for m in data.models]),
                         np.concatenate([m.poses.station for m in data.models]),
                         6 * len(data.stations) + 3 + 6 * robot.n_joints)
    design_notes = _design_notes(robot, data)
    n_rows = int(sum(len(r) for r in data.rows))
    if test_fraction is None:
        test_fraction = 0.25 if n_rows >= HOLDOUT_MIN_ROWS else 0.0
    train, test = split_blocks(n_rows, test_fraction, seed)
    per_train = [np.flatnonzero(np.isin(i, train)) for i in data.index]
    per_test = [np.flatnonzero(np.isin(i, test)) for i in data.index]
    kinds = [m.kind for m in data.models]
    _check_training_contacts(data, per_train, data_path)
    log.info(f"{n_rows} rows: " + ", ".join(f"{k} {len(r)}" for k, r in zip(kinds, data.rows))
        + f"; {len(test)} held out")
    arm = ArmModel(robot, data.stations, orientation=any(m.needs_rotation for m in data.models))
    prob = Problem(arm, tuple(m.subset(i) for m, i in zip(data.models, per_train)))
    if labels is None:
        res = diagnose_problem(prob, tool0=tool0, seed=seed, folds=FOLDS, ripple=ripple, error_model=error_model)
    else:
        res = _explicit(prob, labels, error_model, tool0, seed)
    diag, fitted, z = res.diagnosis, res.problem, res.z
    sel = diag.selected
    P = len(fitted.arm.space())

    # calibration.json: the selected model on all rows (robust, MAP at the diagnosis's prior weight)
    everything = _on_all_rows(fitted, data.models, robot)
    free_z = sel.model.to_z(sel.free) & ~everything.fixed()
    z_all, w_all, prior_z = _final_fit(everything, sel.model, z, free_z, diag.prior_scale)
    unc, std = _uncertainty(everything, z_all, free_z, w_all, prior_z, sel.cv_m, P)
    # the rows of gross residuals at the final fit: listed, and left out of the held-out figures
    # (as on tracker data, manipcal.pipeline.run.run_calibrate)
    d_all, flagged = _gross_rows(everything, z_all, int(free_z.sum()))
    held_out = np.isin(np.arange(n_rows), test)
    pos, rows_all = np.concatenate(data.index), np.concatenate(data.rows)   # of each pose of `everything`
    outliers = [{"row": int(rows_all[k]), "residual_mm": float(d_all[k] * 1e3),
                 "split": "held out" if held_out[pos[k]] else "train"} for k in np.flatnonzero(flagged)]
    if outliers:
        log.info(f"{len(outliers)} row(s) with gross residuals, left out of the final fit and the held-out figures: "
            + ", ".join(f"row {o['row']} ({o['residual_mm']:.2f} mm)" for o in outliers[:10])
            + (" ..." if len(outliers) > 10 else ""))
    flagged_by_model = np.split(flagged, np.cumsum([m.poses.n for m in data.models])[:-1])
    per_test_ok = [i[~f[i]] for i, f in zip(per_test, flagged_by_model)]
    test_models = tuple(m.subset(i) for m, i in zip(data.models, per_test_ok))
    errs_train = fitted.errors(z)
    held, models = {}, []
    for st in diag.steps:
        row = {"name": st.name, "effects": ["registration", "tool"] + [m.kind for m in fitted.measurements]
               + [e.label for e in st.model.effects], "n_params": int(st.free.sum()),
               "cv_mean_mm": st.cv_m * 1e3,
               "extrapolation_cv_mm": None if np.isnan(st.cv_region_m) else st.cv_region_m * 1e3,
               "test_mean_mm": None, "test_max_mm": None}
        if any(len(i) for i in per_test_ok):
            errs = st.model.problem.on(test_models).errors(st.model.to_z(st.x))
            e = np.concatenate(errs)
            row.update(test_mean_mm=float(e.mean() * 1e3), test_max_mm=float(e.max() * 1e3),
                       test_mean_by_kind_mm={k: float(v.mean() * 1e3) for k, v in zip(kinds, errs) if v.size})
            if st is sel:
                held = {k: {"mean_mm": float(v.mean() * 1e3), "max_mm": float(v.max() * 1e3), "n": int(v.size)}
                        for k, v in zip(kinds, errs) if v.size}
        models.append(row)
    with threadpool_limits(limits=1, user_api="blas"):   # small QRs, as in the diagnosis
        ident, idx = fitted.identify(z)
        by_kind = identifiable_by_kind(fitted, z)
    nuisance = _nuisance(everything, z_all)
    q_all = np.vstack([m.poses.q for m in data.models])
    cov = coverage(robot, q_all, None)
    named = [d["effect"] for d in diag.decisions if d["status"] == "named" and d["effect"] != ErrorFrames.name]
    if labels is not None:   # no decisions: the asked-for effects whose drop-one test passes the rule
        named = [e.label for e in sel.model.effects if not e.geometric
                 and any(f["effect"] == e.name and f["joint"] == e.joint for f in diag.findings)]
    report = {
        "data": str(data_path), "robot": robot.source_name, "tip": robot.tip, "n_poses": n_rows,
        "stations": list(data.stations), "kinds": kinds, "rows": n_rows, "held_out_rows": int(len(test)),
        "points_per_pose": data.n_points,
        "nominal_setup": "the set-up (" + ", ".join(
            (["registration"] if any(m.frame == "tracker" for m in data.models) else [])
            + (["tool"] if any(m.uses_tool_point for m in data.models) else [])
            + [_NUISANCE_TEXT[k] for k in kinds if k in _NUISANCE_TEXT]) + ")",
        "rule": {"min_rel_cv_gain": MIN_REL_GAIN, "f_test_alpha": ALPHA, "folds": FOLDS, "test_fraction": test_fraction,
                 "cv": diag.folds, "ties": TIE_RULE},
        "models": models, "findings": diag.findings, "decisions": diag.decisions, "outliers": outliers,
        "prior": {"scale_sigmas": diag.prior_scale, "noise_sigma_mm": diag.sigma_m * 1e3,
                  "sigma": {nm: float(v) for nm, v in zip(sel.model.space().names, prior_sigma(sel.model))
                            if np.isfinite(v)}},
        "rejected": diag.rejected, "suggestions": diag.suggestions,
        "suggested_effects": suggested_effects(fitted.arm, diag.suggestions),
        "selected": sel.name, "named": named,
        "identifiability": {"n_identifiable": int(ident.n_identifiable), "eliminated": ident.folds_into(atol=1e-6),
                            "design_notes": design_notes},
        "identifiable": int(ident.n_identifiable), "eliminated": ident.eliminated_names(),
        "unobservable_directions": _unobservable(fitted, z),
        "identifiable_by_kind": by_kind,
        "train_mean_mm": {k: float(e.mean() * 1e3) for k, e in zip(kinds, errs_train) if e.size},
        "held_out": held, "coverage": cov,
        "u95": (_heldout_u95(fitted, z, sel, diag.prior_scale, test_models, data.stations, cov)
                if any(len(i) for i in per_test_ok) else None),
    }
    compare_with_nominal(report["models"])
    report["self_check"] = check_report(report)   # decisions against the models table: one number per model
    if labels is not None:
        report["effects_asked"] = effects
    info = {"data": str(data_path), "n_poses": n_rows, "n_train_report": int(len(train)),
            "n_test_report": int(len(test)), "seed": seed, "orientation": bool(arm.orientation),
            "error_model": error_model,
            "joint_range_rad": np.column_stack([q_all.min(axis=0), q_all.max(axis=0)]).tolist(),
            "identifiable": int(ident.n_identifiable),
            "measure": {**nuisance, "kinds": kinds, "held_out": held, "named": named}}
    cal = Calibration(everything.arm, z_all[:P], std, info, None, cov, unc)
    nom = diag.steps[0]
    split = np.full(n_rows, "train", dtype=object)
    split[test] = "test"
    preds = _predictions(data, nom.model.problem.on(tuple(data.models)), nom.model.to_z(nom.x),
                         fitted.on(tuple(data.models)), z, split)
    def plotter(folder):
        from ..report.measure_plots import write_measure_plots
        return write_measure_plots(folder, report, diag, data, test, cal, seed)

    _write(Path(out), report, cal, preds, force, inputs, plotter if plots else None)
    return report


def _effect_labels(effects: str | None, robot, path) -> list[str] | None:
    """The labels of ``--effects`` (:func:`manipcal.pipeline.run.parse_effects`), None without;
    ``learned`` refused with the reason."""
    if effects is None:
        return None
    labels = parse_effects(effects, robot.n_joints, robot.joint_types())
    if LEARNED_LABEL in labels:
        raise CalibrationError(f"--effects {LEARNED_LABEL}: the learned residual model is fitted on the residuals of "
                               f"tracker points (x, y, z per pose); {path} is a measurement CSV (several markers, "
                               "plane or socket contacts): leave it out")
    return labels


def _explicit(prob: Problem, labels: list[str], error_model: str, tool0, seed: int):
    """``--effects``: the asked-for effects on the measurement problem, fitted without a search
    and scored by the diagnosis's CV (:func:`manipcal.measurements.diagnosis.explicit_problem`;
    the tracker path's ``--effects``, :func:`manipcal.pipeline.run.calibrate_tracker`)."""
    robot = prob.arm.robot
    geometry = ErrorFrames.name in labels

    def effects_of(data, nominal, x0):
        geo = data.geometry(nominal, x0, error_model) if geometry else []
        return geo + per_joint_effects(robot, data.poses, labels, geo)

    log.info(f"--effects {','.join(labels)}: fitted without a search, scored by the same CV")
    return explicit_problem(prob, effects_of, lambda eff: explicit_model_name(robot, eff, geometry), tool0,
                            folds=FOLDS, seed=seed)


#: Contacts a plane or socket needs among the training rows, where its pose or position is fitted
#: (:meth:`Problem.initial`): a plane's three, a socket's one.
_MIN_CONTACTS = {"plane": 3, "socket": 1}


def _check_training_contacts(data, per_train, path) -> None:
    """Every plane and socket has its :data:`_MIN_CONTACTS` among the training rows, else a
    CalibrationError naming the file, the plane or socket and its rows."""
    for m, rows, tr in zip(data.models, data.rows, per_train):
        if m.kind not in _MIN_CONTACTS:
            continue
        need, of = _MIN_CONTACTS[m.kind], getattr(m, m.kind)     # PlaneModel.plane, SocketModel.socket
        for j, name in enumerate(m.ids):
            mine = np.flatnonzero(of == j)
            n, t = len(mine), int(np.isin(mine, tr).sum())
            if t >= need:
                continue
            listed = ", ".join(str(int(r)) for r in rows[mine][:10]) + (", ..." if n > 10 else "")
            if n < need:
                raise CalibrationError(f"{path}: {m.kind} {name!r}: {n} contact(s) (rows {listed}); at least "
                                       f"{need} needed")
            held = (f"its {n} contacts (rows {listed}) are all held out" if t == 0 else
                    f"{n - t} of its {n} contacts (rows {listed}) are held out")
            raise CalibrationError(f"{path}: {m.kind} {name!r}: {held} for the report ({t} in the training rows); "
                                   f"at least {need} {'is' if need == 1 else 'are'} needed there "
                                   "(--test-fraction 0 holds none out)")


def _on_all_rows(fitted: Problem, models, robot) -> Problem:
    """The selected problem on every row of ``models`` (the nuisance models anchored as
    ``fitted``'s), its transmission ranges widened to them as on tracker data
    (:func:`manipcal.pipeline.run.with_ranges_of`)."""
    everything = fitted.on(tuple(models))
    return everything.with_arm(with_ranges_of(everything.arm, robot, everything.poses()))


def _reference_points(prob: Problem, z: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per model, (measured, predicted) reference point of each pose (N, 3) [m, each pose's
    tracker frame; the base frame for contacts]: the point, the first marker seen, or for a contact
    the tip and where the model puts it on its constraint (projected on the plane, the socket)."""
    x = z[: len(prob.arm.space())]
    out = []
    for m, sl in zip(prob.measurements, prob.slices()):
        o, th = prob.arm_output(m, x, False), z[sl]
        if m.kind == "markers":
            k, i = np.argmax(m.seen, axis=1), np.arange(m.poses.n)
            out.append((m.p_meas[i, k], m.predict(o, th)[i, k]))
        elif m.kind == "plane":
            n, d = m.normals(th)
            dist = m.signed_distance(o, th)
            out.append((o.p - dist[:, None] * n[m.plane], o.p))
        elif m.kind == "socket":
            out.append((th.reshape(-1, 3)[m.socket], o.p))
        else:
            out.append((m.p_meas, o.p))
    return out


def _predictions(data, prob_nom: Problem, z_nom, prob_sel: Problem, z_sel, split) -> str:
    """``predictions.csv`` as a tracker calibration writes it (``manipcal inspect`` reads it): per
    data row the reference point (:func:`_reference_points`) as ``x, y, z``, and each model's
    prediction placed by its own error at it (``x_nom`` = measured + the nominal's error, for a
    contact its distance from its own plane or socket), in mm; training-pose fits."""
    n = data.models[0].poses.q.shape[1]
    header = [f"q{j}" for j in range(1, n + 1)] + ["station", "kind", "x", "y", "z", "x_nom", "y_nom", "z_nom",
                                                   "x_cal", "y_cal", "z_cal", "err_nom_mm", "err_cal_mm", "split"]
    rows = {}
    for m, r_idx, (mn, pn), (ms, ps) in zip(data.models, data.index, _reference_points(prob_nom, z_nom),
                                            _reference_points(prob_sel, z_sel)):
        for k, i in enumerate(r_idx):
            e_nom, e_cal = pn[k] - mn[k], ps[k] - ms[k]
            vals = [repr(float(v)) for v in m.poses.q[k]] + [str(data.stations[m.poses.station[k]]), m.kind]
            vals += [repr(float(v)) for v in np.concatenate([ms[k], ms[k] + e_nom, ms[k] + e_cal]) * 1e3]
            vals += [repr(float(np.linalg.norm(e_nom) * 1e3)), repr(float(np.linalg.norm(e_cal) * 1e3)), split[i]]
            rows[int(i)] = ",".join(vals)
    return ",".join(header) + "\n" + "".join(rows[i] + "\n" for i in sorted(rows))


def _heldout_u95(fitted: Problem, z: np.ndarray, sel, prior_scale: float, test_models, stations, cov) -> dict | None:
    """u95 of the training fit against the held-out points (markers, tracker points; a contact's
    error is a distance to a plane or a socket, not a 3-D point): the figures of
    :func:`manipcal.arm.uncertainty.heldout_u95`, one entry per held-out marker or point."""
    P = len(fitted.arm.space())
    free_z = sel.model.to_z(sel.free) & ~fitted.fixed()
    w, sigma = _robust(fitted, z, int(free_z.sum()))
    unc, _ = _uncertainty(fitted, z, free_z, w, _map_prior(sel.model, prior_scale, sigma), sel.cv_m, P)
    cal = Calibration(fitted.arm, z[:P], None, {"measure": _nuisance(fitted, z)}, None, cov, unc)
    errs, radii = [], []
    for m in test_models:
        if m.kind not in ("markers", "point") or m.poses.n == 0:
            continue
        station = np.asarray(stations)[m.poses.station]
        if m.kind == "markers":
            p = predict_markers(cal, m.poses.q, station)
            errs.append(np.linalg.norm(p - m.p_meas, axis=2)[m.seen])
            radii.append(marker_u95(cal, m.poses.q, station)[m.seen])
        else:
            errs.append(np.linalg.norm(cal.predict(m.poses.q, station=station) - m.p_meas, axis=1))
            radii.append(cal.u95(m.poses.q, station=station))
    return u95_check(np.concatenate(errs), np.concatenate(radii)) if errs else None


def _robust(prob: Problem, z: np.ndarray, n_params: int) -> tuple[np.ndarray, float]:
    """Robust weight of every residual row (m,) from its pose's distance
    (:func:`manipcal.diagnosis.search.robust_weights` with each pose's row count; 1 on rows of no pose),
    and the noise per axis sigma [m] it estimates."""
    g = prob.cv_groups()
    w_pose, _, sigma = robust_weights(group_norms(prob, z), n_params, dims=np.bincount(g[g >= 0]))
    return np.where(g >= 0, w_pose[np.maximum(g, 0)], 1.0), sigma


def _gross_rows(prob: Problem, z: np.ndarray, n_params: int) -> tuple[np.ndarray, np.ndarray]:
    """Each pose's distance (N,) [m] at ``z`` and the gross outliers among them (N,) bool
    (:func:`manipcal.diagnosis.search.robust_weights` with each pose's row count), poses in
    :meth:`Problem.cv_groups` order."""
    g = prob.cv_groups()
    d = group_norms(prob, z)
    return d, robust_weights(d, n_params, dims=np.bincount(g[g >= 0]))[1]


def _map_prior(model: DiagnosisModel, prior_scale: float, sigma: float) -> Prior | None:
    """The diagnosis's MAP prior over the problem's z: the effects' stated sigmas at the weight
    ``prior_scale * sigma`` (None when the diagnosis chose no prior)."""
    return Prior(model.to_z(prior_sigma(model)), prior_scale * sigma) if prior_scale else None


def _final_fit(prob: Problem, model: DiagnosisModel, z: np.ndarray, free_z: np.ndarray, prior_scale: float):
    """The selected model on all rows: one IRLS round from the training fit, MAP at the
    diagnosis's prior weight (as :func:`manipcal.pipeline.run._final_fit`). Returns z, the row
    weights and the prior (over z)."""
    w, sigma = _robust(prob, z, int(free_z.sum()))
    prior = _map_prior(model, prior_scale, sigma)
    z_all, _ = prob.fit(z, free_z, row_weight=w, prior=prior)
    return z_all, w, prior


def _uncertainty(prob: Problem, z: np.ndarray, free_z: np.ndarray, w: np.ndarray, prior, cv_m: float, P: int):
    """What ``predict --uncertainty`` needs (:func:`manipcal.arm.uncertainty.fit_uncertainty`'s dict)
    from the measurement problem: the covariance of the free parameters, sigma^2 (J^T W J +
    G^T G + Lambda)^-1 with the gauge rows G the fit holds and the prior's rows Lambda, the
    nuisance parameters marginalised out (the arm's block of it). The noise of a new point: the
    weighted residuals' per row, or the one the CV error implies when every observation is a
    3-D point (markers, sockets, tracker points; a plane contact is one distance).

    Returns
    -------
    unc : dict
        ``sigma_m``, ``sigma_fit_m``, ``sigma_cv_m``, ``free`` (indices into the arm's x),
        ``factor``.
    std : ndarray, shape (P,)
        Standard uncertainty of the arm's parameters (0 where held).
    """
    idx = np.flatnonzero(free_z)
    r, J = prob.evaluate(z)
    ok = w > 0
    A = (J[:, idx] * w[:, None]).T @ (J[:, idx] * w[:, None])
    G = prob.gauge(z)[:, idx]
    A += G.T @ G
    if prior is not None and prior.active:
        A += np.diag(prior.weights(free_z) ** 2)
    dof = max(int(ok.sum()) - len(idx), 1)
    sigma = float(np.sqrt(np.sum((r * w) ** 2) / dof))
    cov = sigma ** 2 * np.linalg.pinv(A)
    arm = idx < P
    cov_arm = cov[np.ix_(arm, arm)]
    points = all(m.kind != "plane" for m in prob.measurements)
    sigma_cv = float(cv_m) / CHI3_MEAN if points and np.isfinite(cv_m) else None
    std = np.zeros(P)
    std[idx[arm]] = np.sqrt(np.maximum(np.diag(cov_arm), 0.0))
    return ({"sigma_m": max(sigma, sigma_cv or 0.0), "sigma_fit_m": sigma, "sigma_cv_m": sigma_cv,
             "free": idx[arm], "factor": covariance_factor(cov_arm)}, std)


def _nuisance(prob: Problem, z: np.ndarray) -> dict:
    """The fitted nuisance parameters by kind, JSON-ready."""
    out = {}
    for m, sl in zip(prob.measurements, prob.slices()):
        th = z[sl]
        if m.kind == "markers":
            out["markers"] = th.reshape(-1, 3).tolist()
        elif m.kind == "plane":
            n, d = m.normals(th)
            out["planes"] = {i: {"normal": n[j].tolist(), "offset_m": float(d[j])} for j, i in enumerate(m.ids)}
        elif m.kind == "socket":
            out["sockets"] = {i: th[3 * j: 3 * j + 3].tolist() for j, i in enumerate(m.ids)}
    return out


def _write(out: Path, report: dict, cal: Calibration, predictions: str, force: bool = False,
           inputs=None, plotter=None) -> None:
    """calibration.json, predictions.csv, report.json, report.md, and with ``plotter`` the plots
    (``plotter(folder)`` writes them, adding their keys to ``report``, and returns their names) and
    report.html, which shows them (none without, as on tracker data), atomically as a set replacing
    the earlier one (:func:`manipcal.io.files.output_folder`)."""
    from ..report.markdown import report_markdown
    from ..report.html import write_arm_report_html

    with output_folder(out, command="calibrate", force=force, inputs=inputs) as tmp:
        cal.save(tmp / "calibration.json")
        (tmp / "predictions.csv").write_text(predictions)
        if plotter is not None:
            report["plots"] = plotter(tmp)
        # report.html embeds the plots: without them there is none (report.json says so)
        report["report_html"] = "report.html" if plotter is not None else None
        markdown = report_markdown(report, cal) + _markdown(report)
        (tmp / "report.json").write_text(json.dumps(report, indent=1, default=json_default) + "\n")
        (tmp / "report.md").write_text(markdown)
        if plotter is not None:
            write_arm_report_html(tmp, report=report, markdown=markdown)
        else:
            log.info("report.html not written: plots are disabled (it shows them)")


def identifiable_by_kind(prob: Problem, z: np.ndarray) -> dict:
    """What each kind of data identifies on its own and all together: the number of identifiable
    parameters of the complete geometric error model (:func:`geometry_arm`,
    on top of the set-up and the nuisance parameters) and the directions held for want of data.

    Returns ``{kind: {"identifiable", "unobservable"}, ..., "together": {...}}``."""
    geo_arm = geometry_arm(prob.arm.with_effects(()))
    x = np.concatenate([z[: prob.arm.head_size], np.zeros(len(geo_arm.space()) - prob.arm.head_size)])
    out = {}
    parts = [(m.kind, (m,), [z[sl]]) for m, sl in zip(prob.measurements, prob.slices())]
    if len(parts) > 1:
        parts.append(("together", prob.measurements, [z[sl] for sl in prob.slices()]))
    for name, models, thetas in parts:
        p = Problem(geo_arm, tuple(models))
        zz = np.concatenate([x] + thetas)
        ident, _ = p.identify(zz)
        out[name] = {"identifiable": int(ident.n_identifiable), "unobservable": _unobservable(p, zz)}
    return out


def _unobservable(prob: Problem, z: np.ndarray) -> list[str]:
    """The directions :meth:`Problem.gauge` holds, by name."""
    out = [] if prob.scale_observable else ["the overall scale (no known length)"]
    if any(m.kind == "socket" for m in prob.measurements) and prob.yaw_direction(z) is not None:
        out.append("the turn about joint 1's axis (sockets)")
    return out


def _design_notes(robot, data) -> list[dict]:
    """The joints the rows do not move and the effects they cost
    (:func:`manipcal.diagnosis.design.still_joint_notes`, without naming geometric parameters:
    the measurement problem's geometry is chosen on its own Jacobian), each a warning."""
    dirs = [m.poses.direction for m in data.models]
    poses = PoseSet(q=np.concatenate([m.poses.q for m in data.models]),
                    station=np.concatenate([m.poses.station for m in data.models]),
                    direction=None if any(d is None for d in dirs) else np.concatenate(dirs))
    notes = still_joint_notes(robot, poses)
    for note in notes:
        warnings.warn(CalibrationWarning(design_note_warning(data.source, note)), stacklevel=3)
    return notes


def _markdown(r: dict) -> str:
    """The measurement layer's part of report.md: the kinds, their held-out errors and what each
    identifies (after :func:`manipcal.report.markdown.report_markdown`'s sections)."""
    lines = ["", "## Measurement kinds", "",
             f"{r['rows']} rows ({', '.join(r['kinds'])}), {r['held_out_rows']} held out"
             + (f"; not observable from these data: {', '.join(r['unobservable_directions'])} "
                "(held at the URDF's)" if r["unobservable_directions"] else "") + ".", "",
             "Errors per observation (a marker's distance, a contact's distance to its plane or socket):", "",
             "| kind | train mean mm | held-out mean mm | held-out max mm |", "|---|---|---|---|"]
    for k in r["kinds"]:
        h = r["held_out"].get(k, {})
        lines.append(f"| {k} | {r['train_mean_mm'].get(k, float('nan')):.4f} | "
                     f"{h.get('mean_mm', float('nan')):.4f} | {h.get('max_mm', float('nan')):.4f} |")
    lines += ["", "What each kind of data identifies (the complete geometric error model on top of the set-up "
              "and the kinds' own parameters):", ""]
    lines += [f"- {k}: {v['identifiable']} parameters" + (f"; not seen: {', '.join(v['unobservable'])}"
                                                          if v["unobservable"] else "")
              for k, v in r["identifiable_by_kind"].items()]
    return "\n".join(lines) + "\n"


def predict_markers(cal: Calibration, q, station=None) -> np.ndarray:
    """Every marker of a marker calibration at the joint values q, shape (N, K, 3) [m, tracker].

    p_k = p + R o_k with the arm's tool point p and tip orientation R and the fitted offsets o_k
    (``cal.info["measure"]["markers"]``)."""
    offsets = np.asarray(cal.info.get("measure", {}).get("markers", []), dtype=float)
    if offsets.size == 0:
        raise CalibrationError("this calibration has no marker offsets (it was not fitted on several points)")
    poses: PoseSet = cal.poses(q, station)
    p, _ = cal.model.evaluate(cal.x, poses, jacobian=False)
    R, _ = cal.model.evaluate_orientation(cal.x, poses, jacobian=False)
    return p[:, None, :] + np.einsum("nij,kj->nki", R, offsets)


def marker_u95(cal: Calibration, q, station=None, temp_c=None, direction=None) -> np.ndarray:
    """u95 of every marker of a marker calibration at the joint values q, shape (N, K) [m].

    Marker k is the arm's tool point with the tool at its offset o_k (markers alone hold the tool
    at zero: p_k = p + R o_k), so its radius is :meth:`Calibration.u95` of that calibration; the
    offsets' own uncertainty (a few um from thousands of observations) is not added."""
    from dataclasses import replace
    offsets = np.asarray(cal.info.get("measure", {}).get("markers", []), dtype=float)
    if offsets.size == 0:
        raise CalibrationError("this calibration has no marker offsets (it was not fitted on several points)")
    out = []
    for o in offsets:
        x = cal.x.copy()
        x[cal.model.tool_slice] += o
        out.append(replace(cal, x=x).u95(q, station=station, temp_c=temp_c, direction=direction))
    return np.column_stack(out)
