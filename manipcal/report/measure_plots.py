"""The plots of ``calibrate`` on a measurement CSV (markers, plane and socket contacts, points):
the tracker run's plots (:func:`manipcal.report.markdown.write_plots`) on the measurement layer.

* the error plots (:func:`manipcal.report.markdown.write_error_plots`: ``error_histogram``,
  ``residual_components``, ``residual_vs_joint``) over the observations of the held-out rows
  (the training rows without any), gross outliers left out: each observation's error is its
  kind's (a marker's distance, a contact's distance to its plane or socket, a point's distance),
  its signed components those of :func:`manipcal.measurements.observed.observation_residuals`;
* the learning curve (:func:`manipcal.pipeline.evaluation.measure_learning_curve`), with held-out rows and at least 40
  training rows, as on tracker data;
* the evidence plot of every finding (:mod:`manipcal.report.evidence`, the tracker's own
  functions) drawn on the problem's arm part: each row's observed point and what was measured of
  it (:class:`manipcal.measurements.observed.ObservedArm`: a marker body's centroid, a contact's
  tip along its plane's normal or in its socket).

Each PNG has a CSV of the plotted data beside it (same stem); the findings get the evidence keys
and ``report["plot_data"]`` maps each PNG to its CSV, as on tracker data.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..effects.effect import effect_trait
from ..measurements.observed import ObservedArm, observation_residuals
from .forked import logged_job

log = logging.getLogger(__name__)

#: Below this many training rows no learning curve is drawn (as on tracker data).
LC_MIN_TRAIN = 40


def _split(n: int, test, rows, outlier_rows) -> np.ndarray:
    """``train`` / ``held out`` / ``outlier`` of each of ``n`` poses from their file positions
    ``test`` (bool, shape (n,)) and rows."""
    split = np.where(test, "held out", "train").astype(object)
    split[np.isin(rows, list(outlier_rows))] = "outlier"
    return split


def write_measure_plots(out: Path, report: dict, diag, data, test, cal, seed: int) -> list[str]:
    """Every plot of a measurement run (module docstring), each PNG with its CSV.

    Parameters
    ----------
    out : Path
        The folder written to (file by file, atomically).
    report : dict
        The run's report: its ``findings`` are copied and get the evidence keys, ``plot_data``,
        ``learning_curve_csv`` and ``self_check["learning_curve"]`` are added.
    diag : Diagnosis
        Of :func:`manipcal.measurements.diagnosis.diagnose_problem` (or ``explicit_problem``):
        its steps' models (:class:`~manipcal.measurements.diagnosis.DiagnosisModel`) are fitted on the
        training rows.
    data : MeasurementData
        The file read (every row).
    test : ndarray of int
        The held-out rows' positions among the file's data rows (0-based).
    cal : Calibration
        Its ``std`` gives the evidence plots' bands.
    seed : int
        Seeds the learning curve's subsets.

    Returns
    -------
    list of str
        The PNG names written (the error plots, the learning curve, then the evidence plots).
    """
    from .forked import ForkedJobs, relog, worker_count
    from .markdown import write_error_plots, write_learning_curve
    from ..viz.scene import import_pyplot
    from ..diagnosis.selfcheck import check_learning_curve

    plt = import_pyplot()
    sel = diag.selected
    models = tuple(data.models)
    pos, rows = np.concatenate(data.index), np.concatenate(data.rows)   # of each pose, models in turn
    outlier_rows = [o["row"] for o in report.get("outliers") or []]
    held = np.isin(pos, test)
    split = _split(len(pos), held, rows, outlier_rows)
    label = "held-out" if len(test) else "training"
    res, obs_pose = _observation_errors(diag, models, (split == "held out") if len(test) else (split == "train"))
    q = sel.model.problem.on(models).poses().q

    # independent plots as jobs, drawn by forked workers while this process refits the learning
    # curve (as on tracker data); what a job logs is logged again here, in job order
    report["findings"] = [dict(f) for f in report["findings"]]
    jobs = {"error": logged_job(write_error_plots, out, plt, res, rows[obs_pose], split[obs_pose], q[obs_pose],
                             sel.model.robot.joint_types(), label, count="observations")}
    evidence = _EvidenceJobs(out, report["findings"], sel, models, np.flatnonzero(held), outlier_rows, rows,
                             getattr(cal, "std", None))
    jobs.update(evidence.jobs)
    with ForkedJobs(jobs.values(), worker_count()) as run:
        lc = None
        if len(test) and int(np.count_nonzero(~held)) >= LC_MIN_TRAIN:
            log.info("learning curve: refitting every model of the ladder on random shares of the training rows")
            from ..pipeline.evaluation import measure_learning_curve

            lc = measure_learning_curve(diag, data, test, outlier_rows, seed)
        if lc:   # drawn here, while the workers still draw
            report["self_check"]["learning_curve"] = check_learning_curve(report, lc)
            write_learning_curve(out, plt, lc, sel.name, label)
            report["learning_curve_csv"] = "learning_curve.csv"
        done = {k: relog(v) for k, v in zip(jobs, run.results())}
    names = done["error"] + (["learning_curve.png"] if lc else []) + evidence.collect(done, report)
    report["plot_data"] = {p: p[:-4] + ".csv" for p in names}
    return names


def _observation_errors(diag, models, shown: np.ndarray):
    """Every ladder model's signed errors at the observations of the poses ``shown`` (bool, one
    per pose of ``models`` in turn), as :func:`manipcal.report.markdown.write_error_plots` takes
    them, and the pose of each observation."""
    res, obs_pose = [], None
    starts = np.cumsum([0] + [m.poses.n for m in models])[:-1]
    for st in diag.steps:
        parts = observation_residuals(st.model.problem.on(models), st.model.to_z(st.x))
        pose = np.concatenate([i + s for (i, _), s in zip(parts, starts)])
        keep = shown[pose]
        obs_pose = pose[keep]
        res.append(dict(name=st.name, selected=st is diag.selected, dp=np.vstack([d for _, d in parts])[keep],
                        drot=None))
    return res, obs_pose


class _EvidenceJobs:
    """The evidence plots of the findings, on the selected model's observed points at its training
    fit (:class:`~manipcal.measurements.observed.ObservedArm`), as jobs (``jobs``: key -> job);
    :meth:`collect` gives the findings and the report their keys."""

    def __init__(self, out, findings, sel, models, test_pos, outlier_rows, rows, std):
        from .evidence import (SelectedFit, evidence_plot_groups, write_evidence_plot, write_frame_evidence_plot,
                               write_geometry_evidence)

        everything = sel.model.problem.on(models)
        z = sel.model.to_z(sel.x)
        arm = ObservedArm(everything, z)
        x, poses, p_meas, robot = z[: len(everything.arm.space())], everything.poses(), arm.measured, arm.robot

        def error_frame(f):   # a finding of the geometry's error frames (not a joint offset)
            return effect_trait(f["effect"], "geometric", False) and effect_trait(f["effect"], "kind") == "frame"

        self.groups = evidence_plot_groups([f for f in findings if not error_frame(f)])
        self.frames = [f for f in findings if error_frame(f)]
        self.geometric = any(effect_trait(f["effect"], "geometric", False) for f in findings)
        fit = SelectedFit(arm, x, poses)
        if self.groups or self.frames or self.geometric:
            fit.computed()   # once, before the workers fork
        common = (poses, p_meas, test_pos, outlier_rows, rows)
        # the longest first (the workers end together): the error frames by their panels
        self.jobs = {("frame", i): logged_job(write_frame_evidence_plot, out, f, arm, x, robot, *common, std=std, fit=fit)
                     for i, f in sorted(enumerate(self.frames), key=lambda t: -int(t[1]["joint"]))}
        self.jobs.update({("group", i): logged_job(write_evidence_plot, out, g, arm, x, std, robot, *common, fit=fit)
                          for i, g in enumerate(self.groups)})
        if self.geometric:
            self.jobs["geometry"] = logged_job(write_geometry_evidence, out, arm, x, *common, fit)

    def collect(self, done: dict, report: dict) -> list[str]:
        """The PNGs written, in the tracker run's order; the findings (``report["findings"]``, as
        passed) get their keys, the report ``geometry_evidence``."""
        names = []
        for i, g in enumerate(self.groups):
            keys = done[("group", i)]
            if keys is not None:
                for f in g:
                    f.update(keys)
                names.append(keys["evidence_plot"])
        for i, f in enumerate(self.frames):
            keys = done[("frame", i)]
            if keys is not None:
                f.update(keys)
                names.append(keys["evidence_plot"])
        if self.geometric:
            report["geometry_evidence"] = done["geometry"]
            if report["geometry_evidence"]:
                names.append(report["geometry_evidence"]["plot"])
        return names
