"""Hidden effects recovered from each measurement kind alone, and from a mix (issue 14).

Two robots as in tests/test_diagnose_hidden.py (``hidden_effect_scenario``, seeds 21 and 22): an iiwa
with a compliant joint (drawn among 2-6) and a UR10 with a 1.2 mm link-length error (joint 2 or
3), both on top of 0.2 mm / 0.2 mrad random geometry and +-15 % true link masses. Data of one
kind each, simulated by :mod:`manipcal.measurements.simulate` from the true robot:

* ``markers``: a 4-marker body 8-12 cm from the flange, 20 % of the markers hidden, 0.01 mm
  tracker noise per axis;
* ``planes``: contacts with 3 planes in general position, 0.01 mm scatter along the normal;
* ``sockets``: contacts with 4 sockets, 0.01 mm seating scatter per axis, one known distance;
* ``mix``: blocks of poses of each kind, planes three times as many (:data:`MIX_CYCLE`).

Figures: ``python benchmarks/measure_models.py`` (benchmarks/results/measure_models.json).

The search is the arm's diagnosis (:func:`manipcal.measurements.diagnosis.diagnose_problem`: robust
weights, geometry under priors weighed by CV, every physical effect family, effects kept
unproven, ripple tables, drop-one findings) on the measurement layer, default settings (2-8 s a
case). A quarter of the poses (blocks) is held out; each kind's held-out error (mean per
observation: marker distance, distance to the plane, distance to the socket) must be within
NEAR_FLOOR of the noise floor (the same mean of the true errors of those observations), and the
hidden effect must be in the diagnosis's ``findings``.
"""
import numpy as np
import pytest

from manipcal.arm.model import ArmModel
from manipcal.effects import PoseSet
from manipcal.measurements import MarkerModel, PlaneModel, Problem, SocketModel
from manipcal.measurements.diagnosis import diagnose_problem
from manipcal.measurements.simulate import simulate_markers, simulate_planes, simulate_sockets
from manipcal.pipeline.run import split_blocks
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import hidden_effect_scenario

NEAR_FLOOR = 1.25   # held-out error within 25 % of the noise floor (issue 4, issue 14)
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


@pytest.fixture(scope="module")
def robots():
    return {"iiwa7": load_robot("iiwa7"), "ur10": load_robot("ur10")}


def scenario(robot, name, n_poses, seed=21):
    if name == "iiwa7":
        return hidden_effect_scenario(robot, "compliance", seed, joints=(2, 3, 4, 5, 6), n_poses=n_poses)
    return hidden_effect_scenario(robot, "geometry", seed, joints=(2, 3), n_poses=n_poses)


def simulated(robot, name, spec, kind):
    """(model on all poses, per-observation noise floor errors, true tool) of one kind."""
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
    cols, truth = simulate_sockets(robot, spec, SOCKETS)
    poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int))
    D = float(np.linalg.norm(SOCKETS[0] - SOCKETS[1]))
    return (SocketModel(poses, cols["socket"], ("a", "b", "c", "d"), distances=((0, 1, D),)),
            np.linalg.norm(cols["contact_error"], axis=1), truth)


def held_out_ratio(model, floor, fitted, z, test):
    """Mean held-out error over the noise floor of the same observations."""
    prob = fitted.on([model.subset(test)])
    err = prob.errors(z)[0]
    f = floor[test]
    return err.mean() / f[~np.isnan(f)].mean()   # hidden markers: NaN, no observation


def run(robot, name, kinds, seed=21):
    mix = len(kinds) > 1
    joint, spec = scenario(robot, name, N_PLANE_CONTACTS if kinds == ("planes",) else N_MIX if mix else N_POSES, seed)
    N = spec.n_poses
    train, test = split_blocks(N, 0.25, spec.seed)
    parts = [simulated(robot, name, spec, k) for k in kinds]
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


KINDS = [("markers",), ("planes",), ("sockets",), ("markers", "planes", "sockets")]
#: Seed 22 puts the compliance on the iiwa's joint 6: a wrist joint with 2 % of joint 2's gravity
#: torque (the candidates once left it out: 30x the floor).
CASES = [("iiwa7", k, s) for s in (21, 22) for k in KINDS] + [("ur10", k, 21) for k in KINDS]


@pytest.mark.parametrize("name,kinds,seed", CASES, ids=[f"{n}-{'+'.join(k)}-{s}" for n, k, s in CASES])
def test_hidden_effect_from_one_kind(robots, name, kinds, seed):
    robot = robots[name]
    joint, res, ratios = run(robot, name, kinds, seed)
    diag = res.diagnosis
    for k, r in ratios.items():
        assert r < NEAR_FLOOR, f"{k}: held-out {r:.3f} x the noise floor; {diag.decisions}"
    physical = {f["label"] for f in diag.findings if f["effect"] not in ("geometry", "joint_offset")}
    if name == "iiwa7":
        # the compliance of the hidden joint, and its mass part (the true link masses are +-15 %
        # off the URDF's) when the data prove it; nothing at another joint
        assert f"compliance@{joint}" in physical, (joint, physical)
        assert physical <= {f"compliance@{joint}", f"compliance@{joint}+mass"}, (joint, physical)
        return
    assert not physical, physical   # geometric only: no physical effect is named
    geometric = [f for f in diag.findings if f["effect"] in ("geometry", "joint_offset")]
    if kinds == ("planes",):
        # Planes see no length (tests/test_measure_identifiability.py): a 1.2 mm error of one link
        # is the same data as the other links shorter by the same share; the fit holds the
        # overall scale at the URDF's and the error shows on the other long link (joint 3 for the
        # link-2 error of seeds 21 and 23, joint 2 for the link-3 error of seed 22). Not named.
        return
    # geometric findings come ranked by largest_mm (manipcal.diagnosis.search): the link-length error first
    assert geometric[0]["effect"] == "geometry" and geometric[0]["joint"] == joint, (joint, geometric[:3])
