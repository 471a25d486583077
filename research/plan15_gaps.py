#!/usr/bin/env python
"""Issue 15 study: where the 20-pose plan's held-out error comes from, per seed.

For the simulated iiwa of ``benchmarks.plan_u95`` (hidden compliance on joints 2 and 4, q3 held
at 0), per seed:

* ``pred``: the plan's own linear prediction (RMS held-out error over the noise floor's RMS);
* ``plan_map``: the plan's model (its effects) fitted on the planned poses, MAP at the stated
  priors (prior weight 1 at the simulator's noise), scored on the 600 random held-out poses
  (``plan_u95.plan_model_ratio``; on this robot the plan's effects are the true ones);
* ``selected``: what the default diagnosis selected (``calibrate --test-fraction 0``), its prior
  weight and decisions.

``python -m research.plan15_gaps --seeds 0 1 2 [--plan-kw '{"criterion": "I"}'] [--out f.json]``
"""
from __future__ import annotations

from benchmarks import bench_common  # noqa: F401,I001  (first: the thread limits)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks import real_data_diagnosis as rdd  # noqa: E402
from benchmarks.plan_u95 import plan_model_ratio  # noqa: E402
from manipcal.arm.plan import make_plan  # noqa: E402
from manipcal.arm.robot import load_robot  # noqa: E402
from manipcal.arm.simulate import simulate  # noqa: E402

N_PLAN, N_TEST = 20, 600


def one(robot, seed, plan_kw, with_random=False):
    spec = dataclasses.replace(rdd.compliant_spec(robot, N_PLAN + N_TEST, seed), q_fixed={3: 0.0})
    cols_r, truth_r = simulate(robot, spec)
    t0 = time.perf_counter()
    plan = make_plan(robot, N_PLAN, fixed={3: 0.0}, seed=seed, **plan_kw)
    t_plan = time.perf_counter() - t0
    q = cols_r["q"].copy()
    q[:N_PLAN] = plan.q
    cols, truth = simulate(robot, spec, q=q)
    test = np.arange(N_PLAN, N_PLAN + N_TEST)
    pr = plan.summary["predicted"]
    row = {"seed": seed, "plan_s": t_plan, "pred": pr["plan_heldout_rms_mm"] / pr["noise_floor_rms_mm"],
           "pred_random": pr["random_heldout_rms_mm"] / pr["noise_floor_rms_mm"]}
    data = rdd.sim_data(cols, np.arange(N_PLAN))
    row["plan_map"] = plan_model_ratio(robot, plan, cols, truth, np.arange(N_PLAN), test, spec.noise_m)
    res, wall, err = rdd.calibrate(robot, data, test_fraction=0)
    if err:
        row["selected"] = err
    else:
        _, row["sel"] = rdd.held_out_ratio(res.calibration, cols, truth, test)
        row["selected"] = res.report["selected"]
        row["prior_scale"] = res.report["prior"]["scale_sigmas"]
        row["sigma_mm"] = res.report["prior"]["noise_sigma_mm"]
        row["models"] = [(mm["name"], round(mm["cv_mean_mm"], 5)) for mm in res.report["models"]]
        row["decisions"] = [(d["effect"], d["status"], d["why"][:140]) for d in res.report["decisions"]]
    if with_random:
        res, wall, err = rdd.calibrate(robot, rdd.sim_data(cols_r, np.arange(N_PLAN)), test_fraction=0)
        row["random"] = None if err else rdd.held_out_ratio(res.calibration, cols_r, truth_r, test)[1]
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--plan-kw", default="{}")
    ap.add_argument("--random", action="store_true")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    robot = load_robot("iiwa7")
    rows = []
    for s in a.seeds:
        row = one(robot, s, json.loads(a.plan_kw), a.random)
        rows.append(row)
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()
                          if k not in ("decisions", "models")}), flush=True)
        if a.out:
            Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
