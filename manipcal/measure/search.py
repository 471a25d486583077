"""Effects on a :class:`~manipcal.measure.problem.Problem`: geometry, then named physical effects.

A reduced form of the diagnosis (:mod:`manipcal.diagnose`) for any mix of measurement kinds,
until the diagnosis itself takes a measurement problem (it is written for one tracker point per
pose). The steps:

1. **nominal**: registration, tool and the nuisance parameters (:meth:`Problem.initial`);
2. **geometry**: a zero offset per joint and a full error frame per joint, the frames one
   identifiability group each from the tip (as :func:`manipcal.diagnose.geometry_effects`:
   of two equivalent components the later frame's is kept, so a link-length error of link j
   stays on frame j), every identifiable parameter of the composed Jacobian fitted (least
   squares; no prior);
3. **physical effects**: each candidate (``compliance@j``, the URDF gravity torque of joint j)
   fitted on top; the best is named when the nested-model F-test
   (:func:`manipcal.diagnose.f_test`) has p below :data:`manipcal.diagnose.ALPHA`, and the
   search repeats until none passes;
4. each named compliance gets its mass part (``compliance@j+all``: the URDF masses are
   estimates, see :mod:`manipcal.effects.compliance`), and the model is refitted.

Geometric findings are ranked as the diagnosis ranks them, by ``largest_mm``: how far the
block's largest single parameter moves the measured quantity (RMS over the residual rows, mm).
No cross-validation and no prior here: the F-test alone guards the naming.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from ..diagnose import ALPHA, f_test
from ..effects import Compliance, ErrorFrames, JointOffset, error_frame_names
from ..effects.base import PoseSet
from .problem import Problem


@dataclass
class Search:
    """Result of :func:`search_effects`.

    Attributes
    ----------
    problem : Problem
        The final model's problem (its arm carries the selected effects).
    z : ndarray
    ident : Identifiability
    named : list of str
        Physical effects named, in order (``compliance@3``).
    geometry : list of dict
        Per joint ``{"joint", "largest_mm"}``, largest first.
    log : list of str
    """

    problem: Problem
    z: np.ndarray
    ident: object
    named: list = field(default_factory=list)
    geometry: list = field(default_factory=list)
    log: list = field(default_factory=list)


def geometry_arm(arm, error_model: str = "full"):
    """The arm with a joint offset per joint and one error-frame effect per joint, tip first."""
    n = arm.robot.n_joints
    comps = error_frame_names(n, error_model)
    frames = [ErrorFrames(tuple(c for c in comps if c[0] == j)) for j in range(n, 0, -1)]
    return arm.with_effects(list(arm.effects) + [JointOffset(j) for j in range(1, n + 1)]
                            + [f for f in frames if f.components])


def _fit(prob: Problem, z: np.ndarray):
    prob, z, fit, ident = prob.calibrate(z0=z)
    return prob, z, fit.rss, ident


def search_effects(prob: Problem, tool0=None, candidates: list[int] | None = None,
                   max_rounds: int = 3) -> Search:
    """Steps 1-4 of the module docstring.

    Parameters
    ----------
    prob : Problem
        Its arm without effects.
    tool0 : ndarray, shape (3,), optional
        Start of the tool point in the tip frame [m] (contacts; see :meth:`Problem.initial`).
    candidates : list of int, optional
        Joints whose compliance is tried (by default every joint where it applies,
        :meth:`manipcal.effects.Effect.applicable`, as the diagnosis's candidates: a wrist joint
        carries a small torque but can be soft enough to move the tip by 0.3 mm).

    Returns
    -------
    Search
    """
    # many small problems (a few thousand rows x ~60 columns): BLAS threads only add overhead, as
    # in the diagnosis (a 2862 x 60 QR: 87 ms with the default threads on a loaded 2-core
    # machine, 10 ms with one)
    with threadpool_limits(limits=1, user_api="blas"):
        return _search(prob, tool0, candidates, max_rounds)


def _search(prob: Problem, tool0, candidates, max_rounds) -> Search:
    log = []
    prob0, z0 = prob.initial(tool0)
    geo = prob0.with_arm(geometry_arm(prob0.arm))
    prob_g, z_g, rss_g, ident_g = _fit(geo, prob0.extend(z0, geo.arm))
    m = len(prob_g.evaluate(z_g, False)[0])
    log.append(f"geometry: {ident_g.n_identifiable} identifiable parameters, RSS {rss_g:.4g} m^2 on {m} rows")
    robot = prob.arm.robot
    poses = _poses_of(prob)
    joints = ([j for j in range(1, robot.n_joints + 1) if not Compliance(j).applicable(poses, robot)]
              if candidates is None else list(candidates))
    cur, z_cur, rss_cur, ident_cur = prob_g, z_g, rss_g, ident_g
    named: list[int] = []
    for _ in range(max_rounds):
        best = None
        for j in joints:
            if j in named:
                continue
            eff = Compliance(j).prepare(robot, poses)
            cand = cur.with_arm(cur.arm.with_effects(list(cur.arm.effects) + [eff]))
            res = _fit(cand, cur.extend(z_cur, cand.arm))
            F, p = f_test(rss_cur, res[2], ident_cur.n_identifiable, res[3].n_identifiable, m)
            if best is None or res[2] < best[1][2]:
                best = (j, res, F, p)
        if best is None:
            break
        j, res, F, p = best
        log.append(f"compliance@{j}: RSS {rss_cur:.4g} -> {res[2]:.4g} m^2, F = {F:.1f}, p = {p:.2g}")
        if p >= ALPHA:
            break
        named.append(j)
        cur, z_cur, rss_cur, ident_cur = res
    if named:   # the mass part of each named compliance (the URDF masses are estimates)
        effects = [e for e in cur.arm.effects if not isinstance(e, Compliance)]
        effects += [Compliance(j, "all").prepare(robot, poses) for j in named]
        arm = cur.arm.with_effects(effects)
        P_geo = len(prob_g.arm.space())
        z = np.concatenate([z_cur[:P_geo], np.zeros(len(arm.space()) - P_geo), z_cur[len(cur.arm.space()):]])
        for j, sl in zip(named, arm.effect_slices()[-len(named):]):   # start: the torque part's value
            z[sl.start] = z_cur[[s for s, e in zip(cur.arm.effect_slices(), cur.arm.effects)
                                 if isinstance(e, Compliance) and e.joint == j][0].start]
        cur, z_cur, rss_cur, ident_cur = _fit(cur.with_arm(arm), z)
        log.append(f"with the mass parts: RSS {rss_cur:.4g} m^2")
    return Search(cur, z_cur, ident_cur, [f"compliance@{j}" for j in named], geometry_ranking(cur, z_cur), log)


def _poses_of(prob: Problem):
    """All poses of the problem as one PoseSet (the effects' preparation)."""
    ps = [m.poses for m in prob.measurements]
    return PoseSet(q=np.vstack([p.q for p in ps]), station=np.concatenate([p.station for p in ps]))


def geometry_ranking(prob: Problem, z: np.ndarray) -> list[dict]:
    """Per joint, ``largest_mm`` of its joint offset and error frame (see the module docstring)."""
    _, J = prob.evaluate(z)
    names = prob.space().params
    out = {}
    for i, p in enumerate(names):
        if p.effect in ("geometry", "joint_offset") and p.joint is not None:
            mm = float(np.sqrt(np.mean((J[:, i] * z[i]) ** 2))) * 1e3
            out[p.joint] = max(out.get(p.joint, 0.0), mm)
    return sorted(({"joint": j, "largest_mm": v} for j, v in out.items()), key=lambda d: -d["largest_mm"])
