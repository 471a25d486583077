"""The main job: measured poses in, report + calibration out.

``calibrate`` holds out part of the file for the report (blocks of consecutive poses, seeded),
runs the diagnosis (or fits the effects asked for) on the rest, scores every model of the ladder
on the held-out poses, then fits the selected model on *all* poses for ``calibration.json`` and
``calibrated.urdf``. All outputs are built in a temporary folder and moved into ``--out`` only
when every one of them is complete, so a failed run leaves no half set of files.
"""
from __future__ import annotations

import logging
import contextlib
import warnings
import copy
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..arm.model import ArmModel
from ..arm.calibration import Calibration
from ..arm.coverage import LEARNED_LABEL, coverage
from ..diagnosis.search import (ALPHA, MIN_REL_GAIN, TIE_RULE, Diagnosis, Step, free_columns, Linearised, block_findings,
                       default_folds, diagnose, fold_description, geometry_effects)
from ..effects import ErrorFrames, Transmission
from ..effects.effect import PoseSet, direction_from_order, registered_effects
from ..errors import CalibrationError, CalibrationWarning
from ..arm.fitting import calibrate_model, prior_sigma, stacked
from ..arm.uncertainty import fit_uncertainty, heldout_u95
from ..io.files import check_output_set, json_default, output_folder
from ..diagnosis.design import design_note_warning, still_joint_notes
from ..diagnosis.plausibility import check_arm_plausibility
from ..core.large_n import search_note, search_subset
from ..core import progress
from ..diagnosis.selfcheck import check_report
from ..io.tracker import TrackerData, check_enough_poses
from .evaluation import compare_with_nominal, errors_mm, learned_row, model_row
from .final import FinalFit, TrackerTarget, final_fit, step_prior, step_weights
from .result import Result

log = logging.getLogger(__name__)

#: Below this many poses no share is held out for the report: every pose goes to the fit (at 30
#: poses the held-out error of a simulated iiwa is 1.2-1.4x the noise floor, at 50 poses
#: 1.1-1.2x, at 100 poses 1.04-1.08x: below 100 a quarter taken away costs more than the figure
#: it buys), and the report says so.
HOLDOUT_MIN_POSES = 100

#: The effects ``--effects`` names by joint: every arm effect of the registry but the error
#: frames (the geometry, named as a whole), in their order of definition.
_PER_JOINT = {n: c for n, c in registered_effects("arm").items() if not (c.geometric and c.kind == "frame")}
EFFECT_NAMES = (ErrorFrames.name,) + tuple(_PER_JOINT) + (LEARNED_LABEL,)


def poses_from_data(data: TrackerData, stations: tuple[str, ...] | None = None) -> tuple[PoseSet, tuple[str, ...]]:
    """PoseSet and station names (in order of first appearance) of tracker data.

    Approach directions come from the ``dir`` columns, or from the pose order when absent.
    """
    if stations is None:
        seen: dict[str, None] = {}
        for s in data.station:
            seen.setdefault(str(s), None)
        stations = tuple(seen)
    unknown = sorted(set(map(str, data.station)) - set(stations))
    if unknown:
        raise CalibrationError(f"{data.source}: station(s) {unknown} are not in this calibration ({list(stations)})")
    idx = np.array([stations.index(str(s)) for s in data.station], dtype=int)
    direction = data.direction if data.direction is not None else direction_from_order(data.q)
    return PoseSet(q=data.q, station=idx, temp_c=data.temp_c, direction=direction), tuple(stations)


def split_blocks(n: int, test_fraction: float, seed: int, block: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Train and held-out indices: blocks of consecutive poses, a seeded share held out."""
    if test_fraction <= 0:
        return np.arange(n), np.arange(0)
    n_blocks = int(np.ceil(n / block))
    n_test = max(1, int(round(test_fraction * n_blocks)))
    test_blocks = np.random.default_rng(seed + 7919).choice(n_blocks, n_test, replace=False)
    is_test = np.isin(np.arange(n) // block, test_blocks)
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)


def parse_effects(text: str, n_joints: int, joint_types=None) -> list[str]:
    """``"geometry,compliance@2,transmission"`` -> labels, a bare per-joint name for every joint.

    Parameters
    ----------
    text : str
    n_joints : int
    joint_types : sequence of str, optional
        ``"revolute"`` / ``"prismatic"`` per joint (:meth:`Robot.joint_types`): a bare name of an
        effect periodic in a joint angle (``transmission``) then skips the prismatic joints; an
        explicit ``transmission@j`` on one is refused by :func:`build_effects`.

    Returns
    -------
    list of str
    """
    out = []
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise CalibrationError(f"--effects {text!r}: no effect named; expected comma-separated effects, e.g. "
                               "geometry,compliance@2 (or leave --effects out to run the diagnosis)")
    for item in items:
        name, _, joint = item.partition("@")
        if name not in EFFECT_NAMES:
            raise CalibrationError(f"--effects: unknown effect {name!r}; expected {', '.join(EFFECT_NAMES)}"
                                   " (per-joint ones as name@joint; compliance@j+mass adds the mass-distribution part)")
        if joint:
            joint, _, part = joint.partition("+")
            if not joint.isdigit() or not 1 <= int(joint) <= n_joints:
                raise CalibrationError(f"--effects: {item!r}: the joint must be 1..{n_joints}")
            if part and (name not in _PER_JOINT or part not in _PER_JOINT[name].parts):
                takes = [f"{n} (+{' or +'.join(c.parts)})" for n, c in _PER_JOINT.items() if c.parts]
                raise CalibrationError(f"--effects: {item!r}: only {', '.join(takes)} takes a part")
            out.append(item)
        elif name in _PER_JOINT:
            out += [f"{name}@{j}" for j in range(1, n_joints + 1)
                    if not (_PER_JOINT[name].angular and joint_types is not None
                            and joint_types[j - 1] == "prismatic")]
        else:
            out.append(name)
    return out


def build_effects(robot, poses: PoseSet, p_meas: np.ndarray, stations, labels, error_model: str = "full",
                  rot_meas: np.ndarray | None = None):
    """The nominal fit and the configured effects of an explicit ``--effects`` list.

    Parameters
    ----------
    labels : list of str
        From :func:`parse_effects` (``learned`` excluded).

    Returns
    -------
    nominal : ArmModel
    x0 : ndarray
        The nominal fit (registration + tool).
    effects : list of Effect
        Prepared on ``poses``; ``geometry`` expands to joint offsets + identifiable error frames.
    """
    nominal = ArmModel(robot, tuple(stations), (), orientation=rot_meas is not None)
    x0, _, _ = calibrate_model(nominal, poses, p_meas, rot_meas=rot_meas)
    effects = []
    if "geometry" in labels:
        effects += geometry_effects(nominal, poses, x0, error_model, rot_meas)
    return nominal, x0, effects + per_joint_effects(robot, poses, labels, effects)


def per_joint_effects(robot, poses: PoseSet, labels, present=()) -> list:
    """The per-joint effects of ``labels`` (``compliance@2+mass``, ``transmission@3``...), prepared
    on ``poses``; labels of other effects and those already in ``present`` are skipped.

    Raises
    ------
    CalibrationError
        An effect that cannot be fitted on these poses (:meth:`Effect.applicable`).
    """
    out, seen = [], {e.label for e in present}
    for lab in labels:
        name, _, j = lab.partition("@")
        if name in _PER_JOINT:
            j, _, part = j.partition("+")
            e = _PER_JOINT[name](int(j), part) if part else _PER_JOINT[name](int(j))   # a part: checked above
            if e.label in seen:
                continue
            why = e.applicable(poses, robot)
            if why:
                raise CalibrationError(f"--effects {lab}: {why}")
            out.append(e.prepare(robot, poses))
            seen.add(e.label)
    return out


def explicit_model_name(robot, effects, geometry: bool) -> str:
    """The name of an explicitly asked-for model: every block it holds, as ``--effects`` spells it.

    Parameters
    ----------
    robot : Robot
    effects : sequence of Effect
        From :func:`build_effects`.
    geometry : bool
        Whether ``geometry`` was asked for: its joint offsets and error frames (the effects up to
        the first ``ErrorFrames``) are named ``geometry``.

    Returns
    -------
    str
        E.g. ``"geometry + compliance@2"``; a per-joint effect on every joint it applies to by its
        bare name (``"joint_offset"``, ``"geometry + transmission"``); ``"nominal"`` for none.
    """
    rest = list(effects)
    if geometry:
        k = next((i for i, e in enumerate(rest) if isinstance(e, ErrorFrames)), -1)
        rest = rest[k + 1:]
    labels = [e.label for e in rest]
    types = robot.joint_types()
    parts = ["geometry"] if geometry else []
    for e in rest:
        cls = _PER_JOINT.get(e.name)
        every = None if cls is None else [f"{e.name}@{j}" for j in range(1, robot.n_joints + 1)
                                          if not (cls.angular and types[j - 1] == "prismatic")]
        if every and set(every) <= set(labels) and e.label in every:
            if e.name not in parts:
                parts.append(e.name)
        else:
            parts.append(e.label)
    return " + ".join(parts) or "nominal"


def _explicit(robot, poses, p_meas, stations, labels, error_model, folds, seed, rot_meas=None) -> Diagnosis:
    """Fit the asked-for effects without a search (still scored by the same CV)."""
    meas = {"rot_meas": rot_meas}
    nominal, x0, effects = build_effects(robot, poses, p_meas, stations, labels, error_model, rot_meas)
    fold = default_folds(poses.n, folds, seed)
    diag = Diagnosis(folds=fold_description(poses.n, folds))
    steps = [(nominal, x0)]
    if effects:
        model = nominal.with_effects(effects)
        x, _, _ = calibrate_model(model, poses, p_meas, np.concatenate([x0, np.zeros(len(model.space()) - len(x0))]),
                                  **meas)
        steps.append((model, x))
    for k, (model, x) in enumerate(steps):
        r, J = stacked(model, x, poses, p_meas, **meas)
        lin = Linearised(r, J, fold)
        free = free_columns(model, J)
        name = "nominal" if k == 0 else explicit_model_name(robot, model.effects, "geometry" in labels)
        diag.steps.append(Step(name, model, x, free, lin.cv(np.flatnonzero(free))))
        log.info(f"{diag.steps[-1].name}: CV error {diag.steps[-1].cv_m * 1e3:.4f} mm")
    if len(steps) > 1:  # what each asked-for block is worth: drop-one findings
        final = diag.steps[-1]
        diag.findings = block_findings(final.model, final.x, np.flatnonzero(final.free), lin, final.cv_m,
                                       r.size, robot, poses, physical=True)
    return diag


def _inputs(robot, data, prior=None) -> dict:
    """The inputs of a run, by the option that gave them: no output may be written over them."""
    return {"DATA": data.source, "--urdf": robot.urdf_path, **({"--prior": prior.source} if prior is not None else {})}


def run_calibrate(robot, data: TrackerData, out: str | Path, *, effects: str | None = None,
                  seed: int = 0, test_fraction: float | None = None, error_model: str = "full",
                  folds: int = 5, plots: bool = True, orientation: bool | None = None,
                  copy_meshes: bool = False, force: bool = False, prior=None) -> Result:
    """Calibrate ``robot`` on ``data`` and write the outputs to ``out``: :func:`calibrate_tracker`,
    then :meth:`Result.write <manipcal.pipeline.result.Result.write>` (parameters as they take them).

    ``out`` is checked first (an input in it, or a folder that is not a manipcal output without
    ``force``, is refused before any fit).
    """
    out = Path(out)
    check_output_set(out, force=force, inputs=_inputs(robot, data, prior))
    res = calibrate_tracker(robot, data, effects=effects, seed=seed, test_fraction=test_fraction,
                            error_model=error_model, folds=folds, orientation=orientation, prior=prior)
    return res.write(out, plots=plots, copy_meshes=copy_meshes, force=force)


# One BLAS thread, as in the diagnosis: its final fit and identifiability on all poses (71466 x 43 on
# the IPA UR10's series A) took 2-10x longer with two threads while other jobs shared the 2 cores.
@threadpool_limits.wrap(limits=1, user_api="blas")
def calibrate_tracker(robot, data: TrackerData, *, effects: str | None = None, seed: int = 0,
                      test_fraction: float | None = None, error_model: str = "full", folds: int = 5,
                      orientation: bool | None = None, prior=None) -> Result:
    """Calibrate ``robot`` on tracker ``data``: the diagnosis on the training poses, the held-out
    scores, the final fit on every pose, the report's figures; nothing is written
    (:meth:`Result.write <manipcal.pipeline.result.Result.write>` writes the outputs).

    Parameters
    ----------
    robot : Robot
    data : TrackerData
    effects : str, optional
        Comma-separated effects (``"geometry,compliance@2"``); the diagnosis when omitted.
    seed : int
        Seeds the held-out split and the CV folds.
    test_fraction : float, optional
        Share of the poses held out for the report (0: none). By default a quarter, none below
        :data:`HOLDOUT_MIN_POSES` poses.
    error_model : {"full", "rotxyz"}
    folds : int
    orientation : bool, optional
        Fit the measured probe orientations (``rx, ry, rz`` columns) as well as the positions;
        by default whenever the file has them (on the IPA UR10 positions alone leave the wrist
        nearly degenerate: a -8 deg joint-5 offset traded against e5 with 1.9 deg orientation
        error). Held-out figures stay position distances, with the orientation error beside them.
    prior : FleetPrior, optional
        A fleet's prior (:mod:`manipcal.fleet`): the diagnosis runs under it
        (:func:`manipcal.fleet.calibrate.diagnose_fleet`), fewer poses than parameters are
        allowed (the registration and tool still need theirs), and the report says which
        directions the data left to the prior and where the unit lies in its fleet.

    Returns
    -------
    Result

    Notes
    -----
    Each step is logged at INFO level on the ``manipcal`` logger (the command line shows them on
    stderr; ``-q`` silences them).
    """
    run = _prepare(robot, data, effects, seed, test_fraction, orientation, prior)
    diag = _search(robot, run, prior, folds, seed, error_model)
    design_notes = _design_notes(robot, diag, run.poses, run.rot, error_model, data.source)
    final_model, final = _final(robot, run, diag, prior)
    outliers = _outliers(run, final)
    # held-out figures leave out the rows flagged as gross outliers (listed in the report)
    test_ok = run.test[~final.outlier[run.test]] if len(run.test) else run.test
    models = [model_row(st, run.poses, run.data.p, run.rot, test_ok) for st in diag.steps]
    learned_tr = None   # the learned model fitted on the training poses (the report's figures and plots)
    if run.want_learned:
        learned_tr = _fit_learned(robot, diag.selected.model, diag.selected.x, run.poses_tr, run.p_tr, seed)
        models.append(learned_row(diag.selected, learned_tr, models[-1], run.poses, run.data.p, test_ok))
    cal = _calibration(robot, run, diag, final_model, final, seed, error_model, prior)
    check = _training_check(robot, run, diag, prior, test_ok)
    report = _tracker_report(robot, run, diag, models, outliers, design_notes, final, cal, check, folds)
    if prior is not None:   # which directions the data left to the fleet's prior, where the unit lies in its fleet
        _fleet_section(report, prior, cal, diag, final_model, final, run)
    # refuse to write a report that contradicts itself (a bug, raised as such)
    report["self_check"] = check_report(report, check.predicted_mm)
    compare_with_nominal(report["models"])  # every row says whether it predicts worse than the nominal
    writer = partial(_write_tracker_result, report=report, cal=cal, diag=diag, robot=robot, run=run, seed=seed,
                     u95=check.u95_train_fit, learned_tr=learned_tr, inputs=_inputs(robot, data, prior))
    return Result(report, cal, diag, writer)


@dataclass(frozen=True)
class TrackerRun:
    """A tracker file's poses, how a run splits them and what it fits.

    Attributes
    ----------
    data : TrackerData
    poses : PoseSet
        Every pose.
    stations : tuple of str
    labels : list of str or None
        ``--effects``' labels but ``learned`` (None: the diagnosis).
    want_learned : bool
        ``learned`` asked for.
    test_fraction : float
    holdout_note : str or None
        Why no pose is held out, when none is by default.
    train, test, search : ndarray of int
        The training poses, the held-out ones, and the training poses the search runs on
        (:func:`manipcal.core.large_n.search_subset`).
    orientation : bool
        Whether the probe orientations are fitted.
    rot : ndarray, shape (N, 3, 3), or None
        The measured orientations fitted (None without).
    """

    data: TrackerData
    poses: PoseSet
    stations: tuple
    labels: list | None
    want_learned: bool
    test_fraction: float
    holdout_note: str | None
    train: np.ndarray
    test: np.ndarray
    search: np.ndarray
    orientation: bool
    rot: np.ndarray | None

    @property
    def poses_tr(self) -> PoseSet:
        """The search's poses."""
        return self.poses.subset(self.search)

    @property
    def p_tr(self) -> np.ndarray:
        """The search's measured points (n, 3) [m]."""
        return self.data.p[self.search]

    @property
    def rot_tr(self) -> np.ndarray | None:
        """The search's measured orientations (n, 3, 3), or None."""
        return None if self.rot is None else self.rot[self.search]


def _labels(effects: str | None, robot) -> tuple[list[str] | None, bool]:
    """``--effects``' labels but ``learned`` (None without ``--effects``), and whether it asks for ``learned``."""
    labels = parse_effects(effects, robot.n_joints, robot.joint_types()) if effects else None
    want_learned = bool(labels and LEARNED_LABEL in labels)
    if labels is not None:
        labels = [lab for lab in labels if lab != LEARNED_LABEL]
    return labels, want_learned


def _check_poses(robot, data: TrackerData, labels, prior) -> None:
    """Enough poses for the largest model a run may fit (registration + tool + 6 per joint), or
    under a fleet's prior, which holds the effects, for the set-up only."""
    if prior is None:
        check_enough_poses(data, 3 + 6 * robot.n_joints, "of the geometric model (tool and error frames)", per_station=6)
        return
    prior.check_robot(robot)
    if labels is not None:
        raise CalibrationError("--prior: the diagnosis runs under the fleet's prior; leave --effects out")
    check_enough_poses(data, 3, "of the tool (the fleet's prior holds the effects)", per_station=6)


def _holdout(data: TrackerData, test_fraction: float | None, seed: int):
    """``(test_fraction, holdout_note, train, test)``: a quarter held out by default, none below
    :data:`HOLDOUT_MIN_POSES` poses (the note says why)."""
    holdout_note = None
    if test_fraction is None:
        test_fraction = 0.25 if data.n >= HOLDOUT_MIN_POSES else 0.0
        if not test_fraction:
            holdout_note = (f"no poses held out: {data.n} poses are fewer than {HOLDOUT_MIN_POSES}, every one goes to "
                            "the fit; the errors quoted are cross-validated (set --test-fraction to hold some out)")
    if not 0.0 <= test_fraction < 1.0:
        raise CalibrationError(f"test fraction: expected a share in [0, 1), got {test_fraction!r}")
    train, test = split_blocks(data.n, test_fraction, seed)
    if len(test) and len(train) < 0.5 * data.n:
        raise CalibrationError(f"{data.source}: test fraction {test_fraction} leaves too few training poses")
    return test_fraction, holdout_note, train, test


def _prepare(robot, data: TrackerData, effects, seed, test_fraction, orientation, prior) -> TrackerRun:
    """The run's options checked and its poses split (:class:`TrackerRun`)."""
    poses_all, stations = poses_from_data(data)
    labels, want_learned = _labels(effects, robot)
    _check_poses(robot, data, labels, prior)
    test_fraction, holdout_note, train, test = _holdout(data, test_fraction, seed)
    # above large_n.SEARCH_MAX_POSES training poses the search runs on a subset of them (the report says so)
    search = search_subset(train, seed)
    if orientation is None:  # default: use the probe orientations when the file has them
        orientation = data.rot is not None
    if orientation and data.rot is None:
        raise CalibrationError(f"{data.source}: --orientation needs the rx, ry, rz columns")
    log.info(f"{data.source}: {data.n} poses, {len(stations)} station(s); {len(train)} for training, "
             f"{len(test)} held out for the report" + (f"; the search on {len(search)} of the training poses"
                                                        if len(search) < len(train) else ""))
    return TrackerRun(data, poses_all, stations, labels, want_learned, test_fraction, holdout_note, train, test,
                      search, bool(orientation), data.rot if orientation else None)


def _search(robot, run: TrackerRun, prior, folds: int, seed: int, error_model: str) -> Diagnosis:
    """The diagnosis on the search's poses: under a fleet's prior, the search, or the asked-for effects."""
    if prior is not None:
        from ..fleet.calibrate import diagnose_fleet
        return diagnose_fleet(prior, robot, run.poses_tr, run.p_tr, run.stations, folds=folds, seed=seed,
                              error_model=error_model, rot_meas=run.rot_tr)
    if run.labels is None:
        return diagnose(robot, run.poses_tr, run.p_tr, run.stations, folds=folds, seed=seed, error_model=error_model,
                        rot_meas=run.rot_tr)
    return _explicit(robot, run.poses_tr, run.p_tr, run.stations, run.labels, error_model, folds, seed, run.rot_tr)


def _final(robot, run: TrackerRun, diag: Diagnosis, prior) -> tuple[ArmModel, FinalFit]:
    """The selected model on all poses (:func:`manipcal.pipeline.final.final_fit`), fitted as the
    diagnosis fitted it on the training poses: under the step's own state (:func:`step_weights`,
    :func:`step_prior`). Returns the model (its transmission ranges widened to all poses,
    :func:`with_ranges_of`) and the fit."""
    sel = diag.selected
    log.info(f"final fit of '{sel.name}' on all {run.data.n} poses")
    final_model = with_ranges_of(sel.model, robot, run.poses)
    base_prior = None if prior is None else prior.prior(final_model)   # the fleet's, unscaled
    target = TrackerTarget(final_model, run.poses, run.data.p, run.rot, prior_scale=diag.prior_scale, cv_m=sel.cv_m,
                           base_prior=base_prior)
    weights = step_weights(target.distances(sel.x), sel.state, run.search)
    with progress.scope(f"final fit on {run.data.n} poses"):
        final = final_fit(target, sel.x, weights, step_prior(prior_sigma(final_model), sel.state, base_prior))
    return final_model, final


def _outliers(run: TrackerRun, final: FinalFit) -> list[dict]:
    """The rows the final fit flags as gross, each with its residual and split, logged."""
    held = np.isin(np.arange(run.data.n), run.test)
    outliers = [{"row": int(run.data.rows[i]), "residual_mm": float(final.distance[i] * 1e3),
                 "split": "held out" if held[i] else "train"} for i in np.flatnonzero(final.outlier)]
    if outliers:
        log.info(f"{len(outliers)} row(s) with gross residuals, left out of the final fit: "
                 + ", ".join(f"row {o['row']} ({o['residual_mm']:.2f} mm)" for o in outliers[:10])
                 + (" ..." if len(outliers) > 10 else ""))
    return outliers


def _calibration(robot, run: TrackerRun, diag: Diagnosis, final_model, final: FinalFit, seed: int, error_model: str,
                 prior) -> Calibration:
    """calibration.json: the final fit, the learned model on it (asked for), the coverage of its
    drivers over all poses and its uncertainty; checked for plausibility (the wrong robot or units)."""
    data = run.data
    learned = _fit_learned(robot, final_model, final.x, run.poses, data.p, seed) if run.want_learned else None
    ident = final.detail[1]
    info = {"data": str(data.source), "n_poses": int(data.n), "n_train_report": int(len(run.train)),
            "n_search": int(len(run.search)),
            "orientation": run.orientation,
            "n_test_report": int(len(run.test)), "seed": seed, "error_model": error_model,
            "fit_mean_all_mm": float(errors_mm(final_model, final.x, run.poses, data.p).mean()),
            "identifiable": int(ident.n_identifiable), "eliminated": ident.eliminated_names(),
            **({"fleet_prior": str(prior.source)} if prior is not None else {}),
            "joint_range_rad": np.column_stack([data.q.min(axis=0), data.q.max(axis=0)]).tolist()}
    cov = coverage(robot, data.q, data.temp_c)  # the drivers' ranges over the poses of the final fit
    cal = Calibration(final_model, final.x, final.std, info, learned, cov, final.uncertainty)
    check_arm_plausibility(cal, diag.steps[0].cv_m, data.source)   # the wrong robot or units: no findings
    return cal


@dataclass(frozen=True)
class TrainingCheck:
    """The training-pose calibration (the one predictions.csv shows) against the held-out poses.

    Attributes
    ----------
    u95_train_fit : ndarray, shape (N,) [m]
        Its u95 at every pose.
    predicted_mm : float or None
        The held-out mean error by its own predict [mm] (None without held-out poses).
    u95 : dict or None
        :func:`manipcal.arm.uncertainty.heldout_u95` on the held-out poses.
    """

    u95_train_fit: np.ndarray
    predicted_mm: float | None
    u95: dict | None


def _training_check(robot, run: TrackerRun, diag: Diagnosis, prior, test_ok: np.ndarray) -> TrainingCheck:
    """u95 of the training-pose fit, checked on the held-out poses ``test_ok``."""
    sel, data = diag.selected, run.data
    unc = fit_uncertainty(sel.model, sel.x, run.poses_tr, run.p_tr, sel.free, diag.prior_scale, run.rot_tr, sel.cv_m,
                          prior=None if prior is None else prior.prior(sel.model))
    cal_tr = Calibration(sel.model, sel.x, coverage=coverage(robot, data.q[run.search], None if data.temp_c is None
                                                             else data.temp_c[run.search]), uncertainty=unc)
    u95_train_fit = cal_tr.u95(data.q, station=data.station, temp_c=data.temp_c, direction=run.poses.direction)
    if not len(test_ok):
        return TrainingCheck(u95_train_fit, None, None)
    p_pred = cal_tr.predict(data.q[test_ok], station=data.station[test_ok],
                            temp_c=None if data.temp_c is None else data.temp_c[test_ok],
                            direction=None if run.poses.direction is None else run.poses.direction[test_ok])
    predicted_mm = float(np.linalg.norm(p_pred - data.p[test_ok], axis=1).mean() * 1e3)
    return TrainingCheck(u95_train_fit, predicted_mm, heldout_u95(cal_tr, run.poses.subset(test_ok), data.p[test_ok]))


def _tracker_report(robot, run: TrackerRun, diag: Diagnosis, models, outliers, design_notes, final: FinalFit,
                    cal: Calibration, check: TrainingCheck, folds: int) -> dict:
    """report.json's content of a tracker run (before the fleet's section and the self-check)."""
    sel, ident = diag.selected, final.detail[1]
    return {
        "data": str(run.data.source), "robot": robot.source_name, "tip": robot.tip,
        "n_poses": int(run.data.n), "stations": list(run.stations),
        "rule": {"min_rel_cv_gain": MIN_REL_GAIN, "f_test_alpha": ALPHA, "folds": folds,
                 "test_fraction": run.test_fraction,
                 "cv": diag.folds or fold_description(len(run.search), folds), "ties": TIE_RULE},
        "holdout_note": run.holdout_note,
        "search_note": search_note(len(run.train), len(run.search)),
        "n_search": int(len(run.search)),
        "models": models,
        "findings": diag.findings,
        "decisions": diag.decisions,
        "outliers": outliers,
        "prior": {"scale_sigmas": diag.prior_scale, "noise_sigma_mm": diag.sigma_m * 1e3,
                  "sigma": {nm: float(v) for nm, v in zip(sel.model.space().names, prior_sigma(sel.model))
                            if np.isfinite(v)}},
        "rejected": diag.rejected,
        "suggestions": diag.suggestions,
        "suggested_effects": suggested_effects(sel.model, diag.suggestions),
        "selected": sel.name,
        "identifiability": {"n_identifiable": int(ident.n_identifiable),
                            "eliminated": ident.folds_into(atol=1e-6), "design_notes": design_notes},
        "coverage": cal.coverage,
        "u95": check.u95,
    }


def _fleet_section(report: dict, prior, cal: Calibration, diag: Diagnosis, final_model, final: FinalFit,
                   run: TrackerRun) -> None:
    """Add to ``report`` which directions the data left to the fleet's prior and where the unit
    lies in its fleet (:func:`manipcal.fleet.calibrate.fleet_section`)."""
    from ..fleet.calibrate import fleet_section
    _, J_all = stacked(final_model, final.x, run.poses, run.data.p, rot_meas=run.rot)
    w_all = np.where(final.outlier, 0.0, 1.0)
    report["fleet"] = fleet_section(prior, cal, diag, (J_all * w_all[:, None, None]).reshape(-1, J_all.shape[2]),
                                    np.sort(final.detail[1].kept))
    report["prior"]["fleet"] = prior.source


def _write_tracker_result(out: Path, *, plots: bool, copy_meshes: bool, force: bool, report: dict, cal, diag,
                          robot, run: TrackerRun, seed: int, u95, learned_tr, inputs) -> dict:
    """The writer of a tracker run's :class:`Result`: each write starts from the computed report
    (it adds the plots' and the files' keys) and returns the report written."""
    written = copy.deepcopy(report)
    _write_outputs(out, written, cal, diag, robot, run.poses, run.data, run.search, run.test, plots, seed,
                   copy_meshes=copy_meshes, u95=u95, learned_tr=learned_tr, force=force, inputs=inputs)
    return written


def _design_notes(robot, diag: Diagnosis, poses: PoseSet, rot, error_model: str, source) -> list[dict]:
    """The joints the poses do not move and what they cost (:func:`manipcal.diagnosis.design.still_joint_notes`,
    the geometry as the diagnosis chooses it on the nominal fit), each also a :class:`CalibrationWarning`."""
    nominal = diag.steps[0]

    def geometry(p, r):
        return {nm for e in geometry_effects(nominal.model, p, nominal.x, error_model, r) for nm in e.space().names}

    notes = still_joint_notes(robot, poses, geometry, rot)
    for note in notes:
        warnings.warn(CalibrationWarning(design_note_warning(source, note)), stacklevel=3)
    return notes


def with_ranges_of(model: ArmModel, robot, poses: PoseSet) -> ArmModel:
    """``model`` for a fit on ``poses``: its transmission effects' ranges (to which q is clamped,
    :class:`manipcal.effects.Transmission`) prepared on them; the parameter layout is unchanged.
    The final fit sees all poses, so the ranges the diagnosis's training poses gave widen to them."""
    return model.with_effects([e.prepare(robot, poses) if isinstance(e, Transmission) else e for e in model.effects])


def suggested_effects(model, suggestions: list) -> str | None:
    """The ``--effects`` value that fits the selected model plus the suggested effects.

    ``geometry`` stands for the joint offsets and error frames; the physical effects keep their
    labels (``compliance@2+mass``). ``None`` without suggestions.
    """
    if not suggestions:
        return None
    labels = []
    for e in model.effects:
        label = ErrorFrames.name if e.geometric else e.label
        if label not in labels:
            labels.append(label)
    return ",".join(labels + [s["candidate"] for s in suggestions])


def _fit_learned(robot, model, x, poses, p_meas, seed):
    """The polynomial error model of "Reduced Error Model for Learning-based Calibration of Serial
    Manipulators" on the residual that the physical model leaves (base frame).

    Direct variant, full error model, degree 2: on simulated compliant iiwa data fitted on top of
    geometry it was the best of the grid of the paper's Table 2 (docs/reduced_error_model); linear
    error frames.
    """
    from ..arm.learned import ReducedErrorModel, base_residual

    log.info('learned: fitting the polynomial error model of "Reduced Error Model for Learning-based '
        'Calibration of Serial Manipulators" on the residual')
    S = len(model.stations)
    tool = tuple(float(v) for v in x[6 * S: 6 * S + 3])
    # linear error frames (the reduced-error-model paper, eq. 9 as fitted): with a reflector ~0.1 m
    # off the flange some error functions are near-null combinations that rigid (SVD/exp) frames
    # amplify (IPA UR10: 35 mm)
    est = ReducedErrorModel(robot=str(robot.urdf_path), tip=robot.tip, error_model="full", degree=2,
                            method="direct", tool_in_tip=tool, rotation="linear", random_state=seed)
    return est.fit(poses.q, base_residual(model, x, poses, p_meas))


def _write_outputs(out, report, cal, diag, robot, poses, data, train, test, plots, seed,
                   copy_meshes=False, u95=None, learned_tr=None, force=False, inputs=None):
    from ..report.markdown import write_plots, report_markdown
    from ..report.html import arm_scene_job, write_arm_report_html
    from ..io.urdf_export import write_calibrated_urdf

    # the whole set or none of it, replacing the earlier one: a failed run leaves it as it was (and
    # the scene's worker, ended first, writes nothing there after)
    with output_folder(out, command="calibrate", force=force, inputs=inputs) as tmp, contextlib.ExitStack() as workers:
        cal.save(tmp / "calibration.json")
        try:
            report["calibrated_urdf_meshes"] = write_calibrated_urdf(cal, tmp / "calibrated.urdf",
                                                                     copy_meshes=copy_meshes)
            report["calibrated_urdf"] = "calibrated.urdf"
        except CalibrationError as exc:
            report["calibrated_urdf"] = None
            report["calibrated_urdf_why_not"] = str(exc)
        if robot.kinematics is not None:   # a UR kinematics nominal: the driver's file, calibrated
            from ..io.ur_kinematics import write_calibrated_kinematics
            report["calibrated_kinematics"] = write_calibrated_kinematics(cal, tmp / "calibrated_kinematics.yaml")
        _write_predictions(tmp / "predictions.csv", diag, robot, poses, data, test, u95)
        # the 3-D scene, drawn by a worker process while the plots are
        scene = workers.enter_context(arm_scene_job(tmp, report)) if plots else None
        if plots:
            report["plots"] = write_plots(tmp, report, diag, cal, robot, poses, data, train, test, seed,
                                          learned=learned_tr)
        # report.html embeds the plots: without them there is none (report.json says so)
        report["report_html"] = "report.html" if plots else None
        markdown = report_markdown(report, cal)
        (tmp / "report.json").write_text(json.dumps(report, indent=1, default=json_default) + "\n")
        (tmp / "report.md").write_text(markdown)
        if plots:
            write_arm_report_html(tmp, report=report, markdown=markdown, scene=scene)
        else:
            log.info("report.html not written: plots are disabled (it shows them)")


def _write_predictions(path, diag, robot, poses, data, test, u95=None) -> None:
    """Per pose: joints, measured point, nominal and selected-model predictions (both fitted on the
    training poses of the report, so held-out rows show true prediction errors) [mm], and the
    selected model's ``u95_mm`` when given (``u95`` [m], shape (N,))."""
    nominal, sel = diag.steps[0], diag.selected
    p_nom, _ = nominal.model.evaluate(nominal.x, poses, jacobian=False)
    p_cal, _ = sel.model.evaluate(sel.x, poses, jacobian=False)
    split = np.full(data.n, "train", dtype=object)
    split[test] = "test"
    n = robot.n_joints
    header = [f"q{j}" for j in range(1, n + 1)] + ["station", "x", "y", "z", "x_nom", "y_nom", "z_nom",
                                                   "x_cal", "y_cal", "z_cal", "err_nom_mm", "err_cal_mm", "split"]
    if u95 is not None:
        header.append("u95_mm")
    e_nom = np.linalg.norm(p_nom - data.p, axis=1) * 1e3
    e_cal = np.linalg.norm(p_cal - data.p, axis=1) * 1e3
    # the same text as value by value (repr of each float), from whole columns: 200,000 rows 3x faster
    q = data.q.astype(float).tolist()
    pts = (np.concatenate([data.p, p_nom, p_cal], axis=1) * 1e3).tolist()
    tail = np.column_stack([e_nom, e_cal]).tolist()
    u = None if u95 is None else (np.asarray(u95, dtype=float) * 1e3).tolist()
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(header) + "\n")
        for k in range(data.n):
            line = (",".join(map(repr, q[k])) + f",{data.station[k]}," + ",".join(map(repr, pts[k])) + ","
                    + ",".join(map(repr, tail[k])) + f",{split[k]}")
            fh.write(line + (f",{u[k]!r}\n" if u is not None else "\n"))
