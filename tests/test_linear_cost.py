"""Batched and compressed paths (issue 13, "linear cost") against the code they replaced.

Each reference below is the replaced implementation, verbatim but for names.
"""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.arm import ArmModel
from manipcal.effects import Compliance, ErrorFrames, JointOffset, PoseSet, Transmission, error_frame_names
from manipcal.effects.base import direction_from_order
from manipcal.fitting import stacked
from manipcal.identify import compress_rows, identifiability
from manipcal.robot import load_robot


def _setup(urdf, N, effects, seed=0, orientation=True, stations=("A", "B")):
    robot = load_robot(urdf)
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (N, robot.n_joints))
    poses = PoseSet(q=q, station=rng.integers(0, len(stations), N), temp_c=20 + rng.uniform(-4, 4, N),
                    direction=direction_from_order(q))
    model = ArmModel(robot, stations, tuple(e.prepare(robot, poses) for e in effects), orientation=orientation)
    return robot, poses, model, rng.normal(0.0, 1e-2, len(model.space()))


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
