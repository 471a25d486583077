"""Diagnosis: what the nominal model gets wrong, which cause explains it, and the gain.

Two decisions are taken apart (docs/architecture.md, "Naming is not modelling"):

* **findings** are the causes these data prove: a block enters the findings when it passes the
  acceptance *rule* below;
* the **model** used for prediction is chosen for the error it will make where it is used,
  beyond the training poses too: a low-dimensional physical effect of plausible size (the
  compliance of a joint that carries gravity) is *kept unproven* when it worsens neither the
  random-block CV error nor the *extrapolation* score; flexible effects (transmission harmonics,
  ripple tables) must pass the rule *and* not worsen the extrapolation score, and never
  extrapolate beyond the range they were fitted on.

Every candidate's status (named, kept unproven, left out) and the reason is in
``Diagnosis.decisions``.

The search reads its data through a seam (:class:`DiagnosisData`): the tracker's points and
orientations (:class:`PointData`, :func:`diagnose`), or any problem of the measurement layer,
markers, plane and socket contacts, mixed (:mod:`manipcal.measurements.diagnosis`), where a "pose" is
a CV group of :mod:`manipcal.core.problem` and the distance scored is each observation's.

The search, on the training poses:

1. **nominal**: registration (per station) + tool, the URDF as it is.
2. **robust weights** (:func:`robust_weights`): the geometry model is fitted by iteratively
   reweighted least squares with Huber weights on each pose's distance error, scaled by the
   noise the residuals show (1.4826 MAD, for a 3-D distance the median over 1.538); poses
   beyond :data:`OUTLIER_K` sigma are flagged as gross outliers, left out of every fit and of
   every score. The weights hold for the whole search.
3. **geometry**: the complete kinematic error model: a zero offset per joint (``joint_offset``)
   and the identifiable error-frame components (``geometry``), the latter chosen by pivoted QR
   *after* the joint offsets and frame by frame from the tip (so a length error of DH link j
   stays on frame j). Fitted as a MAP estimate (priors of :meth:`manipcal.effects.Effect.
   prior_sigma`: machining and mastering tolerances, joint stiffness ranges) whose prior weight
   is chosen by the CV error among :data:`PRIOR_GRID`. Kept when it does not worsen the CV
   error; named when it passes the rule. Per-joint findings for ``joint_offset`` and
   ``geometry`` are the blocks whose drop-one test passes the rule (the cross-validated error
   grows when that joint's block is set to zero and the rest refitted: ``gain_mm``). They are
   ordered by ``largest_mm``: how far the block's largest single parameter moves the measured
   point (RMS over the poses). Under redundancy other blocks absorb part of a large error, so
   the drop-one gain does not rank the dominant cause reliably; on simulated robots (0.2 mm
   random errors + one 1.2 mm link-length error, 21 seeds) ``largest_mm`` named the right frame
   every time, ``size_mm`` (the whole block's displacement) and the gain of the block fitted
   alone 20 of 21. Without the geometry no physical effect is tried: an effect on top of a
   wrong geometry would stand in for it.
4. **physical effects**, one candidate per effect and joint (``compliance@2``,
   ``transmission@5``, ``backlash@3``, ``thermal@4``): the best is accepted if it passes the
   rule (flexible ones: and the extrapolation check), a named compliance's mass part before any
   new cause (:data:`REFINE_FIRST`), then the search repeats on the extended model until no
   candidate passes.
5. **kept unproven**: the compliance of the joint that carries the most gravity, when not yet in
   the model, is added when neither CV error grows by more than :data:`HARM_SE` standard errors
   and its sag, in the direction of the load, lies between :data:`MIN_SAG_RAD` (the stiffest
   arm joints') and :data:`PLAUSIBLE_SIGMAS` prior standard deviations; then the mass
   part of each named compliance, under its prior (:meth:`_Search.keep_unproven`).
6. **ripple tables** (``ripple@j``) are tried last, greedily, by the rule and the
   extrapolation check; those that pass the rule but not the check are *suggested*, not applied.

**Scoring.** Cross-validation refits every free parameter of the model on the training folds
and scores the mean distance error on the held-out poses [mm]. Random-block folds: poses are
cut into blocks of consecutive poses (so drift and approach history do not leak between folds),
blocks dealt to folds at random; below :data:`LOO_BELOW` poses, leave-one-out, so that every
fold trains on nearly all the poses the final fit will see. **Extrapolation score**: the same
CV with folds that are whole regions of the space of the effects' drivers (:func:`region_folds`:
k-means clusters of the joint values, the gravity torques and the temperature), so a model is
scored where it has seen no pose. The refit is the Gauss-Newton step from the model's fit on all
training poses (a linearisation: its error is second order in the parameter change, ~(1e-3
rad)^2 x 1 m = 1 um here, far below tracker noise), which makes the whole search cost one
Jacobian evaluation per round.

**Rule** (documented, used everywhere): a candidate is accepted when (a) its CV error is at least
``min_rel_gain`` (2 %) below the current model's, and (b) the nested-model F-test on all
training residuals (weighted, without the prior), F = ((RSS0 - RSS1)/(p1 - p0)) / (RSS1/(m - p1)),
has p < ``alpha`` (1e-3). (a) guards against overfitting with many parameters, (b) against a
lucky split. The selected model is never one whose CV error is above the nominal model's.

**One number per model.** Each model of the ladder is fitted and scored once, under its own
state (:class:`SearchState`: robust weights, noise and prior weight, re-estimated when the model
is accepted): its CV error, extrapolation score, held-out error and learning curve all come from
that fit. Candidates are screened on the current model's linearisation under its state; the one
taken is fitted in full and the decision is re-checked on the full fit's figures, which are the
ones the report prints (a screen the full fit does not confirm leaves the candidate out).

**Ties** (:data:`TIE_RULE`): a difference below the standard error of the paired CV difference
is a tie; a tie never removes a kept-unproven effect of plausible size, and never adds a flexible
one.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import scipy.linalg
import scipy.stats
from threadpoolctl import threadpool_limits

from ..arm.model import ArmModel, keeping_maps
from ..arm.coverage import gravity_joints, urdf_gravity_torques
from ..effects import Compliance, ErrorFrames, JointOffset, error_frame_names
from ..effects.effect import Effect, PoseSet, effect_class, effect_trait
from ..effects.thermal import MIN_LINK_LENGTH, link_translation
from ..arm.fitting import ORIENTATION_WEIGHT_M, calibrate_model, fit_model, prior_sigma, stacked
from ..core.identify import Prior, compress_rows, identifiability, r_factor
from ..core.progress import bar as progress_bar
from ..core.selection import ARM_RULE, block_folds, f_test  # noqa: F401  (f_test: part of this API)

log = logging.getLogger(__name__)

#: Poses per block when a fold's rows are compressed to their triangle (1000 poses x 6 rows x
#: ~350 columns: 17 MB a block on the IPA UR10 with ripple candidates).
_POSE_BLOCK = 1000
_XYZ = np.arange(3)
#: The acceptance rule (:data:`manipcal.core.selection.ARM_RULE`): minimum relative CV gain (rule (a)
#: above) and significance level of the nested F-test (rule (b) above).
RULE = ARM_RULE
MIN_REL_GAIN = RULE.min_rel_gain
ALPHA = RULE.alpha
#: Physical effects tried per joint, in this order.
PHYSICAL_EFFECTS = ("compliance", "transmission", "backlash", "thermal")
#: Flexible effects: a shape fitted over the data's range; they must not worsen the
#: extrapolation score.
FLEXIBLE_EFFECTS = ("transmission", "ripple")
#: Consecutive poses per block of the random CV folds (held out together: drift and approach history
#: make neighbours alike), and the clusters of the CV standard error (:func:`cv_standard_error`).
CV_BLOCK = 10
#: Below this many training poses the CV is leave-one-out: folds of 10-pose blocks train on 10
#: to 24 of 20-30 poses and reject a geometry the final fit on all of them needs (simulated iiwa,
#: 20 poses, positions only: geometry rejected, 48-58x the noise floor; with leave-one-out
#: 1.9-2.5x, tests/test_diagnosis_real_data.py).
LOO_BELOW = 60
#: Prior weights tried, in units of the residual noise sigma (0: least squares; 1: the MAP of
#: the stated priors when the residual is noise), a factor 2 apart: on simulated iiwas at 30
#: poses a grid a factor 4 apart gave 1.26-1.49x the noise floor (two compliant joints, 5 seeds),
#: this one 1.24-1.47x; it costs a few solves on the CV triangles.
PRIOR_GRID = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
#: Regions (k-means clusters in the drivers' space) of the extrapolation score.
N_REGIONS = 5
#: Huber threshold of the robust weights and outlier flag, in noise sigmas per axis. For a 3-D
#: Gaussian error the distance exceeds 3 sigma with probability 2.9 % (down-weighted slightly)
#: and 5 sigma with probability 1.5e-5 (flagged: about one false flag in 60,000 good poses).
HUBER_K = 3.0
OUTLIER_K = 5.0
#: Median of the chi distribution with 3 degrees of freedom: median distance / sigma per axis.
CHI3_MEDIAN = float(np.sqrt(scipy.stats.chi2.ppf(0.5, 3)))
#: An unproven effect is kept only while its fitted size is within this many prior sigmas.
PLAUSIBLE_SIGMAS = 3.0
#: The smallest sag of a plausible compliance [rad], at the joint's RMS gravity torque over the
#: training poses: arm joints are 1e4..1e6 N m/rad stiff under loads of 10..100 N m, sags of
#: 0.01..10 mrad (the range :attr:`manipcal.effects.Compliance.PRIOR_SAG_RAD` is sized on). A
#: compliance kept unproven must sag in that range and with its load (a positive compliance): a
#: smaller sag, or a joint yielding against its load, is no physical effect of plausible size, and
#: a tie does not keep it (:data:`TIE_RULE`). What such a fit holds is the noise's share of a
#: near-constant offset, and beyond the training range it grows with the torque: on simulated iiwas
#: without compliance trained on the inner 60 % of each joint's range (development seeds 0-4 of
#: benchmarks/stability.py), the three compliance@2 the tie kept were +0.007, +0.007 mrad (37
#: poses) and -0.002 mrad (200 poses), each predicting worse beyond that range than geometry alone
#: (+1.8 %, +5.6 %, +0.2 %); on the IPA UR10 (300 series-C poses, draws 0-9) the kept one sags
#: 0.17-1.1 mrad. The bound is the physical range's, not chosen on these figures. Evidence that
#: the sag exists in-sample (its estimate beyond two standard errors of zero) was not taken as the
#: rule: the UR10's draw 9 holds its real sag at 0.76 standard errors (0.17 mrad under the prior,
#: least squares 0.007 standard errors), and series B needs it there.
MIN_SAG_RAD = 1e-5
#: IRLS rounds after a model is accepted (:func:`diagnose`'s ``settle``): the noise, and the prior
#: weight it scales (``prior_scale`` x noise), re-estimated from the extended model's own fit and
#: the model refitted under them, until they settle. With none (the noise taken once from a fit
#: under the previous model's prior weight) a 20-pose fit whose residual fell from 0.16 mm to the
#: noise was refitted under a prior 16x too strong, the noise read from that fit 4x too high, and
#: the mass parts could not show a gain under it (simulated iiwa of benchmarks/plan_u95.py, seed 0:
#: noise 0.045 mm for 0.010, 1.46x the noise floor; with 2 rounds 0.009 mm and 1.28x).
SETTLE_ROUNDS = 2
#: In the physical ladder, the mass part of a named compliance that passes the rule is taken before
#: any new cause. On 20 planned poses of the simulated iiwa of benchmarks/plan_u95.py (hidden
#: compliance on joints 2 and 4, true masses +-15 %), a backlash@2 the robot does not have passed
#: the rule on the residual the mass parts leave (CV 0.0275 -> 0.0239 mm, p = 4.5e-4; the mass
#: parts 0.0265 and 0.0251 mm) and was named: 1.49x the noise floor; mass part first 1.27x.
REFINE_FIRST = True
#: A kept-unproven effect is left out when its CV error grows by more than this many standard
#: errors of the paired difference (:func:`cv_standard_error`): evidence of harm where the data
#: are, at the conventional two-sided 95 % (1.96), rounded. Below one standard error the
#: difference is a tie (:data:`TIE_RULE`); between one and two it is not evidence that the effect
#: harms. Its extrapolation score, the score of the poses beyond the data it is kept for, may only
#: tie (grow by at most one standard error): on simulated iiwas without compliance, trained on the
#: inner 60 % of each joint's range (37 poses, seeds 0, 3, 4), a compliance@2 whose extrapolation
#: score grew by 1.4-3.4 % was kept at two standard errors and predicted 1.6-5.6 % worse beyond
#: that range; at one, the growth beyond a tie (seed 4) leaves it out, the two ties keep it. Chosen
#: on these principles; the IPA UR10 draw that showed the need for the CV's margin (300 random
#: series-C poses, seed 9: compliance@2's CV +0.17 %, 1.06 standard errors) is a validation set,
#: and is reported as such.
HARM_SE = 2.0
#: Ties, as the report states them. A CV error is a mean over the CV groups (poses, or
#: observations), and two models' errors on the same groups are paired: the standard error of
#: their difference is ``sd(e_1 - e_0) / sqrt(n)`` (:func:`cv_standard_error`). On the IPA UR10
#: (300 random series-C poses) the extrapolation score of compliance@2 moved by 0.45 % between
#: draws, and leaving it out on such a move took series B from 0.43-0.55 mm to 1.16 mm.
TIE_RULE = ("A difference between two models' CV errors (or extrapolation scores) smaller than its standard "
            "error over the CV groups (the paired per-pose errors, over the blocks the folds hold out together) "
            "is a tie. A tie never removes a low-dimensional physical effect of plausible size: a compliance whose "
            f"fitted sag at the joint's RMS gravity torque lies between {MIN_SAG_RAD * 1e3:g} mrad (the stiffest arm "
            f"joints') and {PLAUSIBLE_SIGMAS:g} prior standard deviations, in the direction of the load, is kept "
            f"unproven and stays unless its CV error grows by more than {HARM_SE:g} standard errors (evidence of harm "
            "at 95 %) or its extrapolation score by more than a tie; a smaller sag, or one against the load, is "
            "no effect of plausible size and a tie does not keep it. A tie never adds a flexible effect: "
            "transmission harmonics and ripple tables must gain more than one standard error, on top of the "
            "rule.")


def cv_folds(n: int, k: int = 5, block: int = CV_BLOCK, seed: int = 0) -> np.ndarray:
    """Fold index of each pose: blocks of ``block`` consecutive poses dealt to ``k`` folds
    (:func:`manipcal.core.selection.block_folds`, the fold logic arms and bases share).

    Returns
    -------
    ndarray of int, shape (n,)
    """
    return block_folds(n, k, block, seed)


def default_folds(n: int, k: int = 5, seed: int = 0) -> np.ndarray:
    """The diagnosis's random folds: leave-one-out below :data:`LOO_BELOW` poses, else
    :func:`cv_folds` (``k`` folds of 10-pose blocks). Shape (n,)."""
    if n < LOO_BELOW:
        return np.arange(n)
    return cv_folds(n, k, seed=seed)


def fold_description(n: int, k: int = 5) -> str:
    """How :func:`default_folds` cuts ``n`` poses, for reports."""
    if n < LOO_BELOW:
        return f"leave-one-out ({n} folds: fewer than {LOO_BELOW} poses)"
    return f"grouped {k}-fold (blocks of 10 consecutive poses)"


def region_folds(robot, poses: PoseSet, k: int = N_REGIONS, seed: int = 0,
                 tau: np.ndarray | None = None) -> np.ndarray:
    """Region of each pose for the extrapolation score: k-means clusters of the drivers.

    The drivers are what the effects depend on: every joint's value, the URDF gravity torque of
    the joints that carry gravity, and the temperature when there is one, each standardised
    (constant drivers dropped). A region held out is a part of the configuration space (and of
    the torque and temperature ranges) that the fold's model has not seen.

    Returns
    -------
    ndarray of int, shape (N,)
    """
    from sklearn.cluster import KMeans

    tau = urdf_gravity_torques(robot, poses.q) if tau is None else tau
    cols = [poses.q] + [tau[:, [j - 1 for j in gravity_joints(robot, poses.q, tau)]]]
    if poses.temp_c is not None:
        cols.append(np.asarray(poses.temp_c, dtype=float)[:, None])
    X = np.column_stack(cols)
    sd = X.std(axis=0)
    X = (X[:, sd > 0] - X[:, sd > 0].mean(axis=0)) / sd[sd > 0]
    k = max(2, min(k, poses.n // 4))
    if X.shape[1] == 0 or poses.n < 2 * k:
        return np.arange(poses.n) % k
    return KMeans(n_clusters=k, n_init=4, random_state=seed).fit_predict(X).astype(int)


def robust_weights(d: np.ndarray, n_params: int = 0, n_per_pose: int = 3,
                   dims: np.ndarray | None = None,
                   sigma: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Huber weights of poses from their distance errors, and the gross outliers.

    Parameters
    ----------
    d : ndarray, shape (N,) [m]
        Distance error of each pose under a fitted model.
    n_params : int
        Parameters of that fit: the residuals' scale is corrected by sqrt(m / (m - p)) for the
        degrees of freedom the fit took (m = ``n_per_pose`` N scalar residuals).
    dims : ndarray of int, shape (N,), optional
        Residual rows behind each distance when they are not all 3 (a plane contact's 1, a pose
        of k markers' 3 k): each distance is then replaced by the 3-D distance of the same
        tail probability, ``sigma sqrt(chi2_3^-1(chi2_k(d^2 / sigma^2)))``, sigma the median
        of ``d / chi_k median`` (under Gaussian noise every ratio has median 1, so their mixture
        too); ``n_per_pose`` is then ignored (m = sum of ``dims``).

    sigma : float, optional
        The noise per axis [m] to weigh at, instead of the one these distances show (a fit's
        weights extended to poses it did not see: their distances are prediction errors, not
        noise); ``n_params``, ``n_per_pose`` and ``dims`` are then not used.

    Returns
    -------
    row_weight : ndarray, shape (N,)
        Multiplier of each pose's residual rows: sqrt of the Huber weight min(1, c / d),
        c = :data:`HUBER_K` sigma; 0 for an outlier.
    outlier : ndarray of bool, shape (N,)
        Distance beyond :data:`OUTLIER_K` sigma.
    sigma : float [m]
        Noise per axis: median distance / :data:`CHI3_MEDIAN` (the MAD estimate for a 3-D error).
    """
    d = np.asarray(d, dtype=float)
    if sigma is not None:   # at a noise already estimated (a fit's state), on other distances
        return _huber(d, float(sigma)) + (float(sigma),)
    if dims is not None and len(d):
        dims = np.asarray(dims, dtype=int)
        s0 = float(np.median(d / np.sqrt(scipy.stats.chi2.ppf(0.5, dims))))
        if s0 > 0:
            d = s0 * np.sqrt(scipy.stats.chi2.isf(scipy.stats.chi2.sf((d / s0) ** 2, dims), 3))
        m = int(dims.sum())
    else:
        m = n_per_pose * len(d)
    dof = np.sqrt(m / max(m - n_params, 1)) if n_params < m else 1.0
    sigma = float(np.median(d) / CHI3_MEDIAN * dof) if len(d) else 0.0
    return _huber(d, sigma) + (sigma,)


def _huber(d: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Row weights and outlier flags of distances ``d`` at the noise ``sigma`` (:func:`robust_weights`)."""
    if sigma <= 0:
        return np.ones(len(d)), np.zeros(len(d), dtype=bool)
    outlier = d > OUTLIER_K * sigma
    w = np.sqrt(np.minimum(1.0, HUBER_K * sigma / np.maximum(d, 1e-300)))
    w[outlier] = 0.0
    return w, outlier


class Linearised:
    """Linearised problem at a fitted point: residual r0 (N, K) and Jacobian J (N, K, P).

    K = 3 (positions) or 6 (positions, then weighted orientations). Folds are refitted on all
    rows, weighted by the robust ``row_weight`` and stacked with the prior rows of the refitted
    columns, ``scale * (x + dx) / sigma``; the score is the position distance over the poses of
    ``score`` (not the flagged outliers).

    Each fold's least squares runs on compressed rows: one QR of the fold's weighted training
    rows with the residual appended, ``[J r] = Q R``, keeps the triangle (at most P + 1 rows), and
    a column subset's fit is the same problem on ``R``'s rows (Q is orthogonal: same solution,
    same conditioning, no normal equations), ``|J_c x + r|^2 = |R[:, c] x + R[:, P]|^2``. The
    ladder tries dozens of subsets of one wide Jacobian; on the IPA UR10's B + C + D (3680 training
    poses with orientations) the ripple tables took 38 s with a lstsq per subset and fold.

    Data of other kinds (:class:`manipcal.measurements.diagnosis.MeasureData`) pad a pose's rows to K
    with zero rows (zero residual and Jacobian: no sum, fit or score changes) and give

    * ``obs`` (N, K) int: the observation of each row (-1: padding); a pose's score is then the
      distance of each of its observations (a marker, a contact), averaged over observations;
    * ``extra`` ``(A (k, P), b (k,))``: rows ``A dx + b`` of every fit, unweighted, in no fold
      and no score: a known distance between sockets, and the gauge rows that hold a direction
      no data see (the overall scale of contacts; :meth:`manipcal.measurements.problem.Problem.gauge`).
    """

    def __init__(self, r0: np.ndarray, J: np.ndarray, folds: np.ndarray, *, regions: np.ndarray | None = None,
                 x: np.ndarray | None = None, sigma: np.ndarray | None = None, scale: float = 0.0,
                 row_weight: np.ndarray | None = None, score: np.ndarray | None = None,
                 obs: np.ndarray | None = None, extra: tuple | None = None, prior: Prior | None = None,
                 _cache: dict | None = None, _shift: np.ndarray | None = None):
        N, _, P = J.shape
        # a prior with a mean or a full covariance (a fleet's): its rows replace the diagonal ones
        self.prior = prior if prior is not None and (prior.mean is not None or prior.root is not None) else None
        if self.prior is not None:
            sigma = prior.sigma
        self.obs, self.extra = obs, extra
        self.r0, self.J, self.P = r0, J, P
        self.fold_sets = {"random": np.asarray(folds), "region": regions}
        self.x = np.zeros(P) if x is None else np.asarray(x, dtype=float)
        self.sigma = np.full(P, np.inf) if sigma is None else np.asarray(sigma, dtype=float)
        self.scale = float(scale)
        self.w = np.ones(N) if row_weight is None else np.asarray(row_weight, dtype=float)
        self.score = (self.w > 0) if score is None else np.asarray(score, dtype=bool)
        self._cache = {} if _cache is None else _cache   # triangles of [J r0], shared by `without`
        self._shift = np.zeros(P) if _shift is None else _shift

    @property
    def folds(self) -> np.ndarray:
        return self.fold_sets["random"]

    def _own_triangles(self, kind: str) -> dict:
        """Per fold of ``kind``, the triangle of its own weighted rows of [J r0], built a block
        of poses at a time (every pose is compressed once per fold set, nothing of J's size is
        copied)."""
        key = ("own", kind)
        if key not in self._cache:
            base = self.r0 + self.J @ self._shift if self._shift.any() else self.r0   # the undisturbed residual
            folds = self.fold_sets[kind]
            tris = {}
            for f in np.unique(folds):
                idx = np.flatnonzero(folds == f)
                R = None
                for a in range(0, len(idx), _POSE_BLOCK):
                    ii = idx[a: a + _POSE_BLOCK]
                    w = self.w[ii][:, None, None]
                    # [J w, r0 w] of these poses written into one array (the same values as the
                    # products and their concatenation)
                    A = np.empty((len(ii), self.J.shape[1], self.P + 1))
                    np.multiply(self.J[ii], w, out=A[:, :, :self.P])
                    np.multiply(base[ii], w[:, :, 0], out=A[:, :, self.P])
                    R = compress_rows(A.reshape(-1, self.P + 1), R)
                tris[f] = R
            self._cache[key] = tris
        return self._cache[key]

    def _triangle(self, key) -> np.ndarray:
        """The triangle of the training rows of fold ``key = (kind, f)`` (``("all", 0)``: every
        row), from the folds' own triangles: the QR of the others' stacked."""
        if key not in self._cache:
            kind, f = key
            own = self._own_triangles("random" if kind == "all" else kind)
            parts = [R for g, R in own.items() if kind == "all" or g != f]
            self._cache[key] = r_factor(np.concatenate(parts))
        R = self._cache[key]
        if self._shift.any():   # residual r0 = base - J shift: in the triangle's column space exactly
            R = R.copy()
            R[:, self.P] -= R[:, : self.P] @ self._shift
        return R

    @property
    def triangle(self) -> np.ndarray:
        """The triangle of all weighted rows of [J r0], shape (<= P + 1, P + 1): column norms,
        identifiability and least squares on it are those of all rows."""
        return self._triangle(("all", 0))

    def _solve(self, R: np.ndarray, cols: np.ndarray, scale: float | None = None) -> np.ndarray:
        # all of R's rows: the last one (when there is one) is zero but for the residual's
        # column, so the same least squares holds with fewer rows than columns too
        A, b = R[:, cols], -R[:, self.P]
        scale = self.scale if scale is None else scale
        if scale > 0 and self.prior is not None:   # scale * (G (x + dx) - h), dx on cols
            G, h = self.prior.system()
            Ap = scale * G[:, cols]
            keep = np.any(Ap != 0.0, axis=1)
            A = np.vstack([A, Ap[keep]])
            b = np.concatenate([b, -scale * (G[keep] @ self.x - h[keep])])
        elif scale > 0:
            s = self.sigma[cols]
            on = np.isfinite(s)
            if on.any():
                d = scale / s[on]
                Ap = np.zeros((int(on.sum()), len(cols)))
                Ap[np.arange(len(d)), np.flatnonzero(on)] = d
                A = np.vstack([A, Ap])
                b = np.concatenate([b, -d * self.x[cols][on]])
        if self.extra is not None:   # rows of every fit (their residual moves with the shift too)
            Ae, be = self.extra
            A = np.vstack([A, Ae[:, cols]])
            b = np.concatenate([b, Ae @ self._shift - be])
        # pivoted QR (LAPACK gelsy): a fold may not determine every column (a ripple knot whose
        # poses are all held out), and it is 5-10x faster than the SVD on these 400-column problems
        return scipy.linalg.lstsq(A, b, lapack_driver="gelsy", check_finite=False)[0]

    def cv(self, cols: np.ndarray, kind: str = "random", scale: float | None = None) -> float:
        """Mean held-out distance error [m] refitting ``cols`` in each fold of ``kind``
        (``"random"`` blocks, or ``"region"``: the extrapolation score)."""
        return _mean(self.cv_errors(cols, kind, scale))

    def cv_errors(self, cols: np.ndarray, kind: str = "random", scale: float | None = None) -> np.ndarray:
        """Held-out distance error [m] of each CV group behind :meth:`cv`: per pose, shape (N,),
        or per observation with ``obs``, shape (n_obs,); NaN where not scored (an outlier)."""
        cols = np.asarray(cols, dtype=int)
        folds = self.fold_sets[kind]
        if self.obs is not None:
            return self._cv_observations(cols, kind, scale)
        errs = np.full(len(self.r0), np.nan)
        for f in np.unique(folds):
            te = np.flatnonzero(folds == f)
            dx = self._solve(self._triangle((kind, f)), cols, scale)
            # only the held-out poses' position rows of the refitted columns are gathered (the poses'
            # rows, then the columns: the same array as one np.ix_ gather, 2x faster)
            res = self.r0[te, :3] + np.take(self.J[te, :3], cols, axis=2) @ dx
            errs[te] = np.linalg.norm(res, axis=1)
        errs[~self.score] = np.nan
        return errs

    def _cv_observations(self, cols, kind, scale) -> np.ndarray:
        """:meth:`cv_errors` per observation (``obs``): the distance of each held-out
        observation of the scored poses (NaN: not scored)."""
        folds = self.fold_sets[kind]
        n_obs = int(self.obs.max()) + 1
        sq = np.zeros(n_obs)
        K = self.J.shape[1]
        for f in np.unique(folds):
            te = np.flatnonzero(folds == f)
            dx = self._solve(self._triangle((kind, f)), cols, scale)
            res = self.r0[te] + self.J[np.ix_(te, np.arange(K), cols)] @ dx
            o = self.obs[te]
            on = o >= 0
            sq += np.bincount(o[on], weights=res[on] ** 2, minlength=n_obs)
        out = np.full(n_obs, np.nan)
        scored = np.unique(self.obs[self.score][self.obs[self.score] >= 0])
        out[scored] = np.sqrt(sq[scored])
        return out

    def displacement_rms(self, idx: np.ndarray, dx: np.ndarray) -> float:
        """RMS over the scored observations of how far the parameter change ``dx`` of columns
        ``idx`` moves the measured point [m]: a pose's position rows (not its weighted
        orientation rows) for tracker data, each observation's rows (a marker, a contact) with
        ``obs``, so a pose of k markers counts k points, not one point k times as long."""
        d = self.J[:, :, np.asarray(idx, dtype=int)] @ np.asarray(dx, dtype=float)   # (N, K)
        if self.obs is None:
            return float(np.sqrt(np.mean(np.sum(d[self.score, :3] ** 2, axis=1))))
        o, keep = self.obs[self.score], self.obs[self.score] >= 0
        sq = np.bincount(o[keep], weights=d[self.score][keep] ** 2)
        return float(np.sqrt(np.mean(sq[np.unique(o[keep])])))

    def prior_rows(self, cols: np.ndarray) -> np.ndarray | None:
        """An informative prior's rows (a fleet's, :attr:`Prior.root`) on ``cols`` at this
        problem's weight, for identifiability (:func:`_free_on_triangle`); None without one."""
        if self.prior is None or not self.prior.informative or self.scale <= 0:
            return None
        return self.scale * np.asarray(self.prior.root)[:, np.asarray(cols, dtype=int)]

    def fit(self, cols: np.ndarray, scale: float | None = None) -> np.ndarray:
        """The linearised MAP step on all training rows for ``cols``, shape (len(cols),)."""
        return self._solve(self.triangle, np.asarray(cols, dtype=int), scale)

    def rss(self, cols: np.ndarray) -> float:
        """Weighted residual sum of squares of the least-squares fit of ``cols`` (no prior; an
        informative prior's rows are observations of their own, :meth:`prior_rows`: its
        residual rows are counted, the F-test of the MAP fits)."""
        R = self.triangle
        cols = np.asarray(cols, dtype=int)
        Ap = self.prior_rows(cols)
        if Ap is not None:
            G = self.scale * np.asarray(self.prior.root)
            c = G @ (self.x - (0.0 if self.prior.mean is None else self.prior.mean))
            A, b = np.vstack([R[:, cols], Ap]), -np.concatenate([R[:, self.P], c])
            e = A @ scipy.linalg.lstsq(A, b, lapack_driver="gelsy", check_finite=False)[0] - b
            return float(e @ e)
        e = R[:, cols] @ self._solve(R, cols, 0.0) + R[:, self.P]
        return float(e @ e)

    def without(self, idx: np.ndarray, x_idx: np.ndarray) -> "Linearised":
        """The problem with parameters ``idx`` set back to zero (from their values ``x_idx``)."""
        shift = self._shift.copy()
        shift[idx] += x_idx
        x = self.x.copy()
        x[idx] = 0.0
        return Linearised(self.r0 - self.J[:, :, idx] @ x_idx, self.J, self.folds, regions=self.fold_sets["region"],
                       x=x, sigma=self.sigma, scale=self.scale, row_weight=self.w, score=self.score,
                       obs=self.obs, extra=self.extra, prior=self.prior, _cache=self._cache, _shift=shift)


def passes_rule(cv_new: float, cv_old: float, pval: float) -> bool:
    """The acceptance rule of the module docstring: the CV error at least ``MIN_REL_GAIN``
    below the smaller model's and the nested F-test's p below ``ALPHA``
    (:data:`RULE`, the rule arms and bases share: :mod:`manipcal.core.selection`)."""
    return RULE.passes(cv_new, cv_old, pval)


@dataclass(frozen=True)
class SearchState:
    """What a model of the ladder is fitted and scored under: the same for its fit, its CV, its
    extrapolation score, its held-out figure and its learning curve.

    Attributes
    ----------
    row_weight : ndarray, shape (N,), or None
        Robust weight of each pose's rows (None: 1; 0: a gross outlier).
    score : ndarray of bool, shape (N,), or None
        Poses scored (None: all).
    sigma_m : float
        Noise per axis the model's robust fit shows [m].
    prior_scale : float
        Prior weight in units of ``sigma_m`` (:data:`PRIOR_GRID`; 0: least squares).
    """

    row_weight: np.ndarray | None = None
    score: np.ndarray | None = None
    sigma_m: float = 0.0
    prior_scale: float = 0.0

    @property
    def scale(self) -> float:
        """The MAP prior's absolute weight, ``prior_scale * sigma_m`` [m]."""
        return self.prior_scale * self.sigma_m


def cv_standard_error(e_new: np.ndarray, e_old: np.ndarray, block: int = CV_BLOCK) -> float:
    """Standard error [m] of the difference of two CV errors, from the paired per-group errors.

    ``e_new`` and ``e_old`` are the held-out errors of the same CV groups (poses, or
    observations, in the data's order) under two models (NaN: a group one of them does not
    score). The CV error is their mean; the standard error of the difference of the means is
    cluster-robust over blocks of ``block`` consecutive groups, the blocks the random folds hold
    out together (drift and approach history make neighbours' errors alike: a per-pose standard
    error would count a block of ten as ten independent draws), and per group below
    :data:`LOO_BELOW` groups (leave-one-out folds). A CV difference below it is a tie
    (:data:`TIE_RULE`).

    Returns
    -------
    float
        ``sqrt(G / (G - 1) * sum_g (S_g - n_g dbar)^2) / n``: ``S_g`` the sum of the differences
        in block g, ``n_g`` their count, ``dbar`` their mean over all ``n`` groups; 0 with fewer
        than two blocks.
    """
    d = np.asarray(e_new, dtype=float) - np.asarray(e_old, dtype=float)
    ok = np.isfinite(d)
    n = int(ok.sum())
    if n < 2:
        return 0.0
    cluster = (np.arange(d.size) // block if d.size >= LOO_BELOW else np.arange(d.size))[ok]
    S = np.bincount(cluster, weights=d[ok])
    cnt = np.bincount(cluster)
    S, cnt = S[cnt > 0], cnt[cnt > 0]
    G = len(S)
    if G < 2:
        return 0.0
    dbar = S.sum() / n
    return float(np.sqrt(G / (G - 1) * np.sum((S - cnt * dbar) ** 2)) / n)


@dataclass
class Step:
    """One model of the ladder, fitted and scored once, under its own :class:`SearchState`.

    ``cv_m`` is the random-block CV error [m], ``cv_region_m`` the extrapolation score [m];
    ``cv_errors`` / ``cv_region_errors`` the held-out error of each CV group behind them (NaN:
    not scored), so two models' difference has a standard error (:func:`cv_standard_error`).
    """

    name: str
    model: ArmModel
    x: np.ndarray
    free: np.ndarray
    cv_m: float
    cv_region_m: float = float("nan")
    state: SearchState = field(default_factory=SearchState)
    cv_errors: np.ndarray | None = None
    cv_region_errors: np.ndarray | None = None


@dataclass
class Diagnosis:
    """Result of :func:`diagnose`.

    Attributes
    ----------
    steps : list of Step
        Models of the ladder, nominal first; the last is the selected one.
    findings : list of dict
        ``{"effect", "joint", "value", "unit", "gain_mm", "evidence"}``: the causes the data prove.
    rejected : list of dict
        ``{"candidate", "effect", "joint", "reason", ...}``: why each candidate was not taken.
    suggestions : list of dict
        Ripple tables that pass the rule on top of the selected model but fail the
        extrapolation check, not applied: ``{"candidate", "effect", "joint", "cv_before_mm",
        "cv_mm", "rel_gain", "p_value", "n_params", "text"}``.
    decisions : list of dict
        ``{"effect", "status", "why", ...}`` for every effect considered, ``status`` one of
        ``"named"``, ``"kept unproven"``, ``"left out"``, with the figures the decision rests on
        [mm]: ``cv_before_mm``, ``cv_after_mm``, ``extrapolation_before_mm``,
        ``extrapolation_after_mm``, ``f_test_p``, ``cv_se_mm`` (standard error of the CV
        difference), ``tie``, ``model_before``, ``model_after`` (the models table's names) and
        ``figures``: ``"full fit"`` (both models as the models table scores them), ``"screen"``
        (the candidate linearised at the model before's fit, never fitted alone) or ``"none"``.
    outliers : ndarray of int
        Indices (into the training poses) of the poses flagged as gross outliers (the robust
        weights of the last round).
    sigma_m : float
        Noise per axis the selected model's robust fit shows [m] (its :class:`SearchState`).
    prior_scale : float
        The selected model's prior weight, in units of ``sigma_m`` (:data:`PRIOR_GRID`).
    folds : str
        How the random folds were cut.
    prior_of : callable or None
        ``model -> Prior`` (unscaled): the prior the search fitted a model under when it is not
        the effects' own (a fleet's, :mod:`manipcal.fleet.calibrate`), for the refits after the
        search (the learning curve); None: the effects' own (:func:`prior_sigma`).
    """

    steps: list = field(default_factory=list)
    findings: list = field(default_factory=list)
    rejected: list = field(default_factory=list)
    suggestions: list = field(default_factory=list)
    decisions: list = field(default_factory=list)
    outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    sigma_m: float = 0.0
    prior_scale: float = 0.0
    folds: str = ""
    prior_of: Callable | None = None

    @property
    def selected(self) -> Step:
        return self.steps[-1]


def geometry_effects(model: ArmModel, poses: PoseSet, x: np.ndarray, error_model: str = "full",
                     rot_meas: np.ndarray | None = None, jacobian: Callable | None = None) -> list[Effect]:
    """Joint offsets + the identifiable error-frame components on these poses.

    Parameters
    ----------
    model : ArmModel
        The nominal model (registration + tool) fitted at ``x``; any model of the data seam
        (:class:`DiagnosisData`) whose set-up is ``x`` and whose effects are appended after it.
    error_model : {"full", "rotxyz"}
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured probe orientations: identifiability then counts them too.
    jacobian : callable, optional
        ``jacobian(model, x) -> J (N, K, P)`` of the data (instead of the tracker points at
        ``poses``).

    Returns
    -------
    list of Effect
        ``JointOffset`` for every joint whose offset is identifiable, then one ``ErrorFrames``.
    """
    n = model.robot.n_joints
    offsets = [JointOffset(j) for j in range(1, n + 1)]
    frames = ErrorFrames(tuple(error_frame_names(n, error_model)))
    trial = model.with_effects(list(model.effects) + offsets + [frames])
    xt = np.concatenate([x, np.zeros(len(trial.space()) - len(x))])
    if jacobian is not None:   # another data seam's rows (DiagnosisData.linear)
        J = jacobian(trial, xt)
    elif rot_meas is None:
        _, J = trial.evaluate(xt, poses)
    else:  # orientations make more components identifiable (the last frame's rotations)
        _, J = stacked(trial, xt, poses, np.zeros((poses.n, 3)), rot_meas=rot_meas)
    P0 = len(x)
    groups = [np.arange(P0), np.arange(P0, P0 + n)]
    start = P0 + n
    # Frame by frame from the tip: of two equivalent components ("Reduced Error Model for
    # Learning-based Calibration of Serial Manipulators", eq. 10: a translation along joint i's axis
    # before or after the joint) the later frame's is kept, so that a length error of DH link j
    # (d_j) stays on frame j. (Eq. 15 of the reduced-error-model paper keeps the earlier one, e13
    # for e22.)
    for j in range(n, 0, -1):
        idx = [start + k for k, (jj, _) in enumerate(frames.components) if jj == j]
        groups.append(np.array(idx, dtype=int))
    ident = identifiability(J.reshape(-1, J.shape[2]), trial.space(), groups=groups)
    kept = set(ident.kept.tolist())
    kept_offsets = [o for k, o in enumerate(offsets) if P0 + k in kept]
    kept_frames = tuple(c for k, c in enumerate(frames.components) if start + k in kept)
    return kept_offsets + [ErrorFrames(kept_frames)]


def physical_candidates(robot, poses: PoseSet, present: set[str],
                        cur: Step | None = None) -> tuple[list[Effect], list[dict]]:
    """Candidate physical effects per joint, and those not applicable with the reason.

    ``cur``, the current model, sizes the prior of a mass part on its fitted compliance."""
    cands, skipped = [], []
    for j in range(1, robot.n_joints + 1):
        for name in PHYSICAL_EFFECTS:
            cls = effect_class(name)
            if cls.on_link and np.linalg.norm(link_translation(robot, j)[1]) < MIN_LINK_LENGTH:
                continue  # grows a link of no length (thermal): no candidate
            e = cls(j)
            if e.angular and robot.joint_types()[j - 1] == "prismatic":
                continue  # periodic in a joint angle (transmission): no candidate on a prismatic joint
            if e.label in present:
                # in the model already: its refinement is next (a stiffness's mass-distribution part)
                e = _refinement(cur, e)
                if e is None or e.label in present:
                    continue
            why = e.applicable(poses)
            if why:
                skipped.append({"candidate": e.label, "effect": e.name, "joint": j, "reason": f"not applicable: {why}"})
                continue
            cands.append(e.prepare(robot, poses))
    return cands, skipped


def _refinement(cur: Step | None, e) -> Effect | None:
    """What the search tries on top of effect ``e`` once it is in the model (a compliance's mass
    part, its prior sized on the compliance fitted in ``cur``), None where ``e`` declares none (a
    platform's effects are no arm effects: they have none)."""
    if not isinstance(e, Effect):
        return None
    fitted = None
    if cur is not None:
        fitted = next((cur.x[sl] for f, sl in zip(cur.model.effects, cur.model.effect_slices())
                       if f.label == e.label), None)
    return e.refinement(fitted)


def _candidates_on_top(cur: Step, cands: list, linearise) -> tuple:
    """Every candidate appended to the current model, linearised once at its fit.

    Returns
    -------
    lin : Linearised
        Of the current model with all candidates' columns after its own.
    blocks : list of (Effect, ndarray of int or None, ndarray of bool)
        Per candidate: its identifiable columns of ``lin`` on top of the current model (None
        when it has none) and the free mask of the model extended by it alone.
    """
    big = cur.model.with_effects(list(cur.model.effects) + cands)
    lin = linearise(big, np.concatenate([cur.x, np.zeros(len(big.space()) - len(cur.x))]))
    P_cur = len(cur.x)
    blocks, start = [], P_cur
    for c in cands:
        cols_c = np.arange(start, start + len(c.space()))
        start += len(cols_c)
        trial = cur.model.with_effects(list(cur.model.effects) + [c])
        idx = np.concatenate([np.arange(P_cur), cols_c])
        free_t = _free_on_triangle(trial, lin.triangle[:, idx], lin.prior_rows(idx))
        new = cols_c[free_t[P_cur:]]
        blocks.append((c, new if new.size else None, free_t))
    return lin, blocks


def _free_on_triangle(model: ArmModel, R: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """Identifiable columns of ``model`` from a triangle of its (weighted) Jacobian's rows
    (:attr:`Linearised.triangle`: the same Gram matrix, so the same pivoted QR), as a mask;
    ``extra`` rows (an informative prior's, :meth:`Linearised.prior_rows`) stacked under them."""
    if extra is not None:
        R = np.vstack([R, extra])
    ident = identifiability(R, model.space(), groups=model.groups())
    free = np.zeros(R.shape[1], dtype=bool)
    free[ident.kept] = True
    return free


def free_columns(model: ArmModel, J: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """Identifiable columns of ``model`` on the Jacobian J (N, K, P), as a mask; ``extra`` rows
    (k, P) (:meth:`DiagnosisData.identifiability_rows`) stacked under them."""
    J = J.reshape(-1, J.shape[2])
    if extra is not None:
        J = np.vstack([J, extra])
    ident = identifiability(J, model.space(), groups=model.groups())
    free = np.zeros(J.shape[1], dtype=bool)
    free[ident.kept] = True
    return free


class DiagnosisData:
    """The data seam of the diagnosis: what the search needs of a data set, whatever it measures.

    The search works on N *poses* (the CV groups of a problem of :mod:`manipcal.core.problem`: rows
    held out together) with up to K residual rows each, on a *model* that has the
    :class:`~manipcal.arm.model.ArmModel` interface the search uses (``space``, ``groups``,
    ``effects``, ``effect_slices``, ``with_effects``, ``head_size``): parameters are the set-up
    first (registration, tool and, for other kinds, their nuisance parameters), then the
    effects in order, so an effect appended to the model appends its columns.

    This class is the tracker's (:class:`PointData`'s) documentation of the interface;
    :class:`manipcal.measurements.diagnosis.MeasureData` is the measurement layer's.

    Attributes
    ----------
    robot : Robot
    poses : PoseSet
        The N poses (the effects' drivers: joint values, temperatures).
    per_pose : int
        Rows per pose when all poses have as many (robust weights' degrees of freedom).
    dims : ndarray of int, shape (N,), or None
        Scored rows per pose when they differ (:func:`robust_weights`).
    """

    robot = None
    poses: PoseSet
    per_pose: int = 3
    dims = None
    #: Physical effects are tried only on top of the geometry (an arm's: an effect on a wrong
    #: geometry would stand in for it); False: on top of the set-up when the geometry is left out.
    geometry_required: bool = True

    def nominal(self):
        """The nominal model fitted: ``(model, x0 (P,), free0 (P,) bool)``."""
        raise NotImplementedError

    def geometry(self, nominal, x0, error_model: str):
        """The geometry effects on top of the nominal (:func:`geometry_effects` on these rows)."""
        return geometry_effects(nominal, self.poses, x0, error_model, jacobian=lambda m, x: self.linear(m, x)[1])

    def linear(self, model, x):
        """``(r (N, K), J (N, K, P), obs, extra)`` at ``x`` (:class:`Linearised`'s arguments)."""
        raise NotImplementedError

    def fit(self, model, x0, free, row_weight, prior):
        """Levenberg-Marquardt on ``free``, rows of pose i weighed by ``row_weight[i]`` (None:
        1), MAP under ``prior``; returns x (P,)."""
        raise NotImplementedError

    def distances(self, model, x) -> np.ndarray:
        """Error of each pose at ``x`` (N,) [m]: the norm of its scored rows."""
        raise NotImplementedError

    def n_rows(self, w) -> int:
        """Scalar residuals of the poses of non-zero weight (the F-test's m)."""
        w = np.ones(self.poses.n) if w is None else w
        return self.per_pose * int(np.count_nonzero(w))

    def setup_stages(self, nominal) -> list:
        """Set-up blocks climbed before the geometry, stage by stage, by the same rule (a list of
        lists of effects; none for an arm: its set-up is the nominal's registration and tool). A
        mobile manipulator's are the mount, then the odometry (:mod:`manipcal.mobile_arm.diagnosis`)."""
        return []

    def extra_candidates(self, cur, present: set) -> list:
        """Physical candidates beyond the arm's per-joint ones (a platform's tilt), prepared."""
        return []

    def cv_folds(self, k: int, seed: int):
        """Fold of each pose, shape (N,) int, or None for the default (:func:`default_folds`)."""
        return None

    #: Prior weights the CV chooses among (:data:`PRIOR_GRID`); an informative prior of its own
    #: (a fleet's) is weighed at the noise, ``(1.0,)``.
    prior_grid = PRIOR_GRID
    #: Noise per axis [m] the prior is weighed at before the data's own is read (0: none).
    noise_m = 0.0

    def n_params(self, model, x, free, scale: float) -> float:
        """Parameters the fit at prior weight ``scale`` [m] determines, for the noise's degrees of
        freedom: every free one (an informative prior's seam counts the effective ones)."""
        return int(np.count_nonzero(free))

    def prior(self, model) -> Prior:
        """The MAP prior of ``model``'s parameters, unscaled (``scale`` 0; the search sets it):
        the effects' own (:func:`prior_sigma`), or a fleet's (:mod:`manipcal.fleet`)."""
        return Prior(prior_sigma(model), 0.0)

    def identifiability_rows(self, model) -> np.ndarray | None:
        """Rows (k, P) stacked under the data's for identifiability: an informative prior's, at
        the noise's weight (a parameter it holds is determined whatever the poses); None."""
        return None


class PointData(DiagnosisData):
    """Tracker points (and optionally probe orientations) of an arm behind the diagnosis's seam:
    the point measurement's adapter (the poses and points of :class:`manipcal.io.tracker.TrackerData`,
    fitted as :class:`manipcal.arm.fitting.TrackerProblem`).

    Parameters as :func:`diagnose`.
    """

    def __init__(self, robot, poses: PoseSet, p_meas: np.ndarray, stations, rot_meas=None,
                 rot_weight: float = ORIENTATION_WEIGHT_M):
        self.robot, self.poses, self.p_meas, self.stations = robot, poses, p_meas, tuple(stations)
        self.rot_meas = rot_meas
        self.meas = {"rot_meas": rot_meas, "rot_weight": rot_weight}
        self.per_pose = 3 if rot_meas is None else 6

    def nominal(self):
        nominal = ArmModel(self.robot, self.stations, (), orientation=self.rot_meas is not None)
        x0, _, _ = calibrate_model(nominal, self.poses, self.p_meas, **self.meas)
        return nominal, x0, np.ones(len(x0), dtype=bool)

    def geometry(self, nominal, x0, error_model):
        """The geometry effects on top of the nominal (:func:`geometry_effects`)."""
        return geometry_effects(nominal, self.poses, x0, error_model, self.rot_meas)

    def linear(self, model, x):
        r, J = stacked(model, x, self.poses, self.p_meas, **self.meas)
        return r, J, None, None

    def fit(self, model, x0, free, row_weight, prior):
        return fit_model(model, self.poses, self.p_meas, x0, free, **self.meas, row_weight=row_weight,
                         prior=prior)[0]

    def distances(self, model, x):
        p, _ = model.evaluate(x, self.poses, jacobian=False)
        return np.linalg.norm(p - self.p_meas, axis=1)


def diagnose(robot, poses: PoseSet, p_meas: np.ndarray, stations: tuple[str, ...], *,
             folds: int = 5, seed: int = 0, error_model: str = "full",
             effects: tuple[str, ...] = PHYSICAL_EFFECTS, max_rounds: int = 6,
             rot_meas: np.ndarray | None = None,
             rot_weight: float = ORIENTATION_WEIGHT_M, ripple: bool = True, robust: bool = True,
             priors: bool = True) -> Diagnosis:
    """Run the search of the module docstring on training poses.

    Parameters
    ----------
    robot : Robot
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
        Measured points, tracker frame of each pose's station.
    stations : tuple of str
    folds : int
        K of the grouped K-fold CV (from :data:`LOO_BELOW` poses on; leave-one-out below).
    seed : int
        Seeds the fold assignment and the regions.
    error_model : {"full", "rotxyz"}
    effects : tuple of str
        Physical effect types to try.
    max_rounds : int
        At most this many physical effects are named.
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured probe orientations: every fit then also matches them (weighted by
        ``rot_weight`` [m/rad], :data:`manipcal.arm.fitting.ORIENTATION_WEIGHT_M`); scores stay position
        distances.
    ripple : bool
        Try the joint-angle ripple tables last (step 6).
    robust : bool
        Robust weights and outlier flags (step 2); False: plain least squares.
    priors : bool
        MAP with the effects' priors, weight chosen by CV; False: plain least squares.

    Returns
    -------
    Diagnosis
    """
    # The linear algebra here is many small problems (<= 3 N x ~200): BLAS threads only add
    # overhead (measured 40x slower lstsq with 2 threads on a loaded 2-core machine).
    return diagnose_data(PointData(robot, poses, p_meas, stations, rot_meas, rot_weight), folds=folds, seed=seed,
                         error_model=error_model, effects=effects, max_rounds=max_rounds,
                         ripple=ripple, robust=robust, priors=priors)


def diagnose_data(data: DiagnosisData, *, folds: int = 5, seed: int = 0, error_model: str = "full",
                  effects: tuple[str, ...] = PHYSICAL_EFFECTS, max_rounds: int = 6,
                  ripple: bool = True, robust: bool = True, priors: bool = True) -> Diagnosis:
    """The search of the module docstring on any data set behind the seam (:class:`DiagnosisData`):
    the tracker's (:func:`diagnose`) or the measurement layer's
    (:func:`manipcal.measurements.diagnosis.diagnose_problem`). Parameters as :func:`diagnose`."""
    # The linear algebra here is many small problems (<= 3 N x ~200): BLAS threads only add
    # overhead (measured 40x slower lstsq with 2 threads on a loaded 2-core machine).
    # keeping_maps: the models' maps on the training poses, built once per run of fits of one model
    with threadpool_limits(limits=1, user_api="blas"), keeping_maps():
        search = _Search(data, folds, seed, robust, priors)
        # a bar counting the fits (how many the search needs is not known ahead), on a terminal only
        with progress_bar(None, "diagnosis: fitting the models", unit="fit") as search.bar:
            return search.run(error_model, effects, max_rounds, ripple)


def _figures(before: Step | None, cv_after: float, cvr_after: float, pval: float | None,
             e_after: np.ndarray | None, model_after: str | None, figures: str) -> dict:
    """The numbers of a decision (:attr:`Diagnosis.decisions`), in mm: the model before's CV error
    and extrapolation score as its step gives them, the other model's (``figures``: ``"full
    fit"``, a model fitted and scored as the models table's rows are, or ``"screen"``, the
    candidate linearised at the model before's fit under its state), the F-test's p, the paired
    standard error of the CV difference and whether the difference is a tie (:data:`TIE_RULE`)."""
    out = {"model_before": None if before is None else before.name, "model_after": model_after,
           "figures": figures, "f_test_p": None if pval is None else float(pval)}
    mm = (lambda v: None if v is None or not np.isfinite(v) else float(v) * 1e3)
    out.update(cv_before_mm=mm(None if before is None else before.cv_m), cv_after_mm=mm(cv_after),
               extrapolation_before_mm=mm(None if before is None else before.cv_region_m),
               extrapolation_after_mm=mm(cvr_after))
    se = None
    if before is not None and before.cv_errors is not None and e_after is not None:
        se = cv_standard_error(e_after, before.cv_errors)
    out["cv_se_mm"] = mm(se)
    out["tie"] = None if se is None or before is None else bool(abs(cv_after - before.cv_m) <= se)
    return out


def _preferred(ok: list):
    """The candidate a round takes among those that pass (``ok`` of :meth:`_Search._screen`):
    the best CV wins, but a smaller candidate within half the acceptance margin of it is preferred
    (a 6-harmonic transmission can imitate a 1-parameter sag on real data); a named compliance's
    mass part that passes the rule goes before any new cause: it refines a sag already proven (the
    URDF's masses are off by their prior's 30 %), and a new one-parameter cause could otherwise
    stand in for it (:data:`REFINE_FIRST`). Returns ``(candidate, CV error, F, p, free columns)``."""
    if REFINE_FIRST:
        ok = [sc for sc in ok if isinstance(sc[0], Effect) and sc[0].refines] or ok
    best_cv = min(sc[1] for sc in ok)
    close = [sc for sc in ok if sc[1] <= best_cv * (1 + MIN_REL_GAIN / 2)]
    c, cvt, F, pval, free_t, _, _ = min(close, key=lambda sc: (int(sc[4].sum()), sc[1]))
    return c, cvt, F, pval, free_t


class _Search:
    """The search of the module docstring, on one data seam (:class:`DiagnosisData`).

    Every model of the ladder is a :class:`Step` fitted and scored once, under the
    :class:`SearchState` (robust weights, noise, prior weight) it was settled under; a decision
    compares two steps' own figures, so the report's decisions and models table print one
    number per model. Candidates are screened on the current model's linearisation under its
    state, and the one taken is re-checked by its full fit before it is accepted."""

    def __init__(self, data: DiagnosisData, folds: int, seed: int, robust: bool, priors: bool):
        self.data, self.robot, self.poses = data, data.robot, data.poses
        n = self.poses.n
        own = data.cv_folds(folds, seed)
        self.fold = default_folds(n, folds, seed) if own is None else np.asarray(own, dtype=int)
        self.tau = urdf_gravity_torques(self.robot, self.poses.q)
        self.regions = region_folds(self.robot, self.poses, seed=seed, tau=self.tau)
        self.robust, self.priors = robust, priors
        # until chosen: the MAP of the stated priors
        self.state = SearchState(prior_scale=1.0 if priors else 0.0, sigma_m=data.noise_m)
        self._fitted = (None, None, None)   # (model, row weights, prior scale) of the last fit
        # the last linearisation made, kept until the next linearise or refit: (model, x, state, lin).
        # The one a step or a prior weight's choice made is what the next linearise of the same
        # model, x and state would rebuild (the step after a prior weight left as it was, the
        # final model's findings after its step); memory as before, since it goes before any other
        self._last_lin = None
        self.bar = None   # :func:`manipcal.core.progress.bar`, counting the fits (set by diagnose_data)
        self.diag = Diagnosis(folds=fold_description(n, folds) if own is None else getattr(
            data, "fold_text", f"{int(self.fold.max()) + 1} folds of the data's own groups"))
        self.decided: dict[str, dict] = {}   # label -> decision (status, why, figures), the last word wins
        self.present: set[str] = set()

    # -- fitting and scoring under the current state ------------------------------------------
    def linearise(self, model, x) -> Linearised:
        s = self.state
        last, self._last_lin = self._last_lin, None
        if last is not None and last[0] is model and last[2] is s and np.array_equal(last[1], x):
            return last[3]
        del last
        r, J, obs, extra = self.data.linear(model, x)
        prior = self.data.prior(model)
        return Linearised(r, J, self.fold, regions=self.regions, x=x, sigma=prior.sigma, scale=s.scale,
                       row_weight=s.row_weight, score=s.score, obs=obs, extra=extra, prior=prior)

    def refit(self, model, x0, free) -> np.ndarray:
        s = self.state
        self._last_lin = None   # a kept linearisation is not held beside the fit
        self._fitted = (model, s.row_weight, s.scale)
        if self.bar is not None:
            self.bar.update()
        return self.data.fit(model, x0, free, s.row_weight, replace(self.data.prior(model), scale=s.scale))

    def step(self, name, model, x, free) -> tuple[Step, Linearised]:
        """``model`` fitted at ``x``, scored under the current state: a model of the ladder."""
        lin = self.linearise(model, x)
        cols = np.flatnonzero(free)
        e, er = lin.cv_errors(cols), lin.cv_errors(cols, "region")
        self._last_lin = (model, x, self.state, lin)
        return Step(name, model, x, free, _mean(e), _mean(er), self.state, e, er), lin

    def reweigh(self, model, x, free, rounds=2) -> np.ndarray:
        """IRLS: robust weights, noise and prior weight from the model's residuals; refitted
        ``rounds`` times (0: the new weights serve the next fits only)."""
        for k in range(max(rounds, 1) if (self.robust or self.priors) else 0):
            d = self.data.distances(model, x)
            w, outlier, sigma = robust_weights(d, self.data.n_params(model, x, free, self.state.scale),
                                               self.data.per_pose, self.data.dims)
            # converged (IRLS): the last fit was of this model with the same outliers, every weight
            # within 1 % and the prior weight within 1 % of these
            m_fit, w_fit, scale_fit = self._fitted
            scale = self.state.prior_scale * sigma if self.priors else 0.0
            settled = (m_fit is model and (w_fit is None) == (not self.robust)
                       and (w_fit is None or (np.array_equal(w > 0, w_fit > 0) and np.max(np.abs(w - w_fit)) < 0.01))
                       and abs(scale - (scale_fit or 0.0)) <= 0.01 * max(scale, 1e-300))
            upd = {"sigma_m": sigma}
            if self.robust:
                upd.update(row_weight=w, score=~outlier)
            self.state = replace(self.state, **upd)
            if settled:
                break
            if k < rounds:
                x = self.refit(model, x, free)
        return x

    def choose_prior(self, model, x, free) -> tuple[np.ndarray, dict]:
        """The prior weight of :data:`PRIOR_GRID` with the least CV error, refitted with it."""
        if not self.priors:
            return x, {}
        lin = self.linearise(model, x)
        cols = np.flatnonzero(free)
        cvs = {g: lin.cv(cols, scale=g * self.state.sigma_m) for g in self.data.prior_grid}
        self._last_lin = (model, x, self.state, lin)   # the step's, if no refit follows
        del lin   # its Jacobian: not held beside the refit's (refit drops the one kept)
        g = min(cvs, key=cvs.get)
        if g != self.state.prior_scale:
            self.state = replace(self.state, prior_scale=g)
            x = self.refit(model, x, free)
        return x, cvs

    def settle(self, model, x0, free) -> np.ndarray:
        """A model to score: fitted; its robust weights, noise (:data:`SETTLE_ROUNDS`) and prior
        weight re-estimated and refitted under them. Its step then carries that state."""
        x = self.reweigh(model, self.refit(model, x0, free), free, SETTLE_ROUNDS)
        return self.choose_prior(model, x, free)[0]

    def m_scalar(self) -> int:
        return self.data.n_rows(self.state.row_weight)

    def decide(self, label, status, why, before=None, after=None, pval=None, cv=None, figures="full fit",
               default=False):
        """Record the decision on ``label``: ``after`` a :class:`Step` (full fit), or ``cv`` a
        screen's ``(cv, extrapolation, per-group errors)``; ``default``: only if none yet."""
        if default and label in self.decided:
            return
        if after is not None:
            fig = _figures(before, after.cv_m, after.cv_region_m, pval, after.cv_errors, after.name, figures)
        elif cv is not None:
            fig = _figures(before, cv[0], cv[1], pval, cv[2], None, "screen")
        else:
            fig = _figures(before, float("nan"), float("nan"), pval, None, None, "none")
        self.decided[label] = {"status": status, "why": why, **fig}

    # -- the search ----------------------------------------------------------------------------
    def run(self, error_model, effects, max_rounds, ripple) -> Diagnosis:
        """The whole search: the nominal and its set-up blocks, the geometry, the physical effects
        (their ladder, the ties that keep them, the ripple tables), then the selected model's
        findings and decisions."""
        data = self.data
        nominal, x0, free0 = data.nominal()
        stages = data.setup_stages(nominal)
        geo, xg, freeg = self._robust_weights(nominal, x0, stages, error_model)
        st0, lin0, free0, geo, xg, freeg = self._nominal_and_setup(nominal, x0, free0, stages, geo, xg, freeg,
                                                                   error_model)
        stg, geometry_in = self._geometry_step(st0, lin0, free0, geo, xg, freeg)
        del lin0
        # a data set whose set-up already carries the error sources the geometry would stand in for
        # (a platform's mount and odometry) tries the physical effects without it
        if geometry_in or not data.geometry_required:
            self.physical_ladder(effects, max_rounds)
            if "compliance" in effects:
                self.keep_unproven()
            if ripple:
                self.ripple_tables()
        if stages:
            self.recheck_setup(stages, geometry_in)
        self._never_worse_than_nominal()
        return self._finish(stg, geometry_in)

    def _robust_weights(self, nominal, x0, stages, error_model):
        """The robust weights, read off the richest model (every set-up block and the geometry):
        IRLS on it, least squares first, then MAP at the noise. Returns that geometry model, its
        parameters and free columns."""
        data = self.data
        rich = nominal.with_effects(list(nominal.effects) + [e for st in stages for e in st])
        xr = np.concatenate([x0, np.zeros(len(rich.space()) - len(x0))])
        geo = rich.with_effects(list(rich.effects) + data.geometry(rich, xr, error_model))
        xg = np.concatenate([xr, np.zeros(len(geo.space()) - len(xr))])
        Jg = data.linear(geo, xg)[1]
        freeg = free_columns(geo, Jg, data.identifiability_rows(geo))
        del Jg
        xg = self.refit(geo, xg, freeg)
        xg = self.reweigh(geo, xg, freeg, 2)
        n_out = 0 if self.state.score is None else int(np.count_nonzero(~self.state.score))
        if n_out:
            log.info(f"{n_out} pose(s) flagged as gross outliers (> {OUTLIER_K:g} x {self.state.sigma_m * 1e3:.4f} mm), "
                "left out of the fits and scores")
        return geo, xg, freeg

    def _nominal_and_setup(self, nominal, x0, free0, stages, geo, xg, freeg, error_model):
        """The nominal's step, then the set-up blocks (a platform's mount, its odometry) by the same
        rule, and the geometry on top of the set-up they took. Returns the step the geometry is
        compared with, its linearisation and free columns, and the geometry model, parameters and
        free columns to try."""
        diag, data = self.diag, self.data
        x0 = self.refit(nominal, x0, free0)
        st0, lin0 = self.step("nominal", nominal, x0, free0)
        diag.steps.append(st0)
        log.info(f"nominal: CV error {st0.cv_m * 1e3:.4f} mm (extrapolation {st0.cv_region_m * 1e3:.4f} mm); {diag.folds}")
        for stage in stages:
            self.physical_ladder(None, len(stage), candidates=lambda cur, st=stage: (
                [e for e in st if e.label not in self.present], []))
        if not stages:
            return st0, lin0, free0, geo, xg, freeg
        # the geometry on top of the set-up the ladder took (not the rich model's blocks)
        base = diag.selected
        del lin0
        lin0 = self.linearise(base.model, base.x)
        geo = base.model.with_effects(list(base.model.effects) + data.geometry(base.model, base.x, error_model))
        xg = np.concatenate([base.x, np.zeros(len(geo.space()) - len(base.x))])
        freeg = free_columns(geo, data.linear(geo, xg)[1], data.identifiability_rows(geo))
        xg = self.refit(geo, xg, freeg)
        return base, lin0, base.free, geo, xg, freeg

    def _geometry_step(self, st0, lin0, free0, geo, xg, freeg):
        """The geometry, its prior weight chosen by CV (the nominal has no prior: same weights, same
        score), taken when it does not worsen the CV error. Returns its step and whether it is in."""
        diag = self.diag
        colsg = np.flatnonzero(freeg)
        xg, cvs = self.choose_prior(geo, xg, freeg)
        if cvs:
            log.info("prior weight " + ", ".join(f"{g:g}: {v * 1e3:.4f}" for g, v in cvs.items())
                + f" mm CV -> {self.state.prior_scale:g} x {self.state.sigma_m * 1e3:.4f} mm")
        stg, ling = self.step("geometry" if st0 is diag.steps[0] else f"{st0.name} + geometry", geo, xg, freeg)
        F, pval = f_test(lin0.rss(np.flatnonzero(free0)), ling.rss(colsg), int(free0.sum()), len(colsg),
                         self.m_scalar())
        del ling
        geo_named = passes_rule(stg.cv_m, st0.cv_m, pval)
        if stg.cv_m <= st0.cv_m:
            diag.steps.append(stg)
            # physical effects that came with it (a fleet's model) are in: not candidates again
            self.present |= {e.label for e in geo.effects if e.name in PHYSICAL_EFFECTS}
            self.decide("geometry", "named" if geo_named else "kept unproven",
                        f"CV error {st0.cv_m * 1e3:.4f} -> {stg.cv_m * 1e3:.4f} mm, F-test p = {pval:.2g}"
                        + ("" if geo_named else "; not proven, kept: the prior holds it where the data "
                           "are thin and it does not worsen the CV error"), st0, stg, pval)
            log.info(f"geometry: {len(colsg)} parameters, CV error {stg.cv_m * 1e3:.4f} mm "
                f"(extrapolation {stg.cv_region_m * 1e3:.4f} mm, F = {F:.1f})")
        else:
            why = _why_rejected(st0.cv_m, stg.cv_m, pval)
            diag.rejected.append({"candidate": "geometry", "effect": "geometry", "joint": None,
                                  "reason": why, "cv_mm": stg.cv_m * 1e3, "p_value": pval})
            self.decide("geometry", "left out", why + "; without it no physical effect is tried", st0, stg, pval)
            log.info(f"geometry left out: {why}")
        return stg, diag.selected is stg

    def _never_worse_than_nominal(self):
        """Back to registration alone when the extended model's CV error is above it, every other
        decision then left out with the reason."""
        diag = self.diag
        st0 = diag.steps[0]
        if diag.selected.cv_m <= st0.cv_m:
            return
        worse = diag.selected
        diag.steps = [st0]
        for lab, d in list(self.decided.items()):
            if d["status"] != "left out":
                self.decide(lab, "left out", f"the extended model's CV error ({worse.cv_m * 1e3:.4f} mm) is above "
                                             f"the nominal's ({st0.cv_m * 1e3:.4f} mm)", st0, worse)

    def _finish(self, stg, geometry_in: bool) -> Diagnosis:
        """The selected model's state, its per-joint geometric findings (on the final model, so
        physical effects do not leak into them), the findings of named effects only, the
        decisions, the noise, the prior weight and the outliers."""
        diag = self.diag
        final = diag.selected
        self.state = final.state   # what the selected model was fitted and scored under
        if geometry_in and stg in diag.steps:
            lin = self.linearise(final.model, final.x)
            diag.findings = block_findings(final.model, final.x, np.flatnonzero(final.free), lin,
                                           final.cv_m, self.m_scalar()) + diag.findings
        named = {lab for lab, d in self.decided.items() if d["status"] == "named"}
        diag.findings = [f for f in diag.findings
                         if effect_trait(f["effect"], "geometric", False) or f.get("label", "") in named]
        diag.decisions = [{"effect": lab, **d} for lab, d in self.decided.items()]
        diag.sigma_m, diag.prior_scale = final.state.sigma_m, final.state.prior_scale
        score = final.state.score
        diag.outliers = np.zeros(0, dtype=int) if score is None else np.flatnonzero(~score)
        self._last_lin = None
        return diag

    def recheck_setup(self, stages, geometry_in: bool):
        """The set-up blocks and the geometry, named when they were tried, re-checked on the final
        model by the drop-one test of :func:`block_findings`: a block the later ones make
        unnecessary (a mount rotation that stood in for a platform's tilt before the tilt was
        tried, a geometry that absorbed part of it) is no finding; it stays in the model, held
        by its prior, *kept unproven*."""
        final = self.diag.selected
        labels = {e.label for st in stages for e in st}
        if geometry_in:
            labels.add("geometry")
        named = {lab for lab in labels if self.decided.get(lab, {}).get("status") == "named"}
        if not named:
            return
        lin = self.linearise(final.model, final.x)
        found = block_findings(final.model, final.x, np.flatnonzero(final.free), lin, final.cv_m, self.m_scalar(),
                               self.robot, self.poses, physical=True)
        del lin
        proven = {f["effect"] if effect_trait(f["effect"], "geometric", False) else
                  next((e.label for e in final.model.effects if e.name == f["effect"] and e.joint == f["joint"]),
                       f["effect"]) for f in found}
        proven |= {"geometry"} if proven & {"geometry", "joint_offset"} else set()
        for lab in sorted(named - proven):
            d = self.decided[lab]
            self.decided[lab] = {**d, "status": "kept unproven",
                                 "why": d["why"] + "; on the final model its drop-one test fails the rule (the blocks "
                                        "tried after it explain what it took): no finding, kept under its prior"}
            self.diag.findings = [f for f in self.diag.findings if f.get("label") != lab]
            log.info(f"{lab}: not needed on the final model (drop-one), kept unproven")

    def _confirm(self, trial, x0, free_t, name, settle: bool = True) -> tuple[Step, Linearised]:
        """The candidate model fitted, and settled (``settle``: its state is then its own; else
        it is fitted under the current model's, so that the comparison is of the models alone):
        its step."""
        xt = self.settle(trial, x0, free_t) if settle else self.refit(trial, x0, free_t)
        return self.step(name, trial, xt, free_t)

    def physical_ladder(self, effects, max_rounds, candidates=None):
        """Step 4: named physical effects, best first, while one passes the rule (re-checked on
        its full fit: one the full fit does not confirm is left out, the search goes on without).

        ``candidates(cur) -> (effects, skipped)`` replaces the per-joint candidates (a set-up
        stage of :meth:`DiagnosisData.setup_stages`; ``effects`` None: all of them are tried)."""
        vetoed: set[str] = set()
        for _ in range(max_rounds):
            cur = self.diag.selected
            if candidates is None:
                cands, skipped = physical_candidates(self.robot, self.poses, self.present, cur)
                cands += self.data.extra_candidates(cur, self.present)
            else:
                cands, skipped = candidates(cur)
            cands = [c for c in cands if (effects is None or c.name in effects) and c.label not in vetoed]
            if not cands:
                break
            scored, ok = self._screen(cur, cands)   # the screen's linearisation is freed on return
            if not ok:
                self._reject_round(cur, scored, skipped)
                break
            c, cvt, F, pval, free_t = _preferred(ok)
            del scored, ok
            self._confirm_candidate(cur, c, cvt, F, pval, free_t, vetoed)

    def _screen(self, cur: Step, cands) -> tuple[list, list]:
        """Every candidate on top of the current model, scored on one linearisation: ``scored``
        (candidate, CV error [m] or None, F, p, free columns or the reason it is not identifiable,
        its new columns, its per-group CV errors) and those of them that pass the rule (a flexible
        shape also must not worsen the extrapolation, and a tie never adds it)."""
        lin, blocks = _candidates_on_top(cur, cands, self.linearise)
        cur_cols = np.flatnonzero(cur.free)
        rss_cur = lin.rss(cur_cols)
        scored = []
        for c, new, free_t in blocks:
            if new is None:
                scored.append((c, None, None, None, "not identifiable on these poses: folds into the current model",
                               None, None))
                continue
            cols = np.concatenate([cur_cols, new])
            e = lin.cv_errors(cols)
            F, pval = f_test(rss_cur, lin.rss(cols), len(cur_cols), len(cols), self.m_scalar())
            scored.append((c, _mean(e), F, pval, free_t, new, e))
        ok = []
        for sc in scored:
            c, cvt, F, pval, free_t, new, e = sc
            if cvt is None or not passes_rule(cvt, cur.cv_m, pval):
                continue
            if c.name in FLEXIBLE_EFFECTS:
                er = lin.cv_errors(np.concatenate([cur_cols, new]), "region")
                why = _flexible_veto(cur, cvt, e, _mean(er))
                if why:
                    self.decide(c.label, "left out", why, cur, pval=pval, cv=(cvt, _mean(er), e))
                    continue
            ok.append(sc)
        return scored, ok

    def _reject_round(self, cur: Step, scored: list, skipped: list) -> None:
        """No candidate of the round passes: each left out with its reason (and those skipped)."""
        diag = self.diag
        for c, cvt, F, pval, why, _, e in scored:
            reason = why if cvt is None else _why_rejected(cur.cv_m, cvt, pval)
            rec = {"candidate": c.label, "effect": c.name, "joint": c.joint, "reason": reason}
            if cvt is not None:
                rec.update(cv_mm=cvt * 1e3, p_value=pval)
            diag.rejected.append(rec)
            self.decide(c.label, "left out", reason, cur, pval=pval,
                        cv=None if cvt is None else (cvt, float("nan"), e), default=True)
        diag.rejected += skipped
        for sk in skipped:
            self.decide(sk["candidate"], "left out", sk["reason"], default=True)

    def _confirm_candidate(self, cur: Step, c, cvt: float, F: float, pval: float, free_t, vetoed: set) -> None:
        """The screen's choice fitted in full: the decision rests on the full fit's figures (the
        ones the models table prints). Vetoed, it is left out and the search goes on without it;
        else it is named, with its finding."""
        diag, robot, poses = self.diag, self.robot, self.poses
        trial = cur.model.with_effects(list(cur.model.effects) + [c])
        st, lint = self._confirm(trial, np.concatenate([cur.x, np.zeros(len(c.space()))]), free_t,
                                 f"{cur.name} + {c.label}")
        veto = _why_rejected(cur.cv_m, st.cv_m, pval) if not passes_rule(st.cv_m, cur.cv_m, pval) else None
        if veto is None and c.name in FLEXIBLE_EFFECTS:
            veto = _flexible_veto(cur, st.cv_m, st.cv_errors, st.cv_region_m)
        if veto:
            self.state = cur.state
            vetoed.add(c.label)
            why = f"the screen passed it (CV {cur.cv_m * 1e3:.4f} -> {cvt * 1e3:.4f} mm), its full fit does not: {veto}"
            diag.rejected.append({"candidate": c.label, "effect": c.name, "joint": c.joint, "reason": why,
                                  "cv_mm": st.cv_m * 1e3, "p_value": pval})
            self.decide(c.label, "left out", why, cur, st, pval)
            log.info(f"{c.label} left out: {why}")
            return
        diag.steps.append(st)
        self.present.add(c.label)
        sl = trial.effect_slices()[-1]
        vals = st.x[sl]
        desc = c.describe(vals, robot, poses)
        size = lint.displacement_rms(np.arange(sl.start, sl.stop), vals)
        del lint   # its Jacobian: not held beside the next round's candidates'
        diag.findings.append({
            "effect": c.name, "joint": c.joint, "label": c.label, "value": desc["value"], "unit": desc["unit"],
            "gain_mm": (cur.cv_m - st.cv_m) * 1e3,
            "evidence": {"size_mm": size * 1e3, "cv_before_mm": cur.cv_m * 1e3, "cv_after_mm": st.cv_m * 1e3,
                         "F": F, "p_value": pval,
                         "n_params": int(free_t[len(cur.x):].sum()), "text": desc["text"]},
        })
        self.decide(c.label, "named", f"CV error {cur.cv_m * 1e3:.4f} -> {st.cv_m * 1e3:.4f} mm, "
                                      f"F-test p = {pval:.2g}", cur, st, pval)
        log.info(f"{c.label}: CV error {cur.cv_m * 1e3:.4f} -> {st.cv_m * 1e3:.4f} mm (F = {F:.1f}); "
                 f"{desc['text']}")

    def keep_unproven(self):
        """Step 5: the compliance of joints that carry gravity, kept where it costs nothing.

        A sag that the training poses cannot tell from a constant offset (its driver, the
        gravity torque, barely varies on them) is not proven there, yet the model needs it
        wherever the torque differs: on the IPA UR10, series C's training poses load joint 2 with
        38..97 N m, series B with -99..+32 N m. One parameter of plausible size (a sag with the
        load, of at least :data:`MIN_SAG_RAD`), kept while neither CV error grows by more than
        its standard error (a tie keeps it: :data:`TIE_RULE`), costs nothing where the data are
        and is right beyond them. A sag below that bound, or against the load, is the noise's
        share of an offset the geometry already holds, and grows wrong beyond the data.

        Only the joint that carries the most gravity (the shoulder of any serial arm: its sag
        dominates) is kept unproven; another joint's compliance must be named. Where the data
        cannot prove a sag they cannot tell which joint sags either, and a choice among joints by
        CV differences of 0.1 % picks noise: on simulated iiwas trained on a narrow torque
        range, a spurious compliance@3 so kept made predictions beyond that range worse. The mass
        part of a named compliance is tried the same way, under its prior (not that of a
        compliance kept unproven: where the data cannot prove a sag they cannot correct the masses
        it carries). The one kept is re-checked on its full fit, under the current model's state.
        """
        robot, poses, tau = self.robot, self.poses, self.tau
        rms = np.sqrt(np.mean(tau ** 2, axis=0))
        joints = gravity_joints(robot, poses.q, tau)
        shoulder = max(joints, key=lambda j: rms[j - 1]) if joints else None
        vetoed: set[str] = set()
        while True:
            cur = self.diag.selected
            cands = [c for c in self._unproven_candidates(cur, shoulder) if c.label not in vetoed]
            if not cands:
                return
            ok = self._unproven_screen(cur, cands)   # the screen's linearisation is freed on return
            if not ok:
                return
            _, c, free_t, _ = min(ok, key=lambda t: t[0])
            self._keep_or_veto(cur, c, free_t, vetoed)

    def _unproven_candidates(self, cur: Step, shoulder: int | None) -> list:
        """The shoulder's compliance (unless in the model), and the mass part of every named
        compliance, its prior a share of the fitted compliance (where the data cannot prove the sag
        they cannot correct the masses it carries: on the IPA UR10, 300 series-C poses, such a part
        moved the CV error by 0.00003 mm, 0.4599 -> 0.4599 mm: its parameters are the prior's, not
        the data's)."""
        robot, poses = self.robot, self.poses
        cands = ([Compliance(shoulder).prepare(robot, poses)]
                 if shoulder and f"compliance@{shoulder}" not in self.present else [])
        cands += [r.prepare(robot, poses) for e in cur.model.effects
                  if self.decided.get(e.label, {}).get("status") == "named"
                  for r in [_refinement(cur, e)] if r is not None and r.label not in self.present]
        return cands

    def _unproven_screen(self, cur: Step, cands) -> list:
        """The candidates on one linearisation, each left out with the reason where it would
        harm the CV error or the extrapolation score, or is of no plausible size
        (:func:`_unproven_veto`). Returns ``(CV error [m], candidate, free columns, new columns)``
        of the others."""
        lin, blocks = _candidates_on_top(cur, cands, self.linearise)
        cur_cols = np.flatnonzero(cur.free)
        ok = []
        for c, new, free_t in blocks:
            if new is None:
                self.decide(c.label, "left out", "not identifiable on these poses", default=True)
                continue
            cols = np.concatenate([cur_cols, new])
            e, er = lin.cv_errors(cols), lin.cv_errors(cols, "region")
            xn = lin.fit(cols)[-len(new):] + lin.x[new]
            why = _unproven_veto(cur, _mean(e), e, _mean(er), er, _sag_sigmas(c, np.abs(xn) / lin.sigma[new]),
                                 _sag_rad(c, xn, free_t[-len(c.space()):]))
            if why:
                self.decide(c.label, "left out", why, cur, cv=(_mean(e), _mean(er), e))
                continue
            ok.append((_mean(e), c, free_t, new))
        return ok

    def _keep_or_veto(self, cur: Step, c, free_t, vetoed: set) -> None:
        """The screen's choice on its full fit, first under the current model's state (an effect
        the data do not prove barely moves the residual, and a re-chosen prior weight or noise
        would be most of the difference): vetoed there, it is left out; kept, it is then settled
        under its own state where that passes too and scores better (a prior weight chosen on the
        model before can hold the part at zero: simulated iiwa, 30 poses, prior weight 16 chosen on
        geometry + compliance@2 + compliance@4)."""
        diag, robot, poses = self.diag, self.robot, self.poses
        trial = cur.model.with_effects(list(cur.model.effects) + [c])
        x0 = np.concatenate([cur.x, np.zeros(len(c.space()))])
        name = f"{cur.name} + {c.label}"
        st = self._confirm(trial, x0, free_t, name, settle=False)[0]   # its Jacobian not held
        sl = trial.effect_slices()[-1]
        sig = prior_sigma(trial)[sl][free_t[sl]]

        def veto(s):
            z = _sag_sigmas(c, np.abs(s.x[sl][free_t[sl]]) / sig)
            return _unproven_veto(cur, s.cv_m, s.cv_errors, s.cv_region_m, s.cv_region_errors, z,
                                  _sag_rad(c, s.x[sl][free_t[sl]], free_t[sl]))

        why = veto(st)
        if why:
            self.state = cur.state
            vetoed.add(c.label)
            self.decide(c.label, "left out", why + " (its full fit)", cur, st)
            return
        settled = self._confirm(trial, st.x, free_t, name)[0]
        if veto(settled) is None and settled.cv_m < st.cv_m:
            st = settled
        self.state = st.state
        diag.steps.append(st)
        self.present.add(c.label)
        if c.part == "mass":
            self.present.add(f"compliance@{c.joint}+mass")
        desc = c.describe(st.x[sl], robot, poses)
        self.decide(c.label, "kept unproven",
                    f"not proven on these poses, kept: it worsens neither the CV error ({cur.cv_m * 1e3:.4f} "
                    f"-> {st.cv_m * 1e3:.4f} mm, by more than {HARM_SE:g} standard errors) nor the extrapolation score "
                    f"({cur.cv_region_m * 1e3:.4f} -> {st.cv_region_m * 1e3:.4f} mm, by more than one); "
                    f"{desc['text']}",
                    cur, st)
        log.info(f"{c.label} kept unproven: CV {cur.cv_m * 1e3:.4f} -> {st.cv_m * 1e3:.4f} mm, extrapolation "
                 f"{cur.cv_region_m * 1e3:.4f} -> {st.cv_region_m * 1e3:.4f} mm")

    def ripple_tables(self):
        """Step 6: joint-angle ripple tables, greedily, by the rule and the extrapolation check.

        A ripple table (:class:`manipcal.effects.Ripple`, 4 deg knots) per joint is tried on the
        selected model, greedily as the physical effects are (the best passing table joins, the
        others are tried on top of it), on the selected model's linearisation (a table is linear
        in its values). A table that passes the rule, gains more than the CV's standard error and
        does not worsen the extrapolation score is applied (it is zero outside the range it was
        fitted on); one that passes the rule only is suggested (``Diagnosis.suggestions``). The
        tables applied are re-checked together on their full fit.
        """
        from ..effects import Ripple

        robot, poses = self.robot, self.poses
        cur = self.diag.selected
        present = {e.label for e in cur.model.effects}
        cands = [Ripple(j).prepare(robot, poses) for j in range(1, robot.n_joints + 1)
                 if f"ripple@{j}" not in present and Ripple(j).applicable(poses, robot) is None]
        if not cands:
            return
        applied, pval_all = self._greedy_ripple(cur, cands)   # its linearisation is freed on return
        if applied:
            self._apply_ripple(cur, applied, pval_all)

    def _greedy_ripple(self, cur: Step, cands) -> tuple[list, float]:
        """The greedy screen of the ripple tables on the selected model's linearisation: the best
        passing table joins, the others are tried on top of it; a table that worsens the
        extrapolation score or gains within the CV's standard error is only suggested. Returns the
        tables applied, each ``(table, gain [mm], p, text, extrapolation before, after [m])``, and
        the F-test p of all of them together."""
        diag = self.diag
        lin, found = _candidates_on_top(cur, cands, self.linearise)
        blocks = [(c, new) for c, new, _ in found if new is not None]
        cols_in, cv_in, cvr_in, e_in = np.flatnonzero(cur.free), cur.cv_m, cur.cv_region_m, cur.cv_errors
        rss_cur = rss_in = lin.rss(cols_in)
        applied = []
        while blocks:
            scored = []
            for c, new in blocks:
                cols = np.concatenate([cols_in, new])
                e, rss_t = lin.cv_errors(cols), lin.rss(cols)
                _, pval = f_test(rss_in, rss_t, len(cols_in), len(cols), self.m_scalar())
                scored.append((_mean(e), pval, rss_t, c, new, e))
            ok = [t for t in scored if passes_rule(t[0], cv_in, t[1])]
            if not ok:
                for cvt, pval, _, c, _, e in scored:
                    self.decide(c.label, "left out", _why_rejected(cv_in, cvt, pval), cur, pval=pval,
                                cv=(cvt, float("nan"), e), default=True)
                break
            cvt, pval, rss_t, c, new, e = min(ok, key=lambda t: t[0])
            blocks = [(b, nw) for b, nw in blocks if b is not c]
            cols = np.concatenate([cols_in, new])
            cvr = lin.cv(cols, "region")
            lo, hi = np.degrees(c.knots[0]), np.degrees(c.knots[-1])
            gain = 1.0 - cvt / cv_in
            text = (f"a periodic error of joint {c.joint}'s angle: a {np.degrees(c.step):.0f}-deg table over "
                    f"{lo:.0f}..{hi:.0f} deg lowers the CV error by {100 * gain:.0f} %")
            se = cv_standard_error(e, e_in)
            if cvr > cvr_in or cv_in - cvt <= se:
                what = (f"worsens the extrapolation score ({cvr_in * 1e3:.4f} -> {cvr * 1e3:.4f} mm)" if cvr > cvr_in
                        else f"its gain is within the CV's standard error ({se * 1e3:.4f} mm): a tie")
                diag.suggestions.append({
                    "candidate": c.label, "effect": c.name, "joint": c.joint, "cv_before_mm": cv_in * 1e3,
                    "cv_mm": cvt * 1e3, "rel_gain": gain, "p_value": pval, "n_params": int(new.size),
                    "text": text + f" but {what}; not applied: add ripple@{c.joint} to --effects to fit it"})
                self.decide(c.label, "left out", diag.suggestions[-1]["text"], cur, pval=pval, cv=(cvt, cvr, e))
                continue
            applied.append((c, (cv_in - cvt) * 1e3, pval, text, cvr_in, cvr))
            cols_in, cv_in, cvr_in, rss_in, e_in = cols, cvt, cvr, rss_t, e
        if not applied:
            return applied, float("nan")
        _, pval_all = f_test(rss_cur, rss_in, int(cur.free.sum()), len(cols_in), self.m_scalar())
        return applied, pval_all

    def _apply_ripple(self, cur: Step, applied: list, pval_all: float) -> None:
        """The applied tables re-checked together on their full fit: named, with their findings,
        or all left out with the full fit's reason."""
        diag, robot, poses = self.diag, self.robot, self.poses
        effects = [a[0] for a in applied]
        trial = cur.model.with_effects(list(cur.model.effects) + effects)
        x0 = np.concatenate([cur.x, np.zeros(len(trial.space()) - len(cur.x))])
        lt = self.linearise(trial, x0)
        free_t = _free_on_triangle(trial, lt.triangle[:, : lt.P])
        del lt
        st = self._confirm(trial, x0, free_t, cur.name + "".join(f" + {c.label}" for c in effects))[0]
        veto = _why_rejected(cur.cv_m, st.cv_m, pval_all) if not passes_rule(st.cv_m, cur.cv_m, pval_all) else None
        veto = veto or _flexible_veto(cur, st.cv_m, st.cv_errors, st.cv_region_m)
        if veto:
            self.state = cur.state
            for c, *_ in applied:
                self.decide(c.label, "left out", f"the screen passed the tables {', '.join(e.label for e in effects)}; "
                                                 f"their full fit does not: {veto}", cur, st, pval_all)
            return
        diag.steps.append(st)
        for (c, gain_mm, pval, text, cvr_a, cvr_b), sl in zip(applied, trial.effect_slices()[-len(effects):]):
            desc = c.describe(st.x[sl], robot, poses)
            diag.findings.append({"effect": c.name, "joint": c.joint, "label": c.label, "value": desc["value"],
                                  "unit": desc["unit"], "gain_mm": gain_mm,   # its gain in the greedy order
                                  "evidence": {"cv_before_mm": cur.cv_m * 1e3, "cv_after_mm": st.cv_m * 1e3,
                                               "p_value": pval, "n_params": int(free_t[sl].sum()),
                                               "text": desc["text"]}})
            self.decide(c.label, "named", text + f" (F-test p = {pval:.2g}; in the greedy screen the extrapolation "
                                                 f"score {cvr_a * 1e3:.4f} -> {cvr_b * 1e3:.4f} mm); zero outside "
                                                 "that range", cur, st, pval_all)
        log.info(f"ripple tables {', '.join(c.label for c in effects)}: CV {cur.cv_m * 1e3:.4f} -> "
                 f"{st.cv_m * 1e3:.4f} mm, extrapolation {cur.cv_region_m * 1e3:.4f} -> {st.cv_region_m * 1e3:.4f} mm")


def _mean(errors: np.ndarray) -> float:
    """Mean of the scored groups' errors (NaN: not scored) [m]."""
    errors = np.asarray(errors, dtype=float)
    ok = np.isfinite(errors)
    return float(errors[ok].mean()) if ok.any() else float("nan")


def _flexible_veto(cur: Step, cv: float, errors: np.ndarray, cv_region: float) -> str | None:
    """Why a flexible effect passing the rule is not added (None: it is): it worsens the
    extrapolation score, or its CV gain is a tie (:data:`TIE_RULE`)."""
    if cv_region > cur.cv_region_m:
        return (f"passes the rule (CV {cur.cv_m * 1e3:.4f} -> {cv * 1e3:.4f} mm) but worsens the extrapolation "
                f"score ({cur.cv_region_m * 1e3:.4f} -> {cv_region * 1e3:.4f} mm)")
    se = cv_standard_error(errors, cur.cv_errors)
    if cur.cv_m - cv <= se:
        return (f"its CV gain ({cur.cv_m * 1e3:.4f} -> {cv * 1e3:.4f} mm) is within the standard error of the "
                f"difference ({se * 1e3:.4f} mm): a tie, which never adds a flexible effect")
    return None


def _sag_sigmas(effect, z: np.ndarray) -> float:
    """The plausibility figure of an unproven compliance: its stiffness's size in prior sigmas
    (the largest of ``z``). A mass part's is 0: its parameters are the URDF's mass errors, held
    by their prior in the MAP fit; a URDF's masses may be off by more than that prior's guess
    (simulated iiwa, masses +-15 %: compliance@2+mass at 3.5 sigmas, and 1.17x the noise floor
    without it), and whether the part harms is the standard-error check's to say."""
    if getattr(effect, "part", "torque") != "torque" or not np.size(z):
        return 0.0
    return float(np.max(z))


def _sag_rad(effect, x: np.ndarray, free: np.ndarray) -> float | None:
    """The signed sag of an unproven compliance at its joint's RMS gravity torque over the
    training poses [rad]: the fitted stiffness (``x[0]`` of ``effect``'s free parameters;
    ``free`` its mask) times that torque, which its prior gives (``PRIOR_SAG_RAD`` there).
    Positive: the joint yields with its load. None for a mass part (its parameters are the
    URDF's mass errors) or a stiffness that is not free."""
    if getattr(effect, "part", "torque") != "torque" or not np.size(x) or not free[0]:
        return None
    sd = float(effect.prior_sigma()[0])
    return float(x[0]) * Compliance.PRIOR_SAG_RAD / sd if np.isfinite(sd) and sd > 0 else 0.0


def _unproven_veto(cur: Step, cv: float, errors, cv_region: float, region_errors, z: float,
                   sag: float | None = None) -> str | None:
    """Why an unproven low-dimensional effect is not kept (None: it is): it is of no plausible
    size (``sag`` [rad], :func:`_sag_rad`: against the load, or below :data:`MIN_SAG_RAD`; None:
    not a stiffness, not checked), its CV error grows by more than :data:`HARM_SE` standard
    errors of the difference (evidence of harm where the data are), its extrapolation score by
    more than one (more than a tie: the score of what it is kept for, the poses beyond the data),
    or its fitted size is beyond :data:`PLAUSIBLE_SIGMAS` prior sigmas."""
    if sag is not None and sag < MIN_SAG_RAD:
        return ("not proven, and its fitted sag at the joint's RMS gravity torque "
                + (f"is against the load ({sag * 1e3:.4f} mrad)" if sag < 0 else
                   f"({sag * 1e3:.4f} mrad) is below the {MIN_SAG_RAD * 1e3:g} mrad of the stiffest arm joints")
                + ": no effect of plausible size, which a tie does not keep")
    se = cv_standard_error(errors, cur.cv_errors)
    if cv - cur.cv_m > HARM_SE * se:
        return (f"not proven, and the CV error grows with it ({cur.cv_m * 1e3:.4f} -> {cv * 1e3:.4f} mm, more than "
                f"{HARM_SE:g} standard errors of the difference, {se * 1e3:.4f} mm)")
    se_r = cv_standard_error(region_errors, cur.cv_region_errors)
    if cv_region - cur.cv_region_m > se_r:
        return (f"not proven, and the extrapolation score grows with it ({cur.cv_region_m * 1e3:.4f} -> "
                f"{cv_region * 1e3:.4f} mm, more than the standard error of the difference, {se_r * 1e3:.4f} mm: "
                "not a tie)")
    if z > PLAUSIBLE_SIGMAS:
        return (f"not proven, and its fitted sag is {z:.1f} prior sigmas (more than {PLAUSIBLE_SIGMAS:g}): "
                "implausible")
    return None


def _why_rejected(cv_before: float, cv_after: float, pval: float) -> str:
    gain = 1 - cv_after / cv_before
    if gain < MIN_REL_GAIN:
        return (f"CV error {cv_before * 1e3:.4f} -> {cv_after * 1e3:.4f} mm "
                f"({gain * 100:+.1f} %), below the {MIN_REL_GAIN * 100:.0f} % needed")
    return f"not significant: F-test p = {pval:.2g} >= {ALPHA:g}"


def block_findings(model: ArmModel, x: np.ndarray, cols: np.ndarray, lin: Linearised, cv_full: float,
                   m_scalar: int, robot=None, poses: PoseSet | None = None, physical: bool = False) -> list[dict]:
    """Drop-one findings: each block of the fitted model that the data need.

    Blocks are each joint offset, each frame's error-frame components and, with ``physical``,
    each physical effect (described by its own ``describe``; needs ``robot`` and ``poses``).
    A block is a finding when setting it to zero and refitting the rest passes the acceptance
    rule in reverse (CV error up by ``MIN_REL_GAIN``, F-test p < ``ALPHA``); ``gain_mm`` is that
    CV increase. Geometric findings come first, ordered by ``largest_mm``.
    """
    sp = model.space()
    rss_full = lin.rss(cols)
    colset = set(cols.tolist())
    blocks: list[tuple[str, int | None, np.ndarray, Effect | None]] = []
    for e, sl in zip(model.effects, model.effect_slices()):
        idx = np.arange(sl.start, sl.stop)
        if isinstance(e, Effect) and e.geometric:   # one block per joint: a joint's offset, its frame's errors
            for j in sorted({p.joint for p in e.space()}):
                blocks.append((e.name, j, np.array([i for i in idx if sp.params[i].joint == j]), None))
        elif physical:
            blocks.append((e.name, e.joint, idx, e))
    geometric, other = [], []
    for effect, joint, idx, e in blocks:
        idx = np.array([i for i in idx if i in colset], dtype=int)
        if idx.size == 0:
            continue
        rest = np.array([c for c in cols if c not in set(idx.tolist())], dtype=int)
        lin_without = lin.without(idx, x[idx])
        cv_without = lin_without.cv(rest)
        F, pval = f_test(lin_without.rss(rest), rss_full, len(rest), len(cols), m_scalar)
        if not passes_rule(cv_full, cv_without, pval):
            continue
        vals = x[idx]
        size = lin.displacement_rms(idx, vals)
        largest = max(lin.displacement_rms([i], [x[i]]) for i in idx)
        if e is None:
            k = int(np.argmax(np.abs(vals)))
            value, unit = float(vals[k]), sp.params[idx[k]].unit
            text = ", ".join(f"{sp.params[i].name} = {x[i]:+.4g} {sp.params[i].unit}" for i in idx)
        else:
            sl = model.effect_slices()[model.effects.index(e)]
            desc = e.describe(x[sl], robot, poses)
            value, unit, text = desc["value"], desc["unit"], desc["text"]
        finding = {"effect": effect, "joint": joint, "value": value, "unit": unit,
                   "gain_mm": (cv_without - cv_full) * 1e3,
                   "evidence": {"largest_mm": largest * 1e3, "size_mm": size * 1e3,
                                "cv_without_mm": cv_without * 1e3, "cv_with_mm": cv_full * 1e3,
                                "F": F, "p_value": pval, "n_params": int(idx.size), "text": text}}
        (geometric if e is None else other).append(finding)
    geometric.sort(key=lambda f: -f["evidence"]["largest_mm"])
    other.sort(key=lambda f: -f["gain_mm"])
    return geometric + other


def explicit_data(data: DiagnosisData, effects_of: Callable, name_of: Callable, *, folds: int = 5,
                  seed: int = 0) -> Diagnosis:
    """Asked-for effects fitted without a search, on any data seam, scored by the diagnosis's CV.

    What ``calibrate --effects`` does on tracker data (:func:`manipcal.pipeline.run.calibrate_tracker`)
    on the rows of ``data``: the nominal model (``data.nominal()``) and the model with the effects
    ``effects_of`` gives, each fitted by least squares (no robust weights, no prior) on its
    identifiable columns, scored by the random-block CV of :class:`Linearised` on ``data``'s rows
    (the padding, observations and held directions of another data seam included), and the
    drop-one findings of every block of the second (:func:`block_findings`). No decisions: none
    is taken.

    Parameters
    ----------
    data : DiagnosisData
    effects_of : callable
        ``effects_of(nominal, x0) -> list of Effect``, prepared, appended to the nominal model
        fitted at ``x0`` (empty: the nominal alone).
    name_of : callable
        ``name_of(effects) -> str``: the second step's name.
    folds, seed : int
        As :func:`diagnose`.

    Returns
    -------
    Diagnosis
        ``steps``: the nominal, then the asked-for model (the selected one); ``findings``.
    """
    with threadpool_limits(limits=1, user_api="blas"):   # small problems, as in diagnose_data
        nominal, x0, free0 = data.nominal()
        own = data.cv_folds(folds, seed)
        n = data.poses.n
        fold = default_folds(n, folds, seed) if own is None else np.asarray(own, dtype=int)
        diag = Diagnosis(folds=fold_description(n, folds) if own is None else getattr(
            data, "fold_text", f"{int(fold.max()) + 1} folds of the data's own groups"))
        steps = [("nominal", nominal, x0, free0)]
        effects = list(effects_of(nominal, x0))
        if effects:
            model = nominal.with_effects(list(nominal.effects) + effects)
            xe = np.concatenate([x0, np.zeros(len(model.space()) - len(x0))])
            free = free_columns(model, data.linear(model, xe)[1])
            steps.append((name_of(effects), model, data.fit(model, xe, free, None, None), free))
        for name, model, x, free in steps:
            r, J, obs, extra = data.linear(model, x)
            lin = Linearised(r, J, fold, obs=obs, extra=extra)
            diag.steps.append(Step(name, model, x, free, lin.cv(np.flatnonzero(free))))
            log.info(f"{name}: CV error {diag.steps[-1].cv_m * 1e3:.4f} mm")
        if len(steps) > 1:   # what each asked-for block is worth: drop-one findings
            final = diag.steps[-1]
            diag.findings = block_findings(final.model, final.x, np.flatnonzero(final.free), lin, final.cv_m,
                                           data.n_rows(None), data.robot, data.poses, physical=True)
    return diag
