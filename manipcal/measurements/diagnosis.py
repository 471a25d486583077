"""The diagnosis (:mod:`manipcal.diagnosis.search`) on marker, plane, socket and mixed data.

The search is the arm's (nominal, robust weights, geometry with its prior weight by CV, the
physical ladder, effects kept unproven, ripple tables, drop-one block findings, decisions); this
module is its data seam (:class:`manipcal.diagnosis.search.DiagnosisData`) for a
:class:`~manipcal.measurements.problem.Problem`:

* **poses** are the problem's CV groups (:meth:`Problem.cv_groups`: one per CSV row); a pose's
  rows (3 per seen marker, 1 per plane contact, 3 per socket contact) are padded with zero rows
  to the most any pose has (zero residual and Jacobian: they change no sum, no fit and no
  score);
* the **score** of a pose is the distance of each of its observations (a marker, a contact;
  :meth:`Problem.observations`), the CV error the mean over the held-out observations;
* the **parameters** the search sees are ``[arm set-up, nuisance blocks, arm effects]``
  (:class:`DiagnosisModel`): the nuisance parameters (marker offsets, planes' poses, sockets'
  positions) belong to the set-up, without a prior (sigma = inf), so an effect appended to the
  model appends its columns as on tracker data; ``to_z`` / ``from_z`` map to the problem's own
  ``z = [arm x, nuisance]``;
* parameters the data cannot see by construction (:meth:`Problem.fixed`) have zero columns (no
  fit or fold moves them), and the directions :meth:`Problem.gauge` holds (the scale of contacts
  without a known length, the turn about joint 1 with sockets) are held in every fit: rows of
  the nonlinear fit (:meth:`Problem.fit`) and of every fold's linear refit (``extra`` rows of
  :class:`manipcal.diagnosis.search.Linearised`), as are the known socket distances;
* robust weights compare poses with different numbers of rows through the chi-square tail
  (:func:`manipcal.diagnosis.search.robust_weights` with ``dims``).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..diagnosis.search import Diagnosis, DiagnosisData, diagnose_data, explicit_data
from ..core.identify import Prior
from ..core.params import ParamSpace
from ..core.problem import group_norms
from .problem import Problem


@dataclass(frozen=True, eq=False)
class DiagnosisModel:
    """A problem's parameters in the diagnosis's order: arm set-up, nuisance blocks, arm effects.

    Offers what the search uses of an :class:`~manipcal.arm.model.ArmModel` (``space``, ``groups``,
    ``effects``, ``effect_slices``, ``with_effects``, ``head_size``, ``robot``).

    Parameters
    ----------
    problem : Problem
        Anchored (:meth:`Problem.initial`); its arm carries the effects.
    """

    problem: Problem

    @property
    def arm(self):
        return self.problem.arm

    @property
    def robot(self):
        return self.problem.arm.robot

    @property
    def effects(self):
        return self.problem.arm.effects

    @cached_property
    def n_nuisance(self) -> int:
        return sum(s.stop - s.start for s in self.problem.slices())

    @property
    def head_size(self) -> int:
        """Set-up parameters: the arm's and the nuisance blocks (none has a prior)."""
        return self.arm.head_size + self.n_nuisance

    @cached_property
    def z_of_x(self) -> np.ndarray:
        """Position in the problem's z of each of this model's parameters, shape (P,) int."""
        H, P_arm = self.arm.head_size, len(self.arm.space())
        return np.concatenate([np.arange(H), np.arange(P_arm, P_arm + self.n_nuisance), np.arange(H, P_arm)])

    def to_z(self, x: np.ndarray) -> np.ndarray:
        """The problem's z (P,) (or a mask over it) from this model's x (P,): the same values,
        reordered (:attr:`z_of_x`)."""
        x = np.asarray(x)
        z = np.empty_like(x)
        z[self.z_of_x] = x
        return z

    def from_z(self, z: np.ndarray) -> np.ndarray:
        """This model's x (P,) (or a mask over it) from the problem's z (P,): :meth:`to_z` undone."""
        return np.asarray(z)[self.z_of_x]

    def space(self) -> ParamSpace:
        params = self.problem.space().params
        return ParamSpace(tuple(params[i] for i in self.z_of_x))

    def effect_slices(self) -> list[slice]:
        n = self.n_nuisance
        return [slice(s.start + n, s.stop + n) for s in self.arm.effect_slices()]

    def groups(self) -> list[np.ndarray]:
        """:meth:`Problem.groups` in this order: set-up, each nuisance block, each effect."""
        start = self.arm.head_size
        out = [np.arange(start)]
        for s in self.problem.slices():
            out.append(np.arange(start, start + s.stop - s.start))
            start += s.stop - s.start
        return out + [np.arange(s.start, s.stop) for s in self.effect_slices()]

    def with_effects(self, effects) -> "DiagnosisModel":
        return DiagnosisModel(self.problem.with_arm(self.arm.with_effects(effects)))

    @cached_property
    def fixed(self) -> np.ndarray:
        """:meth:`Problem.fixed` in this order, shape (P,) bool."""
        return self.from_z(self.problem.fixed())


class MeasureData(DiagnosisData):
    """A :class:`Problem` behind the diagnosis's data seam (module docstring).

    Parameters
    ----------
    problem : Problem
        Its arm without effects (the search adds them).
    tool0 : ndarray, shape (3,) [m], optional
        Start of the tool point in the tip frame (contacts; :meth:`Problem.initial`).
    """

    def __init__(self, problem: Problem, tool0=None):
        if problem.arm.effects:
            raise ValueError("MeasureData: the problem's arm must have no effects (the search adds them)")
        self.problem, self.tool0 = problem, tool0
        self.robot = problem.arm.robot
        self.poses = problem.poses()
        g, o = problem.cv_groups(), problem.observations()
        self._rows = np.flatnonzero(g >= 0)
        self._extra_rows = np.flatnonzero(g < 0)
        N = self.poses.n
        gi = g[self._rows]
        counts = np.bincount(gi, minlength=N)
        if np.any(counts == 0):
            raise ValueError("MeasureData: a pose without residual rows")
        order = np.argsort(gi, kind="stable")
        ki = np.empty(len(gi), dtype=int)
        ki[order] = np.arange(len(gi)) - np.repeat(np.cumsum(counts) - counts, counts)
        self._gi, self._ki, self.K = gi, ki, int(counts.max())
        self.dims = counts
        self.per_pose = self.K
        self.obs = np.full((N, self.K), -1, dtype=int)
        self.obs[gi, ki] = o[self._rows]

    def nominal(self):
        prob, z = self.problem.initial(self.tool0)
        ident, idx = prob.identify(z)
        free = np.zeros(len(z), dtype=bool)
        free[idx[ident.kept]] = True
        z, _ = prob.fit(z, free)
        model = DiagnosisModel(prob)
        return model, model.from_z(z), model.from_z(free)

    def _pad(self, a: np.ndarray) -> np.ndarray:
        out = np.zeros((self.poses.n, self.K) + a.shape[1:])
        out[self._gi, self._ki] = a[self._rows]
        return out

    def linear(self, model: DiagnosisModel, x: np.ndarray):
        z = model.to_z(x)
        r, Jz = model.problem.evaluate(z)
        J = Jz[:, model.z_of_x]
        J[:, model.fixed] = 0.0   # held by construction: no fit or fold moves them
        G = model.problem.gauge(z)[:, model.z_of_x]
        A = np.vstack([G, J[self._extra_rows]])
        b = np.concatenate([np.zeros(len(G)), r[self._extra_rows]])
        return self._pad(r), self._pad(J), self.obs, ((A, b) if len(b) else None)

    def fit(self, model: DiagnosisModel, x0, free, row_weight, prior):
        free_z = model.to_z(np.asarray(free, dtype=bool)) & ~model.problem.fixed()
        w = None
        if row_weight is not None:
            w = np.ones(len(self._rows) + len(self._extra_rows))
            w[self._rows] = np.asarray(row_weight, dtype=float)[self._gi]
        pz = None if prior is None else Prior(model.to_z(prior.sigma), prior.scale)
        z, _ = model.problem.fit(model.to_z(np.asarray(x0, dtype=float)), free_z, row_weight=w, prior=pz)
        return model.from_z(z)

    def distances(self, model: DiagnosisModel, x) -> np.ndarray:
        return group_norms(model.problem, model.to_z(x), self.poses.n)

    def n_rows(self, w) -> int:
        return int(self.dims.sum() if w is None else self.dims[np.asarray(w) > 0].sum())


@dataclass
class MeasureDiagnosis:
    """Result of :func:`diagnose_problem`.

    Attributes
    ----------
    diagnosis : Diagnosis
        Its steps' models are :class:`DiagnosisModel`.
    problem : Problem
        The selected model's problem (its arm carries the selected effects, its models anchored).
    z : ndarray
        The selected fit in the problem's layout.
    """

    diagnosis: Diagnosis
    problem: Problem
    z: np.ndarray


def diagnose_problem(problem: Problem, tool0=None, **kwargs) -> MeasureDiagnosis:
    """The diagnosis (:func:`manipcal.diagnosis.search.diagnose_data`) on a measurement problem.

    Parameters
    ----------
    problem : Problem
        Its arm without effects.
    tool0 : ndarray, shape (3,) [m], optional
        Start of the probe tip in the tip frame (contacts).
    **kwargs
        As :func:`manipcal.diagnosis.search.diagnose` (``folds``, ``seed``, ``effects``, ``ripple``,
        ``robust``, ``priors``, ...).

    Returns
    -------
    MeasureDiagnosis
    """
    diag = diagnose_data(MeasureData(problem, tool0), **kwargs)
    sel = diag.selected
    return MeasureDiagnosis(diag, sel.model.problem, sel.model.to_z(sel.x))


def explicit_problem(problem: Problem, effects_of, name_of, tool0=None, *, folds: int = 5,
                     seed: int = 0) -> MeasureDiagnosis:
    """Asked-for effects fitted without a search on a measurement problem, scored by the
    diagnosis's CV (:func:`manipcal.diagnosis.search.explicit_data`): ``calibrate --effects`` on
    a measurement CSV.

    Parameters
    ----------
    problem : Problem
        Its arm without effects.
    effects_of : callable
        ``effects_of(data, nominal, x0) -> list of Effect``: the effects appended to the nominal
        :class:`DiagnosisModel` fitted at ``x0`` (``data``: the :class:`MeasureData`, whose
        ``geometry`` gives the identifiable geometric effects on these rows).
    name_of : callable
        ``name_of(effects) -> str``, the asked-for model's name.
    tool0 : ndarray, shape (3,) [m], optional
        As :func:`diagnose_problem`.
    folds, seed : int
        As :func:`diagnose_problem`.

    Returns
    -------
    MeasureDiagnosis
        The selected model is the asked-for one.
    """
    data = MeasureData(problem, tool0)
    diag = explicit_data(data, lambda nominal, x0: effects_of(data, nominal, x0), name_of, folds=folds, seed=seed)
    sel = diag.selected
    return MeasureDiagnosis(diag, sel.model.problem, sel.model.to_z(sel.x))
