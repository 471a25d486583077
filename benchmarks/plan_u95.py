#!/usr/bin/env python
"""Issue 15: planned poses and the u95 radius, measured.

Sections (``--only a,b``; results merged section by section into ``results/plan_u95.json``):

* ``iiwa``: simulated iiwa, hidden compliance on joints 2 and 4 (``real_data_diagnosis.
  compliant_spec``), q3 held at 0. ``manipcal plan --fix 3=0 --poses 20`` (library call, seed
  = the scenario seed) against the simulator's own 20 random poses, each calibrated by the
  default ``calibrate --test-fraction 0`` (the diagnosis) and scored on the simulator's 600
  random held-out poses: mean distance error / noise floor (mean distance between the
  noise-free and the measured held-out points). Target: planned <= 1.3x, every seed. Beside it,
  per seed, where the error comes from: ``predicted_ratio`` (the plan's own linear prediction,
  held-out RMS over the noise's), ``plan_model_ratio`` (the plan's model, its effects, fitted
  on the planned poses as a MAP at the stated priors and the simulator's noise: what the
  design assumed) and the diagnosis's selection with its prior weight, noise and decisions.
  Rows are merged by seed (``--seeds 30 31`` adds to the rows of other seeds), each with its
  commit.
* ``panda``: ``plan --urdf panda --poses 30``: every pose checked again, on a fresh collision
  model built from the Panda's collision meshes and its SRDF, inside the limits less the margin,
  flange above z = 0.
* ``u95sim``: simulated iiwa, compliant (as above, q3 free) and geometric (SimSpec defaults),
  default calibrate on 100 poses, ``Calibration.u95`` on 600 held-out poses: share of measured
  points within their u95. Target 90-99 %.
* ``ur10``: IPA UR10, default calibrate on 300 random poses of series C (seeds as
  ``real_data_diagnosis``), u95 on the rest of C and on series B.
* ``timing``: wall time of ``make_plan`` for 20 and 50 poses (iiwa, default options), best of 3.

``--n N`` (iiwa): N planned and N random poses instead of 20 (held-out poses N .. N + 599 of the
same seed's draw: the true robot is the same at every N, its tool, tracker and held-out poses are
drawn after the N training poses and differ). Each calibration's row carries ``floor``: the
planning model's linear figures on its poses (its default effects are the hidden ones) (:func:`design_floor`: the
parameters the data determine, ``P_eff``, and the design-point floor ``sqrt(1 + P_eff / 3N)``).
Rows are merged by (seed, N).

``python -m benchmarks.plan_u95 [--only iiwa,panda,u95sim,ur10,timing] [--seeds 0 1 2 3 4] [--n 20] [--table]``
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from benchmarks import real_data_diagnosis as rdd
from manipcal.effects.effect import PoseSet
from manipcal.arm.plan import CollisionChecker, joint_bounds, make_plan, tip_heights
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec, simulate

RESULTS = bc.REPO / "benchmarks" / "results" / "plan_u95.json"
N_PLAN = 20
N_TEST = 600


def _say(sec, row):
    print(f"[{sec}] " + json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()
                                      if k not in ("std",)}), flush=True)


def plan_model_ratio(robot, plan, cols, truth, train, test, noise_m) -> float:
    """The plan's model fitted on the training poses as the design assumed (MAP at the stated
    priors, noise ``noise_m`` per axis, positions only), held-out mean error / noise floor."""
    from manipcal.arm.model import ArmModel
    from manipcal.diagnosis.search import geometry_effects
    from manipcal.effects.effect import PoseSet
    from manipcal.arm.fitting import calibrate_model, fit_model, prior_sigma
    from manipcal.core.identify import Prior, identifiability
    from manipcal.pipeline.run import per_joint_effects

    def poses(idx):
        return PoseSet(q=cols["q"][idx], station=np.zeros(len(idx), dtype=int), temp_c=cols["temp_c"][idx],
                       direction=cols["direction"][idx])

    tr, te, p_tr = poses(train), poses(test), cols["p"][train]
    nominal = ArmModel(robot, ("0",), ())
    x0, _, _ = calibrate_model(nominal, tr, p_tr)
    eff = geometry_effects(nominal, te, x0)      # the components the workspace determines
    eff += per_joint_effects(robot, tr, [e for e in plan.summary["effects"] if e.startswith("compliance")], eff)
    model = nominal.with_effects(eff)
    x = np.concatenate([x0, np.zeros(len(model.space()) - len(x0))])
    _, J = model.evaluate(x, te)
    free = np.zeros(len(x), dtype=bool)
    free[identifiability(J.reshape(-1, len(x)), model.space(), groups=model.groups()).kept] = True
    x, _ = fit_model(model, tr, p_tr, x, free, prior=Prior(prior_sigma(model), noise_m))
    p, _ = model.evaluate(x, te, jacobian=False)
    err = np.linalg.norm(p - cols["p"][test], axis=1).mean()
    return float(err / np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean())


def design_floor(robot, q_design, q_work, effects, noise_m, scales=(1.0,)) -> dict:
    """Linear figures of a design of ``effects`` on the poses ``q_design``, over the workspace ``q_work``.

    The planning model of ``effects`` (:func:`manipcal.arm.plan.planning_model`, its identifiable
    parameters on ``q_work``), whitened by its priors ``D`` and the noise ``noise_m`` per axis
    (rows ``R = J D / sigma``, 3 a pose). At prior weight ``g`` (the diagnosis's ``prior_scale``:
    prior sigmas ``D / g``; ``g = 1`` the plan's) the hat matrix of the MAP fit has the trace
    ``P_eff(g) = sum_k lam_k / (lam_k + g^2)`` (``lam`` the eigenvalues of ``R^T R``): the
    parameters the data, not the priors, determine. The fitted points' error variance averaged over
    the design's own 3N coordinates is ``sigma^2 P_eff / (3N)`` (Seber & Lee, "Linear Regression
    Analysis", 2003: the trace of the hat matrix is its rank), so a new measurement there is off
    by ``sqrt(1 + P_eff / (3N))`` noise floors (RMS); ``predicted`` is the same over ``q_work``
    (``tr(W M^-1)``, as ``make_plan``'s prediction); ``p_within_1.3`` and ``ratio_5_95`` its
    spread: one calibration's held-out MSE is ``3 sigma^2 + d^T W d`` with ``d ~ N(0, M^-1)``
    (20,000 draws), so they say how often one design of this kind lands within 1.3x.

    Returns
    -------
    dict
        ``P``, ``predicted``, ``p_within_1.3``, ``ratio_5_95`` (g = 1) and per scale ``P_eff`` and ``design_points`` (the RMS ratio).
    """
    from manipcal.arm.plan import build_design, planning_model

    model = planning_model(robot, PoseSet(q=q_work, station=np.zeros(len(q_work), dtype=int)), effects)
    design, _ = build_design(model, np.vstack([q_work, q_design]), noise_m)
    R = design.rows[len(q_work):].reshape(-1, len(design.names))
    lam = np.clip(np.linalg.eigvalsh(R.T @ R), 0.0, None)
    rank = int(np.linalg.matrix_rank(R / np.linalg.norm(R, axis=0)))   # unit columns: units do not matter
    design.rows = design.rows[: len(q_work)]
    M = design.information(design.rows[:0]) + R.T @ R
    # one calibration's held-out MSE is noise + d^T W d, d ~ N(0, M^-1) (the posterior): its
    # distribution, not only its mean tr(W M^-1), says how often a single design lands within 1.3x
    L = np.linalg.cholesky(design.posterior(M))
    mu = np.clip(np.linalg.eigvalsh(L.T @ design.W @ L), 0.0, None)
    z2 = np.random.default_rng(0).standard_normal((20000, len(mu))) ** 2
    ratio = np.sqrt(1.0 + z2 @ mu / (3 * noise_m ** 2))
    out = {"P": len(design.names), "n_rows": int(R.shape[0]),
           "predicted": float(np.sqrt(1.0 + design.mse(M) / (3 * noise_m ** 2))),
           "p_within_1.3": float(np.mean(ratio <= 1.3)), "ratio_5_95": np.percentile(ratio, [5, 95]).tolist()}
    for g in scales:
        p_eff = float(np.sum(lam / (lam + g ** 2))) if g > 0 else float(rank)   # g -> 0: the rank
        out[f"g={g:g}"] = {"P_eff": p_eff, "design_points": float(np.sqrt(1.0 + p_eff / R.shape[0]))}
    return out


def bench_iiwa(seeds, old_rows=(), n_plan: int = N_PLAN) -> dict:
    robot = load_robot("iiwa7")
    commit = bc.machine()["git"]
    rows = [r for r in old_rows if (r.get("seed"), r.get("n_plan", N_PLAN)) not in {(s, n_plan) for s in seeds}]
    for seed in seeds:
        spec = dataclasses.replace(rdd.compliant_spec(robot, n_plan + N_TEST, seed), q_fixed={3: 0.0})
        cols_r, truth_r = simulate(robot, spec)
        t0 = time.perf_counter()
        plan = make_plan(robot, n_plan, fixed={3: 0.0}, seed=seed)
        t_plan = time.perf_counter() - t0
        q = cols_r["q"].copy()
        q[:n_plan] = plan.q      # same true robot, tracker, noise stream and held-out poses
        cols_p, truth_p = simulate(robot, spec, q=q)
        pr = plan.summary["predicted"]
        train, test = np.arange(n_plan), np.arange(n_plan, n_plan + N_TEST)
        row = {"seed": seed, "n_plan": n_plan, "plan_s": t_plan,
               "hidden": {str(j): c for j, c in spec.compliance.items()},
               "predicted": pr, "predicted_ratio": pr["plan_heldout_rms_mm"] / pr["noise_floor_rms_mm"],
               "plan_model_ratio": plan_model_ratio(robot, plan, cols_p, truth_p, train, test, spec.noise_m),
               "load": bc.load(), "git": commit}
        for name, cols, truth in (("planned", cols_p, truth_p), ("random", cols_r, truth_r)):
            res, wall, err = rdd.calibrate(robot, rdd.sim_data(cols, train), test_fraction=0)
            if err:
                row[name] = {"error": err}
                continue
            mean_mm, ratio = rdd.held_out_ratio(res.calibration, cols, truth, test)
            # beside it: the held-out poses the plan could have chosen (flange above the floor)
            up = test[tip_heights(robot, cols["q"][test]) > 0]
            _, ratio_up = rdd.held_out_ratio(res.calibration, cols, truth, up)
            row[name] = {"ratio": ratio, "test_mean_mm": mean_mm, "selected": res.report["selected"],
                         "ratio_flange_above_floor": ratio_up, "n_above_floor": int(len(up)), "wall_s": wall,
                         "prior_scale": res.report["prior"]["scale_sigmas"],
                         "noise_sigma_mm": res.report["prior"]["noise_sigma_mm"],
                         "decisions": {d["effect"]: d["status"] for d in res.report["decisions"]
                                       if d["status"] != "left out"}}
            # the floor: the planning model (its default effects are the hidden ones: geometry, the
            # stiffness and mass part of joints 2 and 4) on these poses, at the plan's prior weight
            # (1), none (0) and the one the diagnosis chose
            scales = sorted({0.0, 1.0, float(res.report["prior"]["scale_sigmas"])})
            row[name]["floor"] = design_floor(robot, cols["q"][train], cols["q"][test], None, spec.noise_m, scales)
        rows.append(row)
        _say("iiwa", {"seed": seed, "predicted": row["predicted_ratio"], "plan_model": row["plan_model_ratio"],
                      **{f"{k}{suffix}": row[k].get(key) for k in ("planned", "random")
                         for suffix, key in (("", "ratio"), ("_above_floor", "ratio_flange_above_floor"))},
                      "selected": row["planned"].get("selected")})
    rows.sort(key=lambda r: (r.get("n_plan", N_PLAN), r["seed"]))
    return {"rows": rows, "target": "planned ratio <= 1.3 every seed (n_plan 20)"}


def bench_panda(seed: int = 0) -> dict:
    robot = load_robot("panda")
    t0 = time.perf_counter()
    plan = make_plan(robot, 30, seed=seed)
    wall = time.perf_counter() - t0
    check = CollisionChecker(robot)            # a fresh model: the SRDF's pairs, nothing else removed
    lo, hi = joint_bounds(robot, plan.summary["constraints"]["margin_deg"])
    collide = check.colliding(plan.q)
    row = {"n": len(plan.q), "wall_s": wall, "srdf": str(check.srdf), "collision_pairs": check.n_pairs,
           "n_colliding": int(collide.sum()), "inside_limits": bool(np.all((plan.q >= lo) & (plan.q <= hi))),
           "min_flange_z_m": float(tip_heights(robot, plan.q).min()),
           "predicted": plan.summary["predicted"], "candidates": plan.summary["candidates"]}
    _say("panda", {k: v for k, v in row.items() if k != "predicted"})
    return {"rows": [row]}


def _u95_row(cal, q, p, direction, temp_c=None, station=None) -> dict:
    pred = cal.predict(q, station=station, temp_c=temp_c, direction=direction)
    u = cal.u95(q, station=station, temp_c=temp_c, direction=direction)
    e = np.linalg.norm(pred - p, axis=1)
    return {"n": int(len(e)), "covered": float(np.mean(e <= u)), "u95_median_mm": float(np.median(u) * 1e3),
            "error_median_mm": float(np.median(e) * 1e3), "error_max_mm": float(e.max() * 1e3),
            "u95_max_mm": float(u.max() * 1e3)}


def bench_u95sim(seeds, n_train: int = 100) -> dict:
    robot = load_robot("iiwa7")
    rows = []
    for kind in ("compliant", "geometric"):
        for seed in seeds:
            total = n_train + N_TEST
            spec = rdd.compliant_spec(robot, total, seed) if kind == "compliant" else SimSpec(n_poses=total, seed=seed)
            cols, _ = simulate(robot, spec)
            res, wall, err = rdd.calibrate(robot, rdd.sim_data(cols, np.arange(n_train)), test_fraction=0)
            row = {"kind": kind, "seed": seed, "n_train": n_train, "wall_s": wall}
            if err:
                row["error"] = err
            else:
                te = np.arange(n_train, total)
                row.update(_u95_row(res.calibration, cols["q"][te], cols["p"][te], cols["direction"][te]),
                           selected=res.report["selected"], sigma_mm=res.calibration.uncertainty["sigma_m"] * 1e3)
            rows.append(row)
            _say("u95sim", row)
    return {"rows": rows, "target": "covered between 0.90 and 0.99"}


def bench_ur10(seeds) -> dict:
    from benchmarks import ur10_common as uc

    if not uc.DATA_DIR.is_dir():
        return {"skipped": f"{uc.DATA_DIR} is absent"}
    rows = []
    for seed, C, B, rest, res, wall, err in rdd.ur10_c300_runs(seeds):
        row = {"seed": seed, "wall_s": wall}
        if err:
            row["error"] = err
        else:
            cal = res.calibration
            for name, s in (("rest_C", C.subset(rest)), ("B", B)):
                st = np.array(s.stations)[s.poses.station]
                row[name] = _u95_row(cal, s.poses.q, s.p, s.poses.direction, s.poses.temp_c, st)
            row.update(selected=res.report["selected"], sigma_mm=cal.uncertainty["sigma_m"] * 1e3,
                       report_u95=res.report.get("u95"))
        rows.append(row)
        _say("ur10", {"seed": seed, "rest_C": row.get("rest_C"), "B": row.get("B")})
    return {"rows": rows}


def bench_timing(sizes=(20, 50)) -> dict:
    robot = load_robot("iiwa7")
    rows = []
    for n in sizes:
        best, plan = bc.best_time(lambda: make_plan(robot, n, seed=0), repeat=3)
        rows.append({"n": n, "best_s": best, "candidates": plan.summary["candidates"]["n"], "load": bc.load(),
                     "n_parameters": plan.summary["n_parameters"]})
        _say("timing", rows[-1])
    return {"rows": rows, "note": "best of 3, one BLAS thread, machine shared with other jobs"}


def iiwa_table(rows, seeds, n_plan: int = N_PLAN) -> str:
    """The README's per-seed table of the ``iiwa`` rows of ``seeds`` at ``n_plan`` poses (markdown)."""
    short = {"geometry + ": "", "compliance@": "c", "backlash@": "b", "transmission@": "t"}

    def name(sel):
        for a, b in short.items():
            sel = sel.replace(a, b)
        return sel

    out = ["| seed | predicted | plan's model, MAP | **planned** (diagnosis) | random | prior weight | selected on the planned poses |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["seed"] in seeds and r.get("n_plan", N_PLAN) == n_plan:
            p, q = r["planned"], r["random"]
            out.append(f"| {r['seed']} | {r['predicted_ratio']:.3f} | {r['plan_model_ratio']:.3f} | **{p['ratio']:.3f}** | "
                       f"{q['ratio']:.3f} | {p['prior_scale']:g} | `{name(p['selected'])}` |")
    return "\n".join(out)


def floor_table(rows, seeds) -> str:
    """Per N (``n_plan``) over the ``iiwa`` rows of ``seeds``: predictions, the design-point floor
    and the achieved ratios (markdown; the README's "What 20 poses can reach")."""
    out = ["| N | rows 3N | predicted (plan) | P (plan's model) | P_eff at g=1 | floor sqrt(1+P_eff/3N) | "
           "linear 5-95 % | linear P(<= 1.3) | **planned** achieved | within 1.3x | random achieved |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for n in sorted({r.get("n_plan", N_PLAN) for r in rows}):
        rs = [r for r in rows if r["seed"] in seeds and r.get("n_plan", N_PLAN) == n and "p_within_1.3" in r["planned"].get("floor", {})]
        if not rs:
            continue
        pred = [r["predicted_ratio"] for r in rs]
        fl = [r["planned"]["floor"] for r in rs]
        pl = [r["planned"]["ratio"] for r in rs]
        ra = [r["random"]["ratio"] for r in rs]

        def rng(v, f="{:.2f}"):
            return f"{f.format(min(v))}-{f.format(max(v))}"

        out.append(f"| {n} | {3 * n} | {rng(pred)} | {rng([f['P'] for f in fl], '{:d}')} | "
                   f"{rng([f['g=1']['P_eff'] for f in fl], '{:.1f}')} | "
                   f"{rng([f['g=1']['design_points'] for f in fl])} | "
                   f"{np.mean([f['ratio_5_95'][0] for f in fl]):.2f}-{np.mean([f['ratio_5_95'][1] for f in fl]):.2f} | "
                   f"{np.mean([f['p_within_1.3'] for f in fl]):.2f} | **{rng(pl)}** (mean {np.mean(pl):.2f}) | "
                   f"{sum(v <= 1.3 for v in pl)}/{len(pl)} | {rng(ra)} (mean {np.mean(ra):.2f}) |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="iiwa,panda,u95sim,ur10,timing")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--n", type=int, default=N_PLAN, help="iiwa: poses planned (and random) per calibration")
    ap.add_argument("--table", action="store_true", help="print the iiwa rows of --seeds as a markdown table, run nothing")
    args = ap.parse_args(argv)
    results = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
    if args.table:
        print(iiwa_table(results["iiwa"]["rows"], set(args.seeds), args.n))
        print()
        print(floor_table(results["iiwa"]["rows"], set(args.seeds)))
        return 0
    fns = {"iiwa": lambda: bench_iiwa(args.seeds, results.get("iiwa", {}).get("rows", ()), args.n), "panda": bench_panda, "u95sim": lambda: bench_u95sim(args.seeds),
           "ur10": lambda: bench_ur10(args.seeds), "timing": bench_timing}
    for sec in args.only.split(","):
        t0 = time.perf_counter()
        out = fns[sec]()
        out["machine"] = bc.machine()
        out["wall_s"] = time.perf_counter() - t0
        results[sec] = out
        bc.write_text_atomic(RESULTS, json.dumps(results, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
