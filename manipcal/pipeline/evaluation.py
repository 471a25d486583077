"""Evaluation of the fitted models beyond the diagnosis's own CV: the learning curve.

The report draws what this module computes (:mod:`manipcal.report.markdown` fits nothing): each
model of the diagnosis's ladder refitted on shares of the training poses and scored on the
held-out poses.
"""
from __future__ import annotations

import numpy as np

from ..core import progress
from ..errors import CalibrationError

__all__ = ["LC_MAX_FIT_POSES", "LC_REPEATS", "LC_SHARES", "learning_curve_data"]


LC_SHARES = (0.25, 0.4375, 0.625, 0.8125, 1.0)   # five training sizes, 25 % to 100 % of the training poses
LC_REPEATS = 3            # random subsets per share below 100 % (the whole set is one subset)
LC_MAX_FIT_POSES = 4000   # repeats x shares x ladder models x training poses above this: one repeat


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
    ``P / 3 + 5`` poses (``P`` its parameters), or whose fit fails, is skipped for that model.

    Returns
    -------
    list of dict
        One row per fit: ``model``, ``selected`` (bool), ``share``, ``train_poses``, ``repeat``,
        ``heldout_mean_mm``.
    """
    from ..arm.fitting import fit_model, prior_sigma
    from ..core.identify import Prior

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
            min_poses = int(np.ceil(len(st.x) / 3)) + 5
            w = st.state.row_weight
            prior = Prior(prior_sigma(st.model), st.state.scale) if st.state.scale > 0 else None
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
