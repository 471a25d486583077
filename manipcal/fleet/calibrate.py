"""``calibrate --prior fleet_prior.json``: the diagnosis of one unit under its fleet's prior.

The MAP prior becomes the fleet's, ``N(mean, covariance)`` (:meth:`manipcal.fleet.prior.
FleetPrior.prior`), on the fleet's model: its joint offsets, error-frame components and the
physical effects the fleet shares take the place of the geometry step
(:meth:`FleetData.geometry`). Registration and tool have no prior, as always. The search is the
diagnosis's (:mod:`manipcal.diagnosis.search`) with three changes, all through its data seam:

* the prior weight is the noise's (prior scale 1): the fleet's prior is a distribution of the
  fleet, not a tolerance whose weight CV has to guess (:attr:`FleetData.prior_grid`);
* the prior's rows count as observations: for identifiability (a parameter the fleet holds is
  determined whatever the poses, :meth:`FleetData.identifiability_rows`), in the F-test of a
  candidate (the nested test of the MAP fits: :attr:`FleetData.n_rows` counts the rows, the
  residual sums of squares hold them) and in the noise's degrees of freedom (the effective
  number of parameters ``tr(H)`` of the MAP fit, :meth:`FleetData.n_params`); so fewer poses
  than parameters are allowed;
* a physical effect the fleet lacks (a compliant joint, a damaged gear) is a candidate under its
  own generic prior and must pass the rule on the unit's own data, as without a fleet.

The report then says which directions of the fleet's parameters the data left to the prior
(:func:`left_to_prior`) and where the unit lies in its fleet, per block (:meth:`FleetPrior.where`).
"""
from __future__ import annotations

import logging

import numpy as np

from ..diagnosis.search import PointData
from .prior import is_refinement, unusual_blocks
from ..diagnosis.search import diagnose_data
from ..effects import Transmission
from ..effects.effect import PoseSet, effect_trait

log = logging.getLogger(__name__)

#: A direction of the fleet's parameters is *left to the prior* when the unit's data hold less
#: information on it than the prior (its posterior variance above half the prior's).
DATA_SHARE = 0.5


class FleetData(PointData):
    """The tracker's data seam of the diagnosis under a fleet prior (module docstring).

    Parameters
    ----------
    fleet : FleetPrior
    robot, poses, p_meas, stations, rot_meas
        As :func:`manipcal.diagnosis.search.diagnose`.
    """

    prior_grid = (1.0,)

    def __init__(self, fleet, robot, poses: PoseSet, p_meas, stations, rot_meas=None, **kw):
        super().__init__(robot, poses, p_meas, stations, rot_meas, **kw)
        fleet.check_robot(robot)
        self.fleet = fleet
        self.noise_m = fleet.noise_m   # the prior's weight before the unit's own noise is read

    def geometry(self, nominal, x0, error_model):
        """The fleet's effects (its offsets, error frames and shared physical effects)."""
        return [e.prepare(self.robot, self.poses) if isinstance(e, Transmission) else e for e in self.fleet.effects]

    def prior(self, model):
        return self.fleet.prior(model)

    def identifiability_rows(self, model):
        return self.fleet.noise_m * self.fleet.prior(model).root

    def n_rows(self, w) -> int:
        """The data's rows and the fleet prior's (pseudo-observations of the MAP fit)."""
        return super().n_rows(w) + len(self.fleet.names)

    def n_params(self, model, x, free, scale) -> float:
        """The MAP fit's effective number of parameters ``tr(H)`` at prior weight ``scale`` [m]."""
        _, J, _, _ = self.linear(model, x)
        return effective_parameters(J.reshape(-1, J.shape[-1])[:, free], model, free, self.fleet.prior(model), scale)


def effective_parameters(Jf: np.ndarray, model, free: np.ndarray, prior, scale: float) -> float:
    """``tr((J^T J + scale^2 G^T G)^-1 J^T J)`` on the free columns: the parameters the data, not
    the prior, determine (the trace of the hat matrix of the MAP fit; ``G`` the prior's rows)."""
    from dataclasses import replace

    free = np.asarray(free, dtype=bool)
    A = Jf.T @ Jf
    if scale <= 0:
        return float(np.linalg.matrix_rank(Jf))
    Ap, _ = replace(prior, scale=scale).rows(free, np.zeros(free.size))
    M = A + Ap.T @ Ap
    return float(np.trace(np.linalg.lstsq(M, A, rcond=None)[0]))


def diagnose_fleet(fleet, robot, poses: PoseSet, p_meas, stations, *, folds: int = 5, seed: int = 0,
                   error_model: str = "full", rot_meas=None, **kw):
    """:func:`manipcal.diagnosis.search.diagnose` under the fleet's prior (module docstring)."""
    data = FleetData(fleet, robot, poses, p_meas, stations, rot_meas)
    diag = diagnose_data(data, folds=folds, seed=seed, error_model=error_model, **kw)
    diag.prior_of = data.prior   # the learning curve's refits: under the fleet's prior, as the search's
    return diag


def left_to_prior(fleet, model, free, J: np.ndarray, sigma_m: float) -> dict:
    """Which directions of the fleet's parameters the unit's data left to the prior.

    In the prior's whitened coordinates (``u = L^-1 (x - mean)``, ``L L^T`` the fleet prior's
    covariance) the data's information is ``B = L^T J^T J L / sigma^2`` (registration and tool
    profiled out: ``J`` the fleet columns' part orthogonal to theirs); along an eigenvector of
    ``B`` with eigenvalue ``b`` the posterior variance is ``1 / (1 + b)`` of the prior's. A
    direction is left to the prior when the data hold less than :data:`DATA_SHARE` of it.

    Parameters
    ----------
    fleet : FleetPrior
    model : ArmModel
        The unit's final model.
    free : ndarray of int or bool
        Its free parameters.
    J : ndarray, shape (m, P)
        The data's Jacobian (weighted rows) at the fit.
    sigma_m : float
        The noise per axis [m].

    Returns
    -------
    dict
        ``n_directions`` (the fleet parameters of the model), ``n_left`` (left to the prior),
        ``data_share`` per direction (sorted, largest first), ``left`` the directions left,
        each with its ``data_share`` and the parameters it is made of (``{name: weight}``,
        the three largest), and ``by_parameter`` (the data's share of each parameter's variance
        reduction: ``1 - posterior / prior`` variance).
    """
    names = model.space().names
    free = np.asarray(free)
    free = np.flatnonzero(free) if free.dtype == bool else np.sort(free.astype(int))
    pos = {nm: i for i, nm in enumerate(names)}
    fl = [k for k, nm in enumerate(fleet.names) if nm in pos and pos[nm] in set(free.tolist())]
    cols = np.array([pos[fleet.names[k]] for k in fl], dtype=int)
    head = np.array([i for i in free if i < model.head_size], dtype=int)
    Jc = J[:, cols]
    if head.size:   # registration and tool profiled out: what the fleet parameters alone explain
        Q, _ = np.linalg.qr(J[:, head])
        Jc = Jc - Q @ (Q.T @ Jc)
    C = fleet.covariance[np.ix_(fl, fl)]
    L = np.linalg.cholesky(C)
    B = (Jc @ L).T @ (Jc @ L) / sigma_m ** 2
    b, V = np.linalg.eigh(0.5 * (B + B.T))
    b = np.clip(b, 0.0, None)
    share = b / (1.0 + b)
    order = np.argsort(-share)
    left = []
    for i in order:
        if share[i] >= DATA_SHARE:
            continue
        d = L @ V[:, i]   # the direction in parameter units
        w = np.abs(d) / np.sqrt(np.diag(C))   # each parameter's part, in its prior sigmas
        top = np.argsort(-w)[:3]
        left.append({"data_share": float(share[i]),
                     "parameters": {fleet.names[fl[t]]: float(w[t] / w.sum()) for t in top}})
    post = np.linalg.inv(np.linalg.inv(C) + Jc.T @ Jc / sigma_m ** 2)
    by = {fleet.names[k]: float(1.0 - post[j, j] / C[j, j]) for j, k in enumerate(fl)}
    return {"n_directions": len(fl), "n_left": len(left), "threshold": DATA_SHARE,
            "data_share": [float(share[i]) for i in order], "left": left, "by_parameter": by}


def fleet_section(fleet, cal, diag, J: np.ndarray, free) -> dict:
    """The report's ``fleet`` section: the prior, which directions the data left to it, where
    the unit lies in its fleet (per block) and the effects it has that the fleet lacks.

    Parameters
    ----------
    fleet : FleetPrior
    cal : Calibration
        The unit's calibration (final fit, with its uncertainty under the fleet prior).
    diag : Diagnosis
    J : ndarray, shape (m, P)
        The final fit's (weighted) data Jacobian.
    free : ndarray of int
        The final fit's free parameters.
    """
    model = cal.model
    sigma = cal.uncertainty["sigma_fit_m"]
    left = left_to_prior(fleet, model, free, J, sigma)
    names = model.space().names
    unc = cal.uncertainty
    fidx = np.asarray(unc["free"])
    cov = unc["factor"] @ unc["factor"].T
    x = {names[i]: float(cal.x[i]) for i in fidx}
    where = fleet.where(x, cov, [names[i] for i in fidx], posterior=True)
    own = [d["effect"] for d in diag.decisions if d["status"] == "named" and not is_refinement(d["effect"])
           and not effect_trait(d["effect"].partition("@")[0], "geometric", False)
           and d["effect"] not in {e.label for e in fleet.effects}]
    outlying_blocks = sorted(b for b, v in where.items() if v["outlying"])
    unusual = unusual_blocks(where)
    return {
        "source": fleet.source, "n_units": fleet.n_units, "prior_scale": diag.prior_scale,
        "shrinkage": fleet.shrinkage, "inflation": fleet.inflation,
        "directions": left,
        "blocks": where,
        "outlying_blocks": outlying_blocks,
        "unusual_blocks": unusual,
        "own_effects": own,
        "outlying": bool(unusual or own),
        "level": 0.99,
    }


def fleet_markdown(sec: dict) -> list[str]:
    """The report.md lines of the ``fleet`` section."""
    lines = ["## Where this unit lies in its fleet", "",
             f"Calibrated under the prior of a fleet of {sec['n_units']} units (`{sec['source']}`: the fleet mean and "
             f"its unit-to-unit covariance, shrunk towards its diagonal by {sec['shrinkage']:.2f} and widened "
             f"{sec['inflation']:.2f}x for the number of units), weighed at the noise.", ""]
    d = sec["directions"]
    lines.append(f"Of the {d['n_directions']} directions of the fleet's parameters, the data hold more than "
                 f"{d['threshold']:.0%} of the information on {d['n_directions'] - d['n_left']}; "
                 f"**{d['n_left']} were left to the prior**"
                 + (":" if d["left"] else "."))
    for dd in d["left"][:8]:
        lines.append(f"- data {dd['data_share']:.0%}: " + ", ".join(f"`{k}` ({v:.0%})" for k, v in dd["parameters"].items()))
    if len(d["left"]) > 8:
        lines.append(f"- ... {len(d['left']) - 8} more (report.json, fleet.directions)")
    lines += ["", "Per block, the squared Mahalanobis distance of this unit's estimate from the fleet mean (under the "
              "fleet, the estimate scatters with the prior's covariance less its own posterior's), its degrees of "
              f"freedom and p-value; flagged beyond the {sec['level']:.0%} quantile:", "",
              "| block | d2 | dof | p | |", "| --- | --- | --- | --- | --- |"]
    for b, v in sec["blocks"].items():
        lines.append(f"| {b} | {v['d2']:.2f} | {v['dof']} | {v['p']:.2g} | {'**outlying**' if v['outlying'] else ''} |")
    lines.append("")
    if sec["own_effects"]:
        lines.append("Named on this unit and not in its fleet: " + ", ".join(f"**{e}**" for e in sec["own_effects"])
                     + " (a fault its fleet does not have).")
    if sec["unusual_blocks"]:
        lines.append("Beyond the 99th percentile over the number of blocks (Bonferroni: about 1 % of normal units): "
                     + ", ".join(f"**{b}**" for b in sec["unusual_blocks"]) + ".")
    lines.append("**This unit is unusual in its fleet.**" if sec["outlying"] else
                 "This unit lies within its fleet" + (" (a block beyond its own 99th percentile is expected in one unit "
                                                      "of seven with ~15 blocks)." if sec["outlying_blocks"] else "."))
    return lines + [""]
