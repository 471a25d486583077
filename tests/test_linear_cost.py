"""The batched paths (issue 13, "linear cost") against the pose-by-pose code they replaced.

Each reference below is the replaced implementation, verbatim but for names. Tolerances: the
same arithmetic in another order (a chain of ~8 4x4 products, a 3x3 log) differs by a few ulp of
quantities of size ~1-10 (metres, rotations, m/rad), so 1e-13 absolute; near a half turn acos
loses digits (measured 2e-14 at 3 rad), hence 1e-13 there too. Where the replaced code and the
new one do identical products with exact zeros added or left out, equality is exact.
"""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.arm import model as arm
from manipcal.core import so3
from manipcal.arm.model import ArmModel, Maps
from manipcal.effects import Compliance, ErrorFrames, JointOffset, PoseSet, Thermal, Transmission, error_frame_names
from manipcal.effects.effect import direction_from_order
from manipcal.effects.ripple import Ripple
from manipcal.arm.fitting import stacked
from manipcal.core.identify import compress_rows, identifiability
from manipcal.arm.robot import load_robot
from manipcal.core.so3 import skew

ATOL = 1e-13  # see module docstring


def _kinematics_pinocchio(model, q, tw, constant, tool):
    """The replaced ArmModel._kinematics: one Pinocchio pass per pose."""
    robot = model.robot
    n, N = robot.n_joints, len(q)
    pm = pin.Model(robot.model)
    data = pm.createData()
    nominal = [pm.jointPlacements[i + 1].copy() for i in range(1, n)]
    nominal.append(pm.frames[robot.tip_id].placement.copy())

    def set_placements(twists):
        pert = []
        for i in range(n):
            M = nominal[i] * pin.exp6(twists[i])
            if i < n - 1:
                pm.jointPlacements[i + 2] = M
            pert.append(M)
        return pert

    pert = set_placements(tw[0]) if N else []
    out = {"p": np.empty((N, 3)), "R_tip": np.empty((N, 3, 3)), "Jq": np.empty((N, 3, n)),
           "Jw": np.empty((N, 3, n)), "R_F": np.empty((N, n, 3, 3)), "r_F": np.empty((N, n, 3))}
    for k in range(N):
        if not constant and k:
            pert = set_placements(tw[k])
        pin.computeJointJacobians(pm, data, q[k])
        oMn = data.oMi[n]
        oMtip = oMn * pert[n - 1]
        out["R_tip"][k] = oMtip.rotation
        p = oMtip.translation + oMtip.rotation @ tool
        out["p"][k] = p
        Jn = pin.getJointJacobian(pm, data, n, pin.LOCAL_WORLD_ALIGNED)
        out["Jq"][k] = Jn[:3] - skew(p - oMn.translation) @ Jn[3:]
        out["Jw"][k] = Jn[3:]
        for i in range(n):
            oF = data.oMi[i + 1] * pert[i]
            out["R_F"][k, i] = oF.rotation
            out["r_F"][k, i] = oF.rotation.T @ (p - oF.translation)
    return out


def _setup(urdf, N, effects, seed=0, orientation=True, stations=("A", "B")):
    robot = load_robot(urdf)
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (N, robot.n_joints))
    poses = PoseSet(q=q, station=rng.integers(0, len(stations), N), temp_c=20 + rng.uniform(-4, 4, N),
                    direction=direction_from_order(q))
    model = ArmModel(robot, stations, tuple(e.prepare(robot, poses) for e in effects), orientation=orientation)
    return robot, poses, model, rng.normal(0.0, 1e-2, len(model.space()))


@pytest.mark.parametrize("urdf", ["iiwa7", "ur10", "tiago"])  # tiago: a prismatic joint first
@pytest.mark.parametrize("pose_dependent", [False, True])
def test_batched_kinematics_equal_the_pinocchio_loop(urdf, pose_dependent):
    n = load_robot(urdf).n_joints
    effects = [ErrorFrames(tuple(error_frame_names(n, "full")))] + [Thermal(3)] * pose_dependent
    N = arm.CHUNK + 5  # a full chunk and a remainder
    _, poses, model, x = _setup(urdf, N, effects)
    maps = model.maps(poses)
    assert maps.constant_frames is not pose_dependent
    tw = maps.twists(x, N, n)
    q = poses.q + maps.joint_changes(x, N, n)
    new = model._kinematics(q, tw, maps.constant_frames, x[model.tool_slice])
    ref = _kinematics_pinocchio(model, q, tw, maps.constant_frames, x[model.tool_slice])
    for key in ref:
        np.testing.assert_allclose(new[key], ref[key], rtol=0, atol=ATOL, err_msg=key)


def test_log3_and_jlog3_equal_pinocchio():
    rng = np.random.default_rng(1)
    angles = [0.0, 1e-12, 1e-8, 1e-5, 1e-4, 1.3e-4, 1e-3, 0.1, 1.0, 3.0, np.pi - 1e-4, np.pi - 1e-7, np.pi]
    axes = rng.normal(size=(len(angles) * 30, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    R = np.array([pin.exp3(a * t) for a, t in zip(axes, np.repeat(angles, 30))])
    R[::7] += rng.normal(0.0, 1e-9, R[::7].shape)  # not quite orthonormal: both renormalise
    np.testing.assert_allclose(so3.log3(R), [pin.log3(r) for r in R], rtol=0, atol=ATOL)
    np.testing.assert_allclose(so3.jlog3(R), [pin.Jlog3(r) for r in R], rtol=0, atol=ATOL)


def test_stacked_equals_the_separate_passes():
    """stacked (one kinematic pass, batched log3 / Jlog3) against the replaced formulation."""
    n = 7
    effects = [ErrorFrames(tuple(error_frame_names(n, "full"))), JointOffset(2), Compliance(2), Transmission(3),
               Thermal(3), Ripple(4)]
    _, poses, model, x = _setup("iiwa7", 300, effects)
    maps = model.maps(poses)
    p_meas = model.evaluate(x, poses, maps, jacobian=False)[0] + 1e-4
    R_meas = model.evaluate_orientation(x + 1e-3, poses, maps)[0]
    w = 0.2
    r, J = stacked(model, x, poses, p_meas, maps, rot_meas=R_meas, rot_weight=w)
    # the replaced code
    p, Jp = model.evaluate(x, poses, maps)
    R, Jrot = model.evaluate_orientation(x, poses, maps)
    Jl = np.array([pin.Jlog3(a.T @ b) for a, b in zip(R_meas, R)])
    r_ref = np.concatenate([p - p_meas, w * np.array([pin.log3(a.T @ b) for a, b in zip(R_meas, R)])], axis=1)
    J_ref = np.concatenate([Jp, w * (Jl @ Jrot)], axis=1)
    np.testing.assert_allclose(r, r_ref, rtol=0, atol=ATOL)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=ATOL * 100)  # compliance columns reach ~1e2 m/(rad/(N m))
    # without the Jacobian: the batched chain's rotations
    np.testing.assert_allclose(model.evaluate_orientation(x, poses, maps, jacobian=False)[0], R, rtol=0, atol=ATOL)


def test_compact_joint_maps_are_exact():
    """A one-joint map keeps its joint's row only: the products with the zero rows added nothing."""
    effects = [ErrorFrames(tuple(error_frame_names(7, "full"))), Compliance(2), Transmission(3), Ripple(4)]
    _, poses, model, x = _setup("iiwa7", 200, effects)
    maps = model.maps(poses)
    assert all(j is not None for _, _, j in maps.joint)
    dense = [(sl, e.joint_map(model.robot, poses), None) for e, sl in zip(model.effects, model.effect_slices())
             if e.kind == "joint"]
    maps_dense = Maps(dense, maps.frame_const, maps.frame_pose)
    for a, b in zip(model.evaluate_frames(x, poses, maps), model.evaluate_frames(x, poses, maps_dense)):
        np.testing.assert_array_equal(a, b)


def _identifiability_full_rows(J, tol=1e-8, groups=None):
    """The replaced identifiability: the same pivoted QR on all rows of J (kept, eliminated, fold)."""
    import scipy.linalg

    n = J.shape[1]
    norms = np.linalg.norm(J, axis=0)
    zero = norms <= 1e-10 * norms.max()
    scale = np.where(zero, 1.0, norms)
    Js = np.where(zero, 0.0, J / scale)
    kept, Q = [], np.zeros((J.shape[0], 0))
    for g in groups or [range(n)]:
        g = np.asarray(list(g), dtype=int)
        Jg = Js[:, g] - Q @ (Q.T @ Js[:, g])
        Qg, R, piv = scipy.linalg.qr(Jg, mode="economic", pivoting=True)
        rank = int(np.sum(np.abs(np.diag(R)) >= tol))
        kept.extend(g[piv[:rank]].tolist())
        Q = np.hstack([Q, Qg[:, :rank]])
    elim = np.array([i for i in range(n) if i not in set(kept)], dtype=int)
    fold = np.linalg.lstsq(J[:, kept], J[:, elim], rcond=None)[0]
    return np.array(kept), elim, fold


@pytest.mark.parametrize("urdf", ["iiwa7", "ur10"])
def test_identifiability_on_compressed_rows_equals_all_rows(urdf):
    """Same identifiable set, same folds. (The order of the kept columns within a group can differ
    where several columns tie at unit norm: the pivot among equals is round-off; only the set is
    used.)"""
    n = load_robot(urdf).n_joints
    effects = [JointOffset(j) for j in range(1, n + 1)] + [ErrorFrames(tuple(error_frame_names(n, "full"))),
                                                            Compliance(2), Transmission(3)]
    _, poses, model, x = _setup(urdf, 400, effects)
    r, J = stacked(model, x, poses, np.zeros((poses.n, 3)), rot_meas=np.broadcast_to(np.eye(3), (poses.n, 3, 3)))
    J = J.reshape(-1, J.shape[2])
    ident = identifiability(J, model.space(), groups=model.groups())
    kept, elim, fold = _identifiability_full_rows(J, groups=model.groups())
    assert len(elim) > 0
    assert sorted(ident.kept) == sorted(kept)
    np.testing.assert_array_equal(ident.eliminated, elim)
    # folds: least squares on the kept columns (rows in the order of the kept ones), on R
    # against on J: round-off times the kept columns' conditioning; measured 7e-15 on folds of
    # size ~1, so 1e-12
    order_new, order_ref = np.argsort(ident.kept), np.argsort(kept)
    np.testing.assert_allclose(ident.fold[order_new], fold[order_ref], rtol=0, atol=1e-12 * max(1.0, np.abs(fold).max()))


def test_compress_rows_keeps_the_gram_matrix():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(5000, 40)) * np.logspace(-3, 2, 40)
    for chunk in (None, 100, 41):
        R = compress_rows(J, chunk=chunk)
        assert R.shape == (40, 40) and np.allclose(np.tril(R, -1), 0.0)
        G = J.T @ J
        np.testing.assert_allclose(R.T @ R, G, rtol=0, atol=1e-12 * np.abs(G).max())
    # successive blocks, and fewer rows than columns
    R = compress_rows(J[3000:], compress_rows(J[:3000]))
    np.testing.assert_allclose(R.T @ R, J.T @ J, rtol=0, atol=1e-12 * np.abs(J.T @ J).max())
    assert compress_rows(J[:7]).shape == (7, 40)


def test_cached_gravity_regressor_equals_pinocchio():
    from manipcal.effects.compliance import gravity_regressor_rows

    robot = load_robot("ur10")
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (50, robot.n_joints))
    zero = np.zeros(robot.model.nv)
    data = robot.model.createData()
    for j in (2, 3, 2):  # the second request of joint 2 comes from the cache
        ref = np.array([pin.computeJointTorqueRegressor(robot.model, data, qk, zero, zero)[j - 1] for qk in q])
        Y = gravity_regressor_rows(robot, q, j)
        np.testing.assert_array_equal(Y, ref)
        Y[:] = 0.0  # the caller's copy: the cache is not touched


def test_lm_on_the_triangle_finds_minpacks_minimum(iiwa, monkeypatch):
    """The large-problem path of levenberg_marquardt (steps solved on the QR triangle of [J r])
    reaches the same minimum as MINPACK, with robust weights and a prior in the fit."""
    import manipcal.core.identify as identify
    from manipcal.arm.model import ArmModel
    from manipcal.effects import Compliance, ErrorFrames, PoseSet, error_frame_names
    from manipcal.arm.fitting import calibrate_model, prior_sigma
    from manipcal.arm.simulate import SimSpec, simulate

    cols, _ = simulate(iiwa, SimSpec(n_poses=300, seed=5, compliance={2: 2e-5}))
    poses = PoseSet(q=cols["q"], station=np.zeros(300, dtype=int))
    model = ArmModel(iiwa, ("0",), (ErrorFrames(tuple(error_frame_names(7, "rotxyz"))),
                                    Compliance(2).prepare(iiwa, poses)), orientation=True)
    w = np.ones(300)
    w[:5] = 0.3
    prior = identify.Prior(prior_sigma(model), 1e-5)
    fits = {}
    for name, entries in (("minpack", 10 ** 12), ("triangle", 0)):
        monkeypatch.setattr(identify, "TRIANGLE_LM_ENTRIES", entries)
        x, fit, _ = calibrate_model(model, poses, cols["p"], rot_meas=cols["rot"], row_weight=w, prior=prior)
        fits[name] = (x, fit)
    (x1, f1), (x2, f2) = fits["minpack"], fits["triangle"]
    # one minimum: the sums of squares agree to the triangle's stopping rule (1e-10 relative
    # decrease); the two optimisers stop at different points of the valley's weakly determined
    # directions (near-redundant last-frame rotations and probe rotation), which move the
    # predicted points by far less than the 10 um tracker noise
    assert f2.rss == pytest.approx(f1.rss, rel=1e-8)
    p1, _ = model.evaluate(x1, poses, jacobian=False)
    p2, _ = model.evaluate(x2, poses, jacobian=False)
    assert np.max(np.linalg.norm(p1 - p2, axis=1)) < 1e-9   # measured 1.5e-13 m
