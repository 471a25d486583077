"""Evaluation of the fitted models beyond the diagnosis's own CV: the models table's held-out
scores (of a tracker run and of a measurement run), the comparison with the nominal model, and
the learning curves.

The report draws what this module computes (:mod:`manipcal.report.markdown` fits nothing): each
model of the diagnosis's ladder refitted on shares of the training poses and scored on the
held-out poses.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core import progress
from ..errors import CalibrationError

__all__ = ["LC_MAX_FIT_POSES", "LC_REPEATS", "LC_SHARES", "base_prior", "compare_with_nominal", "errors_mm",
           "learned_row", "learning_curve_data", "measure_learning_curve", "measurement_model_rows", "min_fit_poses",
           "model_row"]


LC_SHARES = (0.25, 0.4375, 0.625, 0.8125, 1.0)   # five training sizes, 25 % to 100 % of the training poses
LC_REPEATS = 3            # random subsets per share below 100 % (the whole set is one subset)
LC_MAX_FIT_POSES = 4000   # repeats x shares x ladder models x training poses above this: one repeat


def base_prior(diag, model):
    """The unscaled prior the diagnosis fitted ``model`` under: its own (``diag.prior_of``, a
    fleet's under ``calibrate --prior``), else the effects' own."""
    from ..arm.fitting import prior_sigma
    from ..core.identify import Prior

    return diag.prior_of(model) if diag.prior_of is not None else Prior(prior_sigma(model), 0.0)


def min_fit_poses(model, prior) -> int:
    """Fewest poses of a refit: a third of the parameters the data must determine, plus 5; under
    an informative prior (its rows count as observations) those are registration and tool only."""
    n = model.head_size if prior.informative else len(model.space())
    return int(np.ceil(n / 3)) + 5


def learning_curve_data(diag, poses, p_meas: np.ndarray, train, test, seed: int,
                        rot_meas: np.ndarray | None = None) -> list[dict]:
    """Held-out mean error of every ladder model refitted on random shares of the training poses.

    Each model of ``diag.steps`` is refitted as the diagnosis fitted it: under its own state
    (:class:`manipcal.diagnosis.search.SearchState`: the robust weights of the poses drawn, its prior
    weight), from its fit on all training poses, with the measured orientations ``rot_meas``
    (N, 3, 3) when given (:func:`manipcal.arm.fitting.fit_model`), on :data:`LC_REPEATS` seeded
    random subsets of each share of :data:`LC_SHARES`, and scored on the held-out poses ``test``.
    At 100 % the subset is the whole training set and the point is that fit itself, so it is the
    models table's held-out figure. The cost is bounded: one repeat when ``len(train)`` times
    the number of models exceeds :data:`LC_MAX_FIT_POSES`. A share leaving a model fewer than
    ``P / 3 + 5`` poses (``P`` the parameters the data must determine: all of them, or under an
    informative prior such as a fleet's, :attr:`Diagnosis.prior_of`, registration and tool), or
    whose fit fails, is skipped for that model.

    Returns
    -------
    list of dict
        One row per fit: ``model``, ``selected`` (bool), ``share``, ``train_poses``, ``repeat``,
        ``heldout_mean_mm``.
    """
    from ..arm.fitting import fit_model

    train, test = np.asarray(train), np.asarray(test)
    repeats = LC_REPEATS if len(train) * len(diag.steps) <= LC_MAX_FIT_POSES else 1
    rng = np.random.default_rng(seed)
    picks = {}   # positions in ``train``; the same subsets for every model: the curves differ by the model
    for share in LC_SHARES:
        k = int(round(share * len(train)))
        for r in range(1 if k >= len(train) else repeats):
            picks[share, r] = np.sort(rng.choice(len(train), min(k, len(train)), replace=False))
    sub_test = poses.subset(test)
    rows = []
    with progress.bar(len(diag.steps) * len(picks), "learning curve: refitting the models", unit="fit") as bar:
        for st in diag.steps:
            prior = base_prior(diag, st.model)
            min_poses = min_fit_poses(st.model, prior)
            w = st.state.row_weight
            prior = replace(prior, scale=st.state.scale) if st.state.scale > 0 else None
            for (share, r), pos in picks.items():
                bar.update()
                if len(pos) < min_poses:
                    continue
                pick = train[pos]
                if len(pos) == len(train):
                    x = st.x   # the model's own fit: the models table's held-out figure
                else:
                    try:
                        x, _ = fit_model(st.model, poses.subset(pick), p_meas[pick], st.x, st.free,
                                         rot_meas=None if rot_meas is None else rot_meas[pick],
                                         row_weight=None if w is None else w[pos], prior=prior)
                    except (CalibrationError, np.linalg.LinAlgError):  # too few poses for this share
                        continue
                p, _ = st.model.evaluate(x, sub_test, jacobian=False)
                err = float(np.linalg.norm(p - p_meas[test], axis=1).mean() * 1e3)
                if np.isfinite(err):
                    rows.append(dict(model=st.name, selected=st is diag.selected, share=share,
                                     train_poses=len(pick), repeat=r, heldout_mean_mm=err))
    return rows


def measure_learning_curve(diag, data, test, outlier_rows, seed: int) -> list[dict]:
    """Held-out mean error of every ladder model refitted on random shares of the training rows
    (:func:`learning_curve_data` on the measurement layer).

    Each model of ``diag.steps`` is refitted as the diagnosis fitted it: under its own state (the
    robust weights of the rows drawn, its prior weight), from its fit on all training rows, with
    the directions its problem cannot see held (:meth:`Problem.fit`), on the seeded subsets of
    :data:`LC_SHARES`; and scored on the held-out rows not flagged as
    gross outliers, the mean over their observations, as the models table's held-out column (so
    the 100 % point, the model's own fit, is that figure). A share leaving a model fewer than
    ``P / 3 + 5`` rows (``P`` its parameters), or whose fit fails (a plane left with too few
    contacts), is skipped for that model.

    Returns
    -------
    list of dict
        As :func:`learning_curve_data`.
    """
    from ..arm.fitting import prior_sigma
    from ..core.identify import Prior

    steps = diag.steps
    fitted = steps[-1].model.problem
    # the training and held-out poses of each model, as the run's problems hold them
    per_train = [np.flatnonzero(~np.isin(i, test)) for i in data.index]
    per_test = [np.flatnonzero(np.isin(i, test) & ~np.isin(r, list(outlier_rows)))
                for i, r in zip(data.index, data.rows)]
    test_models = tuple(m.subset(i) for m, i in zip(data.models, per_test))
    n_tr = [len(i) for i in per_train]
    starts = np.cumsum([0] + n_tr)[:-1]
    N = int(sum(n_tr))
    if N != fitted.poses().n:
        raise CalibrationError(f"learning curve: {N} training rows, the diagnosis saw {fitted.poses().n}")
    repeats = LC_REPEATS if N * len(steps) <= LC_MAX_FIT_POSES else 1
    rng = np.random.default_rng(seed)
    picks = {}   # positions among the training poses; the same subsets for every model
    for share in LC_SHARES:
        k = int(round(share * N))
        for r in range(1 if k >= N else repeats):
            picks[share, r] = np.sort(rng.choice(N, min(k, N), replace=False))
    rows = []
    with progress.bar(len(steps) * len(picks), "learning curve: refitting the models", unit="fit") as bar:
        for st in steps:
            prob = st.model.problem
            z_st = st.model.to_z(st.x)
            held_out = prob.on(test_models)
            min_poses = int(np.ceil(len(st.x) / 3)) + 5
            w = st.state.row_weight
            prior = (Prior(st.model.to_z(prior_sigma(st.model)), st.state.scale) if st.state.scale > 0 else None)
            free = st.model.to_z(np.asarray(st.free, dtype=bool))
            for (share, r), pick in picks.items():
                bar.update()
                if len(pick) < min_poses:
                    continue
                if len(pick) == N:
                    z = z_st   # the model's own fit: the models table's held-out figure
                else:
                    sub = prob.subset([pick[(pick >= s) & (pick < s + n)] - s for s, n in zip(starts, n_tr)])
                    row_w = None
                    if w is not None:   # each row of a pose weighed as the pose
                        g = sub.cv_groups()
                        row_w = np.where(g >= 0, np.asarray(w)[pick][np.maximum(g, 0)], 1.0)
                    try:
                        z, _ = sub.fit(z_st, free & ~sub.fixed(), row_weight=row_w, prior=prior)
                    except (CalibrationError, np.linalg.LinAlgError, ValueError):   # too few rows of a kind
                        continue
                err = float(np.concatenate(held_out.errors(z)).mean() * 1e3)
                if np.isfinite(err):
                    rows.append(dict(model=st.name, selected=st is diag.selected, share=share,
                                     train_poses=len(pick), repeat=r, heldout_mean_mm=err))
    return rows


def errors_mm(model, x: np.ndarray, poses, p_meas: np.ndarray, learned=None) -> np.ndarray:
    """Distance errors [mm] of a fitted model (and a learned residual model on top), shape (N,)."""
    from ..arm.calibration import predicted_points
    return np.linalg.norm(predicted_points(model, x, poses, learned) - p_meas, axis=1) * 1e3


def model_row(st, poses, p_meas: np.ndarray, rot, test_ok: np.ndarray) -> dict:
    """A step's row of a tracker run's models table: its CV errors and its errors on the held-out
    poses ``test_ok`` [mm] (and their orientation errors [deg] where ``rot``, the measured probe
    orientations (N, 3, 3), were fitted).

    Parameters
    ----------
    st : manipcal.diagnosis.search.Step
    poses : PoseSet
        Every pose of the run; ``p_meas`` (N, 3) [m] their points.
    rot : ndarray, shape (N, 3, 3), or None
    test_ok : ndarray of int
        The held-out poses scored (the gross outliers left out).
    """
    from ..arm.fitting import rotation_residual

    row = {"name": st.name, "effects": ["registration", "tool"] + [e.label for e in st.model.effects],
           "n_params": int(st.free.sum()), "cv_mean_mm": st.cv_m * 1e3,
           "extrapolation_cv_mm": None if np.isnan(st.cv_region_m) else st.cv_region_m * 1e3}
    if not len(test_ok):
        row.update(test_mean_mm=None, test_max_mm=None)
        return row
    err = errors_mm(st.model, st.x, poses.subset(test_ok), p_meas[test_ok])
    row.update(test_mean_mm=float(err.mean()), test_max_mm=float(err.max()))
    if rot is not None:
        R, _ = st.model.evaluate_orientation(st.x, poses.subset(test_ok), jacobian=False)
        ang = np.degrees(np.linalg.norm(rotation_residual(rot[test_ok], R), axis=1))
        row.update(test_rot_mean_deg=float(ang.mean()), test_rot_max_deg=float(ang.max()))
    return row


def learned_row(sel, learned_tr, last: dict, poses, p_meas: np.ndarray, test_ok: np.ndarray) -> dict:
    """The models table's row of the selected step ``sel`` with the learned residual model
    ``learned_tr`` on top (``last``: the selected model's own row), scored as :func:`model_row`."""
    from ..arm.coverage import LEARNED_LABEL

    row = {"name": f"{sel.name} + learned", "effects": last["effects"] + [LEARNED_LABEL],
           # the learned model's own CV is an RMS per coordinate, not comparable: not quoted
           "n_params": int(sel.free.sum()) + int(np.size(learned_tr.coef_)), "cv_mean_mm": None}
    if len(test_ok):
        err = errors_mm(sel.model, sel.x, poses.subset(test_ok), p_meas[test_ok], learned_tr)
        row.update(test_mean_mm=float(err.mean()), test_max_mm=float(err.max()))
    else:
        row.update(test_mean_mm=None, test_max_mm=None)
    return row


def measurement_model_rows(diag, fitted, test_models, kinds) -> tuple[list[dict], dict]:
    """A measurement run's models table (each step's CV and held-out errors, per kind too) and the
    selected model's held-out errors per kind [mm]: ``(rows, {kind: {mean_mm, max_mm, n}})``.
    ``fitted`` is the measurement problem, ``test_models`` its held-out measurement models and
    ``kinds`` their kinds."""
    held, models = {}, []
    scored = any(m.poses.n for m in test_models)
    for st in diag.steps:
        row = {"name": st.name, "effects": ["registration", "tool"] + [m.kind for m in fitted.measurements]
               + [e.label for e in st.model.effects], "n_params": int(st.free.sum()),
               "cv_mean_mm": st.cv_m * 1e3,
               "extrapolation_cv_mm": None if np.isnan(st.cv_region_m) else st.cv_region_m * 1e3,
               "test_mean_mm": None, "test_max_mm": None}
        if scored:
            errs = st.model.problem.on(test_models).errors(st.model.to_z(st.x))
            e = np.concatenate(errs)
            row.update(test_mean_mm=float(e.mean() * 1e3), test_max_mm=float(e.max() * 1e3),
                       test_mean_by_kind_mm={k: float(v.mean() * 1e3) for k, v in zip(kinds, errs) if v.size})
            if st is diag.selected:
                held = {k: {"mean_mm": float(v.mean() * 1e3), "max_mm": float(v.max() * 1e3), "n": int(v.size)}
                        for k, v in zip(kinds, errs) if v.size}
        models.append(row)
    return models, held


def compare_with_nominal(models: list[dict]) -> list[dict]:
    """Mark, in place, the model rows that predict worse than the nominal one (the first row).

    Each row gets ``worse_than_nominal``: True when its held-out mean or its CV mean error is
    above the nominal model's, False when neither is, None when there is nothing to compare
    (no held-out poses and no CV error); and ``note``, the plain sentence saying so (None
    otherwise), which the report and the terminal summary print.

    Parameters
    ----------
    models : list of dict
        Rows with ``test_mean_mm`` and ``cv_mean_mm`` [mm] (None where not computed).

    Returns
    -------
    list of dict
        ``models``.
    """
    nominal = models[0]
    for m in models:
        worse, compared = [], False
        for key, what in (("test_mean_mm", "held-out mean"), ("cv_mean_mm", "CV mean")):
            a, b = m.get(key), nominal.get(key)
            if a is None or b is None:
                continue
            compared = True
            if a > b:
                worse.append(f"{what} {a:.4f} mm against the nominal's {b:.4f} mm")
        m["worse_than_nominal"] = bool(worse) if compared else None
        m["note"] = f"worse than the nominal model: {', '.join(worse)}" if worse else None
    return models
