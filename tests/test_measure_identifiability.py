"""What each measurement kind alone can identify (issue 14), counted on the composed Jacobian.

The error model is the complete one (a zero offset per joint and six error components per frame,
:func:`manipcal.pipeline.measure.geometry_arm`), analysed by the pivoted QR of
:func:`manipcal.core.identify.identifiability` at the nominal on 200 random poses. The baseline is one
tracker point per pose: registration (6) + tool point (3) + the error frames' identifiable part,
4 R + 6 - 3 in all for R revolute joints (the classical count of a position-only calibration:
31 for the 7-joint iiwa, 27 for the 6-joint UR10). Every other kind is counted against it:

* markers (K = 4 on a rigid body): the tool point's 3 give way to the 3 K marker offsets; the
  body's orientation (three or more markers) is seen through them, its 6 shape parameters too;
* planes: no registration (a plane's pose in the tracker frame is a plane's pose in the base
  frame: -6), each plane's three parameters (+3 per plane), and no scale (-1). What a plane
  cannot see: motion of the tip within it and rotation about its normal, so one plane sees only
  3 of the registration's 6 directions (its own three parameters absorb those) and the robot's
  errors along its normal only; every geometric error is still seen by some pose, and three
  planes in general position see all that tracker points see except the scale;
* sockets: no registration (-6), 3 per socket; without a known distance no scale (-1):
  scaling every length (arm, tool, socket positions) about the base scales every residual;
  ``--socket-distance A,B,MM`` gives it back (+1). With sockets alone the turn about joint 1's
  axis is held by a gauge row too (the QR sees J v = w x r, of the residual's size; see
  :meth:`manipcal.measurements.problem.Problem.gauge`), it is one of the registration's six.
"""
import numpy as np
import pytest

from manipcal.arm.model import ArmModel
from manipcal.measurements import MarkerModel, PlaneModel, PointModel, Problem, SocketModel
from manipcal.pipeline.measure import geometry_arm
from manipcal.measurements.simulate import simulate_markers, simulate_planes, simulate_sockets
from manipcal.effects import PoseSet
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec

N = 200
MARKERS = np.array([[0.0, 0.0, 0.08], [0.05, 0.0, 0.10], [0.0, 0.05, 0.10], [-0.04, -0.03, 0.12]])
PLANES = {"iiwa7": [((0, 0, 1), 0.3), ((1, 0, 0), 0.5), ((0, 1, 1), 0.4)],
          "ur10": [((0, 0, 1), 0.2), ((1, 0, 0), 0.7), ((0, 1, 1), 0.6)]}
SOCKETS = np.array([[0.5, 0.0, 0.3], [0.4, 0.3, 0.4], [0.5, -0.3, 0.5], [0.3, 0.2, 0.7]])
#: Position-only tracker points: 4 R + 6 - 3 (R revolute joints).
POINT_COUNT = {"iiwa7": 4 * 7 + 6 - 3, "ur10": 4 * 6 + 6 - 3}


@pytest.fixture(scope="module", params=["iiwa7", "ur10"])
def data(request):
    name = request.param
    robot = load_robot(name)
    spec = SimSpec(n_poses=N, seed=3)
    mk, truth = simulate_markers(robot, spec, MARKERS, hidden=0.2)
    pl, _ = simulate_planes(robot, spec, PLANES[name])
    so, _ = simulate_sockets(robot, spec, SOCKETS)
    poses = lambda cols: PoseSet(q=cols["q"], station=np.zeros(N, dtype=int))   # noqa: E731
    return name, robot, truth, {"markers": MarkerModel(poses(mk), mk["markers"]),
                                "point": PointModel(poses(mk), truth.p_true),
                                "plane": (poses(pl), pl["plane"]), "socket": (poses(so), so["socket"])}


def count(robot, truth, models):
    """Identifiable parameters of the complete error model on these data (nominal start)."""
    orientation = any(m.kind == "markers" for m in models)
    prob = Problem(ArmModel(robot, ("0",), orientation=orientation), tuple(models))
    prob, z = prob.initial(None if orientation or models[0].kind == "point" else truth.tool_in_tip)
    geo = prob.with_arm(geometry_arm(prob.arm))
    ident, _ = geo.identify(prob.extend(z, geo.arm))
    return ident.n_identifiable


def planes(d, k):
    poses, plane = d["plane"]
    m = plane < k
    return PlaneModel(poses.subset(m), plane[m], tuple("ABC"[:k]))


def sockets(d, k, distance=False):
    poses, socket = d["socket"]
    m = socket < k
    dist = ((0, 1, float(np.linalg.norm(SOCKETS[0] - SOCKETS[1]))),) if distance else ()
    return SocketModel(poses.subset(m), socket[m], tuple("abcd"[:k]), distances=dist)


def test_tracker_points_baseline(data):
    name, robot, truth, d = data
    assert count(robot, truth, [d["point"]]) == POINT_COUNT[name]


def test_markers_see_their_offsets(data):
    name, robot, truth, d = data
    # the tool point (3) replaced by 4 marker offsets (12)
    assert count(robot, truth, [d["markers"]]) == POINT_COUNT[name] - 3 + 3 * len(MARKERS)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_planes_miss_registration_and_scale(data, k):
    name, robot, truth, d = data
    # -6 registration, +3 per plane, -1 scale. One plane: its 3 parameters absorb the 3 registration
    # directions it sees (along its normal, tilts); motion within it and rotation about its normal
    # are not seen. Two planes miss the motion along their common line; three see all but the scale.
    assert count(robot, truth, [planes(d, k)]) == POINT_COUNT[name] - 6 + 3 * k - 1


@pytest.mark.parametrize("k", [1, 4])
def test_sockets_miss_the_scale_without_a_distance(data, k):
    name, robot, truth, d = data
    # -6 registration, +3 per socket, -1 scale (lengths: every one could be a factor larger)
    assert count(robot, truth, [sockets(d, k)]) == POINT_COUNT[name] - 6 + 3 * k - 1


def test_a_known_socket_distance_gives_the_scale(data):
    name, robot, truth, d = data
    assert count(robot, truth, [sockets(d, 4, distance=True)]) == POINT_COUNT[name] - 6 + 12


def test_mixed_data_see_what_each_kind_sees_together(data):
    name, robot, truth, d = data
    # markers register the tracker and measure lengths, the contacts see the probe tip (the tool
    # point, 3, which the markers alone do not: their offsets are relative to it); the planes and
    # sockets add their own parameters (3 each) and nothing is lost to scale or registration
    mixed = [d["markers"], planes(d, 3), sockets(d, 4)]
    assert count(robot, truth, mixed) == POINT_COUNT[name] + 3 * len(MARKERS) + 9 + 12


def test_gauge_directions_are_the_symmetries_they_claim(data):
    """The scale: J v is the residual itself (growing everything grows every residual by the
    same factor), so cos(J v, r) = 1. The turn about joint 1: the cost does not change to first
    order (d RSS / d angle = 2 r . J v = 0) though J v does not vanish."""
    name, robot, truth, d = data
    prob = Problem(ArmModel(robot, ("0",), orientation=True), (d["markers"], sockets(d, 4)))
    prob, z = prob.initial(truth.tool_in_tip)
    geo = prob.with_arm(geometry_arm(prob.arm))
    z = prob.extend(z, geo.arm)
    r, J = geo.evaluate(z)
    yaw = J @ geo.yaw_direction(z)
    # 2 r . J v against |r| |J v|: ~1e-12 for a symmetry (round-off), O(1) for a generic direction
    assert abs(r @ yaw) < 1e-9 * np.linalg.norm(r) * np.linalg.norm(yaw)
    contacts = Problem(geo.arm, (sockets(d, 4),))
    cp, cz = contacts.initial(truth.tool_in_tip)
    r, J = cp.evaluate(cz)
    Jv = J @ cp.scale_direction(cz)
    # first order: the cosine is 1 - O(|error|), the errors being ~1e-3 of the lengths
    assert r @ Jv / (np.linalg.norm(r) * np.linalg.norm(Jv)) > 1 - 1e-3
