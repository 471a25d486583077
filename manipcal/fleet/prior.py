"""The population of a fleet by empirical Bayes, and where one unit lies in it.

Unit k's calibration (``calibration.json``) gives its posterior over its parameters,
``N(m_k, S_k)``: the fitted values and the covariance of the free ones
(:func:`manipcal.arm.uncertainty.fit_uncertainty`). Registration and tool are dropped: each
set-up has them anew (the tracker's place, the reflector on the flange); the sub-block of the
covariance is their marginal. The rest is in one parameterisation the fleet shares: the joint
offsets, the error-frame components and the physical effects, by their names (the same URDF, tip
and effects: the pivoted QR keeps the same identifiable components on any rich set of poses of
one model; a component a unit's data eliminated is *missing* for that unit, not zero).

The population is ``N(mu, Sigma)``: ``m_k ~ N(mu, Sigma + S_k)`` on the parameters unit k
determined. ``(mu, Sigma)`` maximise that marginal likelihood by EM (the E-step completes each
unit's parameters, ``t_k, V_k``; the M-step takes their mean and scatter, ``mu = mean t_k``,
``C = mean[(t_k - mu)(t_k - mu)^T + V_k]``). ``Sigma`` is then **shrunk towards its diagonal**:
``Sigma = D^1/2 ((1 - lambda) R + lambda I) D^1/2`` (``R`` the correlation of ``C``, ``D`` its
variances) with the data-driven weight of "A Shrinkage Approach to Large-Scale Covariance Matrix
Estimation and Implications for Functional Genomics" (Schaefer and Strimmer, 2005, target D:
``lambda = sum_{i != j} Var(r_ij) / sum_{i != j} r_ij^2``). ``Var(r_ij)`` grows as 1/K: with few
units the correlations are mostly noise and ``lambda`` goes to 1; with K = 30 units of ~50
parameters it is ~0.5-0.9 on the simulated fleets of benchmarks/fleet.py.

The **prior of a new unit** is the predictive distribution, not the population: the mean is known
only to ``Cov(mu) = (sum_k (Sigma + S_k)^-1)^-1`` (generalised least squares over the units that
determined each parameter), and Sigma itself is an estimate from K units: the covariance is
``c_K^2 (Sigma + Cov(mu))`` with ``c_K = t_{K-1}(0.975) / z(0.975)``, the factor by which the
95 % interval of Student's t with K - 1 degrees of freedom (the predictive of a normal whose
mean and variance are estimated from K draws) is wider than the normal's: 2.19 at K = 3, 1.42 at
K = 5, 1.15 at K = 10, 1.04 at K = 30. That is how a fleet of 3 stays honest.

Where a unit of the fleet lies in it (per block a squared Mahalanobis distance,
:meth:`FleetPrior.where`) is measured against the prior of the fleet estimated **without it**
(leave-one-out: EM on the other K - 1 units, started from the whole fleet's estimate), referred
to the predictive's t distribution (F of the block's size and K - 2 degrees of freedom). With the
unit in, a deviant unit widens the spread it is measured against: a one-parameter block's
distance then stays below about K - 1 however far the unit lies (never beyond the 99th
percentile, 6.6, at K <= 7). A fleet of two has no such distances (one unit left is no fleet).

A fleet of one is refused (:data:`MIN_UNITS`): its spread is unknown, and its own posterior is
no prior for another unit.
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.stats

from ..arm.model import ArmModel
from ..arm.robot import model_digest
from ..core.identify import Prior
from ..effects import ErrorFrames
from ..effects.effect import effect_from_json, effect_trait
from ..errors import CalibrationError
from ..io.files import write_text_atomic

log = logging.getLogger(__name__)

FORMAT = "manipcal-fleet-prior"
FORMAT_VERSION = 1
#: Fewest calibrations a fleet prior is estimated from: with one the unit-to-unit spread is unknown.
MIN_UNITS = 2
#: An effect is the fleet's when at least this share of the units has it in its model; the others
#: are a unit's own (listed, not in the prior: the prior is on what the fleet has, not on which
#: effects exist).
SHARED_SHARE = 0.5
#: A parameter is in the prior when at least this many units determined it (free in their fit).
MIN_OBSERVED = 2
#: A block of a unit is flagged as outlying beyond this quantile of its chi-square distribution.
OUTLIER_LEVEL = 0.99


def is_error_frames(effect) -> bool:
    """The error frames of the geometry (a geometric effect of frames; its blocks are per frame)."""
    return effect.geometric and effect.kind == "frame"


def is_refinement(label: str) -> bool:
    """A compliance's mass part (``compliance@j+mass``) refines a sag by the URDF's masses: a unit
    that has it and the fleet not is not unusual for it (no fault of its own)."""
    return label.endswith("+mass")


def unusual_blocks(blocks: dict) -> list[str]:
    """The blocks that make a unit unusual in its fleet: p below ``1 - OUTLIER_LEVEL`` over the
    number of blocks (Bonferroni). Each block alone is flagged at 1 %, but a unit has ~15 blocks:
    any flag at all would mark ~14 % of normal units; so about 1 % of normal units should be
    unusual. Measured with the leave-one-out distances (:func:`estimate_fleet`) on the 30 normal
    simulated units of benchmarks/fleet.py: 2 of 30 are (compliance@4+mass d2 46 on 7 dof,
    joint_offset@6 19.2 on 1: p 1.2e-4 and 1.5e-4 against the cut 6.7e-4): the distances have
    heavier tails than their reference. With each unit in its own estimate none was (its own
    spread masked it)."""
    if not blocks:
        return []
    cut = (1.0 - OUTLIER_LEVEL) / len(blocks)
    return sorted(b for b, v in blocks.items() if v["p"] < cut)
#: A fleet mean is a finding when it is beyond the two-sided p < FINDING_ALPHA (the level of the
#: diagnosis's F-test) of Student's t with K - 1 degrees of freedom, in its standard errors (the
#: spread behind them is estimated from K units: 12.9 at K = 4, 3.7 at K = 30), and larger than
#: the unit spread.
FINDING_ALPHA = 1e-3
#: EM (accelerated, :func:`_em`) stops when a round moves mu and Sigma by less than this share of
#: the spread (each entry against its variances), or after EM_MAX_ITER rounds. Measured on the
#: simulated fleets of benchmarks/fleet.py (30 units, spread 1/4 and 1/16): 550-780 rounds, the
#: prior's standard deviations within 0.8 % and its means within 0.1 % of a standard deviation of
#: those after 3000 rounds (which do not meet 1e-6: the units barely determine the mass parts of
#: the compliances against their stiffness, and EM creeps along that direction).
EM_TOL = 1e-4
EM_MAX_ITER = 1000
#: Rounds (each three EM rounds) of the EM of a fleet less one unit (:func:`_leave_out`), from the
#: whole fleet's estimate: measured on the first 7 units of benchmarks/fleet.py's fleet, 3 rounds put
#: every block's distance within 3 % of the converged one but the compliances' mass parts' (25 %
#: below it: EM creeps along them; a flag there is then conservative), at 0.05-0.16 s a unit where
#: converging took 1000 rounds, 14 s.
LOO_MAX_ITER = 3
#: A direction of a block where the unit's data hold less than this share of the information (its
#: posterior variance above 90 % of the prior's) carries no evidence on where the unit lies: left out
#: of its Mahalanobis distance (the difference of two near-equal covariances is round-off and the
#: noise estimate's error there, amplified by its inverse).
MIN_SHARE = 0.1
#: Weight of the effects' own priors that keeps a unit's own estimate finite where its data see
#: nothing (:meth:`UnitPosterior.estimate`): 1e-3, a variance 1e6 times the prior's there.
WEAK_PRIOR = 1e-3


@dataclass(frozen=True)
class UnitPosterior:
    """One unit's posterior in the fleet's parameterisation (registration and tool dropped).

    Attributes
    ----------
    name : str
        The calibration file, as given.
    names : tuple of str
        The parameters the unit's fit determined (free), besides registration and tool.
    mean : ndarray, shape (F,)
        Their fitted values [each its unit].
    cov : ndarray, shape (F, F)
        Their posterior covariance.
    noise_m : float
        The fit's noise per axis [m].
    labels : tuple of str
        The effects of the unit's model.
    """

    name: str
    names: tuple
    mean: np.ndarray
    cov: np.ndarray
    noise_m: float
    labels: tuple
    model: ArmModel = field(repr=False, default=None)
    info: np.ndarray = field(repr=False, default=None)
    h: np.ndarray = field(repr=False, default=None)

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The unit's own estimate and its covariance, from its data alone: the likelihood's,
        regularised by its effects' priors at :data:`WEAK_PRIOR` of their weight (a direction the
        data do not determine then has a variance ~1e6 prior variances: it weighs nothing)."""
        s = self.generic
        reg = np.where(np.isfinite(s), (WEAK_PRIOR / s) ** 2, 0.0)
        S = _inv(self.info + np.diag(reg))
        return S @ self.h, S

    @property
    def generic(self) -> np.ndarray:
        from ..arm.fitting import prior_sigma
        sp = self.model.space()
        return prior_sigma(self.model)[[sp.index(nm) for nm in self.names]]


def param_blocks(model: ArmModel) -> dict[str, str]:
    """The block of every effect parameter of ``model``: ``geometry@j`` for frame j's
    error-frame components, the effect's label otherwise (``joint_offset@4``, ``compliance@2``)."""
    out, sp = {}, model.space()
    for e, sl in zip(model.effects, model.effect_slices()):
        for i in range(sl.start, sl.stop):
            p = sp.params[i]
            out[p.name] = f"{e.name}@{p.joint}" if is_error_frames(e) else e.label
    return out


def unit_posterior(cal, name: str) -> UnitPosterior:
    """The posterior of one calibration in the fleet's parameterisation.

    Parameters
    ----------
    cal : Calibration
        With its uncertainty section (``calibration.json`` format 3).
    name : str
        For messages (the file).

    Raises
    ------
    CalibrationError
        A calibration without its uncertainty.
    """
    from ..arm.fitting import prior_sigma

    unc = cal.uncertainty
    if unc is None:
        raise CalibrationError(f"{name}: no 'uncertainty' section (written before calibration format 3): "
                               "calibrate the unit again; the fleet needs each unit's covariance")
    if cal.info.get("fleet_prior"):
        raise CalibrationError(f"{name}: calibrated under the fleet prior {cal.info['fleet_prior']}: its posterior "
                               "holds that fleet's, not this unit's data alone; estimate a fleet from calibrations "
                               "under the generic prior (manipcal calibrate without --prior)")
    free = np.asarray(unc["free"], dtype=int)
    Fac = np.asarray(unc["factor"], dtype=float)
    cov = Fac @ Fac.T
    # the information of the data alone: the posterior's less the generic prior's (weight prior_scale
    # in noise sigmas: cov^-1 = J^T W J / sigma^2 + prior_scale^2 / s^2, manipcal.arm.uncertainty);
    # registration and tool profiled out (the information of the others' marginal: Schur complement)
    I_post = _inv(cov)
    ps = float(unc.get("prior_scale") or 0.0)
    s = prior_sigma(cal.model)[free]
    I_lik = I_post - np.diag(np.where(np.isfinite(s), ps ** 2 / s ** 2, 0.0))
    keep = free >= cal.model.head_size
    h_full = I_post @ np.asarray(cal.x, float)[free]   # I_lik m_lik = I_post m_post (the prior's mean is 0)
    Ikk, Ikh, Ihh = I_lik[np.ix_(keep, keep)], I_lik[np.ix_(keep, ~keep)], I_lik[np.ix_(~keep, ~keep)]
    Ihh_inv = _inv(Ihh) if (~keep).any() else np.zeros((0, 0))
    info = Ikk - Ikh @ Ihh_inv @ Ikh.T
    h = h_full[keep] - Ikh @ Ihh_inv @ h_full[~keep]
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    info = (V * np.clip(w, 0.0, None)) @ V.T   # round-off of the difference: no negative information
    idx = free[keep]
    sp = cal.model.space()
    return UnitPosterior(name, tuple(sp.names[i] for i in idx), np.asarray(cal.x, float)[idx],
                         cov[np.ix_(keep, keep)], float(unc.get("sigma_fit_m") or unc["sigma_m"]),
                         tuple(e.label for e in cal.model.effects), cal.model, info, h)


@dataclass(frozen=True)
class FleetPrior:
    """The population of a fleet and the prior of its next unit (module docstring).

    Attributes
    ----------
    robot : dict
        ``urdf``, ``tip``, ``joints``, ``model_sha256`` of the model every unit was calibrated on.
    effects : tuple of Effect
        The fleet's model (registration and tool apart): the effects most of its units have.
    names : tuple of str
        The parameters the prior holds (F), in the order of the effects' parameters.
    units_of : tuple of str
        The unit of each [m, rad, rad/(N m), ...].
    blocks : tuple of str
        The block of each (:func:`param_blocks`).
    mean : ndarray, shape (F,)
        The fleet mean ``mu``: what every unit shares, its systematic deviation from the URDF.
    population : ndarray, shape (F, F)
        ``Sigma``: the unit-to-unit covariance, shrunk towards its diagonal.
    mean_cov : ndarray, shape (F, F)
        ``Cov(mu)``.
    covariance : ndarray, shape (F, F)
        The prior of a new unit, ``c_K^2 (Sigma + Cov(mu))``.
    n_units : int
    shrinkage : float
        ``lambda`` in [0, 1] (1: diagonal).
    inflation : float
        ``c_K``.
    noise_m : float
        The units' median noise per axis [m].
    n_observed : ndarray of int, shape (F,)
        Units that determined each parameter.
    units : tuple of dict
        Per unit: ``name``, ``effects``, ``own_effects`` (those the fleet lacks), ``blocks``
        (``{block: {"d2", "dof", "p", "outlying"}}``), ``outlying``.
    iterations : int
        EM rounds.
    """

    robot: dict
    effects: tuple
    names: tuple
    units_of: tuple
    blocks: tuple
    mean: np.ndarray
    population: np.ndarray
    mean_cov: np.ndarray
    covariance: np.ndarray
    n_units: int
    shrinkage: float
    inflation: float
    noise_m: float
    n_observed: np.ndarray
    units: tuple = ()
    iterations: int = 0
    source: str = ""

    # -- the model and the prior of a new unit --------------------------------------------------
    def model(self, robot, stations, orientation: bool = False) -> ArmModel:
        """The fleet's model on ``robot`` (checked to be the fleet's: :meth:`check_robot`)."""
        self.check_robot(robot)
        return ArmModel(robot, tuple(stations), tuple(self.effects), orientation)

    def check_robot(self, robot) -> None:
        """Refuse a robot other than the fleet's (its URDF's chain, masses or tip differ)."""
        if self.robot.get("tip") != robot.tip or self.robot.get("model_sha256") != model_digest(robot):
            raise CalibrationError(
                f"{self.source or 'fleet prior'}: the fleet was calibrated on {self.robot.get('urdf')!r} with tip "
                f"{self.robot.get('tip')!r}; this robot ({robot.source_name!r}, tip {robot.tip!r}) is not that model "
                "(its joints, masses or tip differ): a fleet prior holds for units of its own model only")

    def prior(self, model: ArmModel) -> Prior:
        """The MAP prior of ``model``'s parameters, unscaled: the fleet's ``N(mean, covariance)``
        on the parameters it holds (whitening rows, :attr:`manipcal.core.identify.Prior.root`),
        each other effect parameter under its effect's own prior (a fault the fleet lacks, a mass
        column no unit determined), none on registration and tool."""
        from ..arm.fitting import prior_sigma

        names = model.space().names
        sigma = prior_sigma(model).copy()
        pos = {nm: i for i, nm in enumerate(names)}
        idx = np.array([pos[nm] for nm in self.names if nm in pos], dtype=int)
        have = [k for k, nm in enumerate(self.names) if nm in pos]
        mean = np.zeros(len(names))
        mean[idx] = self.mean[have]
        sigma[idx] = np.inf
        C = self.covariance[np.ix_(have, have)]
        L = np.linalg.cholesky(C)
        # root^T root = C^-1: the rows L^-1 (x - mean)
        W = np.linalg.solve(L, np.eye(len(have)))
        root = np.zeros((len(have), len(names)))
        root[:, idx] = W
        return Prior(sigma, 0.0, mean=mean, root=root)

    def generic_std(self) -> np.ndarray:
        """The effects' own prior standard deviation of each parameter of the prior (F,): the
        generic prior a unit without a fleet is calibrated under (at the noise's weight)."""
        d = {}
        for e in self.effects:
            d.update(zip(e.space().names, e.prior_sigma()))
        return np.array([d[nm] for nm in self.names])

    # -- where a unit lies ----------------------------------------------------------------------
    def where(self, x: dict[str, float], cov: np.ndarray | None, names, posterior: bool) -> dict:
        """Per block, where a unit's estimate lies in the fleet: the squared Mahalanobis distance,
        its degrees of freedom, its p-value and the flag beyond :data:`OUTLIER_LEVEL`.

        Parameters
        ----------
        x : dict
            The unit's values by name.
        cov : ndarray, shape (len(names), len(names))
            Their covariance (the unit's fit).
        names : sequence of str
        posterior : bool
            True: ``x`` is a MAP estimate under this prior (a unit calibrated with it): under the
            fleet it is distributed as ``N(mean, covariance - cov)`` (the prior's covariance less
            the posterior's: what the data moved); False: an estimate of its own of a unit not
            among those this prior was estimated from (a unit of the fleet, left out of it:
            :func:`estimate_fleet`): the predictive of a new unit, a multivariate t with K - 1
            degrees of freedom around ``mean`` of scale ``population + mean_cov + cov`` (the
            spread is estimated from K units: the rule of :attr:`inflation` at every level, not
            at 95 % only), so ``d2 / dof`` is referred to F(dof, K - 1).

        Returns
        -------
        dict
            ``{block: {"d2", "dof", "p", "outlying"}}``; blocks the unit does not have, or whose
            directions the data left entirely to the prior (dof 0), are left out.
        """
        pos = {nm: i for i, nm in enumerate(names)}
        out = {}
        for b in dict.fromkeys(self.blocks):
            ks = [k for k, (nm, bb) in enumerate(zip(self.names, self.blocks)) if bb == b and nm in pos]
            if not ks:
                continue
            ii = [pos[self.names[k]] for k in ks]
            d = np.array([x[self.names[k]] for k in ks]) - self.mean[ks]
            S = cov[np.ix_(ii, ii)] if cov is not None else np.zeros((len(ks), len(ks)))
            if posterior:
                # the MAP's scatter is the prior's less the posterior's, in the prior's whitened
                # coordinates I - L^-1 S L^-T: its eigenvalues are the data's share of each
                # direction; those the data left to the prior (share < MIN_SHARE) carry no evidence
                L = np.linalg.cholesky(self.covariance[np.ix_(ks, ks)])
                Li = np.linalg.solve(L, np.eye(len(ks)))
                C = np.eye(len(ks)) - Li @ S @ Li.T
                d = Li @ d
                w, V = np.linalg.eigh(0.5 * (C + C.T))
                on = w >= MIN_SHARE
            else:   # a unit's own estimate: t around mean, scale population + Cov(mu) + S
                C = (self.population + self.mean_cov)[np.ix_(ks, ks)] + S
                w, V = np.linalg.eigh(0.5 * (C + C.T))
                on = w > 0
            dof = int(on.sum())
            if dof == 0:
                continue
            z = V[:, on].T @ d
            d2 = float(np.sum(z ** 2 / w[on]))
            p = float(scipy.stats.chi2.sf(d2, dof) if posterior else
                      scipy.stats.f.sf(d2 / dof, dof, max(self.n_units - 1, 1)))
            out[b] = {"d2": d2, "dof": dof, "p": p, "outlying": bool(p < 1.0 - OUTLIER_LEVEL)}
        return out

    # -- findings -------------------------------------------------------------------------------
    def findings(self) -> list[dict]:
        """The fleet mean as findings: the parameters whose mean is significantly off zero
        (:data:`FINDING_ALPHA`) and larger than the unit spread ("every unit's joint 4 offset
        is -1.3 mrad"), largest first (in its unit's spread)."""
        se = np.sqrt(np.clip(np.diag(self.mean_cov), 0.0, None))
        spread = np.sqrt(np.clip(np.diag(self.population), 0.0, None))
        z_min = float(scipy.stats.t.isf(FINDING_ALPHA / 2, max(self.n_units - 1, 1)))
        out = []
        for k, nm in enumerate(self.names):
            mu = float(self.mean[k])
            if se[k] > 0 and abs(mu) > z_min * se[k] and abs(mu) > spread[k]:
                v, u = shown_unit(mu, self.units_of[k])
                s, _ = shown_unit(spread[k], self.units_of[k])
                what = _what(nm, self.blocks[k])
                out.append({"parameter": nm, "block": self.blocks[k], "mean": mu, "unit": self.units_of[k],
                            "spread": float(spread[k]), "se": float(se[k]), "z": mu / se[k],
                            "share": float(self.share()[k]),
                            "text": f"every unit's {what} is {v:+.3g} {u} (unit to unit {s:.2g} {u}; "
                                    f"{self.n_units} units, {mu / se[k]:.0f} standard errors)"})
        return sorted(out, key=lambda f: -abs(f["mean"]) / max(f["spread"], 1e-300))

    def share(self) -> np.ndarray:
        """Per parameter, the share the fleet holds against the unit spread,
        ``mu^2 / (mu^2 + Sigma_ii)`` (1: every unit the same; 0: nothing shared)."""
        v = np.clip(np.diag(self.population), 0.0, None)
        m2 = self.mean ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(m2 + v > 0, m2 / (m2 + v), 0.0)

    # -- files ----------------------------------------------------------------------------------
    def to_json(self) -> dict:
        gen = self.generic_std()
        sd = np.sqrt(np.diag(self.covariance))
        spread = np.sqrt(np.clip(np.diag(self.population), 0.0, None))
        return {
            "format": FORMAT, "version": FORMAT_VERSION, "robot": self.robot, "n_units": self.n_units,
            "method": {"estimator": "empirical Bayes, EM on the units' posteriors (registration and tool dropped)",
                       "shrinkage": {"lambda": self.shrinkage, "target": "diagonal",
                                     "rule": "Schaefer and Strimmer (2005), target D"},
                       "inflation": {"c_K": self.inflation,
                                     "rule": "t_{K-1}(0.975) / z(0.975): the prior of a new unit is c_K^2 "
                                             "(Sigma + Cov(mu))"},
                       "em_iterations": self.iterations},
            "noise_m": self.noise_m,
            "effects": [e.to_json() for e in self.effects],
            "parameters": [{"name": nm, "unit": u, "block": b, "mean": float(m), "unit_spread": float(s),
                            "prior_std": float(p), "generic_std": float(g), "share": float(sh),
                            "n_units": int(n)}
                           for nm, u, b, m, s, p, g, sh, n in zip(self.names, self.units_of, self.blocks, self.mean,
                                                                  spread, sd, gen, self.share(), self.n_observed)],
            "population_covariance": _rows(self.population),
            "mean_covariance": _rows(self.mean_cov),
            "covariance": _rows(self.covariance),
            "findings": self.findings(),
            "units": list(self.units),
        }

    def save(self, path) -> None:
        """Write ``fleet_prior.json`` atomically."""
        write_text_atomic(path, json.dumps(self.to_json(), indent=1, default=_json_default) + "\n")


def _rows(M: np.ndarray) -> list:
    return [[float(f"{v:.12g}") for v in row] for row in np.asarray(M)]


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def shown_unit(v: float, unit: str) -> tuple[float, str]:
    """A value in the unit a reader expects: mm, mrad, urad/(N m)."""
    return {"m": (v * 1e3, "mm"), "rad": (v * 1e3, "mrad"),
            "rad/(N m)": (v * 1e6, "urad/(N m)")}.get(unit, (v, unit))


def _what(name: str, block: str) -> str:
    """A parameter in words: ``offset4`` -> "joint 4 offset", ``e3_tx`` -> "frame 3 x translation"."""
    effect, _, j = block.partition("@")
    if name.startswith("offset"):
        return f"joint {j} offset"
    if effect_trait(effect, "geometric") and effect_trait(effect, "kind") == "frame" and "_" in name:
        comp = name.split("_", 1)[1]
        return f"frame {j} {comp[1]} {'translation' if comp[0] == 't' else 'rotation'}"
    if effect_trait(effect, "gravity_sag") and "+" not in block:   # a compliance's stiffness
        return f"joint {j} {effect}"
    return f"{name} ({block})"


# -- estimation -------------------------------------------------------------------------------

def _check_same_model(posts: list[UnitPosterior]) -> dict:
    """The robot every calibration shares, or a CalibrationError naming the odd one."""
    first = posts[0].model.robot
    ref = {"urdf": first.source_name, "tip": first.tip, "joints": list(first.joint_names),
           "model_sha256": model_digest(first)}
    for p in posts[1:]:
        r = p.model.robot
        if r.tip != first.tip or model_digest(r) != ref["model_sha256"]:
            raise CalibrationError(
                f"{p.name}: calibrated on {r.source_name!r} (tip {r.tip!r}), {posts[0].name} on {first.source_name!r} "
                f"(tip {first.tip!r}): a fleet is units of one robot model (the same URDF and tip)")
    return ref


def fleet_effects(posts: list[UnitPosterior]) -> tuple[list, dict[str, list[str]]]:
    """The fleet's model: the effects at least :data:`SHARED_SHARE` of the units have (the
    error-frame components as the union of the units'), and the others by unit.

    Returns
    -------
    effects : list of Effect
        Joint offsets by joint, the error frames, then the physical effects (stiffness before
        mass parts, then by label).
    own : dict
        ``{label: [unit names]}`` of the effects that are not the fleet's.
    """
    K = len(posts)
    count: dict[str, list[str]] = {}
    first: dict[str, object] = {}
    comps: set = set()
    for p in posts:
        for e in p.model.effects:
            count.setdefault(e.label, []).append(p.name)
            first.setdefault(e.label, e)
            if is_error_frames(e):
                comps |= set(e.components)
    shared = {lab for lab, who in count.items() if len(who) >= max(MIN_OBSERVED, SHARED_SHARE * K)}
    own = {lab: who for lab, who in count.items() if lab not in shared}
    offsets = sorted((first[lab] for lab in shared if first[lab].geometric and first[lab].kind == "joint"),
                     key=lambda e: e.joint)
    geo = [ErrorFrames(tuple(sorted(comps)))] if any(is_error_frames(first[lab]) for lab in shared) else []
    rest = sorted((first[lab] for lab in shared if not first[lab].geometric), key=lambda e: ("+" in e.label, e.label))
    # effects are rebuilt from their JSON: the fleet's own objects, not a unit's
    return [effect_from_json(e.to_json()) for e in offsets + geo + rest], own


def estimate_fleet(cals, names=None) -> FleetPrior:
    """Estimate the fleet's population from K calibrations of one robot model (module docstring).

    Parameters
    ----------
    cals : sequence of Calibration
    names : sequence of str, optional
        The units' names (their files), for messages and the report.

    Returns
    -------
    FleetPrior

    Raises
    ------
    CalibrationError
        Fewer than :data:`MIN_UNITS` calibrations, calibrations of different models, or without
        their uncertainty.
    """
    cals = list(cals)
    names = [f"unit {k + 1}" for k in range(len(cals))] if names is None else [str(n) for n in names]
    K = len(cals)
    if K < MIN_UNITS:
        raise CalibrationError(
            f"a fleet prior needs at least {MIN_UNITS} calibrations of one robot model, got {K}"
            + (f" ({names[0]})" if K else "") + ": from one unit the unit-to-unit spread is unknown, and its own "
            "posterior is no prior for another unit; calibrate the next unit with the generic prior")
    posts = [unit_posterior(c, n) for c, n in zip(cals, names)]
    robot = _check_same_model(posts)
    effects, own = fleet_effects(posts)
    fm = ArmModel(posts[0].model.robot, ("0",), tuple(effects))
    sp = fm.space()
    blocks_of = param_blocks(fm)
    observed = {nm: sum(nm in p.names for p in posts) for nm in sp.names[fm.head_size:]}
    pnames = [nm for nm in sp.names[fm.head_size:] if observed[nm] >= MIN_OBSERVED]
    if not pnames:
        raise CalibrationError(f"{', '.join(names[:3])}: no parameter besides registration and tool was determined "
                               f"by {MIN_OBSERVED} units or more: nothing for a fleet to share")
    units_of = tuple(sp.params[sp.index(nm)].unit for nm in pnames)
    obs = _observations(posts, pnames)
    mu, Sigma, mean_cov, lam, it = _em(obs, len(pnames))
    c_K = inflation(K)
    cov = c_K ** 2 * (Sigma + mean_cov)
    fp = FleetPrior(robot=robot, effects=tuple(effects), names=tuple(pnames), units_of=units_of,
                    blocks=tuple(blocks_of[nm] for nm in pnames), mean=mu, population=Sigma, mean_cov=mean_cov,
                    covariance=0.5 * (cov + cov.T), n_units=K, shrinkage=lam, inflation=c_K,
                    noise_m=float(np.median([p.noise_m for p in posts])),
                    n_observed=np.array([observed[nm] for nm in pnames]), iterations=it)
    units = []
    for k, p in enumerate(posts):
        # where the unit lies: in the fleet estimated without it (a deviant unit among K widens the
        # spread it is measured against: with itself in, a 1-dof distance stays below ~K - 1)
        loo = _leave_out(fp, obs, k, (mu, Sigma))
        m, S = p.estimate()
        blocks = {} if loo is None else loo.where(dict(zip(p.names, m)), S, p.names, posterior=False)
        mine = [lab for lab in p.labels if lab in own and not is_refinement(lab)]
        units.append({"name": p.name, "effects": list(p.labels), "own_effects": mine, "blocks": blocks,
                      "unusual_blocks": unusual_blocks(blocks),
                      "outlying": bool(mine) or bool(unusual_blocks(blocks)),
                      "noise_mm": p.noise_m * 1e3})
    log.info(f"fleet of {K}: {len(pnames)} parameters, shrinkage {lam:.2f}, c_K {c_K:.2f}, {it} EM rounds; "
             f"{sum(u['outlying'] for u in units)} outlying unit(s)")
    return FleetPrior(**{**fp.__dict__, "units": tuple(units)})


def _observations(posts: list[UnitPosterior], pnames: list[str]) -> list[tuple]:
    """Per unit: the indices into ``pnames`` of the parameters it determined, the data's
    information on them and its vector ``h = I m`` (the parameters outside the fleet's, a unit's own
    effect, profiled out), its fitted values and their posterior variances."""
    pos = {nm: i for i, nm in enumerate(pnames)}
    obs = []
    for p in posts:
        sel = [i for i, nm in enumerate(p.names) if nm in pos]
        o = np.array([pos[p.names[i]] for i in sel], dtype=int)
        out_ = [i for i in range(len(p.names)) if p.names[i] not in pos]
        Ioo, Ioe, Iee = p.info[np.ix_(sel, sel)], p.info[np.ix_(sel, out_)], p.info[np.ix_(out_, out_)]
        Iee_inv = _inv(Iee) if out_ else np.zeros((0, 0))
        obs.append((o, Ioo - Ioe @ Iee_inv @ Ioe.T, p.h[sel] - Ioe @ Iee_inv @ p.h[out_], p.mean[sel],
                    np.diag(p.cov)[sel]))
    return obs


def _em_start(obs: list[tuple], F: int) -> tuple[np.ndarray, np.ndarray]:
    """EM's start: the mean of the fitted values, their variance (at least the units' own)."""
    mu, var = np.zeros(F), np.zeros(F)
    for i in range(F):
        v = [m[list(o).index(i)] for o, _, _, m, _ in obs if i in o]
        s = [c[list(o).index(i)] for o, _, _, _, c in obs if i in o]
        mu[i] = np.mean(v)
        var[i] = max(np.var(v), np.mean(s))
    return mu, np.diag(var)


def _em(obs: list[tuple], F: int, start: tuple | None = None, max_iter: int = EM_MAX_ITER):
    """``(mu, Sigma, Cov(mu), lambda, rounds)`` of the module docstring on the F parameters of the
    units' observations (:func:`_observations`), from ``start`` (``(mu, Sigma)``; by default
    :func:`_em_start`: a fleet less one unit starts from the whole fleet's)."""
    K = len(obs)
    mu, Sigma = _em_start(obs, F) if start is None else start
    # every unit's information and vector on all F parameters (zero where it determined none):
    # the E-step is then one batched solve over the units
    M = np.zeros((K, F, F))
    H = np.zeros((K, F))
    for k, (o, Mo, h, _, _) in enumerate(obs):
        M[k][np.ix_(o, o)] = Mo
        H[k, o] = h

    def em_round(mu, Sigma):
        Si = _inv(Sigma)
        Vs = np.linalg.inv(Si[None] + M)                      # (K, F, F)
        T = np.einsum("kij,kj->ki", Vs, (Si @ mu)[None] + H)   # (K, F)
        mu_new = T.mean(axis=0)
        D = T - mu_new
        Sigma_new, lam = _shrink((D.T @ D + Vs.sum(axis=0)) / K, D)
        return mu_new, 0.5 * (Sigma_new + Sigma_new.T), lam

    mu, Sigma, lam, it = _squarem(em_round, mu, Sigma, max_iter)
    # the generalised-least-squares information on the mean: sum_k (Sigma + S_k)^-1 over the units'
    # parameters, (Sigma + M^-1)^-1 = M - M (Sigma^-1 + M)^-1 M (Woodbury: M may be singular)
    info = np.zeros((F, F))
    for o, Mo, _, _, _ in obs:
        So = _inv(Sigma[np.ix_(o, o)])
        info[np.ix_(o, o)] += Mo - Mo @ _inv(So + Mo) @ Mo
    return mu, Sigma, _inv(info), lam, it


def _squarem(em_round, mu: np.ndarray, Sigma: np.ndarray, max_iter: int = EM_MAX_ITER):
    """EM rounds from ``(mu, Sigma)`` to :data:`EM_TOL`, accelerated: ``(mu, Sigma, lambda, rounds)``.

    SQUAREM ("Simple and Globally Convergent Methods for Accelerating the Convergence of Any EM
    Algorithm", Varadhan and Roland, 2008, the S3 step length): plain EM creeps where the units
    barely determine a direction (2000 rounds moved a prior standard deviation by 20-45 % more on
    the simulated fleets); the extrapolated point is kept only when its covariance is positive
    definite, else the two plain rounds are. One round here is three EM rounds.
    """
    F = len(mu)
    s0 = np.sqrt(np.diag(Sigma))
    scale = np.concatenate([s0, np.outer(s0, s0).ravel()])

    def vec(mu, Sigma):
        return np.concatenate([mu, Sigma.ravel()]) / scale

    def unvec(v):
        v = v * scale
        return v[:F], v[F:].reshape(F, F)

    lam, it = 1.0, 0
    for it in range(1, max_iter + 1):
        mu1, S1, _ = em_round(mu, Sigma)
        mu2, S2, _ = em_round(mu1, S1)
        t0, t1, t2 = vec(mu, Sigma), vec(mu1, S1), vec(mu2, S2)
        r, v = t1 - t0, t2 - 2 * t1 + t0
        alpha = min(-np.sqrt((r @ r) / max(v @ v, 1e-300)), -1.0)
        mu_x, S_x = unvec(t0 - 2 * alpha * r + alpha ** 2 * v)
        S_x = 0.5 * (S_x + S_x.T)
        try:
            np.linalg.cholesky(S_x)
        except np.linalg.LinAlgError:
            mu_x, S_x = mu2, S2
        mu_new, Sigma_new, lam = em_round(mu_x, S_x)
        change = max(np.max(np.abs(mu_new - mu) / np.sqrt(np.diag(Sigma_new))),
                     np.max(np.abs(Sigma_new - Sigma) / np.sqrt(np.outer(np.diag(Sigma_new), np.diag(Sigma_new)))))
        mu, Sigma = mu_new, Sigma_new
        if change < EM_TOL:
            break
    return mu, Sigma, lam, it


def inflation(K: int) -> float:
    """``c_K = t_{K-1}(0.975) / z(0.975)``: how much wider the predictive of a unit is than the
    population, when its mean and spread are estimated from K units (module docstring)."""
    return float(scipy.stats.t.ppf(0.975, K - 1) / scipy.stats.norm.ppf(0.975))


def _leave_out(fp: FleetPrior, obs: list[tuple], k: int, start: tuple) -> FleetPrior | None:
    """The prior of the fleet estimated without unit k (None with one unit left: no fleet)."""
    K = len(obs) - 1
    if K < MIN_UNITS:
        return None
    mu, Sigma, mean_cov, lam, it = _em(obs[:k] + obs[k + 1:], len(fp.names), start, LOO_MAX_ITER)
    c_K = inflation(K)
    cov = c_K ** 2 * (Sigma + mean_cov)
    return FleetPrior(**{**fp.__dict__, "mean": mu, "population": Sigma, "mean_cov": mean_cov,
                         "covariance": 0.5 * (cov + cov.T), "n_units": K, "shrinkage": lam, "inflation": c_K,
                         "iterations": it, "units": ()})


def _shrink(C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, float]:
    """``C`` shrunk towards its diagonal, with the weight of Schaefer and Strimmer's target D
    (module docstring), from the completed, centred samples ``D`` (K, F)."""
    K = len(D)
    d = np.sqrt(np.clip(np.diag(C), 1e-300, None))
    if K < 3:
        return np.diag(np.diag(C)), 1.0
    X = D / d
    W = X[:, :, None] * X[:, None, :]          # (K, F, F)
    wbar = W.mean(axis=0)
    R = C / np.outer(d, d)
    var_r = K / (K - 1) ** 3 * np.sum((W - wbar) ** 2, axis=0)
    off = ~np.eye(len(C), dtype=bool)
    denom = float(np.sum(R[off] ** 2))
    lam = 1.0 if denom <= 0 else float(np.clip(np.sum(var_r[off]) / denom, 0.0, 1.0))
    Rs = (1.0 - lam) * R + lam * np.eye(len(C))
    return Rs * np.outer(d, d), lam


def _inv(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive-definite matrix (pseudo-inverse if it is singular)."""
    A = 0.5 * (A + A.T)
    try:
        L = np.linalg.cholesky(A)
        Li = np.linalg.solve(L, np.eye(len(A)))
        return Li.T @ Li
    except np.linalg.LinAlgError:
        return np.linalg.pinv(A, hermitian=True)


# -- reading ----------------------------------------------------------------------------------

def load_fleet_prior(path) -> FleetPrior:
    """Read ``fleet_prior.json`` (:meth:`FleetPrior.save`), checked field by field.

    Raises
    ------
    CalibrationError
        Not a fleet prior, another version, or a field that is not what manipcal writes (named).
    """
    path = Path(path)
    try:
        d = json.loads(path.read_bytes().decode("utf-8-sig"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the fleet prior ({exc})") from None

    def bad(where, expected):
        return CalibrationError(f"{path}: {where}: expected {expected} (a hand-edited or damaged file?)")

    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise CalibrationError(f"{path}: not a manipcal fleet prior (written by `manipcal fleet prior`)")
    if d.get("version") != FORMAT_VERSION:
        raise CalibrationError(f"{path}: fleet prior version {d.get('version')!r}, this manipcal reads {FORMAT_VERSION}")
    robot = d.get("robot")
    if not isinstance(robot, dict) or not all(isinstance(robot.get(k), str) for k in ("urdf", "tip", "model_sha256")):
        raise bad("robot", "{'urdf', 'tip', 'model_sha256', 'joints'}")
    effects = []
    for k, e in enumerate(d.get("effects") or []):
        try:
            effects.append(effect_from_json(e))
        except (CalibrationError, KeyError, TypeError, ValueError) as exc:
            raise bad(f"effects[{k}]", f"an effect as manipcal writes it ({exc})") from None
    params = d.get("parameters")
    if not isinstance(params, list) or not params:
        raise bad("parameters", "a non-empty list of {'name', 'unit', 'block', 'mean', ...}")
    F = len(params)
    for k, p in enumerate(params):
        if not isinstance(p, dict) or not isinstance(p.get("name"), str) or not _finite(p.get("mean")):
            raise bad(f"parameters[{k}]", "{'name': str, 'mean': a finite number, ...}")
    names = tuple(p["name"] for p in params)
    known = set()
    for e in effects:
        known |= set(e.space().names)
    unknown = [nm for nm in names if nm not in known]
    if unknown:
        raise bad("parameters", f"names of the effects' parameters, got {unknown[:3]}")

    def matrix(key, pd=True):
        M = d.get(key)
        try:
            M = np.array(M, dtype=float)
        except (TypeError, ValueError):
            raise bad(key, f"a {F} x {F} matrix of numbers") from None
        if M.shape != (F, F) or not np.all(np.isfinite(M)):
            raise bad(key, f"a {F} x {F} matrix of finite numbers, got shape {M.shape}")
        if pd and np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 0:
            raise bad(key, "a positive-definite covariance")
        return 0.5 * (M + M.T)

    method = d.get("method") or {}
    units = d.get("units") or []
    return FleetPrior(robot=robot, effects=tuple(effects), names=names,
                      units_of=tuple(str(p.get("unit", "")) for p in params),
                      blocks=tuple(str(p.get("block", "")) for p in params),
                      mean=np.array([float(p["mean"]) for p in params]),
                      population=matrix("population_covariance", pd=False), mean_cov=matrix("mean_covariance"),
                      covariance=matrix("covariance"), n_units=int(d.get("n_units", 0)),
                      shrinkage=float(method.get("shrinkage", {}).get("lambda", float("nan"))),
                      inflation=float(method.get("inflation", {}).get("c_K", float("nan"))),
                      noise_m=float(d.get("noise_m", 1e-5)),
                      n_observed=np.array([int(p.get("n_units", 0)) for p in params]),
                      units=tuple(units), iterations=int(method.get("em_iterations", 0)), source=str(path))


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def summary(fp, out) -> str:
    """The terminal lines of a fleet prior: its size, findings and outlying units."""
    lines = [f"fleet of {fp.n_units} units: {len(fp.names)} parameters; unit-to-unit covariance shrunk towards "
             f"its diagonal by {fp.shrinkage:.2f}, prior widened {fp.inflation:.2f}x for K = {fp.n_units}; wrote {out}"]
    found = fp.findings()
    lines += [f"  {f['text']}" for f in found[:10]] + ([f"  ... {len(found) - 10} more"] if len(found) > 10 else [])
    if not found:
        lines.append("  no systematic deviation from the URDF shared by the fleet")
    for u in fp.units:
        if u["outlying"]:
            why = [f"{b} (d2 {u['blocks'][b]['d2']:.1f}, {u['blocks'][b]['dof']} dof)" for b in u.get("unusual_blocks", [])]
            why += [f"{lab}, which the fleet lacks" for lab in u["own_effects"]]
            lines.append(f"  outlying: {u['name']}: " + "; ".join(why))
    return "\n".join(lines)
