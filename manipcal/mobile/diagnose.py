"""Diagnosis for wheeled bases: which physical effect makes the nominal odometry wrong.

As for arms: start from the nominal spec; every candidate effect (one wheel's diameter, the
wheelbase / centre distance, a wheel's mounting angle, the common scale) is tried on its own on
top of the effects already accepted; candidates are scored by the held-out path error over
grouped folds (a run is a group, so a held-out run is never seen by the fit).

**Acceptance rule.** Of a round's candidates, the best-scoring among those that pass
:data:`manipcal.core.selection.BASE_RULE` is accepted (as in the arm's ladder, :mod:`manipcal.diagnosis.search`
step 4): the nested least-squares F-test and the relative CV gain
of the arms' rule (:mod:`manipcal.core.selection`, the same F-test, the same rule, the same fold
logic), with the base's thresholds as the rule's parameters and their reasons:

1. F-test on the calibration residuals (``trace.residuals``) ``p < alpha`` (1e-3);
2. the cross-validated path RMS drops by more than ``min_rel_gain`` (5 %; the arms' 2 % is
   too lenient here because successive path residuals are correlated: the F-test counts m
   residuals where far fewer are independent, the CV gain guards against that);
3. the CV gain is at least ``min_gain`` (0.1 mm), below the ground-truth noise;
4. the estimate is at least ``min_z`` (4) jackknife standard deviations (over the grouped
   folds) from zero. The Gauss-Newton std of correlated path residuals is too small (about
   5-7x on simulated runs with wheel slip); the fold-to-fold scatter of the estimate is not.
   This removes noise-level "effects" that a lucky realisation of slip makes look useful.

Folds: whole runs dealt round robin to the folds in their recorded order
(:func:`manipcal.core.selection.group_folds`; the arms deal blocks of poses the same way, over a
random permutation).

The loop is the shared greedy ladder (:func:`manipcal.core.selection.climb`): it repeats until
no candidate passes; every candidate of the last round is recorded as rejected with its reason.
Reported values come from a joint refit of the accepted effects on all runs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CalibrationError
from ..core.selection import BASE_RULE, Rule, climb, f_test, fold_pairs, group_folds
from . import model as B
from ..effects.effect import effect_trait
from ..effects.wheels import effects_of
from . import trace as T

__all__ = ["Candidate", "candidates", "cv_score", "Diagnosis", "diagnose"]

#: The base's acceptance rule (module docstring).
RULE = BASE_RULE


@dataclass(frozen=True)
class Candidate:
    """One candidate effect: ``effect`` and, when it belongs to one, the 1-based ``wheel``."""

    effect: str
    wheel: int | None
    mask: np.ndarray

    @property
    def label(self) -> str:
        return self.effect if self.wheel is None else f"{self.effect}[wheel {self.wheel}]"


#: Effects the base diagnosis tries by default. ``reference_offset`` (where the tracked point
#: sits against the wheels' centre) joined in the second session: on omni3/square 221220201934
#: the diagnosis then names it with the third wheel's mounting angle (offset (-28, -33) mm, as
#: the trace calibration fits it), where without it a ``scale`` stood in; on the diff squares
#: it is rejected (0.05 jackknife sigma).
BASE_EFFECTS = ("wheel_diameter", "wheelbase", "wheel_mount_angle", "scale", "reference_offset")


def candidates(spec: B.BaseSpec, effects=BASE_EFFECTS) -> list[Candidate]:
    """The candidate effects of a base: the effect blocks of
    :func:`manipcal.effects.wheels.effects_of`, each a mask of the full space.

    ``wheel_diameter``, ``wheel_position`` (not tried by default: it duplicates the wheelbase and
    the reference offset) and (for omni wheels) ``wheel_mount_angle`` give one candidate per wheel;
    for fixed wheels the mounting angle is the common crab angle (one candidate: wheel 1's yaw,
    which :class:`manipcal.mobile.trace.TraceProblem` ties to every wheel's).
    """
    space = B.param_space(spec)
    all_fixed = all(w.kind == "fixed" for w in spec.wheels)
    out = []
    for eff in effects:
        blocks = effects_of(spec, [eff])
        if all_fixed and effect_trait(eff, "tied_on_fixed", False):
            blocks = blocks[:1]
            out.append(Candidate(eff, None, space.mask(eff, blocks[0].wheel)))
            continue
        out += [Candidate(eff, b.wheel, space.mask(eff, b.wheel)) for b in blocks]
    return out


@dataclass(frozen=True)
class Diagnosis:
    """Result of :func:`diagnose`.

    Attributes
    ----------
    findings : list of dict
        ``{"effect", "wheel", "value", "unit", "gain_mm", "evidence"}`` per accepted effect, in
        acceptance order; ``value`` [m, rad or 1] from the joint refit, ``gain_mm`` the drop of
        cross-validated path RMS when the effect was accepted.
    rejected : list of dict
        Every candidate of the final round with ``reason``.
    history : list of dict
        Per round, every candidate's scores.
    fit : TraceFit or None
        Joint refit of the accepted effects (None when nothing was accepted).
    cv_nominal_mm, cv_final_mm : float
        Cross-validated path RMS of the nominal and of the final model.
    """

    findings: list
    rejected: list
    history: list
    fit: object
    cv_nominal_mm: float
    cv_final_mm: float = field(default=float("nan"))


def cv_score(runs, spec, mask, folds, kw, track=None):
    """Held-out path RMS [m] over the folds (refit on each training part).

    With ``track`` (a mask over the full space), also the jackknife standard deviation of
    those parameters over the folds (grouped, so it sees the run-to-run scatter that the
    Gauss-Newton covariance of correlated path residuals misses).

    Parameters
    ----------
    runs : list of RunData
        The base's runs.
    spec : BaseSpec
        The nominal base.
    mask : ndarray of bool, shape (P,)
        The parameters refitted, over :func:`manipcal.mobile.model.param_space`.
    folds : list of (train, test)
        Indices into ``runs`` of each fold's training and held-out runs.
    kw : dict
        Keyword arguments of :func:`~manipcal.mobile.trace.calibrate_trace`.
    track : ndarray of bool, shape (P,), optional
        The parameters whose jackknife standard deviation is returned too.

    Returns
    -------
    float [m], or (float [m], ndarray) with ``track``
        The path RMS over every held-out run; with ``track``, also the jackknife standard
        deviation of the tracked parameters (their units).
    """
    sq, n = 0.0, 0
    xs = []
    for train, test in folds:
        tr = [runs[i] for i in train]
        te = [runs[i] for i in test]
        x = T.calibrate_trace(tr, spec, mask, **kw).x_full if mask.any() else \
            np.zeros(len(B.param_space(spec)))
        xs.append(x)
        for run, err in zip(te, T.run_errors(spec, x, te)):
            sq += err["path_rms_m"] ** 2 * len(run.pose)
            n += len(run.pose)
    rms = float(np.sqrt(sq / n))
    if track is None:
        return rms
    X = np.array(xs)[:, track]
    K = len(xs)
    jk = np.sqrt((K - 1) / K * np.sum((X - X.mean(axis=0)) ** 2, axis=0))
    return rms, jk


def diagnose(runs, spec: B.BaseSpec, *, effects=BASE_EFFECTS,
             n_folds: int = 5, rule: Rule = RULE, seed: int | None = None, mode: str = T.MODE,
             window: int = T.WINDOW, heading_weight: float = T.HEADING_WEIGHT,
             end_weight: float = 1.0) -> Diagnosis:
    """Greedy forward selection of base effects with grouped cross-validation.

    Parameters
    ----------
    runs : list of RunData
        At least 2 runs (the groups of the folds).
    spec : BaseSpec
        Nominal spec.
    effects : sequence of str
        Candidate effect names (see :func:`candidates`).
    n_folds : int
        Grouped folds (at most the number of runs).
    rule : Rule
        Acceptance rule (:data:`RULE`, see the module docstring); CV errors in metres.
    seed : int or None
        None (default): runs dealt to the folds in their recorded order (round robin, so each
        fold holds a share of every kind of run); an int: at random with that seed
        (:func:`manipcal.core.selection.group_folds`).
    mode, window, heading_weight, end_weight
        Residual definition of :mod:`manipcal.mobile.trace` (``trace.residuals``); a session
        calibration passes the one chosen on the calibration session
        (:func:`manipcal.mobile.tuning.diagnosis_residual`).

    Returns
    -------
    Diagnosis
    """
    if len(runs) < 2:
        raise CalibrationError(f"diagnosis needs at least 2 runs for grouped folds, got {len(runs)}")
    kw = dict(mode=mode, window=window, heading_weight=heading_weight, end_weight=end_weight)
    folds = fold_pairs(group_folds(len(runs), n_folds, seed))
    ladder = _Ladder(runs, spec, folds, kw)
    cv_nominal = cv_score(runs, spec, ladder.mask, folds, kw)
    # the shared ladder: the best CV among the candidates that pass the rule, as in the arm's
    climbed = climb(candidates(spec, effects), ladder.score, ladder.accept, rule, cv_nominal, unit="mm", scale=1e3)
    fit = T.calibrate_trace(runs, spec, ladder.mask, **kw) if ladder.mask.any() else None
    return Diagnosis(findings=_with_values(ladder.findings, fit, spec),
                     rejected=[_row(e) for e in climbed.rejected],
                     history=[[_row(e) for e in entries] for entries in climbed.rounds], fit=fit,
                     cv_nominal_mm=1e3 * cv_nominal, cv_final_mm=1e3 * climbed.cv)


def _row(entry: dict) -> dict:
    """A ladder entry as the diagnosis records it (without the candidate and the CV in metres)."""
    return {k: v for k, v in entry.items() if k not in ("cand", "cv")}


class _Ladder:
    """The state of one base diagnosis as it climbs :func:`manipcal.core.selection.climb`: the
    accepted parameters (``mask``), their count and the calibration residual's sum of squares
    (the F-test's nested model), and the findings in acceptance order."""

    def __init__(self, runs, spec: B.BaseSpec, folds, kw: dict):
        self.runs, self.spec, self.folds, self.kw = runs, spec, folds, kw
        self.mask = np.zeros(len(B.param_space(spec)), dtype=bool)
        r_nominal, _ = T.TraceProblem(spec, runs, self.mask, **kw).evaluate(np.zeros(0), jacobian=False)
        self.rss, self.n_params = float(r_nominal @ r_nominal), 0
        self.findings: list[dict] = []

    def score(self, cand: Candidate, cv_cur: float) -> dict:
        """Candidate ``cand`` on top of the accepted effects: its fit on every run, F-test,
        CV path RMS (``cv`` [m], ``cv_mm``) and jackknife z score; ``cv_cur`` [m] the current model's."""
        m1 = self.mask | cand.mask
        full = T.calibrate_trace(self.runs, self.spec, m1, **self.kw)
        row = {"effect": cand.effect, "wheel": cand.wheel}
        if len(full.space) - self.n_params <= 0:
            row.update(reason="not identifiable together with the accepted effects",
                       cv_mm=np.nan, rel_gain=0.0, p=1.0)
            return row
        rss1 = full.fit.rss
        F, p = f_test(self.rss, rss1, self.n_params, len(full.space), full.fit.residual.size)
        cv1, jk = cv_score(self.runs, self.spec, m1, self.folds, self.kw, track=cand.mask)
        value = full.x_full[cand.mask]
        z = float(np.min(np.abs(value) / np.maximum(jk, 1e-300)))
        row.update(cv_mm=1e3 * cv1, rel_gain=(cv_cur - cv1) / cv_cur, p=p, F=float(F), z=z,
                   rss=rss1, n_params=len(full.space), gain_mm=1e3 * (cv_cur - cv1))
        row["cv"] = row["cv_mm"] / 1e3
        return row

    def accept(self, best: dict, cv_cur: float) -> None:
        """The ladder's pick ``best`` joins the model (``cv_cur`` [m]: the CV before it)."""
        cand = best["cand"]
        self.mask |= cand.mask
        self.n_params, self.rss = best["n_params"], best["rss"]
        self.findings.append({"effect": cand.effect, "wheel": cand.wheel, "mask": cand.mask,
                              "gain_mm": best["gain_mm"],
                              "evidence": {"F": best["F"], "p": best["p"],
                                           "cv_before_mm": 1e3 * cv_cur, "cv_after_mm": best["cv_mm"],
                                           "rel_gain": best["rel_gain"], "z_jackknife": best["z"]}})


def _with_values(findings: list[dict], fit, spec: B.BaseSpec) -> list[dict]:
    """The findings with their values, standard deviations and units from the joint refit
    ``fit`` of the accepted effects (None: nothing accepted), in the report's keys."""
    if fit is not None:
        space = B.param_space(spec)
        for f in findings:
            idx = [i for i, nm in enumerate(fit.space.names) if f["mask"][space.index(nm)]]
            vals = fit.x[idx]
            f["value"] = float(vals[0]) if len(vals) == 1 else [float(v) for v in vals]
            f["std"] = float(fit.std[idx[0]]) if len(idx) == 1 else [float(fit.std[i]) for i in idx]
            f["unit"] = fit.space.params[idx[0]].unit if idx else ""
            f["evidence"]["std"] = f.pop("std")
    return [{k: f[k] for k in ("effect", "wheel", "value", "unit", "gain_mm", "evidence")} for f in findings]
