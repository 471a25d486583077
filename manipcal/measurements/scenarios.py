"""Recovery scenarios of the measurement models: a hidden effect, data of one kind or a mix.

Two robots (:func:`manipcal.arm.simulate.hidden_effect_scenario`): an iiwa with a compliant joint
(drawn among 2-6) and a UR10 with a 1.2 mm link-length error (joint 2 or 3), both on top of
0.2 mm / 0.2 mrad random geometry and +-15 % true link masses. Data of one kind each, simulated
by :mod:`manipcal.measurements.simulate` from the true robot:

* ``markers``: a 4-marker body 8-12 cm from the flange (:data:`MARKERS`), 20 % of the markers
  hidden, 0.01 mm tracker noise per axis;
* ``planes``: contacts with 3 planes in general position (:data:`PLANES`), 0.01 mm scatter along
  the normal;
* ``sockets``: contacts with 4 sockets (:data:`SOCKETS`), 0.01 mm seating scatter per axis, one
  known distance;
* a mix: blocks of 10 poses of each kind, planes three times as many (:data:`MIX_CYCLE`).

A quarter of the poses (the pipeline's held-out blocks, :func:`manipcal.pipeline.run.split_blocks`)
is held out; :func:`recovery_case` runs the diagnosis
(:func:`manipcal.measurements.diagnosis.diagnose_problem`, default settings) on the rest and
scores each kind's held-out error (mean per observation: marker distance, distance to the
plane, distance to the socket) over the noise floor (the same mean of the true errors of those
observations). The test of the measurement models and their benchmark run these cases.
"""
from __future__ import annotations

import numpy as np

from ..arm.model import ArmModel
from ..arm.simulate import SimSpec, hidden_effect_scenario
from ..effects.effect import PoseSet
from .diagnosis import diagnose_problem
from .markers import MarkerModel
from .plane import PlaneModel
from .problem import Problem
from .simulate import simulate_markers, simulate_planes, simulate_sockets
from .socket import SocketModel

__all__ = ["KINDS", "MARKERS", "PLANES", "SOCKETS", "N_POSES", "N_PLANE_CONTACTS", "MIX_CYCLE", "N_MIX",
           "TOOL_DRAWING_ERROR_M", "ROBOTS", "hidden_effect_spec", "simulate_kind", "held_out_ratio",
           "recovery_case"]

#: The data sets of the cases: each kind alone, and the three mixed.
KINDS = [("markers",), ("planes",), ("sockets",), ("markers", "planes", "sockets")]
#: The robots the scenarios are written for (their planes and hidden effects).
ROBOTS = ("iiwa7", "ur10")
#: Poses of a case with markers or sockets alone.
N_POSES = 300
#: A plane contact gives one equation, a marker or socket contact three: planes alone get three
#: times the contacts for the same equations (at 300 the iiwa's ~55 parameters on 220 training
#: equations predicted 1.29x the floor).
N_PLANE_CONTACTS = 900
#: The mix: blocks of 10 poses dealt in this cycle, planes three times as often for the same
#: reason (with a third of 300 poses, 25 held-out plane contacts: their mean scatters by +-16 %
#: and one seed of four gave 1.38x the floor), on 500 poses.
MIX_CYCLE = ("markers", "planes", "planes", "planes", "sockets")
N_MIX = 500
#: Marker offsets in the tip frame [m]: a non-planar body, as a motion-capture target.
MARKERS = np.array([[0.0, 0.0, 0.08], [0.05, 0.0, 0.10], [0.0, 0.05, 0.10], [-0.04, -0.03, 0.12]])
#: Planes (normal, offset [m]) and sockets [m] in the base frame, inside both arms' reach.
PLANES = {"iiwa7": [((0, 0, 1), 0.3), ((1, 0, 0), 0.5), ((0, 1, 1), 0.4)],
          "ur10": [((0, 0, 1), 0.2), ((1, 0, 0), 0.7), ((0, 1, 1), 0.6)]}
SOCKETS = np.array([[0.5, 0.0, 0.3], [0.4, 0.3, 0.4], [0.5, -0.3, 0.5], [0.3, 0.2, 0.7]])
#: The contacts' tool start: the probe's drawing, 1 mm off per axis (the fit recovers the rest).
TOOL_DRAWING_ERROR_M = 1e-3


def _check_name(name: str) -> None:
    if name not in ROBOTS:
        raise ValueError(f"no measurement scenario for robot {name!r}; possible values are {', '.join(ROBOTS)}")


def hidden_effect_spec(robot, name: str, n_poses: int, seed: int = 21) -> tuple[int, SimSpec]:
    """The hidden effect of robot ``name`` drawn by ``seed``: a compliance at one of the iiwa's
    joints 2-6, a link-length error of the UR10 at joint 2 or 3.

    Returns
    -------
    joint : int
        The joint of the hidden effect (1-based).
    spec : SimSpec
        The simulation, ``n_poses`` poses.
    """
    _check_name(name)
    if name == "iiwa7":
        return hidden_effect_scenario(robot, "compliance", seed, joints=(2, 3, 4, 5, 6), n_poses=n_poses)
    return hidden_effect_scenario(robot, "geometry", seed, joints=(2, 3), n_poses=n_poses)


def simulate_kind(robot, name: str, spec: SimSpec, kind: str):
    """Data of one kind on every pose of ``spec``.

    Parameters
    ----------
    robot : Robot
    name : {"iiwa7", "ur10"}
        Chooses the planes.
    spec : SimSpec
    kind : {"markers", "planes", "sockets"}

    Returns
    -------
    model : Measurement
        The measurement model on all poses.
    floor : ndarray [m]
        The true error of every observation, shape (N, K) for markers (NaN where hidden), (N,)
        for contacts: the noise floor.
    truth : manipcal.arm.simulate.Truth
        The simulation's truth (its ``tool_in_tip`` [m]).
    """
    _check_name(name)
    N = spec.n_poses
    if kind == "markers":
        cols, truth = simulate_markers(robot, spec, MARKERS, hidden=0.2)
        poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int))
        floor = np.linalg.norm(cols["markers"] - cols["markers_true"], axis=2)   # NaN where hidden
        return MarkerModel(poses, cols["markers"]), floor, truth
    if kind == "planes":
        cols, truth = simulate_planes(robot, spec, PLANES[name])
        poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int))
        return PlaneModel(poses, cols["plane"], ("A", "B", "C")), np.abs(cols["contact_error"]), truth
    if kind != "sockets":
        raise ValueError(f"unknown measurement kind {kind!r}; possible values are markers, planes, sockets")
    cols, truth = simulate_sockets(robot, spec, SOCKETS)
    poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int))
    D = float(np.linalg.norm(SOCKETS[0] - SOCKETS[1]))
    return (SocketModel(poses, cols["socket"], ("a", "b", "c", "d"), distances=((0, 1, D),)),
            np.linalg.norm(cols["contact_error"], axis=1), truth)


def held_out_ratio(model, floor: np.ndarray, fitted: Problem, z: np.ndarray, test: np.ndarray) -> float:
    """Mean held-out error over the noise floor of the same observations.

    Parameters
    ----------
    model : Measurement
        The kind's model on all its poses.
    floor : ndarray [m]
        :func:`simulate_kind`'s floor of those poses.
    fitted : Problem
        The fitted arm with this kind's measurement (its nuisance parameters).
    z : ndarray
        ``fitted``'s parameters: the arm's, then this kind's.
    test : ndarray of int
        The held-out poses of ``model``.
    """
    prob = fitted.on([model.subset(test)])
    err = prob.errors(z)[0]
    f = floor[test]
    return err.mean() / f[~np.isnan(f)].mean()   # hidden markers: NaN, no observation


def recovery_case(robot, name: str, kinds: tuple[str, ...], seed: int = 21):
    """One case: simulate, hold out a quarter, diagnose the rest, score each kind held out.

    Parameters
    ----------
    robot : Robot
        The nominal robot of ``name``.
    name : {"iiwa7", "ur10"}
    kinds : tuple of str
        One of :data:`KINDS`.
    seed : int

    Returns
    -------
    joint : int
        The hidden effect's joint.
    result : MeasureDiagnosis
        :func:`~manipcal.measurements.diagnosis.diagnose_problem`'s result (``.diagnosis``,
        ``.problem``, ``.z``).
    ratios : dict
        Kind -> held-out mean error over the noise floor.
    """
    from ..pipeline.run import split_blocks   # the held-out blocks ``calibrate`` takes

    mix = len(kinds) > 1
    joint, spec = hidden_effect_spec(robot, name, N_PLANE_CONTACTS if kinds == ("planes",) else N_MIX if mix
                                     else N_POSES, seed)
    N = spec.n_poses
    train, test = split_blocks(N, 0.25, spec.seed)
    parts = [simulate_kind(robot, name, spec, k) for k in kinds]
    # a mix takes blocks of 10 poses of each kind in MIX_CYCLE (one truth: the same spec; blocks,
    # as planes and sockets are dealt in turn)
    cycle = np.array(MIX_CYCLE if mix else kinds)[(np.arange(N) // 10) % (len(MIX_CYCLE) if mix else 1)]
    pick = [np.flatnonzero(cycle == k) for k in kinds]
    tr = [np.intersect1d(train, p) for p in pick]
    te = [np.intersect1d(test, p) for p in pick]
    arm = ArmModel(robot, ("0",), orientation="markers" in kinds)
    prob = Problem(arm, tuple(m.subset(i) for (m, _, _), i in zip(parts, tr)))
    tool0 = parts[0][2].tool_in_tip + TOOL_DRAWING_ERROR_M
    res = diagnose_problem(prob, tool0=None if kinds == ("markers",) else tool0, seed=spec.seed)
    ratios = {}
    for k, (m, floor, _), i in zip(kinds, parts, te):
        fitted = Problem(res.problem.arm, (next(mm for mm in res.problem.measurements if mm.kind == m.kind),))
        zs = np.concatenate([res.z[: len(res.problem.arm.space())]]
                            + [res.z[sl] for mm, sl in zip(res.problem.measurements, res.problem.slices())
                               if mm.kind == m.kind])
        ratios[k] = held_out_ratio(m, floor, fitted, zs, i)
    return joint, res, ratios
