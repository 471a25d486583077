"""The learned reduced error model: counts, rigid frames, CV, save/load, sklearn contract."""
from __future__ import annotations

import json
import pickle

import numpy as np
import pinocchio as pin
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.linear_model import Ridge
from sklearn.model_selection import GridSearchCV, KFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer, StandardScaler
from sklearn.utils.estimator_checks import parametrize_with_checks
from sklearn.utils.validation import check_is_fitted

from manipcal.arm.model import ArmModel
from manipcal.arm.calibration import Calibration, load_calibration
from manipcal.effects import ErrorFrames, PoseSet, error_frame_names
from manipcal.errors import CalibrationError
from manipcal.arm.fitting import calibrate_model
from manipcal.arm.learned import (ReducedErrorModel, _direct_path, base_residual, cv_ridge_mse,
                              error_frame, error_jacobian, learned_from_json, reduced_error_model)
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec, simulate
from manipcal.core.so3 import closest_rotation, skew

ROBOT = load_robot("iiwa7")


def random_q(n, seed=0, fix3=True):
    q = np.random.default_rng(seed).uniform(ROBOT.lower * 0.9, ROBOT.upper * 0.9, (n, ROBOT.n_joints))
    if fix3:
        q[:, 2] = 0.0  # the seed's experiment holds q3 = 0
    return q


@pytest.fixture(scope="module")
def compliant():
    """Compliance of joint 2 only (no geometric error), registered with the nominal model."""
    cols, truth = simulate(ROBOT, SimSpec(n_poses=300, seed=11, geometry_m=0.0, geometry_rad=0.0,
                                          compliance={2: 2e-5}, q_fixed={3: 0.0}))
    q, p = cols["q"], cols["p"]
    tr, te = np.arange(150), np.arange(150, 300)
    nominal = ArmModel(ROBOT, ("0",), ())
    x, _, _ = calibrate_model(nominal, PoseSet(q[tr], np.zeros(150, int)), p[tr])
    y = base_residual(nominal, x, PoseSet(q, np.zeros(300, int)), p)
    return q, p, y, tr, te, truth


@pytest.fixture(scope="module")
def fitted(compliant):
    q, _, y, tr, _, _ = compliant
    return ReducedErrorModel(error_model="full", degree=2, method="direct").fit(q[tr], y[tr])


# -- the reduced error model (seed eq. 10-12, 15) ------------------------------------------------
def test_identifiable_counts_match_seed():
    rot = reduced_error_model(ROBOT, "rotxyz")
    full = reduced_error_model(ROBOT, "full")
    assert len(rot) == 12 and len(full) == 25  # seed section 3.1, after eq. (15)
    # eq. (12): for a point on the flange, the last frame's rotations do nothing
    assert not [c for c in rot if c[0] == 7]
    # eq. (15) keeps the earlier frame of a redundant pair: e1_rz (= e2_ry) stays, e2_ry goes
    assert (1, 5) in rot and (2, 4) not in rot


def test_counts_are_found_not_assumed_with_a_tool_offset():
    # off the flange, the last frame's rotations move the point: the QR must find more functions
    assert len(reduced_error_model(ROBOT, "rotxyz", tool_in_tip=(0.02, -0.01, 0.05))) > 12


# -- rigid error frames (eq. 13-14) --------------------------------------------------------------
def test_closest_rotation_corrects_the_seed_sign():
    rng = np.random.default_rng(1)
    M = np.diag([1.0, 1.0, -1.0]) + 1e-2 * rng.normal(size=(3, 3))  # det < 0
    R = closest_rotation(M)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)  # round-off of one SVD
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    U, S, Vt = np.linalg.svd(M)
    assert np.sign(np.linalg.det(np.diag(S))) == 1.0  # what eq. (14) prints: no correction
    assert np.linalg.det(U @ Vt) < 0  # ... so eq. (14) as printed would return a reflection
    R0 = closest_rotation(np.eye(3) + skew(np.array([0.3, -0.2, 0.1])))
    np.testing.assert_allclose(closest_rotation(R0), R0, atol=1e-12)  # a rotation is its own projection


@pytest.mark.parametrize("size", [1e-3, 1e-2])
def test_svd_and_exp_frames_agree_to_second_order(size):
    rng = np.random.default_rng(2)
    for _ in range(20):
        e = size * rng.normal(size=6)
        a, b = error_frame(e, "svd"), error_frame(e, "exp")
        w, t = np.linalg.norm(e[3:]), np.linalg.norm(e[:3])
        # rotations: atan|w| against |w| about the same axis -> |w|^3 / 3 (x1.01 for round-off)
        assert np.linalg.norm(pin_log3(a.rotation.T @ b.rotation)) <= 1.01 * w ** 3 / 3 + 1e-15
        # translations: t against V(w) t = t + [w]x t / 2 + O(w^2 t)
        assert np.linalg.norm(a.translation - b.translation) <= 0.5 * w * t * (1 + w) + 1e-15


def with_rotation(model, rotation):
    d = model.to_json()
    return learned_from_json({**d, "params": {**d["params"], "rotation": rotation}}, ROBOT)


def pin_log3(R):
    return pin.log3(R)


def pin_se3(reg):
    """The registration's 6 values (translation [m], rotation vector [rad]) as an SE3."""
    return pin.SE3(pin.exp3(reg[3:]), reg[:3])


def pin_fk(robot, data, q):
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)


def test_svd_exp_and_linear_predictions_agree(compliant, fitted):
    q, _, _, _, te, _ = compliant
    tw = fitted.twists(q[te])
    w = np.linalg.norm(tw[..., 3:], axis=2).max()
    t = np.linalg.norm(tw[..., :3], axis=2).max()
    p_svd = fitted.predict(q[te])
    # the same fitted functions, used with the other two ways of applying them
    p_exp = with_rotation(fitted, "exp").predict(q[te])
    p_lin = with_rotation(fitted, "linear").predict(q[te])
    reach = 1.3  # [m] base to flange of the iiwa 7, the largest lever of any frame
    n = ROBOT.n_joints
    # per frame: rotation |w|^3/3 times the lever plus translation |w||t|/2 (test above), summed
    bound = n * (w ** 3 / 3 * reach + 0.5 * w * t * (1 + w))
    assert np.abs(p_svd - p_exp).max() <= 2 * bound  # x2: the frames also compose, second order
    # rigid frames against eq. (9) itself: second order, ~ n (|w| reach + |t|)^2
    assert np.abs(p_svd - p_lin).max() <= n ** 2 * (w * reach + t) ** 2
    assert np.abs(p_svd - p_exp).max() < 1e-7  # far below the 1e-5 m tracker noise


# -- the fits ------------------------------------------------------------------------------------
def test_cv_path_matches_gridsearch():
    rng = np.random.default_rng(3)
    F = rng.normal(size=(100, 8)) * rng.uniform(0.1, 10, 8)
    T = F[:, :2] @ rng.normal(size=(2, 3)) + rng.normal(size=(100, 3))
    alphas = [1e-3, 1.0, 30.0, 1e3]
    folds = list(KFold(5, shuffle=True, random_state=0).split(F))
    mse = cv_ridge_mse(F, T, alphas, folds)
    for k in range(3):
        gs = GridSearchCV(make_pipeline(StandardScaler(), Ridge()), {"ridge__alpha": alphas}, cv=folds,
                          scoring="neg_mean_squared_error").fit(F, T[:, k])
        # equal fold sizes (100 / 5): the mean of fold MSEs is the pooled MSE; 1e-10 is round-off
        np.testing.assert_allclose(mse[:, k], -gs.cv_results_["mean_test_score"], rtol=1e-10)


def test_direct_dual_matches_the_primal_least_squares():
    rng = np.random.default_rng(4)
    N, K, F, alpha = 30, 4, 3, 0.7
    Js, Phi, dp = rng.normal(size=(N, 3, K)), rng.normal(size=(N, F)), rng.normal(size=(N, 3))
    b, W = _direct_path(Phi, Js, dp, [alpha])
    # primal: unknowns [b (K), vec W (K F)], rows Js_i [I, phi_i^T (x) I]; penalty on W only
    A = np.concatenate([Js, np.einsum("nck,nf->nckf", Js, Phi).reshape(N, 3, K * F)], axis=2).reshape(3 * N, -1)
    P = np.diag(np.r_[np.zeros(K), np.full(K * F, alpha)])
    sol = np.linalg.solve(A.T @ A + P, A.T @ dp.ravel())
    np.testing.assert_allclose(b[0], sol[:K], atol=1e-10)  # well-conditioned 4+12 unknowns: round-off
    np.testing.assert_allclose(W[0], sol[K:].reshape(K, F), atol=1e-10)


def test_anchored_solution_learns_a_constant_error_exactly():
    q = random_q(80, seed=5, fix3=False)
    comps = reduced_error_model(ROBOT, "rotxyz")
    e0 = np.random.default_rng(5).normal(0, 1e-4, len(comps))
    y = error_jacobian(ROBOT, q, comps) @ e0  # a purely geometric error, eq. (7) exactly
    errs = {}
    for how in ("anchored", "min_norm"):
        m = ReducedErrorModel(degree=2, per_pose_solution=how, rotation="linear").fit(q[:60], y[:60])
        errs[how] = np.abs(m.predict(q[60:]) - y[60:]).max()
    assert errs["anchored"] < 1e-12  # constants are the ridge intercepts: round-off on 1e-4 m
    assert errs["min_norm"] > 1e3 * errs["anchored"]  # the projection J^+ J e0 is not polynomial


def test_recovers_hidden_compliance(compliant):
    """A smooth configuration-dependent error (gravity sag of joint 2) is learned.

    Nominal error ~0.39 mm, all of it compliance (no geometric error simulated), tracker noise
    ~0.016 mm. The gravity torque is a trigonometric function of q2, q4, q5, q6 over +-150 deg;
    degree-2 polynomials of the angles capture ~3/4 of it (measured 0.10 mm left with the direct
    fit, 0.23 mm per pose), so 0.4 x (direct) and 0.75 x (per pose) nominal leave margin for the
    seed of the simulation while failing if the learned part did nothing. A constant geometric
    calibration cannot follow the sag (0.34 mm here): the direct fit must also beat it by 2x.
    """
    q, p, y, tr, te, truth = compliant
    nominal = np.linalg.norm(y[te], axis=1).mean()
    geometry = ArmModel(ROBOT, ("0",), (ErrorFrames(tuple(error_frame_names(7, "full"))),))
    xg, _, _ = calibrate_model(geometry, PoseSet(q[tr], np.zeros(len(tr), int)), p[tr])
    geo = np.linalg.norm(base_residual(geometry, xg, PoseSet(q[te], np.zeros(len(te), int)), p[te]), axis=1).mean()
    direct = ReducedErrorModel(error_model="full", degree=2, method="direct").fit(q[tr], y[tr])
    per_pose = ReducedErrorModel(error_model="full", degree=2, method="per_pose").fit(q[tr], y[tr])
    d_direct = np.linalg.norm(y[te] - direct.predict(q[te]), axis=1).mean()
    d_pose = np.linalg.norm(y[te] - per_pose.predict(q[te]), axis=1).mean()
    assert d_direct < 0.4 * nominal
    assert d_pose < 0.75 * nominal
    assert d_direct < 0.5 * geo
    assert per_pose.function_r2_.shape == (25,) and np.nanmax(per_pose.function_r2_) > 0.5


# -- save / load ---------------------------------------------------------------------------------
def test_json_round_trip_is_bit_identical(compliant, fitted, tmp_path):
    q, p, _, tr, te, _ = compliant
    back = learned_from_json(json.loads(json.dumps(fitted.to_json())), ROBOT)
    np.testing.assert_array_equal(back.predict(q[te]), fitted.predict(q[te]))
    # through calibration.json: the learned correction is added in the base frame
    nominal = ArmModel(ROBOT, ("0",), ())
    x, fit, _ = calibrate_model(nominal, PoseSet(q[tr], np.zeros(len(tr), int)), p[tr])
    cal = Calibration(nominal, x, None, {}, fitted)
    cal.save(tmp_path / "calibration.json")
    again = load_calibration(tmp_path / "calibration.json")
    np.testing.assert_array_equal(again.predict(q[te]), cal.predict(q[te]))
    with_learning = np.linalg.norm(cal.predict(q[te]) - p[te], axis=1).mean()
    without = np.linalg.norm(Calibration(nominal, x).predict(q[te]) - p[te], axis=1).mean()
    assert with_learning < 0.5 * without  # the stored correction is the one that was learned
    point = again.point_predictor()          # a learned residual: the call goes through predict
    assert not point.fast
    # against an independent sum: Pinocchio's nominal point with the fitted registration and tool,
    # plus the learned model's own base-frame correction turned into the tracker frame
    data = ROBOT.model.createData()
    base_in_tracker = pin_se3(x[:6])
    for qk in q[te[:5]]:
        pin_fk(ROBOT, data, qk)
        p_base = data.oMf[ROBOT.tip_id].act(x[6:9]) + fitted.predict(qk[None])[0]
        # ~1 m of chain composed in another order: round-off ~1e-15 m, 1e-12 m catches any frame mix-up
        np.testing.assert_allclose(point(qk), base_in_tracker.act(p_base), atol=1e-12)


def test_bad_inputs_name_the_problem():
    m = ReducedErrorModel()
    with pytest.raises(CalibrationError, match=r"shape \(N, 7\)"):
        m.fit(np.zeros((20, 6)), np.zeros((20, 3)))
    with pytest.raises(CalibrationError, match=r"\(N, 3\)"):
        m.fit(random_q(20), np.zeros((20, 2)))
    with pytest.raises(CalibrationError, match="error_model"):
        ReducedErrorModel(error_model="rot").fit(random_q(20), np.zeros((20, 3)))
    with pytest.raises(CalibrationError, match="version"):
        learned_from_json({"kind": "x"}, ROBOT)


# -- scikit-learn's contract ---------------------------------------------------------------------
#: Checks that feed X with a number of columns other than the robot's 7 joints (or 1-D y, or
#: features made for classifiers): the estimator rightly raises, so they cannot apply. The
#: contract they test is checked on 7-joint data in the ``test_sklearn_*`` tests below.
NEEDS_7_JOINTS = (
    "check_fit_score_takes_y", "check_estimators_overwrite_params", "check_dont_overwrite_parameters",
    "check_estimators_fit_returns_self", "check_readonly_memmap_input", "check_n_features_in_after_fitting",
    "check_positive_only_tag_during_fit", "check_estimators_dtypes", "check_dtype_object",
    "check_pipeline_consistency", "check_estimators_nan_inf", "check_estimators_pickle",
    "check_f_contiguous_array_estimator", "check_regressors_train", "check_regressor_data_not_an_array",
    "check_regressor_multioutput", "check_regressors_no_decision_function", "check_regressors_int",
    "check_methods_sample_order_invariance", "check_methods_subset_invariance", "check_dict_unchanged",
    "check_fit_idempotent", "check_fit_check_is_fitted", "check_n_features_in", "check_fit2d_predict1d",
)


def _expected_failures(est):
    return {c: "X must be joint angles of the robot's 7 joints and y (N, 3) positions" for c in NEEDS_7_JOINTS}


@parametrize_with_checks([ReducedErrorModel(degree=1, cv=3)], expected_failed_checks=_expected_failures)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


@pytest.fixture(scope="module")
def joint_data():
    """60 iiwa poses and the residual of a constant geometric error in the model's span [m]."""
    q = random_q(60, seed=6)
    y = error_jacobian(ROBOT, q, reduced_error_model(ROBOT, "rotxyz")) @ np.linspace(-1e-4, 1e-4, 12)
    return q, y


def _est():
    return ReducedErrorModel(degree=2, cv=3)


@pytest.fixture(scope="module")
def fitted_on_joints(joint_data):
    q, y = joint_data
    return _est().fit(q, y)


# The checks below are the contracts of the 28 estimator checks above that need 7-joint data,
# rerun on iiwa joint angles (check names in brackets). "Same predictions" is bit-for-bit where
# the same float64 numbers reach the same code, else to round-off as stated.
def test_sklearn_fit_returns_self_and_keeps_params(joint_data):
    # [check_estimators_fit_returns_self, check_estimators_overwrite_params, check_dont_overwrite_parameters]
    q, y = joint_data
    est = _est()
    params = est.get_params(deep=True)
    before = set(vars(est))
    assert est.fit(q, y) is est
    assert est.get_params(deep=True) == params
    added = set(vars(est)) - before
    assert added and all(a.endswith("_") and not a.startswith("_") for a in added), added
    assert est.n_features_in_ == 7   # [check_n_features_in, check_n_features_in_after_fitting]


def test_sklearn_check_is_fitted(joint_data):
    # [check_fit_check_is_fitted]
    q, y = joint_data
    est = _est()
    with pytest.raises(NotFittedError):
        check_is_fitted(est)
    for call in (lambda: est.predict(q), lambda: est.error_parameters(q), lambda: est.twists(q), est.to_json):
        with pytest.raises(NotFittedError):
            call()
    check_is_fitted(est.fit(q, y))


def test_sklearn_rejects_nan_and_inf(joint_data, fitted_on_joints):
    # [check_estimators_nan_inf]: a clear ValueError at fit and at predict, for X and for y
    q, y = joint_data
    for bad in (np.nan, np.inf, -np.inf):
        qb, yb = q.copy(), y.copy()
        qb[3, 4], yb[5, 1] = bad, bad
        with pytest.raises(ValueError, match="Input X contains"):
            _est().fit(qb, y)
        with pytest.raises(ValueError, match="Input y contains"):
            _est().fit(q, yb)
        with pytest.raises(ValueError, match="Input X contains"):
            fitted_on_joints.predict(qb)


def test_sklearn_dtypes_lists_and_object_arrays(joint_data, fitted_on_joints):
    # [check_estimators_dtypes, check_dtype_object, check_regressor_data_not_an_array,
    #  check_regressors_int]: every input form reaches the model as the same float64 numbers
    q, y = joint_data
    p = fitted_on_joints.predict(q)
    q32 = q.astype(np.float32)
    p32 = _est().fit(q32, y).predict(q32)
    # float32 angles are the float64 ones rounded (6e-8 relative): same model on those numbers
    np.testing.assert_array_equal(p32, _est().fit(q32.astype(np.float64), y).predict(q32.astype(np.float64)))
    # ... and they move the learned error by ~1e-7 rad x 1 m lever on 1e-4 m errors: far below 1e-9 m
    np.testing.assert_allclose(p32, p, atol=1e-9)
    np.testing.assert_array_equal(_est().fit(q.tolist(), y.tolist()).predict(q.tolist()), p)
    np.testing.assert_array_equal(_est().fit(q.astype(object), y).predict(q.astype(object)), p)
    with pytest.raises(ValueError):
        _est().fit(np.full(q.shape, "argh", dtype=object), y)
    # integer inputs: whole radians and micrometres as integers give the model of their floats
    qi = np.clip(np.round(q), ROBOT.lower, ROBOT.upper).astype(np.int64)
    yi = np.round(y * 1e6).astype(np.int64)
    for dtype in (np.int32, np.int64):
        np.testing.assert_array_equal(_est().fit(qi.astype(dtype), yi.astype(dtype)).predict(qi.astype(dtype)),
                                      _est().fit(qi.astype(float), yi.astype(float)).predict(qi.astype(float)))


def test_sklearn_readonly_memmap_and_f_order(joint_data, fitted_on_joints, tmp_path):
    # [check_readonly_memmap_input, check_estimators_pickle(readonly_memmap=True),
    #  check_regressors_train(readonly_memmap=True), check_f_contiguous_array_estimator]
    q, y = joint_data
    p = fitted_on_joints.predict(q)
    np.save(tmp_path / "q.npy", q)
    np.save(tmp_path / "y.npy", y)
    qm, ym = np.load(tmp_path / "q.npy", mmap_mode="r"), np.load(tmp_path / "y.npy", mmap_mode="r")
    assert not qm.flags.writeable and not ym.flags.writeable
    est = _est().fit(qm, ym)
    np.testing.assert_array_equal(est.predict(qm), p)
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(est)).predict(qm), p)
    np.testing.assert_array_equal(np.asarray(qm), q)   # the read-only inputs were not written to
    qf, yf = np.asfortranarray(q), np.asfortranarray(y)
    # F-order changes the summation order inside BLAS only: round-off on 1e-4 m errors
    np.testing.assert_allclose(_est().fit(qf, yf).predict(qf), p, rtol=0, atol=1e-15)


def test_sklearn_rejects_1d_and_wrong_width(joint_data, fitted_on_joints):
    # [check_fit2d_predict1d, check_n_features_in, check_regressor_multioutput]
    q, y = joint_data
    with pytest.raises(ValueError, match="Expected 2D array"):
        fitted_on_joints.predict(q[0])
    with pytest.raises(ValueError, match="Expected 2D array"):
        _est().fit(q[:, 0], y)
    with pytest.raises(ValueError, match="X has 6 features, but ReducedErrorModel is expecting 7"):
        fitted_on_joints.predict(q[:, :6])
    with pytest.raises(CalibrationError, match=r"\(N, 3\)"):
        _est().fit(q, y[:, 0])           # a single output cannot be a position residual
    assert fitted_on_joints.predict(q[:1]).shape == (1, 3)
    assert not hasattr(fitted_on_joints, "decision_function")   # [check_regressors_no_decision_function]
    assert not hasattr(fitted_on_joints, "predict_proba")


def test_sklearn_dict_unchanged_by_predict(joint_data, fitted_on_joints):
    # [check_dict_unchanged]: predicting, scoring and serialising leave the fitted state alone
    q, y = joint_data
    est = clone(fitted_on_joints).fit(q, y)
    state = pickle.dumps(vars(est))
    est.predict(q)
    est.error_parameters(q)
    est.twists(q)
    est.score(q, y)
    est.to_json()
    assert pickle.dumps(vars(est)) == state


def test_sklearn_idempotent_pickle_and_invariances(joint_data, fitted_on_joints):
    # [check_fit_idempotent, check_estimators_pickle, check_methods_sample_order_invariance,
    #  check_methods_subset_invariance, check_fit_score_takes_y, check_regressors_train]
    q, y = joint_data
    est = fitted_on_joints
    p1 = est.predict(q)
    np.testing.assert_array_equal(clone(est).fit(q, y).predict(q), p1)  # seeded folds
    refit = clone(est).fit(q, y)
    refit.fit(q, y)
    np.testing.assert_array_equal(refit.predict(q), p1)
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(est)).predict(q), p1)
    perm = np.random.default_rng(0).permutation(len(q))
    # one pose's prediction does not depend on the others: only vectorised round-off (1e-18 m)
    np.testing.assert_allclose(est.predict(q[perm]), p1[perm], rtol=0, atol=1e-18)
    np.testing.assert_allclose(np.vstack([est.predict(q[i:i + 1]) for i in range(5)]), p1[:5], rtol=0, atol=1e-18)
    assert est.score(q, y) > 0.99  # a constant error in the model's own span: R^2 ~ 1
    assert est.score(q, y) > est.score(q, -y)   # score uses y


def test_sklearn_pipeline_and_grid_search(joint_data, fitted_on_joints):
    # [check_pipeline_consistency]: in a pipeline the model sees the same angles and predicts the same
    q, y = joint_data
    pipe = make_pipeline(FunctionTransformer(validate=True), _est()).fit(q, y)
    np.testing.assert_array_equal(pipe.predict(q), fitted_on_joints.predict(q))
    assert pipe.score(q, y) == fitted_on_joints.score(q, y)
    # and it is tunable by the usual tools: the degree chosen by cross-validated search
    gs = GridSearchCV(_est(), {"degree": [1, 2]}, cv=3).fit(q, y)
    assert gs.best_params_["degree"] in (1, 2) and gs.best_estimator_.n_features_in_ == 7
