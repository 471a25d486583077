"""Base effects as blocks of one parameter space, the odometry read off the planar Pinocchio model
they build, and the trace fit as a problem of the shared contract (manipcal.core.problem)."""
from pathlib import Path

import numpy as np
import pytest

from helpers import odometry_runs

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.effects import wheels as BE
from manipcal.mobile import trace as T
from manipcal.core.problem import Problem, fit, group_norms, identify, jacobian_error

ROBOTS = Path(__file__).resolve().parents[1] / "mobile" / "robots"
SPECS = sorted(p.stem for p in ROBOTS.glob("*.toml"))


def _x(spec, seed, size=3e-3):
    return np.random.default_rng(seed).normal(0.0, size, len(B.param_space(spec)))


def test_the_full_space_keeps_its_names_and_layout():
    """Saved calibrations and the diagnosis index the vector by these names in this order."""
    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    assert B.param_space(spec).names == [
        "wheel_diameter1", "wheel_diameter2", "wheel_diameter3", "wheelbase",
        "wheel1_x", "wheel1_y", "wheel2_x", "wheel2_y", "wheel3_x", "wheel3_y",
        "wheel1_yaw", "wheel2_yaw", "wheel3_yaw", "scale", "ref_x", "ref_y"]
    space = B.param_space(spec)
    assert [p.effect for p in space][:4] == ["wheel_diameter"] * 3 + ["wheelbase"]
    assert space.mask("wheel_position", 2).sum() == 2 and space.params[6].joint == 2
    assert [p.unit for p in space][10:14] == ["rad", "rad", "rad", "1"]


def test_every_effect_declares_a_prior_with_its_reason():
    spec = B.load_spec(ROBOTS / "optiodom_diff.toml")
    model = BE.full_model(spec)
    for eff in model.effects:
        assert np.all(np.isfinite(eff.prior_sigma())) and np.all(eff.prior_sigma() > 0)
        assert len(eff.sigma_why) > 10, eff
    assert model.prior_sigma().shape == (len(model.space()),)
    with pytest.raises(CalibrationError, match="unknown base effects"):
        BE.effects_of(spec, ["wheel_radius"])


@pytest.mark.parametrize("name", SPECS)
def test_pinocchio_odometry_is_the_written_out_rolling_constraints(name):
    """The odometry is read off the contact-frame Jacobians; the papers' closed form
    (constraint_matrices) gives the same matrix. Both are exact: round-off only (1e-12 of M)."""
    spec = B.load_spec(ROBOTS / f"{name}.toml")
    for seed in range(4):
        x = _x(spec, seed)
        A, W = B.constraint_matrices(spec, x)
        M_closed = np.linalg.lstsq(A, W, rcond=None)[0]
        M, _ = B.odometry_matrix(spec, x, with_jac=True)
        scale = np.abs(M).max()
        np.testing.assert_allclose(M, M_closed, atol=1e-12 * scale)
        np.testing.assert_allclose(B.odometry_matrix(spec, x), M_closed, atol=1e-12 * scale)


@pytest.mark.parametrize("name", SPECS)
def test_the_placement_chain_jacobian_against_central_differences(name):
    """dM through the wheel placements (-ad(delta) J, then d(A^+ W)) against central differences
    of the Pinocchio route. Step 1e-6: truncation ~h^2 |M'''| ~ 1e-12 relative, round-off
    ~eps |M| / h ~ 1e-10 relative; 1e-8 of the largest entry leaves room for both."""
    spec = B.load_spec(ROBOTS / f"{name}.toml")
    x = _x(spec, 7)
    _, dM = B.odometry_matrix(spec, x, with_jac=True)
    h = 1e-6
    fd = np.array([(B.odometry_matrix(spec, x + h * e) - B.odometry_matrix(spec, x - h * e)) / (2 * h)
                   for e in np.eye(len(x))])
    assert np.abs(dM).max() > 1e-3     # not vacuous
    np.testing.assert_allclose(dM, fd, atol=1e-8 * np.abs(dM).max())


def test_geometry_derivatives_against_central_differences():
    """The forward-mode derivatives the effects carry (scale multiplies the diameters' columns).
    The geometry is linear in every parameter but scale x diameter: central differences are
    exact up to round-off (eps / h ~ 1e-10)."""
    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    x = _x(spec, 3, 1e-2)
    g = B.geometry(spec, x, with_jac=True)
    h = 1e-6
    for k, e in enumerate(np.eye(len(x))):
        up, dn = B.geometry(spec, x + h * e), B.geometry(spec, x - h * e)
        np.testing.assert_allclose(g.dp[k], (up.p - dn.p) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(g.dpsi[k], (up.psi - dn.psi) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(g.dr[k], (up.r - dn.r) / (2 * h), atol=1e-9)


def test_a_model_of_some_effects_is_the_full_model_with_the_others_at_zero():
    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    effects = (BE.WheelDiameter(2), BE.WheelMountAngle(3), BE.Scale(), BE.ReferenceOffset())
    small = BE.WheeledModel(spec, effects)
    assert small.space().names == ["wheel_diameter2", "wheel3_yaw", "scale", "ref_x", "ref_y"]
    z = np.array([4e-4, 3e-3, 1e-2, -0.03, 0.02])
    full = B.param_space(spec)
    x = np.zeros(len(full))
    for nm, v in zip(small.space().names, z):
        x[full.index(nm)] = v
    M_small, dM_small = B.odometry_matrix(spec, z, with_jac=True, model=small)
    M_full, dM_full = B.odometry_matrix(spec, x, with_jac=True)
    np.testing.assert_allclose(M_small, M_full, atol=1e-15)
    cols = [full.index(nm) for nm in small.space().names]
    np.testing.assert_allclose(dM_small, dM_full[cols], atol=1e-15)
    with pytest.raises(CalibrationError, match="has 3 wheels"):
        BE.WheeledModel(spec, (BE.WheelDiameter(4),)).geometry(np.zeros(1))


# ------------------------------------------------------------------ the trace problem

def _runs(spec, x_true, n_runs=4, seed=0, noise=2e-4):
    """Runs whose ground truth is the odometry at ``x_true`` plus mocap noise (helpers.odometry_runs)."""
    return odometry_runs(spec, x_true, n_runs, seed, noise)[0]


#: jacobian_error's step 1e-7 on residuals of metres: truncation ~1e-14, round-off
#: ~eps / 1e-7 ~ 2e-9 relative; 1e-6 leaves room for both (as tests/test_problem_contract.py).
JAC_TOL = 1e-6


@pytest.mark.parametrize("mode", ["path", "end", "segment"])
def test_trace_problem_meets_the_contract(mode):
    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    runs = _runs(spec, _x(spec, 1))
    prob = T.TraceProblem(spec, runs, T.physical_mask(spec, omni_mount=True), mode=mode, window=10)
    assert isinstance(prob, Problem)
    z = np.random.default_rng(2).normal(0.0, 1e-3, len(prob.space()))
    r, J = prob.evaluate(z)
    assert J.shape == (r.size, len(prob.space()))
    r0 = T.residuals(spec, prob.x_full(z), runs, mode=mode, window=10)
    np.testing.assert_array_equal(prob.evaluate(z, jacobian=False)[0], r0)
    # with the Jacobian M is A^+ W by the normal equations, without it by lstsq: round-off
    np.testing.assert_allclose(r, r0, atol=1e-14)
    g = prob.cv_groups()
    assert g.shape == r.shape and list(np.unique(g)) == list(range(len(runs)))
    np.testing.assert_allclose(group_norms(prob, z), [np.linalg.norm(r[g == k]) for k in range(len(runs))],
                               rtol=1e-12)   # summation order only
    assert jacobian_error(prob, z) < JAC_TOL


def test_trace_problem_ties_and_held_diameter_in_its_jacobian():
    """A differential drive's crab angle moves both yaws; a held mean diameter moves the last
    diameter against the others: both are columns of E, checked through the FD Jacobian."""
    spec = B.load_spec(ROBOTS / "optiodom_diff.toml")
    runs = _runs(spec, _x(spec, 4, 1e-3), n_runs=3)
    prob = T.TraceProblem(spec, runs, T.physical_mask(spec, crab=True), hold_mean_diameter=True)
    assert prob.space().names == ["wheel_diameter1", "wheelbase", "wheel1_yaw"]
    x = prob.x_full(np.array([1e-3, 0.0, 2e-3]))
    full = B.param_space(spec)
    assert x[full.index("wheel_diameter2")] == -1e-3 and x[full.index("wheel2_yaw")] == 2e-3
    assert jacobian_error(prob, np.array([3e-4, -1e-3, 1e-3])) < JAC_TOL


def test_calibrate_trace_is_the_generic_fit_of_the_trace_problem():
    """A hidden diameter / centre-distance / offset error comes back out of the generic
    identify + fit on the problem, as calibrate_trace reports it."""
    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    mask = T.physical_mask(spec)
    full = B.param_space(spec)
    x_true = np.zeros(len(full))
    x_true[mask] = [4e-4, -3e-4, 2e-4, 1.5e-3, -0.02, 0.01]
    runs = _runs(spec, x_true, n_runs=6, seed=5)
    prob = T.TraceProblem(spec, runs, mask)
    z0 = np.zeros(len(prob.space()))
    free = np.isin(np.arange(z0.size), identify(prob, z0).kept)
    assert free.all()
    z, _ = fit(prob, z0, free, max_nfev=100)
    tf = T.calibrate_trace(runs, spec, mask)
    np.testing.assert_allclose(tf.x_full, prob.x_full(z), atol=1e-15)
    # 0.2 mm of mocap noise on ~1500 samples: the estimates land within ~1e-5 of the truth
    # (their Gauss-Newton std here is < 5e-6 m); 5e-5 m is ten of those
    np.testing.assert_allclose(tf.x_full, x_true, atol=5e-5)
