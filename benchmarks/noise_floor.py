#!/usr/bin/env python3
"""Issue 2's acceptance run through the command line: geometric calibration vs the noise floor.

    python -m benchmarks.noise_floor [--seed 0] [--workdir DIR]

Simulates 800 poses of an iiwa 7 with geometric errors only and q3 = 0 (the seed's experiment),
calibrates ``--effects geometry`` on the first 100 poses, predicts the last 600 and compares the
held-out mean distance error with the noise floor: the error of the true robot (the simulator's
noise-free positions) on the same measurements.
"""
import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run(*args):
    subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", type=Path, default=None)
    a = ap.parse_args(argv)
    work = a.workdir or Path(tempfile.mkdtemp(prefix="manipcal-floor-"))
    work.mkdir(parents=True, exist_ok=True)
    sim = work / "sim.csv"
    run("simulate", "--urdf", "iiwa7", "--poses", 800, "--seed", a.seed, "--fix", "3=0", "--out", sim)
    lines = sim.read_text().splitlines()
    (work / "train.csv").write_text("\n".join(lines[:101]) + "\n")
    (work / "test.csv").write_text("\n".join([lines[0]] + lines[201:801]) + "\n")
    run("calibrate", work / "train.csv", "--urdf", "iiwa7", "--effects", "geometry", "--test-fraction", 0,
        "--no-plots", "--out", work / "cal")
    run("predict", work / "cal" / "calibration.json", work / "test.csv", "--out", work / "pred.csv")
    test = np.genfromtxt(work / "test.csv", delimiter=",", names=True, dtype=None, encoding=None)
    pred = np.loadtxt(work / "pred.csv", delimiter=",", skiprows=1)
    meas = np.column_stack([test["x"], test["y"], test["z"]])
    true = np.column_stack([test["x_true"], test["y_true"], test["z_true"]])
    err = np.linalg.norm(pred - meas, axis=1)
    floor = np.linalg.norm(true - meas, axis=1)
    print(f"held-out (600 poses) mean {err.mean():.4f} mm, max {err.max():.4f} mm; noise floor mean "
          f"{floor.mean():.4f} mm: ratio {err.mean() / floor.mean():.3f} (target < 1.15)")
    return 0 if err.mean() < 1.15 * floor.mean() else 1


if __name__ == "__main__":
    sys.exit(main())
