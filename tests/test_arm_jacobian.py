"""The analytic identification Jacobian against central differences on the manifold.

Every parameter of manipcal is a coordinate of a chart (twists through exp6/exp3, joint-angle
changes through pin.integrate of a 1-DoF joint, which is plain addition), so a central difference
in the parameter is a difference on the manifold. Step h = 1e-6: truncation error ~h^2 |f'''| ~ 1e-12
(lever ~1 m), round-off ~eps |f| / h ~ 1e-10 m; hence atol 1e-8 on columns of size ~1.
"""
import numpy as np
import pytest

from manipcal.arm.model import ArmModel
from manipcal.effects import (Backlash, Compliance, ErrorFrames, JointOffset, PoseSet, Thermal, Transmission,
                              error_frame_names)
from manipcal.effects.effect import direction_from_order
from manipcal.arm.robot import load_robot

H = 1e-6
ATOL = 1e-8  # see module docstring


def _fd(model, x, poses, maps):
    P = len(x)
    out = np.empty((poses.n, 3, P))
    for i in range(P):
        dx = np.zeros(P)
        dx[i] = H
        pp, _ = model.evaluate(x + dx, poses, maps, jacobian=False)
        pm, _ = model.evaluate(x - dx, poses, maps, jacobian=False)
        out[:, :, i] = (pp - pm) / (2 * H)
    return out


@pytest.mark.parametrize("urdf", ["iiwa7", "ur10"])
def test_jacobian_matches_central_differences(urdf):
    robot = load_robot(urdf)
    rng = np.random.default_rng(3)
    N, n = 12, robot.n_joints
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (N, n))
    poses = PoseSet(q=q, station=rng.integers(0, 2, N), temp_c=20 + rng.uniform(-4, 4, N),
                    direction=direction_from_order(q))
    effects = [ErrorFrames(tuple(error_frame_names(n, "full"))), JointOffset(2), Compliance(2), Transmission(3),
               Backlash(4), Thermal(3)]
    effects = [e.prepare(robot, poses) for e in effects]
    model = ArmModel(robot, ("A", "B"), tuple(effects))
    # away from zero so that Jexp6/Jexp3 are not the identity: the chain rule is exercised
    x = rng.normal(0.0, 1e-2, len(model.space()))
    maps = model.maps(poses)
    _, J = model.evaluate(x, poses, maps)
    Jfd = _fd(model, x, poses, maps)
    scale = np.maximum(1.0, np.abs(Jfd).max(axis=(0, 1)))  # compliance columns are in rad/(N m): ~1e2
    err = np.abs(J - Jfd).max(axis=(0, 1)) / scale
    worst = int(np.argmax(err))
    assert err.max() < ATOL, f"{model.space().names[worst]}: {err.max():.2e}"


def test_base_frame_jacobian_has_no_registration_columns():
    robot = load_robot("iiwa7")
    q = np.random.default_rng(0).uniform(-1, 1, (5, 7))
    model = ArmModel(robot, ("0",), (ErrorFrames(((1, 0),)),))
    _, J = model.evaluate(np.zeros(len(model.space())), PoseSet(q=q, station=np.zeros(5, int)), frame="base")
    assert np.all(J[:, :, :6] == 0.0)
    # a translation error on frame 1 moves the point by R_F1 * dt: a unit column
    np.testing.assert_allclose(np.linalg.norm(J[:, :, 9], axis=1), 1.0, atol=1e-12)  # rotations keep lengths


def test_orientation_jacobian_matches_central_differences():
    """Local rotation Jacobian: R(x + dx) = R(x) exp3(Jrot dx); differences of log3 on SO(3)."""
    import pinocchio as pin

    robot = load_robot("iiwa7")
    rng = np.random.default_rng(4)
    N, n = 10, robot.n_joints
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (N, n))
    poses = PoseSet(q=q, station=rng.integers(0, 2, N), temp_c=20 + rng.uniform(-4, 4, N),
                    direction=direction_from_order(q))
    effects = [e.prepare(robot, poses) for e in (ErrorFrames(tuple(error_frame_names(n, "full"))), Compliance(2),
                                                   Transmission(3), Thermal(3))]
    model = ArmModel(robot, ("A", "B"), tuple(effects), orientation=True)
    x = rng.normal(0.0, 1e-2, len(model.space()))
    maps = model.maps(poses)
    R0, Jrot = model.evaluate_orientation(x, poses, maps)
    fd = np.empty_like(Jrot)
    for i in range(len(x)):
        dx = np.zeros(len(x))
        dx[i] = H
        Rp, _ = model.evaluate_orientation(x + dx, poses, maps)
        Rm, _ = model.evaluate_orientation(x - dx, poses, maps)
        fd[:, :, i] = np.array([(pin.log3(a.T @ b) - pin.log3(a.T @ c)) / (2 * H) for a, b, c in zip(R0, Rp, Rm)])
    scale = np.maximum(1.0, np.abs(fd).max(axis=(0, 1)))
    err = np.abs(Jrot - fd).max(axis=(0, 1)) / scale
    assert err.max() < ATOL, model.space().names[int(np.argmax(err))]
    # positions do not depend on the probe's rotation
    _, J = model.evaluate(x, poses, maps)
    sl = slice(model.tool_slice.stop, model.tool_slice.stop + 3)
    assert np.all(J[:, :, sl] == 0.0)


@pytest.mark.parametrize("urdf", ["iiwa7", "ur10", "panda"])
def test_gravity_torque_equals_pinocchio_regressor(urdf):
    """The prediction path's gravity torque (Pinocchio's gravity on a model carrying pi) against
    the regressor, for any pi: negative masses too (the compliance basis is a free
    combination), and an exact zero mass."""
    from manipcal.arm.model import gravity_torque
    from manipcal.effects.compliance import gravity_regressor_rows, urdf_inertial_parameters

    robot = load_robot(urdf)
    rng = np.random.default_rng(5)
    q = rng.uniform(robot.lower, robot.upper, (20, robot.n_joints))
    pi = urdf_inertial_parameters(robot) * rng.uniform(-1.0, 2.0, 10 * robot.n_joints)
    pi[20] = 0.0                                   # body 3 massless, its first moment kept
    for j in range(1, robot.n_joints + 1):
        ref = gravity_regressor_rows(robot, q, j) @ pi
        # two summation orders of the same torques (~10-100 N m): round-off ~1e-13 N m; the
        # stand-in mass of the massless body (1e-12 of the largest) adds < 1e-10 N m
        np.testing.assert_allclose(gravity_torque(robot, q, pi, j), ref, atol=1e-9)


def test_batched_prediction_equals_pinocchio_path():
    """evaluate(jacobian=False) (batched gravity through Pinocchio, each effect's own evaluation)
    against the identification pass (the effects' linear maps; its chain is checked against
    Pinocchio's joint Jacobians in test_linear_cost.py)."""
    robot = load_robot("iiwa7")
    rng = np.random.default_rng(6)
    q = rng.uniform(robot.lower, robot.upper, (40, 7))
    poses = PoseSet(q=q, station=np.zeros(40, dtype=int), temp_c=20 + rng.uniform(-3, 3, 40),
                    direction=direction_from_order(q))
    effects = [e.prepare(robot, poses) for e in (ErrorFrames(tuple(error_frame_names(7, "full"))), Compliance(2),
                                                   Compliance(4, "mass"), Transmission(3), Thermal(3), Backlash(5))]
    model = ArmModel(robot, ("0",), tuple(effects))
    x = rng.normal(0.0, 1e-3, len(model.space()))
    p_fast, _ = model.evaluate(x, poses, jacobian=False)
    p_pin, _ = model.evaluate(x, poses)  # the identification pass
    np.testing.assert_allclose(p_fast, p_pin, atol=1e-12)  # same chain, round-off only


def test_batched_prediction_in_chunks_equals_one_pass():
    """Above arm.CHUNK poses the chain runs chunk by chunk: same points, pose-dependent frames
    (thermal growth) included."""
    from manipcal.arm import model as arm

    robot = load_robot("iiwa7")
    rng = np.random.default_rng(11)
    N = 2 * arm.CHUNK + 7                        # two full chunks and a remainder
    q = rng.uniform(robot.lower, robot.upper, (N, 7))
    poses = PoseSet(q=q, station=np.zeros(N, dtype=int), temp_c=20 + rng.uniform(-3, 3, N))
    effects = [e.prepare(robot, poses) for e in (ErrorFrames(tuple(error_frame_names(7, "full"))),
                                                   Thermal(3), Compliance(2))]
    model = ArmModel(robot, ("0",), tuple(effects))
    x = rng.normal(0.0, 1e-3, len(model.space()))
    p_all, _ = model.evaluate(x, poses, jacobian=False)
    parts = [model.evaluate(x, poses.subset(np.arange(i, min(i + 1000, N))), jacobian=False)[0]
             for i in range(0, N, 1000)]          # every part below the chunk size
    # the same products per pose, only grouped differently: equal here bit for bit; 1e-14 m
    # leaves room for a BLAS that blocks batches by size, far below any misplaced chunk (~0.1 m)
    np.testing.assert_allclose(p_all, np.concatenate(parts), rtol=0, atol=1e-14)
