"""The problem contract (manipcal.core.problem): the arm's tracker data satisfy it, its Jacobian is
the finite-difference one, and the generic fit recovers a hidden link error as the arm's own
fit does; arm and base effects are one kind of block (manipcal.core.params.Block)."""
import numpy as np

from manipcal.arm.model import ArmModel
from manipcal.effects import ErrorFrames, JointOffset, PoseSet, error_frame_names
from manipcal.arm.fitting import TrackerProblem, calibrate_model
from manipcal.core.problem import Problem, fit, group_norms, identify, jacobian_error

#: Central differences of step 1e-7 on metre-sized residuals: truncation ~1e-14 x O(1) third
#: derivatives, round-off ~eps / 1e-7 ~ 2e-9; 1e-6 relative leaves room for both.
JAC_TOL = 1e-6


def _data(robot, seed=0, N=40, rot=False):
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, size=(N, robot.n_joints)) * 0.8
    poses = PoseSet(q=q, station=np.zeros(N, dtype=int))
    n = robot.n_joints
    effects = (JointOffset(n), ErrorFrames(tuple(error_frame_names(n))))
    model = ArmModel(robot, ("0",), effects, orientation=rot)
    x_true = np.zeros(len(model.space()))
    x_true[:6] = rng.normal(0, 0.3, 6)
    x_true[model.head_size:] = rng.normal(0, 2e-4, len(x_true) - model.head_size)
    if rot:
        p, R = model.evaluate_frames(x_true, poses)[:2]
    else:
        p, _ = model.evaluate(x_true, poses, jacobian=False)
        R = None
    return model, poses, p, R, x_true


def test_tracker_problem_meets_the_contract(iiwa):
    model, poses, p, R, x = _data(iiwa, rot=True)
    prob = TrackerProblem(model, poses, p, rot_meas=R)
    assert isinstance(prob, Problem)
    r, J = prob.evaluate(x)
    assert r.shape == (6 * poses.n,) and J.shape == (r.size, len(prob.space()))
    assert np.abs(r).max() < 1e-12        # noise-free data at the true parameters
    g = prob.cv_groups()
    assert g.shape == r.shape and set(np.bincount(g)) == {6}
    z = x + np.random.default_rng(1).normal(0, 1e-3, x.size)
    assert jacobian_error(prob, z) < JAC_TOL
    r = prob.evaluate(z, jacobian=False)[0]
    np.testing.assert_allclose(group_norms(prob, z), np.linalg.norm(r.reshape(poses.n, 6), axis=1),
                               rtol=1e-12)   # summation order only


def test_generic_fit_matches_the_arms_fit(iiwa):
    model, poses, p, _, x_true = _data(iiwa, seed=3)
    noise = np.random.default_rng(4).normal(0, 20e-6, p.shape)   # 20 um tracker noise
    prob = TrackerProblem(model, poses, p + noise)
    x_arm, _, ident_arm = calibrate_model(model, poses, p + noise)
    # the arm's fit chose its columns at the registration-only start, this at the optimum: the
    # same rank (which of two near-equal columns is pivoted first may differ)
    assert identify(prob, x_arm).n_identifiable == ident_arm.n_identifiable
    free = np.zeros(len(x_arm), dtype=bool)
    free[ident_arm.kept] = True
    z, out = fit(prob, x_arm + np.where(free, 1e-4, 0.0), free)
    # both minimise the same sum of squares from nearby starts: the same optimum to far below
    # the noise (20 um on 120 rows moves parameters by ~1e-5; agreement asked: 1e-9 m)
    pa, _ = model.evaluate(x_arm, poses, jacobian=False)
    pz, _ = model.evaluate(z, poses, jacobian=False)
    assert np.abs(pa - pz).max() < 1e-9


def test_the_arms_fit_is_the_generic_fit_weighted_with_a_prior_and_blockwise(iiwa, monkeypatch):
    """fit_model is core.problem.fit of TrackerProblem: robust weights multiply each pose's rows
    (residual and Jacobian alike), and the large fits' triangle (built a block of poses at a
    time, the prior's rows under it) reaches the optimum the dense fit reaches."""
    from manipcal.arm.fitting import fit_model, prior_sigma
    from manipcal.core import identify as ident_mod
    from manipcal.core.identify import Prior

    model, poses, p, R, x_true = _data(iiwa, seed=5, rot=True)
    rng = np.random.default_rng(6)
    p_meas = p + rng.normal(0, 20e-6, p.shape)        # 20 um tracker noise
    w = rng.uniform(0.5, 1.0, poses.n)
    w[3] = 0.0                                          # a pose left out
    x0 = x_true + rng.normal(0, 1e-4, x_true.size)
    r0, J0 = TrackerProblem(model, poses, p_meas, rot_meas=R).evaluate(x0)
    prob = TrackerProblem(model, poses, p_meas, rot_meas=R, row_weight=w)
    r, J = prob.evaluate(x0)
    # the same products, element by element: exact
    np.testing.assert_array_equal(r, r0 * np.repeat(w, 6))
    np.testing.assert_array_equal(J, J0 * np.repeat(w, 6)[:, None])
    np.testing.assert_array_equal(prob.evaluate(x0, jacobian=False)[0].reshape(-1, 6)[3], 0.0)
    _, _, ident = calibrate_model(model, poses, p_meas, x0, rot_meas=R)
    free = np.zeros(x0.size, dtype=bool)
    free[ident.kept] = True
    prior = Prior(prior_sigma(model), 20e-6)
    x_dense, _ = fit_model(model, poses, p_meas, x0, free, rot_meas=R, row_weight=w, prior=prior)
    monkeypatch.setattr(ident_mod, "TRIANGLE_LM_ENTRIES", 0)   # every fit on the triangle
    x_tri, _ = fit_model(model, poses, p_meas, x0, free, rot_meas=R, row_weight=w, prior=prior)
    # two solvers of one sum of squares from one start: the same optimum to far below the
    # noise (20 um on 40 poses; agreement asked: 1e-9 m in every prediction)
    pd, _ = model.evaluate(x_dense, poses, jacobian=False)
    pt, _ = model.evaluate(x_tri, poses, jacobian=False)
    assert np.abs(pd - pt).max() < 1e-9


def test_arm_and_base_effects_are_one_kind_of_block(iiwa):
    """Arm and base effects meet one declared interface (manipcal.core.params.Block): a name, a label,
    a ParamSpace block and its priors, one finite-or-inf sigma per parameter."""
    from manipcal.effects import Compliance
    from manipcal.mobile import model as B
    from manipcal.effects.wheels import effects_of
    from manipcal.core.params import Block

    from pathlib import Path
    spec = B.load_spec(Path(__file__).resolve().parents[1] / "mobile" / "robots" / "optiodom_omni3.toml")
    arm_effects = [JointOffset(2), ErrorFrames(tuple(error_frame_names(iiwa.n_joints))), Compliance(2)]
    for e in arm_effects + list(effects_of(spec)):
        assert isinstance(e, Block), e
        assert e.label.startswith(e.name)
        assert np.shape(e.prior_sigma()) == (len(e.space()),)
        assert all(p.effect == e.name for p in e.space())
