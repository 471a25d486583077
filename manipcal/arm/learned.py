"""Learning-based calibration with a reduced error model ("Reduced Error Model for Learning-based
Calibration of Serial Manipulators", sections 2.3-2.5).

The position error of the arm at a pose is written, as in the reduced-error-model paper, eq. (9),
through per-joint error frames ``E_i`` (eq. 3, or the rotation-only eq. 5) on the frames after each
joint::

    dp(q) = J_e(q) e(q)                                   (eq. 9, one pose)

where ``e(q)`` holds only the *identifiable* error components (the reduced-error-model paper removes
the redundant ones analytically, eq. 10-12, 15; here they are found numerically with the pivoted QR
of :func:`manipcal.core.identify.identifiability` on ``J_e`` at random configurations: 12 functions for
the rotation model of the iiwa and 25 for the full one, with the measured point on the flange).
Every error function is a polynomial of the joint angles up to degree 4 on centred and scaled
features, ``e_k(q) = b_k + w_k . phi(q)``. Two ways to fit ``b, W``:

* ``method="per_pose"`` (the reduced-error-model paper's): solve eq. (9) pose by pose for ``e_i`` (3
  equations, K unknowns, see :class:`ReducedErrorModel` for the solution used), then one ridge
  regression per error function with the penalty chosen by m-fold cross-validation;
* ``method="direct"``: all coefficients at once from the stacked linear equations
  ``dp_i = J_e(q_i) (b + W phi(q_i))``, one ridge problem (``b`` not penalised) solved in its
  dual (kernel) form, the penalty chosen by m-fold cross-validation over poses.

Predicted error frames are made rigid before use (the reduced-error-model paper's remark before eq. 13): the
rotation part ``I + [w]x`` of eq. (3) is projected to the closest rotation
``R = U diag(1, 1, det(U V^T)) V^T`` (eq. 13-14, with the determinant correction in place of the
paper's sign(det(S)), which is always +1), or the twist is mapped with ``pin.exp6``. The two
agree to second order in the error size (see :func:`error_frame`).

The model is a scikit-learn regressor: ``X`` = joint angles (N, n) [rad], ``y`` = position
residual of the measured point in the robot BASE frame (N, 3) [m], as
:class:`manipcal.arm.calibration.Calibration` adds it on top of its physical model.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.linear_model import Ridge
from sklearn.model_selection import KFold
from sklearn.preprocessing import PolynomialFeatures, StandardScaler
from sklearn.utils.validation import check_is_fitted, validate_data

from .model import ArmModel
from ..effects.effect import Effect, PoseSet
from ..effects.error_frames import ErrorFrames, error_frame_names
from ..errors import CalibrationError
from ..core.identify import identifiability
from ..core.params import Param, ParamSpace
from .robot import Robot, load_robot
from ..core.so3 import closest_rotation, skew

#: ``to_json`` layout tag and version.
JSON_KIND = "manipcal-reduced-error-model"
#: 2 adds the training range of the joint angles (``q_range``); version 1 files still load.
JSON_VERSION = 2
#: Ridge penalties tried by cross-validation (standardised features, so the penalty compares
#: with N, the diagonal of X^T X: 1e-6 is no penalty, 1e6 removes every non-constant term).
DEFAULT_ALPHAS = tuple(np.logspace(-6, 6, 25))
#: Random configurations for the structural identifiability of the error model.
N_STRUCTURAL_POSES = 200


# --------------------------------------------------------------------------------------------
# robot, error model and its Jacobian
# --------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def _robot(name: str, tip: str | None) -> Robot:
    # Robot is immutable: one instance per (urdf, tip) is shared by every fit.
    return load_robot(name, tip)


def _tool(tool_in_tip) -> np.ndarray:
    tool = np.zeros(3) if tool_in_tip is None else np.asarray(tool_in_tip, dtype=float)
    if tool.shape != (3,) or not np.all(np.isfinite(tool)):
        raise CalibrationError(f"tool_in_tip: expected 3 finite coordinates [m], got {tool_in_tip!r}")
    return tool


def error_jacobian(robot: Robot, q: np.ndarray, components, tool_in_tip=None) -> np.ndarray:
    """J_e(q) of the reduced-error-model paper, eq. (7)/(9): the point's motion per unit error
    component, base frame.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (N, n) [rad]
    components : sequence of (int, int)
        ``(joint, component)`` pairs, see :class:`~manipcal.effects.ErrorFrames`.
    tool_in_tip : array_like, shape (3,) [m], optional
        The measured point in the tip frame (the flange origin by default, as in the
        reduced-error-model paper).

    Returns
    -------
    ndarray, shape (N, 3, K)
        [m/m] for translations, [m/rad] for rotations, evaluated at zero error.
    """
    frames = ErrorFrames(tuple(components))
    model = ArmModel(robot, ("0",), (frames,))
    x = np.zeros(len(model.space()))
    x[6:9] = _tool(tool_in_tip)
    q = np.asarray(q, dtype=float)
    _, J = model.evaluate(x, PoseSet(q, np.zeros(len(q), dtype=int)), frame="base")
    return J[:, :, 9:]


@functools.lru_cache(maxsize=64)
def _structural_components(robot: Robot, error_model: str, tool: tuple) -> tuple[tuple[int, int], ...]:
    return reduced_error_model(robot, error_model, tool)


def reduced_error_model(robot: Robot, error_model: str = "rotxyz", tool_in_tip=None,
                        q: np.ndarray | None = None, seed: int = 0) -> tuple[tuple[int, int], ...]:
    """The identifiable error components for position-only data and a known base frame.

    The numeric counterpart of the reduced-error-model paper, eq. (10)-(12), (15): the pivoted QR
    (which drops the components with no effect on the point) keeps a basis frame by frame from the
    base, so that a redundant pair keeps the component of the earlier frame (eq. 15 keeps e13 and
    eliminates e22).

    Parameters
    ----------
    robot : Robot
    error_model : {"rotxyz", "full"}
        Eq. (5) of the reduced-error-model paper (3 rotations per joint) or eq. (3) (all 6 components).
    tool_in_tip : array_like, shape (3,) [m], optional
        The measured point in the tip frame; the flange origin by default.
    q : ndarray, shape (N, n) [rad], optional
        Configurations to analyse; ``N_STRUCTURAL_POSES`` uniform in the joint limits by default
        (the structure of the robot, independent of one data set).
    seed : int
        Seed of the random configurations.

    Returns
    -------
    tuple of (int, int)
        Kept ``(joint, component)`` pairs in chain order; 12 for ``rotxyz`` and 25 for ``full``
        on the iiwa with the point on the flange.
    """
    n = robot.n_joints
    components = error_frame_names(n, error_model)
    if q is None:
        rng = np.random.default_rng(seed)
        q = rng.uniform(robot.lower, robot.upper, size=(N_STRUCTURAL_POSES, n))
    J = error_jacobian(robot, q, components, tool_in_tip).reshape(-1, len(components))
    # zero columns (round-off) are eliminated by identifiability itself (identify.ZERO_COLUMN)
    groups = [[k for k, (j, _) in enumerate(components) if j == jj] for jj in range(1, n + 1)]
    ident = identifiability(J, ErrorFrames(tuple(components)).space(), groups=groups)
    return tuple(components[k] for k in sorted(ident.kept))


# --------------------------------------------------------------------------------------------
# error frames as rigid transforms (the reduced-error-model paper, eq. 3, 13-14)
# --------------------------------------------------------------------------------------------
def error_frame(e: np.ndarray, rotation: str = "svd") -> pin.SE3:
    """A rigid error frame E from the six error parameters (tx, ty, tz, rx, ry, rz).

    Parameters
    ----------
    e : ndarray, shape (6,) [m, rad]
    rotation : {"svd", "exp"}
        ``svd``: the matrix of the reduced-error-model paper, eq. (3), translation as is and
        rotation ``I + [w]x`` projected by :func:`manipcal.core.so3.closest_rotation` (eq. 13-14,
        corrected: the reduced-error-model paper prints sign(det(S)), which is +1 for every M since
        S holds non-negative singular values, and so would return a reflection when det(M) < 0;
        det(U V^T) is Horn et al.'s correction). ``exp``: ``pin.exp6(e)``.

    Returns
    -------
    pin.SE3

    Notes
    -----
    The closest rotation to ``I + [w]x`` is the rotation by atan|w| about w, and exp3 rotates by
    |w|: the rotations differ by |w| - atan|w| ~ |w|^3 / 3. The translations differ by
    ``V(w) t - t ~ [w]x t / 2``, second order. With errors of ~1e-3 (rad, m) the frames
    agree to ~1e-9 m and rad, far below tracker noise.
    """
    e = np.asarray(e, dtype=float)
    if rotation == "exp":
        return pin.exp6(e)
    if rotation != "svd":
        raise CalibrationError(f"unknown rotation {rotation!r}; expected 'svd' or 'exp'")
    return pin.SE3(closest_rotation(np.eye(3) + skew(e[3:])), e[:3].copy())


@dataclass(frozen=True, eq=False)
class _PoseTwists(Effect):
    """Given error twists per pose and joint, as a frame effect of one unit parameter.

    Lets :meth:`ArmModel.evaluate` (with its per-pose placements) do the perturbed forward
    kinematics of ``A_E = prod A_i E_i`` (the reduced-error-model paper, eq. 4) with ``x = 1``.
    """

    twists: np.ndarray  # (N, n, 6)
    kind = "frame"

    def space(self) -> ParamSpace:
        return ParamSpace((Param("learned_unit", "learned", "1", None),))

    def frame_map(self, robot, poses: PoseSet) -> np.ndarray:
        return self.twists[..., None]


def perturbed_positions(robot: Robot, q: np.ndarray, twists: np.ndarray, tool_in_tip=None) -> np.ndarray:
    """Points of the chain with error frame ``exp6(twists[k, i])`` after each joint i (eq. 4).

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (N, n) [rad]
    twists : ndarray, shape (N, n, 6) [m, rad]
    tool_in_tip : array_like, shape (3,) [m], optional

    Returns
    -------
    ndarray, shape (N, 3) [m], base frame.
    """
    q = np.asarray(q, dtype=float)
    model = ArmModel(robot, ("0",), (_PoseTwists(np.asarray(twists, dtype=float)),))
    x = np.zeros(len(model.space()))
    x[6:9] = _tool(tool_in_tip)
    x[9] = 1.0
    p, _ = model.evaluate(x, PoseSet(q, np.zeros(len(q), dtype=int)), jacobian=False, frame="base")
    return p


# --------------------------------------------------------------------------------------------
# cross-validated ridge paths
# --------------------------------------------------------------------------------------------
def _ridge_path(Fs: np.ndarray, T: np.ndarray, alphas) -> np.ndarray:
    """Ridge coefficients for every alpha from one SVD (sklearn Ridge with an intercept).

    Fs (n, F) standardised features, T (n, K). Returns coef (n_alphas, F, K); the intercept is
    ``T.mean(0) - Fs.mean(0) @ coef``.
    """
    Fc = Fs - Fs.mean(axis=0)
    U, s, Vt = np.linalg.svd(Fc, full_matrices=False)
    UtT = U.T @ (T - T.mean(axis=0))
    d = s[None, :] / (s[None, :] ** 2 + np.asarray(alphas)[:, None])  # (A, r)
    return Vt.T[None] @ (d[:, :, None] * UtT[None])


def cv_ridge_mse(F: np.ndarray, T: np.ndarray, alphas, folds) -> np.ndarray:
    """Out-of-fold mean squared error of ridge per penalty and target.

    The same numbers as ``GridSearchCV(make_pipeline(StandardScaler(), Ridge(alpha)))`` run per
    target with these folds (the scaler is refitted on each training fold), from one SVD per fold.

    Parameters
    ----------
    F : ndarray, shape (n, F)
        Raw (unscaled) features.
    T : ndarray, shape (n, K)
        Targets.
    alphas : sequence of float, length A
    folds : iterable of (train_idx, test_idx)

    Returns
    -------
    ndarray, shape (A, K)
    """
    sse = np.zeros((len(alphas), T.shape[1]))
    for tr, te in folds:
        scaler = StandardScaler().fit(F[tr])
        Ftr, Fte = scaler.transform(F[tr]), scaler.transform(F[te])
        coef = _ridge_path(Ftr, T[tr], alphas)
        icpt = T[tr].mean(axis=0)[None, :] - Ftr.mean(axis=0) @ coef
        pred = Fte[None] @ coef + icpt[:, None, :]
        sse += np.sum((pred - T[te][None]) ** 2, axis=1)
    return sse / len(T)


def _direct_path(Phi: np.ndarray, Js: np.ndarray, dp: np.ndarray, alphas):
    """Solutions of the direct ridge problem for every penalty, in dual form.

    Minimises ``sum_i |dp_i - Js_i (b + W phi_i)|^2 + alpha |W|_F^2`` over b (K,) (not
    penalised) and W (K, F). With the Gram matrix ``G[(i,a),(j,b)] = (phi_i . phi_j)
    (Js_i Js_j^T)_ab`` and ``X0`` the stacked Js: ``W phi_j = sum_i (phi_i . phi_j) Js_i^T a_i``,
    ``a = (G + alpha I)^-1 (y - X0 b)``, and b by generalised least squares. One eigen
    decomposition serves every alpha.

    Returns
    -------
    b : ndarray, shape (A, K)
    W : ndarray, shape (A, K, F)
    """
    N, _, K = Js.shape
    JJ = np.einsum("iak,jbk->iajb", Js, Js)
    G = ((Phi @ Phi.T)[:, None, :, None] * JJ).reshape(3 * N, 3 * N)
    d, V = np.linalg.eigh(G)
    d = np.clip(d, 0.0, None)
    X0 = Js.reshape(3 * N, K)
    y = dp.reshape(3 * N)
    VX, Vy = V.T @ X0, V.T @ y
    bs, Ws = [], []
    for alpha in alphas:
        g = 1.0 / (d + alpha)
        M = VX.T @ (g[:, None] * VX)
        b = np.linalg.lstsq(M, VX.T @ (g * Vy), rcond=None)[0]
        a = V @ (g * (Vy - VX @ b))
        u = np.einsum("iak,ia->ik", Js, a.reshape(N, 3))  # Js_i^T a_i
        bs.append(b)
        Ws.append(u.T @ Phi)
    return np.array(bs), np.array(Ws)


# --------------------------------------------------------------------------------------------
# the estimator
# --------------------------------------------------------------------------------------------
class ReducedErrorModel(RegressorMixin, BaseEstimator):
    """Learned configuration-dependent error frames (the reduced-error-model paper), as a
    scikit-learn regressor.

    Parameters
    ----------
    robot : str or Path
        Robot name or URDF path for :func:`manipcal.arm.robot.load_robot` (``"iiwa7"``).
    tip : str, optional
        Tip frame (the robot's default when omitted).
    error_model : {"rotxyz", "full"}
        Rotation-only error frames (the reduced-error-model paper, eq. 5) or full ones (eq. 3); the
        identifiable set is found by :func:`reduced_error_model` (12 or 25 functions on the iiwa,
        flange point).
    degree : int
        Polynomial degree of the joint-angle features (the reduced-error-model paper: up to 4).
    method : {"per_pose", "direct"}
        See the module docstring.
    per_pose_solution : {"anchored", "min_norm"}
        How eq. (9) (3 equations, K unknowns at one pose) is solved for ``method="per_pose"``.
        Its solutions form a (K - 3)-dimensional affine set; the minimum-norm one,
        ``e_i = Js_i^+ dp_i``, is the unique solution in the row space of J_e(q_i), smooth in q
        where J_e has full row rank. ``anchored`` (default) takes the minimum-norm *deviation*
        from the constant least-squares solution of eq. (8), ``e_i = e0 + Js_i^+ (dp_i - Js_i
        e0)``: a purely geometric (constant) error then comes out as constant functions, which
        the ridge intercepts learn exactly, whereas plain ``min_norm`` turns it into the
        projection ``Js_i^+ Js_i e0``, a rational trigonometric function of q that polynomials
        only approximate. Both work on columns scaled to unit RMS norm over the training poses
        (``col_scale_``), so that metres and radians are weighted alike.
    alphas : sequence of float, optional
        Ridge penalties tried (``DEFAULT_ALPHAS``).
    cv : int
        Folds of the m-fold cross-validation choosing the penalty (per error function for
        ``per_pose``, one for ``direct``).
    rotation : {"svd", "exp", "linear"}
        How predicted error frames act: rigid frames from :func:`error_frame` through the
        perturbed forward kinematics (eq. 4), or the linearised ``J_e(q) e(q)`` of eq. (9).
    tool_in_tip : tuple of 3 float, optional
        The measured point in the tip frame [m] (the flange origin by default, as in the
        reduced-error-model paper).
    features : {"angles", "trig"}
        Polynomial inputs: the joint angles (the reduced-error-model paper's) or their sines and cosines (an
        extension: gravity torques and Jacobians are polynomials of those, not of the angles).
    random_state : int
        Seed of the fold assignment.

    Attributes
    ----------
    components_ : tuple of (int, int)
        The K identifiable ``(joint, component)`` pairs.
    col_scale_ : ndarray, shape (K,)
        RMS norm of each J_e column over the training poses [m/m or m/rad].
    poly_ : PolynomialFeatures
    scaler_ : StandardScaler
    coef_ : ndarray, shape (K, F)
        Coefficients of the scaled error functions ``col_scale_ * e(q)`` on the standardised
        features; ``intercept_`` shape (K,).
    alpha_ : ndarray, shape (K,)
        Chosen penalty per function (all equal for ``direct``).
    function_r2_ : ndarray, shape (K,) or None
        Cross-validated R^2 of each error function at its chosen penalty (``per_pose``).
    cv_position_rmse_ : float
        Out-of-fold RMS position error per axis at the chosen penalty [m] (``direct``; for
        ``per_pose`` NaN, its CV works on the error functions).
    q_range_ : ndarray, shape (n, 2) [rad] or None
        Smallest and largest training angle of each joint. The error functions are evaluated at
        the joint angles clamped to it, so the polynomial is never extrapolated (held at its
        value at the nearest edge of the training box); the kinematics that carry the error
        frames to the point (J_e(q), the chain) take the true angles. None for a model read
        from a version-1 file: unclamped.
    n_features_in_ : int
    """

    def __init__(self, robot="iiwa7", tip=None, error_model="rotxyz", degree=3, method="per_pose",
                 per_pose_solution="anchored", alphas=None, cv=5, rotation="svd", tool_in_tip=None,
                 features="angles", random_state=0):
        self.robot = robot
        self.features = features
        self.tip = tip
        self.error_model = error_model
        self.degree = degree
        self.method = method
        self.per_pose_solution = per_pose_solution
        self.alphas = alphas
        self.cv = cv
        self.rotation = rotation
        self.tool_in_tip = tool_in_tip
        self.random_state = random_state

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = True
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        return tags

    # -- helpers ---------------------------------------------------------------------------
    def _get_robot(self) -> Robot:
        return getattr(self, "robot_", None) or _robot(str(self.robot), self.tip)

    def _check_options(self):
        for name, value, allowed in (("error_model", self.error_model, ("rotxyz", "full")),
                                     ("method", self.method, ("per_pose", "direct")),
                                     ("per_pose_solution", self.per_pose_solution, ("anchored", "min_norm")),
                                     ("rotation", self.rotation, ("svd", "exp", "linear")),
                                     ("features", self.features, ("angles", "trig"))):
            if value not in allowed:
                raise CalibrationError(f"{name}={value!r}; expected one of {list(allowed)}")
        if int(self.degree) != self.degree or not 1 <= self.degree <= 6:
            raise CalibrationError(f"degree={self.degree!r}; expected an integer from 1 to 6")

    def _check_q(self, X, robot: Robot):
        n = robot.n_joints
        if X.shape[1] != n:
            raise CalibrationError(f"expected joint angles of shape (N, {n}) for {robot.source_name}, "
                                   f"got n_features = {X.shape[1]}")

    def _inputs(self, X: np.ndarray) -> np.ndarray:
        """Regression inputs: the joint angles (the reduced-error-model paper's) or their sines and
        cosines."""
        return X if self.features == "angles" else np.hstack([np.sin(X), np.cos(X)])

    def _features(self, X: np.ndarray) -> np.ndarray:
        return self.scaler_.transform(self.poly_.transform(self._inputs(X)))

    # -- fit -------------------------------------------------------------------------------
    def fit(self, X, y):
        """Learn the error functions.

        Parameters
        ----------
        X : array_like, shape (N, n) [rad]
            Joint angles of the training poses.
        y : array_like, shape (N, 3) [m]
            Measured minus modelled position of the measured point, robot base frame.

        Returns
        -------
        self
        """
        self._check_options()
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        cv = int(self.cv)
        if len(X) < max(cv, 2):
            raise CalibrationError(f"n_samples = {len(X)} poses: need at least {max(cv, 2)} for "
                                   f"{cv}-fold cross-validation")
        robot = self._get_robot()
        self._check_q(X, robot)
        if y.ndim != 2 or y.shape[1] != 3:
            raise CalibrationError(f"expected position residuals of shape (N, 3) [m], got {y.shape}")
        alphas = np.asarray(DEFAULT_ALPHAS if self.alphas is None else self.alphas, dtype=float)
        tool = _tool(self.tool_in_tip)
        self.q_range_ = np.column_stack([X.min(axis=0), X.max(axis=0)])

        self.components_ = _structural_components(robot, self.error_model, tuple(tool.tolist()))
        J = error_jacobian(robot, X, self.components_, tool)
        scale = np.sqrt(np.mean(np.sum(J ** 2, axis=1), axis=0))
        self.col_scale_ = np.where(scale > 0, scale, 1.0)
        Js = J / self.col_scale_
        Z = self._inputs(X)
        self.poly_ = PolynomialFeatures(int(self.degree), include_bias=False).fit(Z)
        F = self.poly_.transform(Z)
        self.scaler_ = StandardScaler().fit(F)
        Fs = self.scaler_.transform(F)
        folds = list(KFold(cv, shuffle=True, random_state=self.random_state).split(X))
        K = len(self.components_)

        if self.method == "per_pose":
            T = self._per_pose_targets(Js, y)
            mse = cv_ridge_mse(F, T, alphas, folds)
            best = np.argmin(mse, axis=0)
            self.alpha_ = alphas[best]
            var = np.var(T, axis=0)
            self.function_r2_ = 1.0 - mse[best, np.arange(K)] / np.where(var > 0, var, 1.0)
            self.coef_ = np.zeros((K, Fs.shape[1]))
            self.intercept_ = np.zeros(K)
            for a in np.unique(self.alpha_):
                cols = np.flatnonzero(self.alpha_ == a)
                r = Ridge(alpha=float(a)).fit(Fs, T[:, cols])
                self.coef_[cols] = r.coef_
                self.intercept_[cols] = r.intercept_
            self.cv_position_rmse_ = float("nan")
        else:
            sse = np.zeros(len(alphas))
            for tr, te in folds:
                sc = StandardScaler().fit(F[tr])
                b, W = _direct_path(sc.transform(F[tr]), Js[tr], y[tr], alphas)
                e_te = b[:, None, :] + np.einsum("akf,nf->ank", W, sc.transform(F[te]))
                pred = np.einsum("nck,ank->anc", Js[te], e_te)
                sse += np.sum((pred - y[te][None]) ** 2, axis=(1, 2))
            best = int(np.argmin(sse))
            b, W = _direct_path(Fs, Js, y, alphas[best:best + 1])
            self.intercept_, self.coef_ = b[0], W[0]
            self.alpha_ = np.full(K, alphas[best])
            self.function_r2_ = None
            self.cv_position_rmse_ = float(np.sqrt(sse[best] / y.size))
        return self

    def _per_pose_targets(self, Js: np.ndarray, dp: np.ndarray) -> np.ndarray:
        """Per-pose solutions of eq. (9) in scaled units, shape (N, K); see ``per_pose_solution``."""
        K = Js.shape[2]
        e0 = np.zeros(K)
        if self.per_pose_solution == "anchored":
            e0 = np.linalg.lstsq(Js.reshape(-1, K), dp.reshape(-1), rcond=None)[0]  # eq. (8)
        rest = dp - Js @ e0
        return e0 + np.einsum("nkc,nc->nk", np.linalg.pinv(Js), rest)

    # -- predict ---------------------------------------------------------------------------
    def error_parameters(self, X) -> np.ndarray:
        """The error functions e(q) at new poses, shape (N, K) [m or rad]."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        self._check_q(X, self._get_robot())
        rng = getattr(self, "q_range_", None)
        if rng is not None:  # no polynomial extrapolation: inputs clamped to the training box
            X = np.clip(X, rng[:, 0], rng[:, 1])
        return (self.intercept_ + self._features(X) @ self.coef_.T) / self.col_scale_

    def twists(self, X) -> np.ndarray:
        """Predicted error twists of every frame, shape (N, n, 6) [m, rad] (zeros where eliminated)."""
        e = self.error_parameters(X)
        n = self._get_robot().n_joints
        tw = np.zeros((len(e), n, 6))
        for k, (j, c) in enumerate(self.components_):
            tw[:, j - 1, c] = e[:, k]
        return tw

    def predict(self, X) -> np.ndarray:
        """Predicted position error of the measured point, base frame.

        Parameters
        ----------
        X : array_like, shape (N, n) [rad]

        Returns
        -------
        ndarray, shape (N, 3) [m]
            ``p(q; E(q)) - p(q; I)`` with rigid error frames (``rotation`` = svd/exp), or
            ``J_e(q) e(q)`` (``linear``).
        """
        robot = self._get_robot()
        tw = self.twists(X)
        X = np.asarray(X, dtype=float)
        tool = _tool(self.tool_in_tip)
        if self.rotation == "linear":
            J = error_jacobian(robot, X, self.components_, tool)
            e = np.stack([tw[:, j - 1, c] for j, c in self.components_], axis=1)
            return np.einsum("nck,nk->nc", J, e)
        rigid = tw
        if self.rotation == "svd":  # the eq. (13-14) frame, as the twist that exp6 maps onto it
            rigid = np.zeros_like(tw)
            R = closest_rotation(np.eye(3) + skew(tw[..., 3:]))
            for k, i in zip(*np.nonzero(np.any(tw != 0.0, axis=2))):
                rigid[k, i] = pin.log6(pin.SE3(R[k, i], tw[k, i, :3].copy())).vector
        p_nominal = robot.tip_positions(X, tool)
        return perturbed_positions(robot, X, rigid, tool) - p_nominal

    # -- save / load -----------------------------------------------------------------------
    def to_json(self) -> dict:
        """A JSON-ready dict that :func:`learned_from_json` turns back into this model.

        Floats are stored with Python's shortest round-trip repr, so predictions after a round
        trip are bit for bit the same.
        """
        check_is_fitted(self)
        params = self.get_params()
        params["robot"] = str(params["robot"])
        params["alphas"] = None if self.alphas is None else [float(a) for a in self.alphas]
        params["tool_in_tip"] = None if self.tool_in_tip is None else [float(v) for v in self.tool_in_tip]
        return {
            "kind": JSON_KIND, "version": JSON_VERSION, "params": params,
            "n_features_in": int(self.n_features_in_),
            "components": [list(c) for c in self.components_],
            "col_scale": self.col_scale_.tolist(),
            "scaler_mean": self.scaler_.mean_.tolist(),
            "scaler_scale": self.scaler_.scale_.tolist(),
            "scaler_var": self.scaler_.var_.tolist(),
            "coef": self.coef_.tolist(), "intercept": self.intercept_.tolist(),
            "alpha": self.alpha_.tolist(),
            "function_r2": None if self.function_r2_ is None else self.function_r2_.tolist(),
            "cv_position_rmse": None if np.isnan(self.cv_position_rmse_) else self.cv_position_rmse_,
            "q_range": None if getattr(self, "q_range_", None) is None else self.q_range_.tolist(),
        }


def learned_from_json(d: dict, robot: Robot | None = None) -> ReducedErrorModel:
    """Rebuild a fitted :class:`ReducedErrorModel` from :meth:`ReducedErrorModel.to_json`.

    Parameters
    ----------
    d : dict
    robot : Robot, optional
        The calibration's robot (reloaded from the stored name when omitted); it must have the
        stored number of joints.

    Returns
    -------
    ReducedErrorModel
    """
    if d.get("kind") != JSON_KIND or d.get("version") not in (1, JSON_VERSION):
        raise CalibrationError(f"learned model: expected kind {JSON_KIND!r} version {JSON_VERSION}, "
                               f"got {d.get('kind')!r} version {d.get('version')!r}")
    params = dict(d["params"])
    if params.get("tool_in_tip") is not None:
        params["tool_in_tip"] = tuple(params["tool_in_tip"])
    if params.get("alphas") is not None:
        params["alphas"] = tuple(params["alphas"])
    m = ReducedErrorModel(**params)
    n = int(d["n_features_in"])
    if robot is not None:
        if robot.n_joints != n:
            raise CalibrationError(f"learned model: stored for {n} joints, the robot has {robot.n_joints}")
        m.robot_ = robot
    m.n_features_in_ = n
    m.components_ = tuple((int(j), int(c)) for j, c in d["components"])
    m.col_scale_ = np.array(d["col_scale"], dtype=float)
    m.poly_ = PolynomialFeatures(int(m.degree), include_bias=False).fit(m._inputs(np.zeros((1, n))))
    m.scaler_ = StandardScaler()
    m.scaler_.mean_ = np.array(d["scaler_mean"], dtype=float)
    m.scaler_.scale_ = np.array(d["scaler_scale"], dtype=float)
    m.scaler_.var_ = np.array(d["scaler_var"], dtype=float)
    m.scaler_.n_features_in_ = len(m.scaler_.mean_)
    m.scaler_.n_samples_seen_ = 0
    m.coef_ = np.array(d["coef"], dtype=float)
    m.intercept_ = np.array(d["intercept"], dtype=float)
    m.alpha_ = np.array(d["alpha"], dtype=float)
    m.function_r2_ = None if d.get("function_r2") is None else np.array(d["function_r2"], dtype=float)
    rmse = d.get("cv_position_rmse")
    m.cv_position_rmse_ = float("nan") if rmse is None else float(rmse)
    # version 1 stored no training range: such a model keeps evaluating its polynomial unclamped
    rng = d.get("q_range")
    m.q_range_ = None if rng is None else np.array(rng, dtype=float)
    return m


# --------------------------------------------------------------------------------------------
# the residual the learned model is fitted on
# --------------------------------------------------------------------------------------------
def base_residual(model: ArmModel, x: np.ndarray, poses: PoseSet, p_meas: np.ndarray) -> np.ndarray:
    """Measured minus modelled point in the robot base frame, through each pose's registration.

    Parameters
    ----------
    model : ArmModel
    x : ndarray, shape (P,)
        Fitted parameters (registration first, see :mod:`manipcal.arm.model`).
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
        Measured points in the tracker frame of each pose's station.

    Returns
    -------
    ndarray, shape (N, 3) [m]
    """
    S = len(model.stations)
    reg = x[: 6 * S].reshape(S, 6)
    base_in_tracker_R = np.array([pin.exp3(w) for w in reg[:, 3:]])[poses.station]
    p_meas_in_base = np.einsum("nji,nj->ni", base_in_tracker_R, p_meas - reg[poses.station, :3])
    p_model, _ = model.evaluate(x, poses, jacobian=False, frame="base")
    return p_meas_in_base - p_model
