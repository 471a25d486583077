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
and the held-out figures leave them out; the final fit is the tracker run's function
(:func:`manipcal.pipeline.final.final_fit` on a :class:`~manipcal.pipeline.final.MeasureTarget`),
and :func:`calibrate_measurements` returns the tracker run's :class:`~manipcal.pipeline.result.Result`
(:func:`manipcal.calibrate` takes measurement CSVs through it).

The calibration file is the usual one (:class:`manipcal.arm.calibration.Calibration`: the arm, its
effects and parameters, fitted on all rows as a tracker calibration is, with the uncertainty
``predict --uncertainty`` reads); the nuisance parameters (marker offsets, planes, sockets) and
the figures are in its ``info["measure"]``, which :func:`predict_markers` reads.
"""
from __future__ import annotations

import copy
import logging
import json
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..arm.model import ArmModel
from ..arm.calibration import Calibration
from ..arm.coverage import LEARNED_LABEL, coverage
from ..diagnosis.search import ALPHA, MIN_REL_GAIN, TIE_RULE
from ..effects import ErrorFrames, JointOffset, error_frame_names
from ..effects.effect import PoseSet
from ..errors import CalibrationError, CalibrationWarning
from ..arm.fitting import prior_sigma
from ..core.identify import Prior
from ..io.files import check_output_set, json_default, output_folder
from ..diagnosis.design import design_note_warning, still_joint_notes
from ..diagnosis.selfcheck import check_report
from .evaluation import compare_with_nominal, measurement_model_rows
from .run import (explicit_model_name, parse_effects, per_joint_effects, split_blocks,
                  suggested_effects, with_ranges_of)
from ..io.tracker import check_distinct_poses
from ..arm.uncertainty import u95_check
from ..io.measurement_csv import read_measurement_csv
from ..measurements.diagnosis import DiagnosisModel, diagnose_problem, explicit_problem
from ..measurements.problem import Problem
from .final import FinalFit, MeasureTarget, final_fit, problem_uncertainty, reread_weights
from .result import Result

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
    """Calibrate from a measurement-layer CSV and write the outputs: :func:`calibrate_measurements`,
    then :meth:`Result.write <manipcal.pipeline.result.Result.write>`.

    Parameters
    ----------
    robot : Robot
    data_path, out : path-like
        The CSV; the output folder (``calibration.json``, ``report.json``, ``report.md``,
        ``report.html``), which the set replaces as a whole (:func:`manipcal.io.files.output_folder`:
        a failed run leaves none of them; one holding an input is refused, before any fit).
    force : bool
        Replace an ``out`` that is not a manipcal output, or holds files its run did not write.
    plots : bool
        Write the plots (:func:`manipcal.report.measure_plots.write_measure_plots`) and
        ``report.html``, which shows them (none without, as on tracker data).
    seed, test_fraction, socket_distances, tool0, limit_tol, ripple, effects, error_model
        As :func:`calibrate_measurements`.

    Returns
    -------
    dict
        The report (also written as ``report.json``).
    """
    check_output_set(out, force=force, inputs=_inputs(robot, data_path))       # now, not after the fits
    res = calibrate_measurements(robot, data_path, seed=seed, test_fraction=test_fraction,
                                 socket_distances=socket_distances, tool0=tool0, limit_tol=limit_tol, ripple=ripple,
                                 effects=effects, error_model=error_model)
    return res.write(Path(out), plots=plots, force=force).report


def _inputs(robot, data_path) -> dict:
    """The inputs of a run, by the option that gave them: no output may be written over them."""
    return {"DATA": data_path, "--urdf": robot.urdf_path}


@dataclass(frozen=True)
class MeasureSplit:
    """The rows of a measurement file held out for the report.

    Attributes
    ----------
    n_rows : int
    test_fraction : float
    train, test : ndarray of int
        Data rows (0 .. n_rows - 1) in training and held out.
    per_train, per_test : list of ndarray of int
        Per measurement model, its poses in training and held out.
    """

    n_rows: int
    test_fraction: float
    train: np.ndarray
    test: np.ndarray
    per_train: list
    per_test: list


def _split(data, test_fraction: float | None, seed: int) -> MeasureSplit:
    """The held-out rows: blocks of 10 consecutive rows, a quarter from :data:`HOLDOUT_MIN_ROWS` on."""
    n_rows = int(sum(len(r) for r in data.rows))
    if test_fraction is None:
        test_fraction = 0.25 if n_rows >= HOLDOUT_MIN_ROWS else 0.0
    train, test = split_blocks(n_rows, test_fraction, seed)
    return MeasureSplit(n_rows, test_fraction, train, test, [np.flatnonzero(np.isin(i, train)) for i in data.index],
                        [np.flatnonzero(np.isin(i, test)) for i in data.index])


def _read(robot, data_path, socket_distances, limit_tol):
    """The measurement file, refused when its design is degenerate (one pose repeated, two
    alternating), as on tracker data."""
    data = read_measurement_csv(data_path, robot, socket_distances, limit_tol)
    check_distinct_poses(data.source, np.concatenate([m.poses.q for m in data.models]),
                         np.concatenate([m.poses.station for m in data.models]),
                         6 * len(data.stations) + 3 + 6 * robot.n_joints)
    return data


def calibrate_measurements(robot, data_path, *, seed: int = 0, test_fraction: float | None = None,
                           socket_distances=(), tool0=None, limit_tol=None, ripple: bool = True,
                           effects: str | None = None, error_model: str = "full") -> Result:
    """Calibrate from a measurement-layer CSV (see :mod:`manipcal.io.measurement_csv`); nothing is
    written (:meth:`Result.write <manipcal.pipeline.result.Result.write>` writes the outputs).

    Parameters
    ----------
    robot : Robot
    data_path : path-like
        The CSV.
    seed : int
        Seeds the held-out split and the diagnosis's folds.
    test_fraction : float, optional
        Share of the rows held out, in blocks of 10 consecutive rows (0.25; none below
        :data:`HOLDOUT_MIN_ROWS` rows).
    socket_distances : sequence of str
        ``"A,B,MM"`` known socket distances.
    tool0 : ndarray, shape (3,) [m], optional
        Start of the probe tip in the tip frame, for contacts.
    limit_tol : float, optional
        Tolerance of the joint limits [rad] (:func:`manipcal.io.measurement_csv.read_measurement_csv`).
    ripple : bool
        Try the ripple tables (the diagnosis's step 6).
    effects : str, optional
        Comma-separated effects (``"geometry,compliance@2"``, as ``calibrate --effects`` on tracker
        data: :func:`manipcal.pipeline.run.parse_effects`), fitted without a search and scored
        by the same CV (:func:`manipcal.measurements.diagnosis.explicit_problem`); the diagnosis
        when omitted. ``learned`` is refused (it learns tracker points' residuals).
    error_model : {"full", "rotxyz"}
        The error-frame components of the geometry (the diagnosis's, or ``geometry`` in ``effects``).

    Returns
    -------
    Result
        Its report carries the same ``models``, ``findings``, ``decisions``, ``selected``,
        ``outliers``, ``prior`` and ``identifiability`` as a tracker run's, and per kind the
        held-out errors and what each kind identifies.
    """
    labels = _effect_labels(effects, robot, data_path)
    data = _read(robot, data_path, socket_distances, limit_tol)
    design_notes = _design_notes(robot, data)
    split = _split(data, test_fraction, seed)
    _check_training_contacts(data, split.per_train, data_path)
    log.info(f"{split.n_rows} rows: " + ", ".join(f"{m.kind} {len(r)}" for m, r in zip(data.models, data.rows))
             + f"; {len(split.test)} held out")
    arm = ArmModel(robot, data.stations, orientation=any(m.needs_rotation for m in data.models))
    prob = Problem(arm, tuple(m.subset(i) for m, i in zip(data.models, split.per_train)))
    if labels is None:
        res = diagnose_problem(prob, tool0=tool0, seed=seed, folds=FOLDS, ripple=ripple, error_model=error_model)
    else:
        res = _explicit(prob, labels, error_model, tool0, seed)
    everything = _on_all_rows(res.problem, data.models, robot)
    final = _final(everything, res)
    test_models = _held_out_models(data, split, final.outlier)
    report = _report(robot, data, data_path, split, res, final, test_models, labels, effects, design_notes)
    info = {"data": str(data_path), "n_poses": split.n_rows, "n_train_report": int(len(split.train)),
            "n_test_report": int(len(split.test)), "seed": seed, "orientation": bool(arm.orientation),
            "error_model": error_model, "joint_range_rad": _joint_range(data),
            "identifiable": report["identifiable"],
            "measure": {**_nuisance(everything, final.x), "kinds": report["kinds"], "held_out": report["held_out"],
                        "named": report["named"]}}
    P = len(res.problem.arm.space())
    cal = Calibration(everything.arm, final.x[:P], final.std, info, None, report["coverage"], final.uncertainty)
    nom = res.diagnosis.steps[0]
    split_of = np.full(split.n_rows, "train", dtype=object)
    split_of[split.test] = "test"
    preds = _predictions(data, nom.model.problem.on(tuple(data.models)), nom.model.to_z(nom.x),
                         res.problem.on(tuple(data.models)), res.z, split_of)
    writer = partial(_write_result, report=report, cal=cal, predictions=preds, inputs=_inputs(robot, data_path),
                     plot_args=(res.diagnosis, data, split.test, cal, seed))
    return Result(report, cal, res.diagnosis, writer)


def _final(everything: Problem, res) -> FinalFit:
    """The selected model on all rows (:func:`manipcal.pipeline.final.final_fit`): robust, MAP at the
    diagnosis's prior weight, the noise read again at the training fit (:func:`reread_weights`)."""
    diag, sel = res.diagnosis, res.diagnosis.selected
    free_z = sel.model.to_z(sel.free) & ~everything.fixed()
    target = MeasureTarget(everything, free_z, sel.cv_m)
    w, sigma = reread_weights(target.distances(res.z), int(free_z.sum()), target.dims)
    return final_fit(target, res.z, w, _map_prior(sel.model, diag.prior_scale, sigma))


def _joint_range(data) -> list:
    """Each joint's [min, max] over every row [rad]."""
    q_all = np.vstack([m.poses.q for m in data.models])
    return np.column_stack([q_all.min(axis=0), q_all.max(axis=0)]).tolist()


def _outliers(data, split: MeasureSplit, final: FinalFit) -> list[dict]:
    """The rows of gross residuals at the final fit (train or held out), listed in the report and
    left out of the held-out figures, as on tracker data."""
    held_out = np.isin(np.arange(split.n_rows), split.test)
    pos, rows_all = np.concatenate(data.index), np.concatenate(data.rows)   # of each pose of `everything`
    outliers = [{"row": int(rows_all[k]), "residual_mm": float(final.distance[k] * 1e3),
                 "split": "held out" if held_out[pos[k]] else "train"} for k in np.flatnonzero(final.outlier)]
    if outliers:
        log.info(f"{len(outliers)} row(s) with gross residuals, left out of the final fit and the held-out figures: "
                 + ", ".join(f"row {o['row']} ({o['residual_mm']:.2f} mm)" for o in outliers[:10])
                 + (" ..." if len(outliers) > 10 else ""))
    return outliers


def _held_out_models(data, split: MeasureSplit, flagged: np.ndarray) -> tuple:
    """Per measurement model, its held-out poses but the gross ones (``flagged``, over every pose)."""
    flagged_by_model = np.split(flagged, np.cumsum([m.poses.n for m in data.models])[:-1])
    per_test_ok = [i[~f[i]] for i, f in zip(split.per_test, flagged_by_model)]
    return tuple(m.subset(i) for m, i in zip(data.models, per_test_ok))


def _named(diag, labels) -> list[str]:
    """The physical effects named: the decisions' (the diagnosis), or with ``--effects`` (no
    decisions) the asked-for effects whose drop-one test passes the rule."""
    if labels is None:
        return [d["effect"] for d in diag.decisions if d["status"] == "named" and d["effect"] != ErrorFrames.name]
    return [e.label for e in diag.selected.model.effects if not e.geometric
            and any(f["effect"] == e.name and f["joint"] == e.joint for f in diag.findings)]


def _nominal_setup(data, kinds) -> str:
    """The report's words for the set-up the nominal model fits."""
    return "the set-up (" + ", ".join(
        (["registration"] if any(m.frame == "tracker" for m in data.models) else [])
        + (["tool"] if any(m.uses_tool_point for m in data.models) else [])
        + [_NUISANCE_TEXT[k] for k in kinds if k in _NUISANCE_TEXT]) + ")"


def _report(robot, data, data_path, split: MeasureSplit, res, final: FinalFit, test_models, labels, effects,
            design_notes) -> dict:
    """report.json's content of a measurement file's run (the tracker run's keys and the kinds')."""
    diag, fitted, z = res.diagnosis, res.problem, res.z
    sel, kinds = diag.selected, [m.kind for m in data.models]
    models, held = measurement_model_rows(diag, fitted, test_models, kinds)
    with threadpool_limits(limits=1, user_api="blas"):   # small QRs, as in the diagnosis
        ident, _ = fitted.identify(z)
        by_kind = identifiable_by_kind(fitted, z)
    cov = coverage(robot, np.vstack([m.poses.q for m in data.models]), None)
    named = _named(diag, labels)
    report = {
        "data": str(data_path), "robot": robot.source_name, "tip": robot.tip, "n_poses": split.n_rows,
        "stations": list(data.stations), "kinds": kinds, "rows": split.n_rows, "held_out_rows": int(len(split.test)),
        "points_per_pose": data.n_points, "nominal_setup": _nominal_setup(data, kinds),
        "rule": {"min_rel_cv_gain": MIN_REL_GAIN, "f_test_alpha": ALPHA, "folds": FOLDS,
                 "test_fraction": split.test_fraction, "cv": diag.folds, "ties": TIE_RULE},
        "models": models, "findings": diag.findings, "decisions": diag.decisions,
        "outliers": _outliers(data, split, final),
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
        "train_mean_mm": {k: float(e.mean() * 1e3) for k, e in zip(kinds, fitted.errors(z)) if e.size},
        "held_out": held, "coverage": cov,
        "u95": (_heldout_u95(fitted, z, sel, diag.prior_scale, test_models, data.stations, cov)
                if any(m.poses.n for m in test_models) else None),
    }
    compare_with_nominal(report["models"])
    report["self_check"] = check_report(report)   # decisions against the models table: one number per model
    if labels is not None:
        report["effects_asked"] = effects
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
    target = MeasureTarget(fitted, free_z, sel.cv_m)
    w, sigma = reread_weights(target.distances(z), int(free_z.sum()), target.dims)
    unc, _ = problem_uncertainty(fitted, z, free_z, target.row_weights(w), _map_prior(sel.model, prior_scale, sigma),
                                 sel.cv_m)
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


def _map_prior(model: DiagnosisModel, prior_scale: float, sigma: float) -> Prior | None:
    """The diagnosis's MAP prior over the problem's z: the effects' stated sigmas at the weight
    ``prior_scale * sigma`` (None when the diagnosis chose no prior)."""
    return Prior(model.to_z(prior_sigma(model)), prior_scale * sigma) if prior_scale else None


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


def _write_result(out: Path, *, plots: bool, copy_meshes: bool, force: bool, report: dict, cal: Calibration,
                  predictions: str, inputs: dict, plot_args: tuple) -> dict:
    """The writer of a measurement file's :class:`Result`: calibration.json, predictions.csv,
    report.json, report.md, and with ``plots`` the plots
    (:func:`manipcal.report.measure_plots.write_measure_plots` on ``plot_args``: the diagnosis, the
    data, the held-out rows, the calibration, the seed) and report.html, which shows them (none
    without, as on tracker data), atomically as a set replacing the earlier one
    (:func:`manipcal.io.files.output_folder`). Returns the report written (a copy of ``report``
    with the plots' and the files' keys)."""
    from ..report.markdown import report_markdown
    from ..report.html import write_arm_report_html
    from ..report.measure_plots import write_measure_plots

    if copy_meshes:
        raise CalibrationError(f"{inputs['DATA']}: copy_meshes is for a tracker CSV's run (it writes calibrated.urdf); "
                               "a measurement CSV's writes none")
    report = copy.deepcopy(report)   # each write starts from the computed report
    with output_folder(out, command="calibrate", force=force, inputs=inputs) as tmp:
        cal.save(tmp / "calibration.json")
        (tmp / "predictions.csv").write_text(predictions)
        if plots:
            diag, data, test, cal_, seed = plot_args
            report["plots"] = write_measure_plots(tmp, report, diag, data, test, cal_, seed)
        # report.html embeds the plots: without them there is none (report.json says so)
        report["report_html"] = "report.html" if plots else None
        markdown = report_markdown(report, cal) + _markdown(report)
        (tmp / "report.json").write_text(json.dumps(report, indent=1, default=json_default) + "\n")
        (tmp / "report.md").write_text(markdown)
        if plots:
            write_arm_report_html(tmp, report=report, markdown=markdown)
        else:
            log.info("report.html not written: plots are disabled (it shows them)")
    return report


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
