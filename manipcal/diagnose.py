"""Diagnosis: what the nominal model gets wrong, which cause explains it, and the gain.

The search, on the training poses:

1. **nominal**: registration (per station) + tool, the URDF as it is.
2. **geometry**: the complete kinematic error model: a zero offset per joint (``joint_offset``)
   and the identifiable error-frame components (``geometry``), the latter chosen by pivoted QR
   *after* the joint offsets and frame by frame from the tip (so a length error of DH link j
   stays on frame j). Accepted by the rule below. Per-joint findings for ``joint_offset`` and
   ``geometry`` are the blocks whose drop-one test passes the rule (the cross-validated error
   grows when that joint's block is set to zero and the rest refitted: ``gain_mm``). They are
   ordered by ``largest_mm``: how far the block's largest single parameter moves the measured
   point (RMS over the poses). Under redundancy other blocks absorb part of a large error, so
   the drop-one gain does not rank the dominant cause reliably; on simulated robots (0.2 mm
   random errors + one 1.2 mm link-length error, 21 seeds) ``largest_mm`` named the right frame
   every time, ``size_mm`` (the whole block's displacement) and the gain of the block fitted
   alone 20 of 21.
3. **physical effects**, one candidate per effect and joint (``compliance@2``,
   ``transmission@5``, ``backlash@3``, ``thermal@4``): the best is accepted if it passes the
   rule, then the search repeats on the extended model until no candidate passes.
4. **suggestions**: joint-angle ripple tables (``ripple@j``), explicit-only effects, are tried
   on the selected model by the same rule and reported, not applied
   (:func:`ripple_suggestions`): a table corrects nothing outside the joint ranges it was
   fitted on.

**Scoring.** Grouped K-fold cross-validation: poses are cut into blocks of consecutive poses (so
drift and approach history do not leak between folds), blocks are dealt to folds at random. Each
fold refits every free parameter of the model on its training blocks and the score is the mean
distance error on the held-out blocks [mm]. The refit is the Gauss-Newton step from the model's
fit on all training poses (a linearisation: its error is second order in the parameter change,
~(1e-3 rad)^2 x 1 m = 1 um here, far below tracker noise), which makes the whole search cost one
Jacobian evaluation per round.

**Rule** (documented, used everywhere): a candidate is accepted when (a) its CV error is at least
``min_rel_gain`` (2 %) below the current model's, and (b) the nested-model F-test on all
training residuals, F = ((RSS0 - RSS1)/(p1 - p0)) / (RSS1/(m - p1)), has p < ``alpha``
(1e-3). (a) guards against overfitting with many parameters, (b) against a lucky split.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.stats
from threadpoolctl import threadpool_limits

from .arm import ArmModel
from .effects import Backlash, Compliance, ErrorFrames, JointOffset, Thermal, Transmission, error_frame_names
from .effects.base import Effect, PoseSet
from .effects.thermal import MIN_LINK_LENGTH, link_translation
from .fitting import ORIENTATION_WEIGHT_M, calibrate_model, fit_model, stacked
from .identify import identifiability

#: Minimum relative CV gain for acceptance (rule (a) above).
MIN_REL_GAIN = 0.02
#: Significance level of the nested F-test (rule (b) above).
ALPHA = 1e-3
#: Physical effects tried per joint, in this order.
PHYSICAL_EFFECTS = ("compliance", "transmission", "backlash", "thermal")


def cv_folds(n: int, k: int = 5, block: int = 10, seed: int = 0) -> np.ndarray:
    """Fold index of each pose: blocks of ``block`` consecutive poses dealt to ``k`` folds.

    Returns
    -------
    ndarray of int, shape (n,)
    """
    n_blocks = int(np.ceil(n / block))
    k = max(2, min(k, n_blocks))
    order = np.random.default_rng(seed).permutation(n_blocks)
    fold_of_block = np.empty(n_blocks, dtype=int)
    fold_of_block[order] = np.arange(n_blocks) % k
    return fold_of_block[np.arange(n) // block]


@dataclass
class _Linear:
    """Linearised problem at a fitted point: residual r0 (N, K) and Jacobian J (N, K, P).

    K = 3 (positions) or 6 (positions, then weighted orientations); folds are refitted on all
    rows, the score is the position distance only.
    """

    r0: np.ndarray
    J: np.ndarray
    folds: np.ndarray

    def cv(self, cols: np.ndarray) -> float:
        """Mean held-out distance error [m] refitting ``cols`` in each fold."""
        errs = np.empty(len(self.r0))
        Jc = self.J[:, :, cols]  # the columns first: J[tr] would copy every column of J per fold
        for f in np.unique(self.folds):
            tr, te = self.folds != f, self.folds == f
            A = Jc[tr].reshape(-1, len(cols))
            dx = np.linalg.lstsq(A, -self.r0[tr].ravel(), rcond=None)[0]
            res = self.r0[te] + Jc[te] @ dx
            errs[te] = np.linalg.norm(res[:, :3], axis=1)
        return float(np.mean(errs))

    def without(self, idx: np.ndarray, x_idx: np.ndarray) -> "_Linear":
        """The problem with parameters ``idx`` set back to zero (from their values ``x_idx``)."""
        return _Linear(self.r0 - self.J[:, :, idx] @ x_idx, self.J, self.folds)

    def rss(self, cols: np.ndarray) -> float:
        A = self.J[:, :, cols].reshape(-1, len(cols))
        b = -self.r0.ravel()
        dx = np.linalg.lstsq(A, b, rcond=None)[0]
        r = b - A @ dx
        return float(r @ r)


class _CompressedLinear:
    """:class:`_Linear` for many column subsets of one wide Jacobian, on compressed rows.

    Per fold, one QR of the training rows with the residual appended, ``[J r] = Q R``, keeps
    the triangle (at most P + 1 rows). A subset's least squares on the fold is then the same
    problem on ``R``'s rows (Q is orthogonal: same solution, same conditioning, no normal
    equations), ``|J_c x + r|^2 = |R[:, c] x + R[:, P]|^2``. The ripple
    suggestions try dozens of subsets of ~340 columns: on the IPA UR10's B + C + D (3680
    training poses with orientations) they took 38 s through ``_Linear``.
    """

    def __init__(self, lin: _Linear):
        self.lin = lin
        P = lin.J.shape[2]
        self.P = P

        def triangle(J, r):
            return np.linalg.qr(np.column_stack([J.reshape(-1, P), r.ravel()]), mode="r")

        self.folds = {f: triangle(lin.J[lin.folds != f], lin.r0[lin.folds != f])
                      for f in np.unique(lin.folds)}
        self.all = triangle(lin.J, lin.r0)

    @property
    def J(self) -> np.ndarray:
        return self.lin.J

    def _fit(self, R, cols):
        # all of R's rows: the last one (when there is one) is zero but for the residual's
        # column, so the same least squares holds with fewer rows than columns too
        dx, *_ = np.linalg.lstsq(R[:, cols], -R[:, self.P], rcond=None)
        return dx

    def cv(self, cols: np.ndarray) -> float:
        """:meth:`_Linear.cv`."""
        lin = self.lin
        errs = np.empty(len(lin.r0))
        for f, R in self.folds.items():
            te = lin.folds == f
            res = lin.r0[te] + lin.J[te][:, :, cols] @ self._fit(R, cols)
            errs[te] = np.linalg.norm(res[:, :3], axis=1)
        return float(np.mean(errs))

    def rss(self, cols: np.ndarray) -> float:
        """:meth:`_Linear.rss`."""
        R = self.all
        e = R[:, cols] @ self._fit(R, cols) + R[:, self.P]
        return float(e @ e)


def passes_rule(cv_new: float, cv_old: float, pval: float) -> bool:
    """The acceptance rule of the module docstring: the CV error at least ``MIN_REL_GAIN``
    below the smaller model's and the nested F-test's p below ``ALPHA``."""
    return cv_new < cv_old * (1 - MIN_REL_GAIN) and pval < ALPHA


def f_test(rss0: float, rss1: float, p0: int, p1: int, m: int) -> tuple[float, float]:
    """Nested-model F statistic and its p-value (``m`` scalar residuals)."""
    if p1 <= p0 or rss1 <= 0 or m <= p1:
        return 0.0, 1.0
    F = ((rss0 - rss1) / (p1 - p0)) / (rss1 / (m - p1))
    return float(F), float(scipy.stats.f.sf(F, p1 - p0, m - p1))


@dataclass
class Step:
    """One model of the ladder."""

    name: str
    model: ArmModel
    x: np.ndarray
    free: np.ndarray
    cv_m: float


@dataclass
class Diagnosis:
    """Result of :func:`diagnose`.

    Attributes
    ----------
    steps : list of Step
        Accepted models, nominal first; the last is the selected one.
    findings : list of dict
        ``{"effect", "joint", "value", "unit", "gain_mm", "evidence"}``.
    rejected : list of dict
        ``{"candidate", "effect", "joint", "reason", ...}``: why each candidate was not taken.
    suggestions : list of dict
        Explicit-only effects that pass the rule on top of the selected model but are not
        applied (:func:`ripple_suggestions`): ``{"candidate", "effect", "joint", "cv_before_mm",
        "cv_mm", "rel_gain", "p_value", "n_params", "text"}``, in the order of the greedy search
        (each on top of those before it).
    """

    steps: list = field(default_factory=list)
    findings: list = field(default_factory=list)
    rejected: list = field(default_factory=list)
    suggestions: list = field(default_factory=list)

    @property
    def selected(self) -> Step:
        return self.steps[-1]


def geometry_effects(model: ArmModel, poses: PoseSet, x: np.ndarray, error_model: str = "full",
                     rot_meas: np.ndarray | None = None) -> list[Effect]:
    """Joint offsets + the identifiable error-frame components on these poses.

    Parameters
    ----------
    model : ArmModel
        The nominal model (registration + tool) fitted at ``x``.
    error_model : {"full", "rotxyz"}
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured probe orientations: identifiability then counts them too.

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
    if rot_meas is None:
        _, J = trial.evaluate(xt, poses)
    else:  # orientations make more components identifiable (the last frame's rotations)
        _, J = stacked(trial, xt, poses, np.zeros((poses.n, 3)), rot_meas=rot_meas)
    P0 = len(x)
    groups = [np.arange(P0), np.arange(P0, P0 + n)]
    start = P0 + n
    # Frame by frame from the tip: of two equivalent components (seed 004 eq. 10: a translation
    # along joint i's axis before or after the joint) the later frame's is kept, so that a length
    # error of DH link j (d_j) stays on frame j. (Seed eq. 15 keeps the earlier one, e13 for e22.)
    for j in range(n, 0, -1):
        idx = [start + k for k, (jj, _) in enumerate(frames.components) if jj == j]
        groups.append(np.array(idx, dtype=int))
    ident = identifiability(J.reshape(-1, J.shape[2]), trial.space(), groups=groups)
    kept = set(ident.kept.tolist())
    kept_offsets = [o for k, o in enumerate(offsets) if P0 + k in kept]
    kept_frames = tuple(c for k, c in enumerate(frames.components) if start + k in kept)
    return kept_offsets + [ErrorFrames(kept_frames)]


def physical_candidates(robot, poses: PoseSet, present: set[str]) -> tuple[list[Effect], list[dict]]:
    """Candidate physical effects per joint, and those not applicable with the reason."""
    cands, skipped = [], []
    for j in range(1, robot.n_joints + 1):
        for name in PHYSICAL_EFFECTS:
            if name == "thermal":
                _, t = link_translation(robot, j)
                if np.linalg.norm(t) < MIN_LINK_LENGTH:
                    continue
                e = Thermal(j)
            else:
                e = {"compliance": Compliance, "transmission": Transmission, "backlash": Backlash}[name](j)
            if e.angular and robot.joint_types()[j - 1] == "prismatic":
                continue  # periodic in a joint angle (transmission): no candidate on a prismatic joint
            if e.label in present:
                if name != "compliance" or f"compliance@{j}+mass" in present:
                    continue
                # the stiffness alone is in the model: its mass-distribution correction is next
                e = Compliance(j, "mass")
            why = e.applicable(poses)
            if why:
                skipped.append({"candidate": e.label, "effect": e.name, "joint": j, "reason": f"not applicable: {why}"})
                continue
            cands.append(e.prepare(robot, poses))
    return cands, skipped


def _candidates_on_top(cur: Step, cands: list, linearise) -> tuple:
    """Every candidate appended to the current model, linearised once at its fit.

    Returns
    -------
    lin : _CompressedLinear
        Of the current model with all candidates' columns after its own.
    blocks : list of (Effect, ndarray of int or None, ndarray of bool)
        Per candidate: its identifiable columns of ``lin`` on top of the current model (None
        when it has none) and the free mask of the model extended by it alone.
    """
    big = cur.model.with_effects(list(cur.model.effects) + cands)
    lin = _CompressedLinear(linearise(big, np.concatenate([cur.x, np.zeros(len(big.space()) - len(cur.x))])))
    P_cur = len(cur.x)
    blocks, start = [], P_cur
    for c in cands:
        cols_c = np.arange(start, start + len(c.space()))
        start += len(cols_c)
        trial = cur.model.with_effects(list(cur.model.effects) + [c])
        free_t = _free_columns(trial, lin.J[:, :, np.concatenate([np.arange(P_cur), cols_c])])
        new = cols_c[free_t[P_cur:]]
        blocks.append((c, new if new.size else None, free_t))
    return lin, blocks


def _free_columns(model: ArmModel, J: np.ndarray) -> np.ndarray:
    ident = identifiability(J.reshape(-1, J.shape[2]), model.space(), groups=model.groups())
    free = np.zeros(J.shape[2], dtype=bool)
    free[ident.kept] = True
    return free


def diagnose(robot, poses: PoseSet, p_meas: np.ndarray, stations: tuple[str, ...], *,
             folds: int = 5, seed: int = 0, error_model: str = "full",
             effects: tuple[str, ...] = PHYSICAL_EFFECTS, max_rounds: int = 6,
             progress: Callable[[str], None] | None = None, rot_meas: np.ndarray | None = None,
             rot_weight: float = ORIENTATION_WEIGHT_M, suggest: bool = True) -> Diagnosis:
    """Run the search of the module docstring on training poses.

    Parameters
    ----------
    robot : Robot
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
        Measured points, tracker frame of each pose's station.
    stations : tuple of str
    folds : int
        K of the grouped K-fold CV.
    seed : int
        Seeds the fold assignment.
    error_model : {"full", "rotxyz"}
    effects : tuple of str
        Physical effect types to try.
    max_rounds : int
        At most this many physical effects are added.
    progress : callable, optional
        Called with a line of text at each step.
    rot_meas : ndarray, shape (N, 3, 3), optional
        Measured probe orientations: every fit then also matches them (weighted by
        ``rot_weight`` [m/rad], :data:`manipcal.fitting.ORIENTATION_WEIGHT_M`); scores stay position
        distances.
    suggest : bool
        Also try the explicit-only ripple tables on the selected model and report those that
        pass (``Diagnosis.suggestions``, :func:`ripple_suggestions`).

    Returns
    -------
    Diagnosis
    """
    # The linear algebra here is many small problems (<= 3 N x ~200): BLAS threads only add
    # overhead (measured 40x slower lstsq with 2 threads on a loaded 2-core machine).
    with threadpool_limits(limits=1, user_api="blas"):
        return _diagnose(robot, poses, p_meas, stations, folds, seed, error_model, effects, max_rounds, progress,
                         rot_meas, rot_weight, suggest)


def _diagnose(robot, poses, p_meas, stations, folds, seed, error_model, effects, max_rounds, progress,
              rot_meas, rot_weight, suggest):
    say = progress or (lambda s: None)
    fold = cv_folds(poses.n, folds, seed=seed)
    diag = Diagnosis()
    m_scalar = (3 if rot_meas is None else 6) * poses.n
    meas = {"rot_meas": rot_meas, "rot_weight": rot_weight}

    def linearise(model, x):
        r, J = stacked(model, x, poses, p_meas, **meas)
        return _Linear(r, J, fold)

    # 1. nominal
    nominal = ArmModel(robot, tuple(stations), (), orientation=rot_meas is not None)
    x0, fit0, _ = calibrate_model(nominal, poses, p_meas, **meas)
    free0 = np.ones(len(x0), dtype=bool)
    lin0 = linearise(nominal, x0)
    cv0 = lin0.cv(np.flatnonzero(free0))
    diag.steps.append(Step("nominal", nominal, x0, free0, cv0))
    say(f"nominal: CV error {cv0 * 1e3:.4f} mm")

    # 2. geometry
    geo_effects = geometry_effects(nominal, poses, x0, error_model, rot_meas)
    geo = nominal.with_effects(geo_effects)
    xg0 = np.concatenate([x0, np.zeros(len(geo.space()) - len(x0))])
    ling = linearise(geo, xg0)
    freeg = _free_columns(geo, ling.J)
    colsg = np.flatnonzero(freeg)
    cvg = ling.cv(colsg)
    F, pval = f_test(lin0.rss(np.flatnonzero(free0)), ling.rss(colsg), int(free0.sum()), len(colsg), m_scalar)
    if passes_rule(cvg, cv0, pval):
        xg, _ = fit_model(geo, poses, p_meas, xg0, freeg, **meas)
        ling = linearise(geo, xg)
        cvg = ling.cv(colsg)
        diag.steps.append(Step("geometry", geo, xg, freeg, cvg))
        say(f"geometry: {len(colsg)} parameters, CV error {cvg * 1e3:.4f} mm (F = {F:.1f})")
    else:
        diag.rejected.append({"candidate": "geometry", "effect": "geometry", "joint": None,
                              "reason": _why_rejected(cv0, cvg, pval), "cv_mm": cvg * 1e3, "p_value": pval})

    # 3. physical effects
    present: set[str] = set()
    for _ in range(max_rounds):
        cur = diag.selected
        cands, skipped = physical_candidates(robot, poses, present)
        cands = [c for c in cands if c.name in effects]
        if not cands:
            break
        lin, blocks = _candidates_on_top(cur, cands, linearise)
        P_cur = len(cur.x)
        cur_cols = np.flatnonzero(cur.free)
        rss_cur = lin.rss(cur_cols)
        scored = []
        for c, new, free_t in blocks:
            if new is None:
                scored.append((c, None, None, None, "not identifiable on these poses: folds into the current model"))
                continue
            cols = np.concatenate([cur_cols, new])
            cvt = lin.cv(cols)
            F, pval = f_test(rss_cur, lin.rss(cols), len(cur_cols), len(cols), m_scalar)
            scored.append((c, cvt, F, pval, free_t))
        ok = [s for s in scored if s[1] is not None and passes_rule(s[1], cur.cv_m, s[3])]
        if not ok:
            for c, cvt, F, pval, why in scored:
                reason = why if cvt is None else _why_rejected(cur.cv_m, cvt, pval)
                rec = {"candidate": c.label, "effect": c.name, "joint": c.joint, "reason": reason}
                if cvt is not None:
                    rec.update(cv_mm=cvt * 1e3, p_value=pval)
                diag.rejected.append(rec)
            diag.rejected += skipped
            break
        # the best CV wins, but a smaller candidate within half the acceptance margin of it is
        # preferred (a 6-harmonic transmission can imitate a 1-parameter sag on real data)
        best_cv = min(s[1] for s in ok)
        close = [s for s in ok if s[1] <= best_cv * (1 + MIN_REL_GAIN / 2)]
        c, cvt, F, pval, free_t = min(close, key=lambda s: (int(s[4].sum()), s[1]))
        trial = cur.model.with_effects(list(cur.model.effects) + [c])
        xt0 = np.concatenate([cur.x, np.zeros(len(c.space()))])
        xt, _ = fit_model(trial, poses, p_meas, xt0, free_t, **meas)
        lint = linearise(trial, xt)
        cv_t = lint.cv(np.flatnonzero(free_t))
        name = f"{cur.name} + {c.label}"
        diag.steps.append(Step(name, trial, xt, free_t, cv_t))
        present.add(c.label)
        sl = trial.effect_slices()[-1]
        vals = xt[sl]
        desc = c.describe(vals, robot, poses)
        size = np.sqrt(np.mean(np.sum((lint.J[:, :, sl] @ vals) ** 2, axis=1)))
        diag.findings.append({
            "effect": c.name, "joint": c.joint, "value": desc["value"], "unit": desc["unit"],
            "gain_mm": (cur.cv_m - cv_t) * 1e3,
            "evidence": {"size_mm": size * 1e3, "cv_before_mm": cur.cv_m * 1e3, "cv_after_mm": cv_t * 1e3,
                         "F": F, "p_value": pval,
                         "n_params": int(free_t[P_cur:].sum()), "text": desc["text"]},
        })
        say(f"{c.label}: CV error {cur.cv_m * 1e3:.4f} -> {cv_t * 1e3:.4f} mm (F = {F:.1f}); {desc['text']}")
    if len(diag.steps) > 1 and diag.steps[1].name == "geometry":
        # per-joint geometric findings on the final model, so physical effects do not leak into them
        final = diag.selected
        lin = linearise(final.model, final.x)
        diag.findings = block_findings(final.model, final.x, np.flatnonzero(final.free), lin,
                                       final.cv_m, m_scalar) + diag.findings
    if suggest:
        diag.suggestions = ripple_suggestions(robot, poses, diag.selected, linearise, m_scalar)
        for sug in diag.suggestions:
            say(f"suggested, not applied: {sug['candidate']} (CV error {sug['cv_before_mm']:.4f} -> "
                f"{sug['cv_mm']:.4f} mm)")
    return diag


def ripple_suggestions(robot, poses: PoseSet, cur: Step, linearise, m_scalar: int) -> list[dict]:
    """Joint-angle ripple tables that would pass the rule on top of ``cur``, not applied.

    A ripple table (:class:`manipcal.effects.Ripple`, 4 deg knots) per joint is tried on the
    selected model with the acceptance rule of the module docstring, greedily as the physical
    effects are (the best passing table joins, the others are tried on top of it), on the
    selected model's linearisation (a table is linear in its values). None is added to the
    model: a table holds only inside the joint ranges it was fitted on and corrects
    nothing outside them, and with tens of knots per joint it can stand in for a smooth physical
    effect that the data do not yet separate (on the IPA UR10, tables chosen on series C
    alone absorbed the joint-2 compliance that series B needs). The user adds it explicitly
    (``--effects ...,ripple@j``). On the first 300 poses of the IPA UR10's series C the
    diagnosis selects geometry + compliance@2 (CV 0.426 mm, 0.450 mm on the other 2473 poses)
    and suggests ripple@2, @1, @3 (CV 0.317, 0.218, 0.166 mm): the cause found by hand in
    docs/ur10_findings.md. Fitted as suggested, the other 2473 poses come to 0.186 mm.

    Parameters
    ----------
    robot : Robot
    poses : PoseSet
    cur : Step
        The selected model.
    linearise : callable
        ``(model, x) -> _Linear`` on the diagnosis's folds.
    m_scalar : int
        Scalar residuals of the F-test.

    Returns
    -------
    list of dict, in the order of a greedy search (each table on top of those before it)
    """
    from .effects import Ripple

    present = {e.label for e in cur.model.effects}
    cands = [Ripple(j).prepare(robot, poses) for j in range(1, robot.n_joints + 1)
             if f"ripple@{j}" not in present and Ripple(j).applicable(poses, robot) is None]
    if not cands:
        return []
    lin, found = _candidates_on_top(cur, cands, linearise)
    blocks = [(c, new) for c, new, _ in found if new is not None]
    # greedy, as the physical ladder: the best passing table joins, the rest are tried on top
    cols_in, cv_in = np.flatnonzero(cur.free), cur.cv_m
    rss_in = lin.rss(cols_in)
    out = []
    while blocks:
        scored = []
        for c, new in blocks:
            cols = np.concatenate([cols_in, new])
            cvt, rss_t = lin.cv(cols), lin.rss(cols)
            _, pval = f_test(rss_in, rss_t, len(cols_in), len(cols), m_scalar)
            scored.append((cvt, pval, rss_t, c, new))
        ok = [t for t in scored if passes_rule(t[0], cv_in, t[1])]
        if not ok:
            break
        cvt, pval, rss_t, c, new = min(ok, key=lambda t: t[0])
        lo, hi = np.degrees(c.knots[0]), np.degrees(c.knots[-1])
        gain = 1.0 - cvt / cv_in
        out.append({"candidate": c.label, "effect": c.name, "joint": c.joint,
                    "cv_before_mm": cv_in * 1e3, "cv_mm": cvt * 1e3, "rel_gain": gain,
                    "p_value": pval, "n_params": int(new.size),
                    "text": f"a periodic error of joint {c.joint}'s angle that the selected model "
                            f"does not describe: a {np.degrees(c.step):.0f}-deg table over "
                            f"{lo:.0f}..{hi:.0f} deg lowers the CV error by {100 * gain:.0f} %"
                            + (" on top of the tables above" if out else "")
                            + f"; not applied (it holds only inside that range): add ripple@{c.joint} "
                              "to --effects to fit it"})
        cols_in, cv_in, rss_in = np.concatenate([cols_in, new]), cvt, rss_t
        blocks = [(b, n) for b, n in blocks if b is not c]
    return out


def _why_rejected(cv_before: float, cv_after: float, pval: float) -> str:
    gain = 1 - cv_after / cv_before
    if gain < MIN_REL_GAIN:
        return (f"CV error {cv_before * 1e3:.4f} -> {cv_after * 1e3:.4f} mm "
                f"({gain * 100:+.1f} %), below the {MIN_REL_GAIN * 100:.0f} % needed")
    return f"not significant: F-test p = {pval:.2g} >= {ALPHA:g}"


def block_findings(model: ArmModel, x: np.ndarray, cols: np.ndarray, lin: _Linear, cv_full: float,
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
        if e.name == "joint_offset":
            blocks.append(("joint_offset", e.joint, idx, None))
        elif e.name == "geometry":
            for j in sorted({p.joint for p in e.space()}):
                blocks.append(("geometry", j, np.array([i for i in idx if sp.params[i].joint == j]), None))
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
        size = np.sqrt(np.mean(np.sum((lin.J[:, :, idx] @ vals) ** 2, axis=1)))
        largest = max(np.sqrt(np.mean(np.sum((lin.J[:, :, i] * x[i]) ** 2, axis=1))) for i in idx)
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
