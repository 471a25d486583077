"""Wall time of a wheeled base's trace calibration and diagnosis on the OptiOdom sessions.

Issue 16 moved the odometry matrix onto the planar Pinocchio model built from the base effects
(:mod:`manipcal.effects.wheels`); this measures what that costs. Timed: one
:func:`manipcal.mobile.trace.calibrate_trace` (default mask) on the differential square session
230620202317 (10 runs) and on the omni3 square session 221220201934 (11 runs), one
:func:`manipcal.mobile.diagnose.diagnose` on the differential session, and the odometry matrix
with its parameter Jacobian alone. Best of ``--repeat`` for the calibrations, one diagnosis.
Needs /work/shared/data/optiodom (located relative to this folder); without it, exits with a
message.

    python -m benchmarks.base_trace_timing --label after --json benchmarks/results/base_trace_timing.json

The JSON keeps earlier labels. benchmarks/results/base_trace_timing.json holds two runs of each,
``before`` on commit d40dee6 (the NumPy closed form, the matrix per run) and ``after`` on the
issue-16 branch, alternated under the same load.
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from manipcal.io.files import write_text_atomic
from manipcal.mobile import model as B
from manipcal.mobile import trace as T
from manipcal.mobile.diagnose import diagnose
from manipcal.io.optiodom import read_session

DATA = bc.SHARED / "data" / "optiodom"
SESSIONS = {"diff": DATA / "diff" / "square" / "230620202317",
            "omni3": DATA / "omni3" / "square" / "221220201934"}


def best(f, repeat):
    out, times = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--label", required=True)
    ap.add_argument("--json")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    if not DATA.is_dir():
        sys.exit(f"{DATA}: OptiOdom data absent, nothing measured")
    rec = {"load_before": list(os.getloadavg())}
    for kind, path in SESSIONS.items():
        s = read_session(path)
        spec = B.spec_from_session(s)
        runs = T.runs_from_session(s, spec)
        x = np.random.default_rng(0).normal(0.0, 1e-3, len(B.param_space(spec)))
        t_m, _ = best(lambda: [B.odometry_matrix(spec, x, with_jac=True) for _ in range(100)], a.repeat)
        t_fit, fit = best(lambda: T.calibrate_trace(runs, spec), a.repeat)
        rec[kind] = {"session": s.id, "runs": len(runs), "samples": int(sum(len(r.pose) for r in runs)),
                     "odometry_matrix_with_jac_us": 1e4 * t_m, "calibrate_trace_s": t_fit,
                     "lm_evaluations": int(fit.fit.n_iter), "fitted": fit.space.names,
                     "x": [float(v) for v in fit.x]}
        if kind == "diff":
            t_d, d = best(lambda: diagnose(runs, spec), 1)
            rec[kind]["diagnose_s"] = t_d
            rec[kind]["findings"] = [f["effect"] + ("" if f["wheel"] is None else str(f["wheel"]))
                                     for f in d.findings]
        print(kind, {k: v for k, v in rec[kind].items() if k not in ("x",)})
    rec["load_after"] = list(os.getloadavg())
    rec["commit"] = subprocess.run(["git", "-C", str(bc.REPO), "rev-parse", "--short", "HEAD"],
                                   capture_output=True, text=True).stdout.strip()
    if a.json:
        old = json.loads(open(a.json).read()) if os.path.exists(a.json) else {}
        old[a.label] = rec
        write_text_atomic(a.json, json.dumps(old, indent=1))


if __name__ == "__main__":
    main()
