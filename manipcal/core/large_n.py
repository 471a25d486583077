"""Large data sets: the search on a subset of the training poses, plots on a subset (the final
fit's progress line is :func:`manipcal.core.progress.scope`).

Everything here applies only above a size no data set of the usual kind reaches (the IPA UR10's
largest series has 11,911 poses, the other benchmarks' simulations at most 3,000): below it a run is
exactly what it was.

**The search subset** (:data:`SEARCH_MAX_POSES`). The diagnosis compares models by their CV
errors and the F-test on the training poses. Above :data:`SEARCH_MAX_POSES` training poses it
runs on a seeded random :data:`SEARCH_MAX_POSES` of them, taken as whole blocks of
:data:`manipcal.diagnosis.search.CV_BLOCK` consecutive poses (the blocks its random folds hold out
together), and the selected model is then fitted on every pose (:func:`manipcal.pipeline.run.
run_calibrate`'s final fit). Why this size: a decision needs a CV gain of 2 % and more than the
standard error of the paired CV difference, which falls as 1 / sqrt(N); at 20,000 poses that
standard error is at most ~0.3 % of the CV error (measured on the 200,000 simulated iiwa poses of
``benchmarks/scale.py``, two hidden compliances: 0.0003-0.32 % over the 30 decisions of the
search), so more poses cannot turn a 2 % decision, and each 4-deg ripple knot (the most local
parameter tried) still has ~200 poses under it (poses spread over a 340-deg range). The cost is
what sets the bound: the search's linearisations hold (N, K, P) Jacobians, P up to ~600 columns
with the ripple candidates of a 7-joint arm, 20,000 x 6 x 600 x 8 B = 0.58 GB; without the bound
200,000 poses needed 5.4 GB and more than 5 minutes (main at d419255, issue 26). The report says
when the subset was used (:func:`search_note`).

**Plots** (:data:`PLOT_MAX_POSES`): a scatter of more than 20,000 points is a filled area and
costs its drawing time per point; the error and evidence plots and the 3-D scene then draw a
seeded random subset, and each PNG says so in small print (:func:`plot_note`), the scene in its
legend. The learning curve and every figure quoted use all poses.
"""
from __future__ import annotations

import numpy as np

#: Most training poses the diagnosis searches on (the module docstring says why this many).
SEARCH_MAX_POSES = 20_000
#: Most poses drawn in one scatter plot.
PLOT_MAX_POSES = 20_000
#: Poses per block of the search subset: the random CV folds' blocks
#: (:data:`manipcal.diagnosis.search.CV_BLOCK`, repeated here to keep this module free of the diagnosis).
BLOCK = 10


def search_subset(train: np.ndarray, seed: int, max_poses: int | None = None,
                  block: int = BLOCK) -> np.ndarray:
    """The training poses the search runs on: all of them up to ``max_poses``, else a seeded
    random set of whole blocks of ``block`` consecutive training poses, ``max_poses`` in all,
    in their order.

    Parameters
    ----------
    train : ndarray of int, shape (n,)
        Training pose indices (sorted).
    seed : int
        The run's seed (the held-out split's and the folds').

    Returns
    -------
    ndarray of int, shape (min(n, max_poses),)
        A subset of ``train``, sorted.
    """
    train = np.asarray(train)
    max_poses = SEARCH_MAX_POSES if max_poses is None else max_poses
    if len(train) <= max_poses:
        return train
    n_blocks = int(np.ceil(len(train) / block))
    keep = np.random.default_rng(seed + 104729).permutation(n_blocks)[: max_poses // block]
    pos = (np.sort(keep)[:, None] * block + np.arange(block)).ravel()
    return train[pos[pos < len(train)]]


def search_note(n_train: int, n_search: int) -> str | None:
    """The report's sentence on the search subset (None when every training pose was searched)."""
    if n_search >= n_train:
        return None
    return (f"the search (the models, their CV errors and decisions) ran on {n_search} of the {n_train} training "
            f"poses, a seeded random set of 10-pose blocks: above {n_search} poses more cannot turn its "
            "decisions (their CV standard error is a fraction of a percent, the rule asks for 2 %); the selected "
            "model was then fitted on all poses, and the held-out figures are on the held-out poses")


def plot_subset(idx: np.ndarray, seed: int = 0, max_poses: int | None = None) -> np.ndarray:
    """At most ``max_poses`` (:data:`PLOT_MAX_POSES`) of the poses ``idx`` for a scatter plot:
    all, or a seeded random subset in their order."""
    idx = np.asarray(idx)
    max_poses = PLOT_MAX_POSES if max_poses is None else max_poses
    if len(idx) <= max_poses:
        return idx
    return np.sort(np.random.default_rng(seed + 7).choice(idx, max_poses, replace=False))


#: The note every plot saved now carries (:func:`plot_note`), innermost last.
_PLOT_NOTES: list[str] = []


def plot_note(note: str | None, job):
    """``job`` (a callable) wrapped so that every PNG it saves (:func:`manipcal.io.files.save_png`)
    carries ``note`` in small print at its lower left corner (None: ``job`` itself)."""
    if not note:
        return job

    def noted(*args, **kw):
        _PLOT_NOTES.append(note)
        try:
            return job(*args, **kw)
        finally:
            _PLOT_NOTES.pop()
    return noted


def current_plot_note() -> str | None:
    """The note of the innermost :func:`plot_note` running (None outside one)."""
    return _PLOT_NOTES[-1] if _PLOT_NOTES else None
