"""manipcal.core.so3's skew matrix and projection onto SO(3), against Pinocchio and first principles."""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.arm.model import kabsch
from manipcal.core.so3 import closest_rotation, skew


def test_skew_is_pinocchio_s_one_vector_and_many():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(4, 5, 3))
    S = skew(v)
    assert S.shape == (4, 5, 3, 3)
    for idx in np.ndindex(4, 5):
        np.testing.assert_array_equal(S[idx], pin.skew(v[idx]))   # the same products: exact
    w = rng.normal(size=3)
    np.testing.assert_array_equal(skew(w), pin.skew(w))
    # [v]x w = v x w; np.cross and the matrix product round differently: ulps on O(1) values
    np.testing.assert_allclose(skew(v[0, 0]) @ w, np.cross(v[0, 0], w), rtol=0, atol=1e-15)


def test_closest_rotation_is_the_frobenius_nearest():
    rng = np.random.default_rng(1)
    for _ in range(20):
        R_true = pin.exp3(rng.normal(size=3))
        M = R_true + 0.05 * rng.normal(size=(3, 3))
        R = closest_rotation(M)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)   # one SVD's round-off
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        # nearer to M than any rotation close to it (a local minimum of |R - M|_F on SO(3))
        d0 = np.linalg.norm(R - M)
        for _ in range(10):
            assert np.linalg.norm(R @ pin.exp3(1e-3 * rng.normal(size=3)) - M) > d0
    # a reflection-like matrix still gives a proper rotation; batched input as one by one
    Ms = np.stack([np.diag([1.0, 1.0, -1.0]) + 1e-2 * rng.normal(size=(3, 3)) for _ in range(5)])
    Rs = closest_rotation(Ms)
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-12)
    for M, R in zip(Ms, Rs):
        np.testing.assert_allclose(closest_rotation(M), R, atol=1e-15)


def test_kabsch_recovers_a_rigid_motion():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(30, 3))
    R_true, t_true = pin.exp3(rng.normal(size=3)), rng.normal(size=3)
    R, t = kabsch(a, a @ R_true.T + t_true)
    np.testing.assert_allclose(R, R_true, atol=1e-12)   # exact data: SVD round-off
    np.testing.assert_allclose(t, t_true, atol=1e-12)
    # mirrored points: still a proper rotation (the best one), never the reflection
    R, _ = kabsch(a, a * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
