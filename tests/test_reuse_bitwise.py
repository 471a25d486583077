"""Work the search no longer repeats (issue 25, "Speed": series A of the IPA UR10): every reuse
gives the numbers of the computation it replaces to the last bit, not to round-off, because the
CV's pivoted least squares on near-rank-deficient folds (the ripple tables') turns a round-off
difference in a triangle into a different set of dropped columns (5.5e-5 mm on series A).
"""
import numpy as np
import pytest

from manipcal.arm.fitting import fit_model, jacobian_blocks, jacobian_triangle
from manipcal.arm import model as model_module
from manipcal.arm.model import ArmModel, keeping_maps
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import hidden_effect_scenario, simulate
from manipcal.core import identify
from manipcal.core.identify import compress_rows, levenberg_marquardt, r_factor
from manipcal.diagnosis import search
from manipcal.diagnosis.search import diagnose
from manipcal.effects.effect import PoseSet
from helpers import offsets_and_sag_model


@pytest.fixture(scope="module")
def ur10():
    return load_robot("ur10", "tool0")


def _old_compress_rows(J, R=None):
    """compress_rows as it was: the blocks concatenated under R, then numpy's QR."""
    chunk = max(identify.COMPRESS_CHUNK, 8 * J.shape[1])
    for a in range(0, len(J), chunk):
        block = J[a: a + chunk] if R is None else np.concatenate([R, J[a: a + chunk]])
        R = np.linalg.qr(block, mode="r")
    return R


def test_compress_rows_bit_equal_to_the_concatenated_blocks():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(9000, 60)) * np.logspace(-3, 2, 60)
    R0 = np.triu(rng.normal(size=(60, 60)))
    J0 = J.copy()
    assert np.array_equal(compress_rows(J), _old_compress_rows(J))
    assert np.array_equal(compress_rows(J, R0), _old_compress_rows(J, R0))
    assert np.array_equal(J, J0)   # the caller's rows untouched


def test_r_factor_scratch_only_when_fortran(ur10):
    rng = np.random.default_rng(1)
    A = rng.normal(size=(500, 30))
    ref = r_factor(A)
    C = A.copy()
    assert np.array_equal(r_factor(C, overwrite=True), ref)
    assert np.array_equal(C, A)      # C order: LAPACK worked on a copy
    F = np.asfortranarray(A)
    assert np.array_equal(r_factor(F, overwrite=True), ref)
    assert not np.array_equal(F, A)  # the caller's scratch, factorised in place


def test_jacobian_triangle_bit_equal_to_the_gathered_blocks(ur10):
    """[J[:, :, cols] w, r] written into one array: the triangle of the gather, product and
    column_stack it replaces, to the bit (2 blocks of 2048 poses and a partial one)."""
    model, poses, x = offsets_and_sag_model(ur10, 4500)
    rng = np.random.default_rng(2)
    rot = np.array([np.eye(3)] * poses.n)
    w = rng.uniform(0.0, 1.0, poses.n)
    cols = np.arange(len(x)) % 3 != 1
    r = rng.normal(size=(poses.n, 6))
    for c, wt, res in [(cols, w, r), (None, None, r), (None, w, None), (np.flatnonzero(cols), None, None)]:
        R = None
        for a, b, J in jacobian_blocks(model, x, poses, None, rot):
            J = J if c is None else J[:, :, c]
            if wt is not None:
                J = J * wt[a:b, None, None]
            A = J.reshape(-1, J.shape[2])
            if res is not None:
                A = np.column_stack([A, res[a:b].reshape(-1)])
            R = _old_compress_rows(A, R)
        got = jacobian_triangle(model, x, poses, rot_meas=rot, row_weight=wt, cols=c, residual=res)
        assert np.array_equal(got, R)


def test_maps_cached_for_the_last_pose_set(ur10):
    model, poses, _ = offsets_and_sag_model(ur10, 50)
    assert model.maps(poses) is not model.maps(poses)   # outside keeping_maps: built every time
    with keeping_maps():
        _maps_kept(ur10, model, poses)
    assert model.maps(poses) is not model.maps(poses)   # dropped on leaving


def _maps_kept(ur10, model, poses):
    maps = model.maps(poses)
    assert model.maps(poses) is maps   # the same pose set: not rebuilt
    other = PoseSet(q=poses.q.copy(), station=poses.station.copy())
    maps2 = model.maps(other)
    assert maps2 is not maps            # another pose set (equal values): its own maps
    for (sl, A, j), (sl2, A2, j2) in zip(maps.joint, maps2.joint):
        assert sl == sl2 and j == j2 and np.array_equal(A, A2)
    shifted = PoseSet(q=poses.q + 0.1, station=poses.station)
    assert not np.array_equal(model.maps(shifted).joint[-1][1], maps.joint[-1][1])
    # one set kept in all: another model's maps replace them (a model that outlives its fit holds none)
    again = model.maps(poses)
    assert model.maps(poses) is again
    ArmModel(ur10, ("A",), model.effects[:2], orientation=True).maps(poses)
    assert model.maps(poses) is not again


@pytest.mark.parametrize("triangle", [False, True])   # MINPACK, and the triangle LM of the large fits
def test_fit_evaluates_its_start_once(ur10, monkeypatch, triangle):
    model, poses, x_true = offsets_and_sag_model(ur10, 300)
    if triangle:   # the threshold lowered: 300 poses take the large fits' path
        monkeypatch.setattr(identify, "TRIANGLE_LM_ENTRIES", 0)
    rng = np.random.default_rng(3)
    p, _ = model.evaluate(x_true, poses, jacobian=False)
    p = p + rng.normal(0.0, 1e-5, p.shape)
    R = model.evaluate_orientation(x_true, poses, jacobian=False)[0]
    x0 = np.zeros_like(x_true)
    starts = []
    real = model.evaluate_points_rotations

    def counting(x, *args, **kw):
        if np.array_equal(x, x0):
            starts.append(1)
        return real(x, *args, **kw)

    object.__setattr__(model, "evaluate_points_rotations", counting)   # frozen dataclass: an instance attribute
    try:
        x, fit = fit_model(model, poses, p, x0, np.arange(len(x0)) < 18, rot_meas=R)
    finally:
        object.__delattr__(model, "evaluate_points_rotations")
    assert len(starts) == 1   # was 2 (triangle LM) or 3 (MINPACK): the size check, the optimiser's first call
    # converged from the zero start: the residual is the simulated noise (1e-5 m a coordinate)
    assert np.sqrt(fit.rss / fit.residual.size) < 2e-5


def test_start_reused_only_at_the_start():
    calls = []

    def residual(x):
        calls.append(x.copy())
        return np.array([x[0] - 1.0, 2.0 * (x[1] - 3.0), x[0] * x[1] - 3.0])

    fit = levenberg_marquardt(residual, lambda x: np.array([[1.0, 0.0], [0.0, 2.0], [x[1], x[0]]]), np.zeros(2))
    assert np.allclose(fit.x, [1.0, 3.0], atol=1e-9)
    assert sum(np.array_equal(c, np.zeros(2)) for c in calls) == 1


def test_search_reuses_a_linearisation_to_the_bit(monkeypatch):
    """The diagnosis keeps its last linearisation for the next one of the same model, x and state
    (a step after a prior weight left as it was, the final model's findings): the same search
    as rebuilding it, every figure equal, with fewer Jacobians."""
    iiwa = load_robot("iiwa7")
    _, spec = hidden_effect_scenario(iiwa, "compliance", 3, joints=(2,))
    cols, _ = simulate(iiwa, spec)
    N = spec.n_poses
    poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int), temp_c=cols["temp_c"], direction=cols["direction"])
    built = []
    real_linear = search.PointData.linear

    def counting(self, model, x):
        built.append((id(model), np.asarray(x).tobytes()))
        return real_linear(self, model, x)

    monkeypatch.setattr(search.PointData, "linear", counting)
    # geometry only: the final model's findings then linearise the model of the last step, at its
    # x and state (a search that names physical effects reuses where the same happens)
    kw = dict(seed=3, effects=(), ripple=False)
    a = diagnose(iiwa, poses, cols["p"], ("0",), **kw)
    reused = len(built)

    real_linearise = search._Search.linearise

    def rebuilding(self, model, x):
        self._last_lin = None   # the old way: always built anew
        return real_linearise(self, model, x)

    monkeypatch.setattr(search._Search, "linearise", rebuilding)
    built.clear()
    b = diagnose(iiwa, poses, cols["p"], ("0",), **kw)
    assert len(built) > reused   # fewer Jacobians (before: as many)
    assert [s.name for s in a.steps] == [s.name for s in b.steps]
    for s, t in zip(a.steps, b.steps):
        assert s.cv_m == t.cv_m and s.cv_region_m == t.cv_region_m and np.array_equal(s.x, t.x)
    assert a.decisions == b.decisions
    assert np.array_equal(a.outliers, b.outliers)


def test_large_maps_not_kept(ur10, monkeypatch):
    """Maps above MAPS_CACHE_BYTES are rebuilt (200,000 poses with ripple tables: ~380 MB)."""
    model, poses, _ = offsets_and_sag_model(ur10, 50)
    monkeypatch.setattr(model_module, "MAPS_CACHE_BYTES", 0)
    with keeping_maps():
        assert model.maps(poses) is not model.maps(poses)
