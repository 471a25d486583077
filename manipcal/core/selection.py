"""What arms and bases share when they select effects: the nested F-test, the acceptance rule
and the fold logic.

Both diagnoses (:mod:`manipcal.diagnosis.search` for arms, :mod:`manipcal.mobile.diagnose` for
wheeled bases) grow a model greedily: a candidate effect joins when it passes a :class:`Rule`
on top of the effects already accepted. The rule's core is the same for both:

1. the nested least-squares F-test of the calibration residuals (:func:`f_test`) gives
   ``p < alpha``;
2. the cross-validated error drops by more than ``min_rel_gain`` of the current model's.

A base needs two more conditions, each a parameter of the same rule with its reason
(:data:`BASE_RULE`): an absolute CV gain (``min_gain``) and a jackknife z score (``min_z``).
Their reasons: path residuals of a run are strongly correlated (the error accumulates), so the
F-test counts far more independent residuals than there are and passes noise; the
Gauss-Newton standard deviation of such residuals is 5-7x too small on simulated runs with
wheel slip, the fold-to-fold scatter of the estimate is not.

Folds are whole **groups** dealt at random to ``k`` folds (:func:`group_folds`): a group never
straddles training and test. An arm's group is a block of consecutive poses (drift and
approach history do not leak between folds), a base's group is a run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

__all__ = ["f_test", "Rule", "ARM_RULE", "BASE_RULE", "Ladder", "climb", "group_folds",
           "block_folds", "fold_pairs"]


def f_test(rss0: float, rss1: float, p0: int, p1: int, m: int) -> tuple[float, float]:
    """Nested-model F statistic and its p-value.

    ``F = ((rss0 - rss1) / (p1 - p0)) / (rss1 / (m - p1))`` for a model of ``p1`` parameters
    containing one of ``p0``, on ``m`` scalar residuals.

    Parameters
    ----------
    rss0, rss1 : float
        Residual sums of squares of the smaller and the larger model [residual unit squared].
    p0, p1 : int
        Their numbers of fitted parameters.
    m : int
        Number of scalar residuals.

    Returns
    -------
    F, p : float
        ``(0, 1)`` when the test is undefined (no added parameter, a perfect fit, or no degree
        of freedom left).
    """
    if p1 <= p0 or rss1 <= 0 or m <= p1:
        return 0.0, 1.0
    F = ((rss0 - rss1) / (p1 - p0)) / (rss1 / (m - p1))
    return float(F), float(scipy.stats.f.sf(F, p1 - p0, m - p1))


@dataclass(frozen=True)
class Rule:
    """The acceptance rule of a candidate effect (module docstring).

    Attributes
    ----------
    alpha : float
        Significance level of the nested F-test.
    min_rel_gain : float
        The CV error must drop by more than this fraction of the current model's.
    min_gain : float
        And by more than this much (absolute, the CV error's unit); 0: no such condition.
    min_z : float
        And the estimate must be at least this many jackknife standard deviations from zero;
        0: no such condition.
    why : str
        Why the thresholds are what they are (written into reports).
    """

    alpha: float
    min_rel_gain: float
    min_gain: float = 0.0
    min_z: float = 0.0
    why: str = ""

    def passes(self, cv_new: float, cv_old: float, pval: float, z: float = np.inf) -> bool:
        """Whether a candidate with CV error ``cv_new`` (the current model: ``cv_old``),
        F-test p-value ``pval`` and jackknife z score ``z`` is accepted."""
        return not self.reasons(cv_new, cv_old, pval, z)

    def reasons(self, cv_new: float, cv_old: float, pval: float, z: float = np.inf,
                unit: str = "", scale: float = 1.0) -> list[str]:
        """Why a candidate is rejected (empty: accepted). ``scale`` and ``unit`` print the
        absolute gain (e.g. 1e3 and "mm" for errors in metres)."""
        why = []
        if not pval < self.alpha:
            why.append(f"F-test p = {pval:.3g} >= {self.alpha:g}")
        if not cv_new < cv_old * (1 - self.min_rel_gain):
            rel = (cv_old - cv_new) / cv_old if cv_old > 0 else 0.0
            why.append(f"CV gain {100 * rel:.1f} % < {100 * self.min_rel_gain:g} %")
        if self.min_gain > 0 and not cv_old - cv_new >= self.min_gain:
            why.append(f"CV gain {scale * (cv_old - cv_new):.3f} {unit} < "
                       f"{scale * self.min_gain:g} {unit}".replace("  ", " "))
        if self.min_z > 0 and not z >= self.min_z:
            why.append(f"|value| / jackknife std = {z:.2f} < {self.min_z:g}")
        return why

    def best_passing(self, candidates, cv_old: float):
        """The candidate to accept in a round of greedy selection: the least CV error among
        those that pass the rule (None when none does). A candidate that scores better but
        fails the rule does not block one that passes. Both diagnoses choose so (the arm's
        ladder adds its own preference among near-equal passing candidates).

        Parameters
        ----------
        candidates : iterable of dict
            Each with ``cv`` (CV error, the unit of ``cv_old``), ``p`` (F-test p-value) and
            optionally ``z`` (jackknife z score; inf when absent).
        cv_old : float
            The current model's CV error.

        Returns
        -------
        dict or None
        """
        passing = [c for c in candidates if self.passes(c["cv"], cv_old, c["p"], c.get("z", np.inf))]
        return min(passing, key=lambda c: c["cv"]) if passing else None

    def as_dict(self) -> dict:
        return {"f_test_alpha": self.alpha, "min_rel_cv_gain": self.min_rel_gain,
                "min_cv_gain": self.min_gain, "min_jackknife_z": self.min_z, "why": self.why}


#: The arm's rule (:mod:`manipcal.diagnosis.search`): 2 % CV gain and p < 1e-3.
ARM_RULE = Rule(alpha=1e-3, min_rel_gain=0.02,
                why="pose residuals are close to independent: the F-test and a 2 % CV gain")

#: The base's rule (:mod:`manipcal.mobile.diagnose`): the arm's F-test, a 5 % CV gain, at least
#: 0.1 mm (1e-4 m: below the motion capture's noise) and 4 jackknife sigmas.
BASE_RULE = Rule(alpha=1e-3, min_rel_gain=0.05, min_gain=1e-4, min_z=4.0,
                 why="path residuals are correlated (errors accumulate): the F-test counts far "
                     "more independent residuals than there are, and the Gauss-Newton std is "
                     "5-7x too small on simulated runs with slip; a 5 % and 0.1 mm CV gain and "
                     "4 jackknife sigmas over the grouped folds guard against noise-level effects")


@dataclass(frozen=True)
class Ladder:
    """What :func:`climb` found.

    Attributes
    ----------
    cv : float
        The final model's CV error (the unit of the scores).
    rounds : list of list of dict
        Every round's entries as scored (``cand``: the candidate), before any reason was added.
    rejected : list of dict
        The last round's entries, each with its ``reason`` (empty when the pool ran out).
    """

    cv: float
    rounds: list
    rejected: list


def climb(pool, score, accept, rule: Rule, cv_start: float, unit: str = "", scale: float = 1.0) -> Ladder:
    """The greedy ladder: each round scores every candidate left on top of the accepted ones and
    accepts the one :meth:`Rule.best_passing` picks, until none passes (or none is left).

    Parameters
    ----------
    pool : sequence
        The candidates.
    score : callable
        ``score(candidate, cv)`` -> dict: ``cv`` (its CV error), ``p`` (its F-test p-value) and
        optionally ``z`` (its jackknife z score), or ``reason`` for a candidate that cannot be
        scored (never accepted); ``cv`` is the current model's CV error. Other keys are kept.
    accept : callable
        ``accept(entry, cv)``: the picked entry joins the model (``cv``: the CV error before it).
    rule : Rule
    cv_start : float
        The CV error of the model the ladder starts from.
    unit, scale
        How :meth:`Rule.reasons` prints an absolute gain in the rejected entries' reasons.

    Returns
    -------
    Ladder
    """
    cv, rounds, pool = cv_start, [], list(pool)
    while pool:
        entries = [{**score(c, cv), "cand": c} for c in pool]
        rounds.append([dict(e) for e in entries])
        pick = rule.best_passing([e for e in entries if "reason" not in e], cv)
        if pick is None:
            for e in entries:
                if "reason" not in e:
                    e["reason"] = "; ".join(rule.reasons(e["cv"], cv, e["p"], e.get("z", np.inf),
                                                         unit=unit, scale=scale))
            return Ladder(cv, rounds, entries)
        accept(pick, cv)
        cv = pick["cv"]
        pool = [c for c in pool if c is not pick["cand"]]
    return Ladder(cv, rounds, [])


def group_folds(n_groups: int, k: int = 5, seed: int | None = 0) -> np.ndarray:
    """Fold of each group: the groups dealt round robin to ``k`` folds (so folds differ by at
    most one group), over a seeded random permutation or, with ``seed=None``, in their order.
    ``k`` is clipped to [2, n_groups].

    In order is for groups recorded in a designed sequence, a base's runs: OptiOdom sessions
    record the clockwise runs, then the counter-clockwise ones (or squares, then circles), so
    dealing them in order gives every fold a share of each kind, where a random deal can leave
    a fold's training part without one kind (on the simulated Sweeper session of
    tests/test_sweeper_sim.py one random deal in three did, and the wheelbase's CV gain went
    to -78 %). An arm's pose blocks have no such design and are dealt at random.

    Parameters
    ----------
    n_groups : int
        Number of groups (runs, pose blocks).
    k : int
        Requested number of folds.
    seed : int or None
        Seed of the permutation; None: the groups in their order.

    Returns
    -------
    ndarray of int, shape (n_groups,)
    """
    k = max(2, min(k, n_groups))
    order = np.arange(n_groups) if seed is None else np.random.default_rng(seed).permutation(n_groups)
    fold_of_group = np.empty(n_groups, dtype=int)
    fold_of_group[order] = np.arange(n_groups) % k
    return fold_of_group


def block_folds(n: int, k: int = 5, block: int = 10, seed: int = 0) -> np.ndarray:
    """Fold of each of ``n`` items cut into groups of ``block`` consecutive items
    (:func:`group_folds` with ``k`` and ``seed``).

    Returns
    -------
    ndarray of int, shape (n,)
    """
    n_blocks = int(np.ceil(n / block))
    return group_folds(n_blocks, k, seed)[np.arange(n) // block]


def fold_pairs(fold: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(train, test)`` index arrays for each fold label, in label order.

    Parameters
    ----------
    fold : array_like of int, shape (n,)
        Fold label of each item (:func:`group_folds`, :func:`block_folds`).

    Returns
    -------
    list of (ndarray, ndarray)
        Per label, the indices into ``fold`` of the training and the test items.
    """
    fold = np.asarray(fold)
    return [(np.flatnonzero(fold != f), np.flatnonzero(fold == f)) for f in np.unique(fold)]
