#!/usr/bin/env python3
"""Held-out accuracy of the measurement models (issue 14's closing figures).

    python -m benchmarks.measure_models [--seeds 21 22] [--json benchmarks/results/measure_models.json]

The cases of tests/test_measure_recovery.py (:mod:`manipcal.measurements.scenarios`: the
simulation and scoring are the library's, not repeated): a compliant iiwa and a UR10 with a
link-length error, data of one kind (4 markers with 20 % hidden, contacts with 3 planes, 4
sockets with one known distance) or a mix; per kind
the held-out mean error over the noise floor, the physical findings of the diagnosis
(:func:`manipcal.measurements.diagnosis.diagnose_problem`, default settings), whether the hidden
effect is among them, and the first geometric finding (by ``largest_mm``).
"""
import argparse
import json
import sys
import time
from pathlib import Path

from manipcal.arm.robot import load_robot
from manipcal.io.files import write_text_atomic
from manipcal.measurements.scenarios import KINDS, recovery_case

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[21, 22])
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "measure_models.json"))
    args = ap.parse_args(argv)
    robots = {"iiwa7": load_robot("iiwa7"), "ur10": load_robot("ur10")}
    rows = []
    for seed in args.seeds:
        for name in robots:
            for kinds in KINDS:
                t0 = time.perf_counter()
                joint, res, ratios = recovery_case(robots[name], name, kinds, seed)
                diag = res.diagnosis
                named = [f["label"] for f in diag.findings if f["effect"] not in ("geometry", "joint_offset")]
                geo = [f for f in diag.findings if f["effect"] == "geometry"]
                hidden = f"compliance@{joint}" if name == "iiwa7" else f"geometry@{joint}"
                top = geo[0]["joint"] if geo else None
                row = {"robot": name, "seed": seed, "kinds": "+".join(kinds), "hidden": hidden,
                       "named": named, "geometry_top_joint": top,
                       "hidden_named": hidden in named if name == "iiwa7" else top == joint,
                       "selected": diag.selected.name,
                       "held_out_over_floor": {k: round(float(v), 4) for k, v in ratios.items()},
                       "seconds": round(time.perf_counter() - t0, 2)}
                rows.append(row)
                print(f"{name:6s} seed {seed} {row['kinds']:24s} {hidden} named {named or '-'} "
                      f"geometry top {top} hidden named {row['hidden_named']}  "
                      + "  ".join(f"{k} {v:.3f}x" for k, v in row["held_out_over_floor"].items()), flush=True)
    write_text_atomic(args.json, json.dumps({"cases": rows, "note": "held-out mean error / noise floor per kind; the diagnosis "
                                             "(manipcal.measurements.diagnosis); timings on a shared 2-core machine"}, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
