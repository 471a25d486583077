"""Hidden-effect benchmark of the mobile-manipulator calibration: TIAGo and iiwa-on-omni, every
case of manipcal.mobile_arm.scenarios, 5 seeds each (the tests run seed 0).

    PYTHONPATH=. python benchmarks/mobile_manipulator.py [--seeds 5] [--out benchmarks/results/mobile_manipulator.json]
"""
import argparse
import json
import time
from pathlib import Path

from manipcal.io.files import write_text_atomic
from manipcal.mobile_arm.scenarios import CASES, expected, run_case


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "mobile_manipulator.json"))
    args = ap.parse_args()
    rows = []
    for name in ("tiago", "iiwa7_omni"):
        for case in CASES:
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                named, held, floor, _ = run_case(name, case, seed)
                rows.append({"robot": name, "case": case, "seed": seed, "named": sorted(named),
                             "exact": named == expected(name, case), "held_out_mm": held * 1e3,
                             "floor_mm": floor * 1e3, "ratio": held / floor, "seconds": time.perf_counter() - t0})
                r = rows[-1]
                print(f"{name:10s} {case:16s} seed {seed}: exact {r['exact']}, {r['ratio']:.3f} x floor, "
                      f"{r['seconds']:.1f} s", flush=True)
    summary = {"cases": len(rows), "exact": sum(r["exact"] for r in rows),
               "within_1.10": sum(r["ratio"] <= 1.10 for r in rows), "worst_ratio": max(r["ratio"] for r in rows)}
    write_text_atomic(args.out, json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    print(summary)


if __name__ == "__main__":
    main()
