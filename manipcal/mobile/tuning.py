"""Hyper-parameters of the trace fit, chosen on the calibration session only.

What the trace fit of :mod:`manipcal.mobile.trace` needs besides the data -- the weight of
heading against position (``heading_weight``), the weight of each run's end point against its
path (``end_weight``) and which effects beyond the wheel diameters and the wheelbase it fits (a
differential drive's crab angle, the tracked-point offset, an omni wheel's mounting angles) --
is chosen here by grouped cross-validation **on the calibration session's runs alone** (a run
is a group dealt whole to a fold, :func:`manipcal.core.selection.group_folds`: a held-out run is
never seen by the fit). No other session is read, so every session validated afterwards is
data nothing was tuned on. :func:`manipcal.mobile.session.calibrate_session` hands the chosen
residual (heading weight, end weight, window) to the base diagnosis as well, so no figure it
reports rests on a value picked on a validation session.

**The score is what is reported**: the mean end-point error (radial error of the last sample,
odometry started at :func:`manipcal.mobile.trace.start_pose`) of the held-out runs. The fit
itself keeps the path (``"path"`` residuals, :data:`MODES`) and weights each run's end point
by ``end_weight`` (:data:`END_WEIGHTS`): on the OptiOdom squares the path and the end points
disagree (the December calibration session 231220200029: path residuals alone leave a CV
end-point error of 27 mm, with the end point weighted 10-30x 8.1 mm), and an end-weighted path
fit still sees what end points of closed runs cannot (the common scale of the diameters).

**Fixed by principle, not searched**: ``window = 20`` samples (1 s at the OptiOdom 20 Hz) for
the path residual. Successive path residuals are strongly correlated (the error accumulates),
so a denser sampling adds little information and a sparser one little bias; on the June
calibration session the CV end-point error moves by 0.2 mm between windows 5 and 50 (5.55 /
5.51 / 5.33 mm), below the run-to-run scatter. The candidate heading weights span the range in
which heading and position carry comparable weight for the OptiOdom runs (0: position only, as
the OptiOdom authors fit; 1 m/rad: a heading error counts like a position error of a run of
1 m, the scale of the 0.75-1.7 m squares; 0.1 m/rad between them). The candidate end weights
span the end point counting as one path sample (1) to ten times the whole path: a run of
70-90 s has 70-90 path samples at the window of 20, so ``end_weight**2`` = 9 / 100 / 900 makes
the end point about a tenth of, equal to, and ten times the rest of the run.

Why not nested CV: the chosen setup's own CV score is not what is reported. The reported
figures are the other sessions' (never read here), so the selection needs one level of
cross-validation only; the CV score of each candidate is written out (``scores``) to show how
clear the choice was.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from ..errors import CalibrationError
from ..core.progress import bar as progress_bar
from ..core.selection import fold_pairs, group_folds
from . import model as B
from . import trace as T
from .diagnose import cv_score

__all__ = ["MODES", "TraceSetup", "candidate_setups", "default_setup", "cv_end_error",
           "select_setup", "Selection", "diagnosis_residual", "WINDOW", "HEADING_WEIGHTS",
           "END_WEIGHTS", "N_FOLDS"]

#: Path-residual spacing [samples], fixed by principle (module docstring).
WINDOW = 20
#: Candidate heading weights [m/rad] (module docstring).
HEADING_WEIGHTS = (0.0, 0.1, 1.0)
#: Candidate end-point weights of the path residuals [1] (module docstring).
END_WEIGHTS = (1.0, 3.0, 10.0, 30.0)
#: Residual modes offered. End-point residuals alone are not: a session's runs share one path type,
#: and the end points of runs of one curvature cannot separate the wheelbase from a
#: curvature-dependent slip, which no CV over those runs can see. Measured: chosen on the June
#: circles (250620202251) an end-point fit won the CV and made the December circles worse by
#: 158-416 % (wheelbase +2.7 %); on the squares it ties UMBmark (docs/base_results.md). The
#: end point weighted within the path (:data:`END_WEIGHTS`) keeps what the path sees.
MODES = ("path",)
#: Grouped folds of the selection (at most the number of runs).
N_FOLDS = 5


@dataclass(frozen=True)
class TraceSetup:
    """One candidate hyper-parameter setting of the trace fit.

    Attributes
    ----------
    mode : str
        ``"path"`` or ``"end"`` (:func:`manipcal.mobile.trace.residuals`); the default
        candidates are path residuals only (:data:`MODES`).
    heading_weight : float [m/rad]
    extra : tuple of str
        Effects fitted beyond the wheel diameters and the wheelbase: ``"crab"`` (fixed wheels:
        common mounting yaw), ``"reference_offset"``, ``"wheel_mount_angle"`` (omni wheels).
    window : int [samples]
    end_weight : float [1]
        Weight of each run's end-point residual among its path residuals (``"path"`` mode).
    """

    mode: str
    heading_weight: float
    extra: tuple = ()
    window: int = WINDOW
    end_weight: float = 1.0

    @property
    def label(self) -> str:
        ex = " + " + " + ".join(self.extra) if self.extra else ""
        ew = f", end weight {self.end_weight:g}" if self.mode == "path" and self.end_weight != 1 else ""
        return f"{self.mode} residuals, heading weight {self.heading_weight:g} m/rad{ew}{ex}"

    def mask(self, spec: B.BaseSpec) -> np.ndarray:
        """Mask over :func:`manipcal.mobile.model.param_space` of the fitted parameters."""
        m = T.physical_mask(spec, crab="crab" in self.extra,
                            omni_mount="wheel_mount_angle" in self.extra)
        space = B.param_space(spec)
        off = space.mask("reference_offset")
        return (m | off) if "reference_offset" in self.extra else (m & ~off)

    def fit_kwargs(self) -> dict:
        """Keyword arguments of :func:`manipcal.mobile.trace.calibrate_trace`; end-point
        residuals hold the mean diameter (closed runs do not see it)."""
        return {"mode": self.mode, "window": self.window, "heading_weight": self.heading_weight,
                "hold_mean_diameter": self.mode == "end", "end_weight": self.end_weight}

    def residual_kwargs(self) -> dict:
        """The residual definition alone (``mode``, ``window``, ``heading_weight``,
        ``end_weight``): what :func:`manipcal.mobile.diagnose.diagnose` takes."""
        return {"mode": self.mode, "window": self.window, "heading_weight": self.heading_weight,
                "end_weight": self.end_weight}

    def as_dict(self) -> dict:
        d = asdict(self)
        d["extra"] = list(self.extra)
        return d


def candidate_setups(spec: B.BaseSpec) -> list[TraceSetup]:
    """:data:`MODES` x :data:`HEADING_WEIGHTS` x :data:`END_WEIGHTS` x extra effects for the
    base's drive type.

    Fixed wheels (differential): extras none, crab, offset, both. Omni wheels: none, offset,
    mounting angles, both.
    """
    fixed = all(w.kind == "fixed" for w in spec.wheels)
    other = "crab" if fixed else "wheel_mount_angle"
    extras = [(), (other,), ("reference_offset",), (other, "reference_offset")]
    return [TraceSetup(mode, hw, ex, end_weight=ew) for mode in MODES for ew in END_WEIGHTS
            for hw in HEADING_WEIGHTS for ex in extras]


def default_setup(spec: B.BaseSpec) -> TraceSetup:
    """The module defaults of :mod:`manipcal.mobile.trace` as a setup (no selection): path
    residuals, ``trace.WINDOW``, ``trace.HEADING_WEIGHT`` and :func:`trace.physical_mask`."""
    omni = any(w.kind == "omni" for w in spec.wheels)
    return TraceSetup(T.MODE, T.HEADING_WEIGHT, ("reference_offset",) if omni else (), T.WINDOW)


def _folds(n_runs: int, n_folds: int):
    """Whole runs dealt to the folds (:func:`manipcal.core.selection.group_folds`, the diagnoses'
    fold logic)."""
    return fold_pairs(group_folds(n_runs, n_folds, seed=None))


def cv_end_error(runs, spec: B.BaseSpec, setup: TraceSetup, *, n_folds: int = N_FOLDS) -> float:
    """Mean end-point error [m] of held-out runs, grouped folds (a run is a group).

    Parameters
    ----------
    runs : list of RunData
        The calibration session's runs (at least 2).
    spec : BaseSpec
        Nominal spec.
    setup : TraceSetup
        The hyper-parameters scored.
    n_folds : int
        Grouped folds, clipped to [2, number of runs].

    Returns
    -------
    float [m]
    """
    if len(runs) < 2:
        raise CalibrationError(f"hyper-parameter selection needs at least 2 runs, got {len(runs)}")
    mask = setup.mask(spec)
    errs = []
    for train, test in _folds(len(runs), n_folds):
        fit = T.calibrate_trace([runs[i] for i in train], spec, mask, **setup.fit_kwargs())
        errs += [e["end_m"] for e in T.run_errors(spec, fit.x_full, [runs[i] for i in test])]
    return float(np.mean(errs))


@dataclass(frozen=True)
class Selection:
    """Result of :func:`select_setup`.

    Attributes
    ----------
    setup : TraceSetup
        The chosen setting (lowest CV end-point error).
    scores : list of dict
        Every candidate: its setting and ``cv_end_mm``, best first.
    chosen_on : str
        What the choice saw (the calibration runs' names' session).
    n_folds : int
    """

    setup: TraceSetup
    scores: list
    chosen_on: str
    n_folds: int

    def as_dict(self) -> dict:
        return {"setup": self.setup.as_dict(), "label": self.setup.label,
                "chosen_on": self.chosen_on, "n_folds": self.n_folds,
                "criterion": "mean end-point error of held-out runs of the calibration session",
                "scores": self.scores}


def select_setup(runs, spec: B.BaseSpec, *, setups=None, n_folds: int = N_FOLDS) -> Selection:
    """Choose the trace fit's hyper-parameters by grouped CV of the end-point error.

    Parameters
    ----------
    runs : list of RunData
        The calibration session's runs only.
    spec : BaseSpec
        Nominal spec.
    setups : list of TraceSetup, optional
        Default :func:`candidate_setups`.
    n_folds : int
        Grouped folds, clipped to [2, number of runs] (:func:`manipcal.core.selection.group_folds`);
        ``Selection.n_folds`` is the number used.

    Returns
    -------
    Selection
    """
    setups = candidate_setups(spec) if setups is None else list(setups)
    if not setups:
        raise CalibrationError("hyper-parameter selection: no candidate setups")
    scores = []
    with progress_bar(len(setups), "base: tuning the trace fit", unit="setup") as bar:
        for i, s in enumerate(setups):
            scores.append((cv_end_error(runs, spec, s, n_folds=n_folds), i, s))
            bar.update()
    scores.sort(key=lambda t: (t[0], t[1]))        # ties: the earlier (simpler) candidate
    sessions = sorted({r.name.split("/")[0] for r in runs})
    return Selection(setup=scores[0][2],
                     scores=[{**s.as_dict(), "label": s.label, "cv_end_mm": 1e3 * e}
                             for e, _, s in scores],
                     chosen_on=", ".join(sessions), n_folds=len(_folds(len(runs), n_folds)))


def diagnosis_residual(runs, spec: B.BaseSpec, *, n_folds: int = N_FOLDS) -> dict:
    """The residual of the base diagnosis, chosen on the calibration runs alone.

    The diagnosis (:func:`manipcal.mobile.diagnose.diagnose`) explains the path: it scores a
    candidate effect by the held-out path RMS. Its residual is therefore the path's, with the
    end point weighted like any other sample (``end_weight = 1``: weighting it would make the
    F-test count one residual per run like hundreds of path samples) and :data:`WINDOW` (both
    by principle); its heading weight is the one of :data:`HEADING_WEIGHTS` whose fit of the
    wheel geometry (:func:`manipcal.mobile.trace.physical_mask`) has the lowest held-out path
    RMS over the same grouped folds, i.e. chosen by the diagnosis' own score.

    Parameters
    ----------
    runs : list of RunData
        The calibration session's runs (at least 2).
    spec : BaseSpec
    n_folds : int

    Returns
    -------
    dict
        ``mode``, ``window``, ``heading_weight``, ``end_weight`` (keyword arguments of
        :func:`~manipcal.mobile.diagnose.diagnose`), ``scores`` (heading weight -> held-out
        path RMS [mm]) and ``chosen_on``.
    """
    if len(runs) < 2:
        raise CalibrationError(f"hyper-parameter selection needs at least 2 runs, got {len(runs)}")
    folds = _folds(len(runs), n_folds)
    mask = T.physical_mask(spec)
    scores = {}
    for hw in HEADING_WEIGHTS:
        kw = dict(mode="path", window=WINDOW, heading_weight=hw, end_weight=1.0)
        scores[hw] = 1e3 * cv_score(runs, spec, mask, folds, kw)
    best = min(HEADING_WEIGHTS, key=lambda h: (scores[h], HEADING_WEIGHTS.index(h)))
    return {"mode": "path", "window": WINDOW, "heading_weight": best, "end_weight": 1.0,
            "scores": {f"{h:g}": v for h, v in scores.items()},
            "chosen_on": ", ".join(sorted({r.name.split("/")[0] for r in runs})),
            "criterion": "held-out path RMS of the wheel geometry's fit, grouped folds of the "
                         "calibration session's runs (the diagnosis' own score)"}
