"""What holds the IPA UR10 at 0.44 mm on series C, what the diagnosis rule sees, what orientation adds.

    python -m research.ur10_explore [--only residuals effects rule orientation train_cb] [--plots DIR]

Exploration, not library: reads /work/shared (relative to this file), prints tables (the figures
of docs/ur10_findings.md), writes nothing unless ``--plots DIR`` is given. Same protocol as
``benchmarks.ipa_ur10``: 300 poses of C (``default_rng(0)``) train, the other 2,473 C poses and
all of B are held out. Sections:

* ``residuals``: the residual of the geometric calibration on held-out C against every candidate
  cause: joint angles (k-nearest-neighbour predictability of the residual vector from subsets of
  joints; best single harmonic per joint), pose order (lag correlation, drift by row blocks),
  temperature, tracker std columns, probe orientation / line-of-sight incidence, approach
  direction (backlash), wrist and elbow configuration, distance from the base;
* ``effects``: held-out C and B for effect lists fitted explicitly (compliance of one or several
  joints, the mass part, transmission harmonics, backlash, high-order cyclic bands, the learned
  effect, ripple tables in one stage or two, knot spacing);
* ``rule``: the CV gain of compliance@2 under the diagnosis' grouped folds, under folds that hold
  out a range of q2 (extrapolation), and after the ripple is modelled;
* ``orientation``: the measured probe orientation against the calibrated model's, and whether its
  residual carries the position error;
* ``train_cb``: training on C + B.
~3 min in all on 2 cores.
"""
from __future__ import annotations

# the benchmarks' shared pieces (thread limits, the UR10 data sets)
from benchmarks import bench_common  # noqa: F401,I001  (first: the thread limits)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np
import pinocchio as pin
from sklearn.linear_model import RidgeCV
from sklearn.model_selection import KFold, cross_val_predict
from sklearn.neighbors import KNeighborsRegressor

from manipcal.arm.calibration import Calibration
from manipcal.diagnosis.search import MIN_REL_GAIN, cv_folds
from manipcal.arm.fitting import stacked
from manipcal.arm.learned import base_residual
from manipcal.pipeline.run import _fit_learned

from benchmarks import ur10_common as uc

SECTIONS = ("residuals", "effects", "rule", "orientation", "train_cb")


class Setup:
    """Robot, series, the seed-0 split and the geometric calibration with its held-out residual."""

    def __init__(self):
        self.robot = uc.ur10()
        self.C, self.B = uc.load_series("C"), uc.load_series("B")
        tr, te = uc.train_split(self.C.data.n)
        self.train, self.held = self.C.subset(tr), self.C.subset(te)
        self.geo = self.fit("geometry")
        self.r = base_residual(self.geo.model, self.geo.x, self.held.poses, self.held.p)  # (N, 3) m, base
        self.Jq = joint_jacobian(self.geo, self.held)

    def fit(self, labels, extra=(), rot=False, train=None):
        t = train or self.train
        return uc.fit_labels(self.robot, t.poses, t.p, t.stations, labels, extra,
                             rot_meas=t.data.rot if rot else None)

    def scores(self, cal) -> str:
        ec, eb = uc.errors_mm(cal, self.held), uc.errors_mm(cal, self.B)
        return f"C {ec.mean():.3f} / {ec.max():.2f}   B {eb.mean():.3f} / {eb.max():.2f}"


def joint_jacobian(cal: Calibration, s: uc.Series, h: float = 1e-6) -> np.ndarray:
    """d p_base / d q of the calibrated model by central differences, (N, 3, n) [m/rad]
    (h = 1 urad: truncation ~h^2 x 1 m, round-off ~1e-16 / h; both far below 1 nm)."""
    q = s.poses.q
    out = np.empty((len(q), 3, q.shape[1]))
    for j in range(q.shape[1]):
        d = np.zeros(q.shape[1])
        d[j] = h
        out[:, :, j] = (cal.predict(q + d, frame="base") - cal.predict(q - d, frame="base")) / (2 * h)
    return out


def knn_score(X: np.ndarray, r: np.ndarray, k: int = 8) -> float:
    """Mean |r - prediction| [same unit as r] of a distance-weighted kNN regression from X, 5-fold."""
    X = (X - X.mean(0)) / X.std(0)
    pred = cross_val_predict(KNeighborsRegressor(k, weights="distance"), X, r, cv=KFold(5, shuffle=True, random_state=0))
    return float(np.linalg.norm(r - pred, axis=1).mean())


def best_harmonics(r, Jq, q, joint, orders=range(1, 41), top=3):
    """Share of the residual's sum of squares explained by one harmonic pair of q_joint, best first."""
    rss0 = np.sum(r ** 2)
    out = []
    for k in orders:
        A = np.stack([Jq[:, :, joint] * np.sin(k * q[:, joint])[:, None],
                      Jq[:, :, joint] * np.cos(k * q[:, joint])[:, None]], axis=2).reshape(-1, 2)
        c, *_ = np.linalg.lstsq(A, r.ravel(), rcond=None)
        out.append((1 - np.sum((r.ravel() - A @ c) ** 2) / rss0, k, float(np.hypot(*c))))
    return sorted(out, reverse=True)[:top]


def section_residuals(S: Setup, plots: Path | None) -> None:
    r_mm, q = S.r * 1e3, S.held.poses.q
    e = np.linalg.norm(r_mm, axis=1)
    print(f"geometry model, held-out C residual: mean {e.mean():.3f} mm (2473 poses)")

    print("\n-- joint angles: kNN (k=8) prediction of the 3-D residual from subsets of the joints, 5-fold")
    print(f"   no model: {e.mean():.3f} mm")
    m, d = S.robot.model, S.robot.model.createData()
    elbow = np.empty((len(q), 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(m, d, qk)
        elbow[k] = d.oMi[3].translation
    subsets = {"q1": [0], "q2": [1], "q3": [2], "q4..q6": [3, 4, 5], "q1,q2": [0, 1], "q1,q2,q3": [0, 1, 2],
               "all six (sin, cos)": None}
    for name, cols in subsets.items():
        X = np.column_stack([np.sin(q), np.cos(q)]) if cols is None else q[:, cols]
        print(f"   from {name:20s}: {knn_score(X, r_mm):.3f} mm")
    print(f"   from the elbow position  : {knn_score(elbow, r_mm):.3f} mm")
    print("   best single harmonic pair per joint (share of residual sum of squares, order k, amplitude mrad;"
          " joints 5, 6 move the probe too little for the amplitude to mean anything):")
    for j in range(4):
        top = best_harmonics(S.r, S.Jq, q, j)
        print(f"     joint {j + 1}: " + ", ".join(f"k={k} {f * 100:.1f} % {a * 1e3:.2f}" for f, k, a in top))

    print("\n-- pose order (the file is in measurement order)")
    rows = S.held.data.rows
    pos = {int(t): i for i, t in enumerate(rows)}
    for lag in (1, 2, 5, 10):
        a = np.array([i for i, t in enumerate(rows) if int(t) + lag in pos])
        b = np.array([pos[int(rows[i]) + lag] for i in a])
        c = np.mean([np.corrcoef(r_mm[a, k], r_mm[b, k])[0, 1] for k in range(3)])
        print(f"   lag {lag:2d} rows: correlation of residual components {c:+.3f} ({len(a)} pairs)")
    blocks = np.array_split(np.arange(len(rows)), 6)
    print("   mean error by sixth of the file: " + ", ".join(f"{e[b].mean():.3f}" for b in blocks))
    mean_vec = [np.linalg.norm(r_mm[b].mean(0)) for b in blocks]
    print("   |mean residual vector| by sixth (drift would show here): " + ", ".join(f"{v:.3f}" for v in mean_vec))

    print("\n-- temperature")
    t = S.held.poses.temp_c
    for v in np.unique(t):
        msk = t == v
        print(f"   {v:.4f} C: {msk.sum():4d} poses, mean {e[msk].mean():.3f} mm, |mean vector| "
              f"{np.linalg.norm(r_mm[msk].mean(0)):.3f} mm")

    print("\n-- tracker std columns")
    sd = np.linalg.norm(S.held.position_std, axis=1) * 1e3
    print(f"   |std| median {np.median(sd):.4f} mm, max {sd.max():.4f}; corr(|std|, error) "
          f"{np.corrcoef(sd, e)[0, 1]:+.3f}; error of the 10 % noisiest {e[sd > np.percentile(sd, 90)].mean():.3f} "
          f"vs the rest {e[sd <= np.percentile(sd, 90)].mean():.3f}")

    print("\n-- probe orientation and line of sight")
    R = S.held.data.rot
    sight = S.held.p / np.linalg.norm(S.held.p, axis=1)[:, None]
    for k, ax in enumerate("xyz"):
        inc = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ni,ni->n", R[:, :, k], sight)), 0, 1)))
        print(f"   angle of probe {ax} axis to the line of sight: {inc.min():.0f}..{inc.max():.0f} deg, "
              f"corr with error {np.corrcoef(inc, e)[0, 1]:+.3f}")
    dist = np.linalg.norm(S.held.p, axis=1)
    print(f"   tracker distance {dist.min():.2f}..{dist.max():.2f} m, corr with error {np.corrcoef(dist, e)[0, 1]:+.3f}")
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
    print(f"   probe z tilt from tracker z: {tilt.min():.0f}..{tilt.max():.0f} deg, corr {np.corrcoef(tilt, e)[0, 1]:+.3f}")

    print("\n-- approach direction (backlash): residual along each joint's motion [mrad], by direction")
    dirn = S.held.poses.direction
    for j in range(6):
        Jj = S.Jq[:, :, j]
        proj = np.einsum("ni,ni->n", Jj, S.r) / np.maximum(np.einsum("ni,ni->n", Jj, Jj), 1e-12)
        lever = np.linalg.norm(Jj, axis=1) > 0.2  # only poses where joint j moves the probe >= 0.2 m/rad
        p, n_ = proj[lever & (dirn[:, j] > 0)], proj[lever & (dirn[:, j] < 0)]
        if len(p) > 10 and len(n_) > 10:
            diff = p.mean() - n_.mean()
            se = np.sqrt(p.var() / len(p) + n_.var() / len(n_))
            print(f"   joint {j + 1}: +dir {p.mean() * 1e3:+.4f} ({len(p)}), -dir {n_.mean() * 1e3:+.4f} ({len(n_)}), "
                  f"difference {diff * 1e3:+.4f} +- {se * 1e3:.4f} mrad")
        else:
            print(f"   joint {j + 1}: lever below 0.2 m/rad on most poses")

    print("\n-- configuration and reach")
    qd = np.degrees(q)
    print(f"   elbow q3 {qd[:, 2].min():.0f}..{qd[:, 2].max():.0f} deg, wrist q5 {qd[:, 4].min():.0f}..{qd[:, 4].max():.0f}"
          " deg: one elbow and one wrist branch in all of C")
    reach = np.linalg.norm(S.geo.predict(q, frame="base")[:, :2], axis=1)
    qs = np.percentile(reach, [0, 25, 50, 75, 100])
    for a, b in zip(qs[:-1], qs[1:]):
        msk = (reach >= a) & (reach <= b)
        print(f"   horizontal reach {a:.2f}..{b:.2f} m: mean error {e[msk].mean():.3f} mm")

    if plots:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 3, figsize=(16, 5))
        for k in range(3):
            sc = ax[k].scatter(qd[:, 0], qd[:, 1], c=r_mm[:, k], s=6, cmap="coolwarm", vmin=-0.8, vmax=0.8)
            ax[k].set_xlabel("q1 [deg]")
            ax[k].set_ylabel("q2 [deg]")
            ax[k].set_title(f"held-out C residual {'xyz'[k]} (base) [mm], geometry model")
        fig.colorbar(sc, ax=ax)
        plots.mkdir(parents=True, exist_ok=True)
        fig.savefig(plots / "ur10_findings_residual_q1q2.png", dpi=60)
        fig, ax = plt.subplots(1, 3, figsize=(16, 4))
        for j in range(3):
            Jj = S.Jq[:, :, j]
            proj = np.einsum("ni,ni->n", Jj, S.r) / np.einsum("ni,ni->n", Jj, Jj)
            ax[j].scatter(qd[:, j], proj * 1e3, s=2, alpha=0.5)
            ax[j].set_ylim(-1.5, 1.5)
            ax[j].set_xlabel(f"q{j + 1} [deg]")
            ax[j].set_ylabel("residual along the joint's motion [mrad]")
        fig.tight_layout()
        fig.savefig(plots / "ur10_findings_ripple.png", dpi=60)
        print(f"\n   plots: {plots / 'ur10_findings_residual_q1q2.png'}, {plots / 'ur10_findings_ripple.png'}")


def section_effects(S: Setup) -> None:
    print("effects fitted explicitly on the 300 C poses (positions only unless said): "
          "held-out C mean / max, B mean / max [mm]")
    T = uc.JointTable
    step = float(np.deg2rad(uc.RIPPLE_STEP_DEG))
    runs = [
        ("geometry", "geometry", ()),
        ("geometry + compliance@2", "geometry,compliance@2", ()),
        ("geometry + compliance@2+mass (both parts)", "geometry,compliance@2+all", ()),
        ("geometry + compliance@2,3", "geometry,compliance@2,compliance@3", ()),
        ("geometry + compliance@2,3,4", "geometry,compliance@2,compliance@3,compliance@4", ()),
        ("geometry + compliance@2, probe payload column", "geometry", (uc.payload_compliance(S.robot, 2),)),
        ("geometry + transmission@1 (k=1..3)", "geometry,transmission@1", ()),
        ("geometry + transmission@2 (k=1..3)", "geometry,transmission@2", ()),
        ("geometry + compliance@2 + transmission@1,2,3", "geometry,compliance@2,transmission@1,transmission@2,transmission@3", ()),
        ("geometry + compliance@2 + backlash (all joints)", "geometry,compliance@2,backlash", ()),
        ("geometry + cyclic j1 k=10-14, j2 k=18-22", "geometry",
         (uc.Cyclic(1, tuple(range(10, 15))), uc.Cyclic(2, tuple(range(18, 23))))),
        ("geometry + cyclic j1 k=12, j2 k=20, j3 k=18", "geometry",
         (uc.Cyclic(1, (12,)), uc.Cyclic(2, (20,)), uc.Cyclic(3, (18,)))),
        ("geometry + compliance@2 + tables j1-3, one stage, no detrend", "geometry,compliance@2",
         tuple(T(j, step, -1, trim=0.0, min_support=uc.MIN_SUPPORT) for j in uc.RIPPLE_JOINTS)),
        ("geometry + compliance@2 + tables j1-3, one stage, detrend 1", "geometry,compliance@2",
         tuple(T(j, step, 1, trim=0.0, min_support=uc.MIN_SUPPORT) for j in uc.RIPPLE_JOINTS)),
    ]
    for name, labels, extra in runs:
        t0 = time.perf_counter()
        cal = S.fit(labels, extra)
        print(f"   {name:64s} {S.scores(cal)}  ({time.perf_counter() - t0:.1f} s)", flush=True)
    base = S.fit("geometry,compliance@2", rot=True)
    print(f"   {'geometry + compliance@2, orientations fitted':64s} {S.scores(base)}")
    for joints in ((1,), (2,), (3,), (1, 2), (1, 2, 3), (1, 2, 3, 4, 5, 6)):
        cal = uc.add_ripple_tables(base, S.train.poses, S.train.p, joints)
        print(f"   {'  + two-stage tables j' + ','.join(map(str, joints)) + f' ({uc.RIPPLE_STEP_DEG:g} deg)':64s} {S.scores(cal)}")
    for step_deg in (2.0, 3.0, 6.0, 8.0, 12.0):
        cal = uc.add_ripple_tables(base, S.train.poses, S.train.p, step_deg=step_deg)
        print(f"   {f'  + two-stage tables j1-3, {step_deg:g} deg knots':64s} {S.scores(cal)}")
    for det in (-1, 0, 3):
        cal = uc.add_ripple_tables(base, S.train.poses, S.train.p, detrend=det)
        print(f"   {f'  + two-stage tables j1-3, detrend {det}':64s} {S.scores(cal)}")
    for trim in (0.0, 0.05):
        cal = uc.add_ripple_tables(base, S.train.poses, S.train.p, trim=trim)
        print(f"   {f'  + two-stage tables j1-3, trim {trim:g}':64s} {S.scores(cal)}")
    for extra in ("backlash@3", "backlash"):
        cal = uc.add_ripple_tables(S.fit("geometry,compliance@2," + extra, rot=True), S.train.poses, S.train.p)
        print(f"   {'geometry + compliance@2 + ' + extra + ', orientations, + tables':64s} {S.scores(cal)}")
    # the learned effect ("Reduced Error Model for Learning-based Calibration of Serial
    # Manipulators" polynomial model) on top, as `--effects geometry,compliance@2,learned`
    pos = S.fit("geometry,compliance@2")
    learned = _fit_learned(S.robot, pos.model, pos.x, S.train.poses, S.train.p, 0, lambda s: None)
    print(f"   {'geometry + compliance@2 + learned (as the CLI: the reduced-error-model paper, degree 2)':64s} "
          f"{S.scores(Calibration(pos.model, pos.x, learned=learned))}")
    e = learned.error_parameters(S.held.poses.q)
    print(f"     its error functions reach {np.abs(e).max():.3g} (m or rad) on held-out C: rigid error frames "
          "(rotation='svd') turn that into tens of mm")
    lin = learned.set_params(rotation="linear")
    print(f"   {'  the same with rotation=linear (first-order frames)':64s} "
          f"{S.scores(Calibration(pos.model, pos.x, learned=lin))}")


def cv_mm(model, x, poses, p, folds, cols=None, rot=None) -> float:
    """Mean held-out position error [mm] of the linearised refit in each fold (the diagnosis' CV)."""
    r, J = stacked(model, x, poses, p, rot_meas=rot)
    cols = np.arange(J.shape[2]) if cols is None else cols
    errs = np.empty(poses.n)
    for f in np.unique(folds):
        tr, te = folds != f, folds == f
        A = J[tr][:, :, cols].reshape(-1, len(cols))
        dx = np.linalg.lstsq(A, -r[tr].ravel(), rcond=None)[0]
        errs[te] = np.linalg.norm((r[te] + J[te][:, :, cols] @ dx)[:, :3], axis=1)
    return float(errs.mean() * 1e3)


def section_rule(S: Setup) -> None:
    from manipcal.diagnosis.search import free_columns

    t = S.train
    q2 = t.poses.q[:, 1]
    grouped = cv_folds(t.poses.n, 5, seed=0)
    by_q2 = np.digitize(q2, np.quantile(q2, [0.2, 0.4, 0.6, 0.8]))
    print("CV error of the 300 training poses [mm], linearised refit per fold (as the diagnosis)")
    print(f"   {'model':52s} {'grouped blocks':>15s} {'q2 fifths held out':>19s}")
    rows = {}
    for name, labels, extra, rot in [
        ("geometry", "geometry", (), False),
        ("geometry + compliance@2", "geometry,compliance@2", (), False),
        ("geometry, orientations", "geometry", (), True),
        ("geometry + compliance@2, orientations", "geometry,compliance@2", (), True),
    ]:
        cal = S.fit(labels, extra, rot=rot)
        _, J = stacked(cal.model, cal.x, t.poses, t.p)
        cols = np.flatnonzero(free_columns(cal.model, J))
        rr = t.data.rot if rot else None
        rows[name] = (cv_mm(cal.model, cal.x, t.poses, t.p, grouped, cols, rr),
                      cv_mm(cal.model, cal.x, t.poses, t.p, by_q2, cols, rr))
        print(f"   {name:52s} {rows[name][0]:15.4f} {rows[name][1]:19.4f}")
    # with the ripple modelled (two-stage tables refitted inside each fold with everything else)
    for rot in (False, True):
        for lab in ("geometry", "geometry,compliance@2"):
            cal = S.fit(lab, rot=rot)
            cal = uc.add_ripple_tables(cal, t.poses, t.p)
            _, J = stacked(cal.model, cal.x, t.poses, t.p)
            cols = np.flatnonzero(free_columns(cal.model, J))
            rr = t.data.rot if rot else None
            name = ("geometry" if lab == "geometry" else "geometry + compliance@2") + " + tables" + (", orientations" if rot else "")
            # q2 fifths: not with tables (a held-out fifth leaves its knots without data; the
            # detrend constraint then fills them from the other knots: not a test of anything)
            rows[name] = (cv_mm(cal.model, cal.x, t.poses, t.p, grouped, cols, rr), np.nan)
            print(f"   {name:52s} {rows[name][0]:15.4f} {'n/a':>19s}")
    print(f"   relative CV gain of compliance@2 (rule: >= {MIN_REL_GAIN * 100:.0f} %):")
    for a, b in [("geometry", "geometry + compliance@2"), ("geometry, orientations", "geometry + compliance@2, orientations"),
                 ("geometry + tables", "geometry + compliance@2 + tables"),
                 ("geometry + tables, orientations", "geometry + compliance@2 + tables, orientations")]:
        g = [(1 - rows[b][k] / rows[a][k]) * 100 for k in range(2)]
        print(f"     {a:40s} grouped {g[0]:+.1f} %" + ("" if np.isnan(g[1]) else f", q2 fifths {g[1]:+.1f} %"))


def section_orientation(S: Setup) -> None:
    """Measured probe orientation against the calibrated model's, positions-only and orientation fits."""
    from manipcal.arm.model import ArmModel
    from manipcal.arm.fitting import initial_probe_rotation

    for labels, rot in (("geometry", False), ("geometry", True), ("geometry,compliance@2", True)):
        cal = S.fit(labels, rot=rot)
        vals = cal.values()
        model, x = cal.model, cal.x
        if not rot:  # add a probe rotation to the positions-only model, fitted in closed form on training poses
            model = ArmModel(model.robot, model.stations, model.effects, orientation=True)
            x = np.concatenate([x[: model.tool_slice.stop], np.zeros(3), x[model.tool_slice.stop:]])
            x = initial_probe_rotation(model, S.train.poses, x, S.train.data.rot)
        R, _ = model.evaluate_orientation(x, S.held.poses)
        w = np.array([pin.log3(a.T @ b) for a, b in zip(S.held.data.rot, R)])  # (N, 3) rad, measured -> model
        ang = np.degrees(np.linalg.norm(w, axis=1))
        r = base_residual(cal.model, cal.x, S.held.poses, S.held.p) * 1e3
        e = np.linalg.norm(r, axis=1)
        how = "positions + orientations" if rot else "positions only"
        print(f"{labels}, fitted on {how}: held-out C position {e.mean():.3f} mm, orientation {ang.mean():.4f} deg "
              f"mean / {ang.max():.3f} max (tracker std median "
              f"{np.degrees(np.median(np.linalg.norm(S.held.euler_std, axis=1))):.4f} deg)")
        print("   wrist parameters: " + ", ".join(f"{k} {vals[k] * (1e3 if k.startswith('e5_t') else 1):+.4g}"
                                               + (" mm" if k.startswith("e5_t") else " rad")
                                               for k in ("offset5", "e5_tx", "e5_tz", "e5_rx") if k in vals))
        print(f"   corr(|orientation error|, |position error|) {np.corrcoef(ang, e)[0, 1]:+.3f}")
        X = np.column_stack([w, np.sin(S.held.poses.q), np.cos(S.held.poses.q)])
        pred = cross_val_predict(RidgeCV(alphas=np.logspace(-6, 2, 9)), X, r, cv=KFold(5, shuffle=True, random_state=0))
        X0 = X[:, 3:]
        pred0 = cross_val_predict(RidgeCV(alphas=np.logspace(-6, 2, 9)), X0, r, cv=KFold(5, shuffle=True, random_state=0))
        print(f"   position residual from (orientation residual, sin/cos q), linear 5-fold: {e.mean():.3f} -> "
              f"{np.linalg.norm(r - pred, axis=1).mean():.3f} mm (from sin/cos q alone: "
              f"{np.linalg.norm(r - pred0, axis=1).mean():.3f}); kNN from the orientation residual alone: "
              f"{knn_score(w, r):.3f} mm")


def section_train_cb(S: Setup) -> None:
    tr_b, te_b = uc.train_split(S.B.data.n, 300, 0)
    Bt, Bh = S.B.subset(tr_b), S.B.subset(te_b)
    both = uc.Series("C+B", uc.TrackerData(**{f: (np.concatenate([getattr(S.train.data, f), getattr(Bt.data, f)])
                                                  if isinstance(getattr(S.train.data, f), np.ndarray)
                                                  else getattr(S.train.data, f))
                                              for f in ("q", "p", "station", "temp_c", "rot", "direction", "source", "rows")}),
                     uc.PoseSet(q=np.concatenate([S.train.poses.q, Bt.poses.q]),
                                station=np.concatenate([S.train.poses.station, Bt.poses.station]),
                                temp_c=np.concatenate([S.train.poses.temp_c, Bt.poses.temp_c]),
                                direction=np.concatenate([S.train.poses.direction, Bt.poses.direction])),
                     S.train.stations, None, None)
    print("trained on 300 C + 300 B (both seed 0): held-out C (2473) and the other 1195 B poses [mm]")
    for name, labels, rot in [("geometry", "geometry", False), ("geometry + compliance@2", "geometry,compliance@2", False),
                              ("geometry + compliance@2+all", "geometry,compliance@2+all", False),
                              ("geometry + compliance@2,3", "geometry,compliance@2,compliance@3", False),
                              ("geometry + compliance@2, orientations", "geometry,compliance@2", True)]:
        cal = S.fit(labels, rot=rot, train=both)
        tab = uc.add_ripple_tables(cal, both.poses, both.p)
        for nm, c in ((name, cal), (name + " + tables", tab)):
            ec, eb = uc.errors_mm(c, S.held), uc.errors_mm(c, Bh)
            print(f"   {nm:56s} C {ec.mean():.3f} / {ec.max():.2f}   B {eb.mean():.3f} / {eb.max():.2f}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    ap.add_argument("--plots", type=Path, default=None, help="folder for the residual plots")
    args = ap.parse_args(argv)
    if not (uc.DATA_DIR / uc.SERIES_FILES["C"]).exists():
        print(f"IPA data not found under {uc.DATA_DIR.resolve()}", file=sys.stderr)
        return 2
    S = Setup()
    for name in args.only:
        t0 = time.perf_counter()
        print(f"\n=== {name} ===")
        if name == "residuals":
            section_residuals(S, args.plots)
        else:
            {"effects": section_effects, "rule": section_rule, "orientation": section_orientation,
             "train_cb": section_train_cb}[name](S)
        print(f"({name}: {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
