"""The experiments of section 3 (Tables 2-3, Figs. 2-3) of "Reduced Error Model for Learning-based
Calibration of Serial Manipulators" on any measured or simulated data set: study code, not library
(``python -m research.reproduce_reduced_error_model`` runs it). Moved out of
:mod:`manipcal.arm.learned` (issue 17): the library keeps the model, this folder the comparisons
made with it.
"""
from __future__ import annotations

import numpy as np

from manipcal.arm.model import ArmModel
from manipcal.effects import ErrorFrames, PoseSet, error_frame_names
from manipcal.arm.fitting import calibrate_model
from manipcal.arm.learned import ReducedErrorModel, base_residual
from manipcal.arm.robot import Robot

__all__ = ["compare_on_split", "training_size_study"]


def _distances(model: ArmModel, x, poses: PoseSet, p_meas, learned=None) -> np.ndarray:
    r = base_residual(model, x, poses, p_meas)
    if learned is not None:
        r = r - learned.predict(poses.q)
    return np.linalg.norm(r, axis=1)


def _poses(q, idx) -> PoseSet:
    return PoseSet(q[idx], np.zeros(len(idx), dtype=int))


def compare_on_split(robot: Robot, q: np.ndarray, p_meas: np.ndarray, train, test,
                     degrees=(2, 3, 4), error_models=("full", "rotxyz"), methods=("per_pose", "direct"),
                     on_geometry: bool = True, cv: int = 5, at_tool: bool = False, progress=None):
    """Held-out distance errors of the learned models and of the references (the reduced-error-model
    paper, Table 2).

    The data are registered first: nominal model + registration + tool (``calibrate_model`` on
    ``ArmModel(robot, ("0",), ())``) on the training poses, then every learned model is fitted
    on the base-frame residual of the training poses and scored on the test poses. The
    references are the nominal model itself and a geometric calibration (the identifiable set of
    full error frames, ``ErrorFrames``); with ``on_geometry`` every learned model is also fitted
    on the residual that the geometric calibration leaves (the ``learned`` effect's intended use).
    ``J_e`` is taken at the flange as in the reduced-error-model paper (12 / 25 functions on the
    iiwa), or at the calibrated reflector with ``at_tool``.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (N, n) [rad]
    p_meas : ndarray, shape (N, 3) [m]
        Measured points, one tracker station.
    train, test : ndarray of int
        Pose indices.
    progress : callable(str), optional
        Called with a line per step.

    Returns
    -------
    rows : list of dict
        ``base`` ("nominal"/"geometry"), ``error_model``, ``method``, ``degree``,
        ``n_functions``, ``mean_mm``, ``std_mm``, ``max_mm`` (``error_model`` is "-" for the
        reference rows).
    distances : dict
        ``(base, error_model, method, degree) -> ndarray (n_test,) [m]``, and the references
        under ``(base, "-", "-", 0)``.
    """
    say = progress or (lambda s: None)
    q = np.asarray(q, dtype=float)
    tr, te = _poses(q, train), _poses(q, test)
    nominal = ArmModel(robot, ("0",), ())
    x_nom, _, _ = calibrate_model(nominal, tr, p_meas[train])
    tool = tuple(float(v) for v in x_nom[6:9])
    point = tool if at_tool else None
    bases = {"nominal": (nominal, x_nom)}
    say(f"registered on {len(train)} poses; tool at {np.round(np.array(tool) * 1e3, 2).tolist()} mm")
    geometry = ArmModel(robot, ("0",), (ErrorFrames(tuple(error_frame_names(robot.n_joints, "full"))),))
    x_geo, _, ident = calibrate_model(geometry, tr, p_meas[train])
    bases["geometry"] = (geometry, x_geo)
    say(f"geometric calibration: {ident.n_identifiable - 9} identifiable error-frame components")

    rows, distances = [], {}

    def record(base, em, method, degree, nf, d):
        distances[(base, em, method, degree)] = d
        rows.append({"base": base, "error_model": em, "method": method, "degree": degree, "n_functions": nf,
                     "mean_mm": 1e3 * d.mean(), "std_mm": 1e3 * d.std(), "max_mm": 1e3 * d.max()})

    for base, (model, x) in bases.items():
        record(base, "-", "-", 0, 0, _distances(model, x, te, p_meas[test]))
    for base in (("nominal", "geometry") if on_geometry else ("nominal",)):
        model, x = bases[base]
        y_train = base_residual(model, x, tr, p_meas[train])
        for em in error_models:
            for method in methods:
                for degree in degrees:
                    est = ReducedErrorModel(robot=robot.source_name, tip=robot.tip, error_model=em,
                                            degree=degree, method=method, cv=cv, tool_in_tip=point)
                    est.fit(q[train], y_train)
                    d = _distances(model, x, te, p_meas[test], est)
                    record(base, em, method, degree, len(est.components_), d)
                    say(f"{base} + {em} {method} degree {degree}: held-out mean {1e3 * d.mean():.4f} mm")
    return rows, distances


def training_size_study(robot: Robot, q: np.ndarray, p_meas: np.ndarray, sizes, repeats: int = 25,
                        folds: int = 5, error_model: str = "rotxyz", degree: int = 3,
                        method: str = "per_pose", cv: int = 5, seed: int = 0, at_tool: bool = False,
                        progress=None):
    """Held-out distance errors against the training-set size (the reduced-error-model paper, Table
    3, Fig. 3).

    Each repeat shuffles the poses into ``folds`` folds (seeded); for each fold, the model is
    registered and fitted on the first ``size`` poses of the other folds and scored on the fold,
    so every pose is tested once per repeat. Registration as in :func:`compare_on_split`.

    Returns
    -------
    dict
        ``size -> ndarray (repeats * N,)`` of held-out distance errors [m].
    """
    say = progress or (lambda s: None)
    q = np.asarray(q, dtype=float)
    rng = np.random.default_rng(seed)
    nominal = ArmModel(robot, ("0",), ())
    out = {int(s): [] for s in sizes}
    for r in range(repeats):
        fold_of = np.empty(len(q), dtype=int)
        fold_of[rng.permutation(len(q))] = np.arange(len(q)) % folds
        order = rng.permutation(len(q))
        for f in range(folds):
            test = np.flatnonzero(fold_of == f)
            pool = order[fold_of[order] != f]
            for s in out:
                train = pool[:s]
                tr = _poses(q, train)
                x, _, _ = calibrate_model(nominal, tr, p_meas[train])
                est = ReducedErrorModel(robot=robot.source_name, tip=robot.tip, error_model=error_model,
                                        degree=degree, method=method, cv=cv,
                                        tool_in_tip=tuple(float(v) for v in x[6:9]) if at_tool else None)
                est.fit(q[train], base_residual(nominal, x, tr, p_meas[train]))
                out[s].append(_distances(nominal, x, _poses(q, test), p_meas[test], est))
        say(f"training-size study: repeat {r + 1}/{repeats} done")
    return {s: np.concatenate(v) for s, v in out.items()}
