"""The statistics of the Sweeper circle and square tests (M. Habibnejad Korayem and A. Nakhaei,
"Design and performance tests of a mobile mechanical manipulator", Sec. 6-4, 6-5).

Usage::

    python scripts/sweeper_tests.py circle [FILE] [--json]
    python scripts/sweeper_tests.py square [FILE] [--json]

FILE defaults to ``mobile/trials/sweeper_<test>.csv``. Prints the path plan (eq. 9-15), the
per-alpha means and deviations, the t-test (eq. 16-22), the linear error model (eq. 23-31,
36-37) and its lack-of-fit F-test (eq. 32-34, 38), each decision in words. Lengths in mm.
With ``--json``: ``{"x": {"mean": [...], "t": ..., "P": ..., "Q": ..., "F": ..., "F_crit": ...},
"y": {...}, ...}``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from manipcal.errors import CalibrationError
from manipcal.mobile.papers.sweeper_stats import (SWEEPER_GEOMETRY, analyse_trials, circle_pulses,
                                           distance_per_pulse, path_radius, read_trials,
                                           square_pulses)

REPO = Path(__file__).resolve().parents[1]
MM = 1e3


def _plan(test, levels):
    """Rows of the path plan for each alpha, in mm and pulses."""
    if test == "circle":
        radius, left = path_radius(levels), circle_pulses(levels)
        return ("alpha  R [mm]  N_left  N_right",
                [f"{a:5g}  {r * MM:6.1f}  {n:6.0f}  {a * n:7.0f}"
                 for a, r, n in zip(levels, radius, left)],
                {"R_mm": (radius * MM).tolist(), "N_left": left.tolist(),
                 "N_right": (levels * left).tolist()})
    plan = square_pulses(levels)
    return ("alpha  side [mm]  pulses/side  pulses/corner  pulses total",
            [f"{a:5g}  {s * MM:9.0f}  {p:11.0f}  {plan.corner_pulses:13.0f}  {t:12.0f}"
             for a, s, p, t in zip(levels, plan.side, plan.side_pulses, plan.total_pulses)],
            {"side_mm": (plan.side * MM).tolist(), "side_pulses": plan.side_pulses.tolist(),
             "corner_pulses": plan.corner_pulses, "total_pulses": plan.total_pulses.tolist()})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("test", choices=("circle", "square"))
    parser.add_argument("file", nargs="?", type=Path, default=None,
                        help="trial table (default: mobile/trials/sweeper_<test>.csv)")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    parser.add_argument("--level", type=float, default=0.95, help="confidence level (0.95)")
    args = parser.parse_args(argv)
    path = args.file or REPO / "mobile" / "trials" / f"sweeper_{args.test}.csv"
    try:
        analysis = analyse_trials(read_trials(path), level=args.level)
    except CalibrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    header, rows, plan = _plan(args.test, analysis.x.levels)

    if args.json:
        out = analysis.as_dict(scale=MM)
        out.update(test=args.test, file=str(path), unit="mm", plan=plan)
        print(json.dumps(out, indent=2))
        return 0

    print(f"Sweeper {args.test} test, {path}")
    print(f"distance per pulse L = {distance_per_pulse(SWEEPER_GEOMETRY) * MM:.4f} mm (eq. 14)")
    print("path plan (eq. 9-15):" if args.test == "circle" else "path plan (eq. 14):")
    print("  " + header)
    for row in rows:
        print("  " + row)
    if args.test == "square":
        print("(the Sweeper paper reports no t-test for the squares; it is printed here for completeness)")
    for label, axis in (("x", analysis.x), ("y", analysis.y)):
        print(f"\n{label} error [mm]: alpha, n, mean, std (divisor n, eq. 8)")
        for a, n, m, s in zip(axis.levels, axis.counts, axis.means, axis.stds):
            print(f"  {a:5g}  {n:2d}  {m * MM:9.3f}  {s * MM:8.3f}")
        t, f = axis.t_test, axis.lack_of_fit
        print(f"  t*_{label} = {t.statistic:.4f} (dof {t.dof}, critical {t.critical:.4f}, "
              f"p = {t.p_value:.3g})")
        print(f"  P_{label} = {axis.model.P * MM:.4f} mm per unit alpha, "
              f"Q_{label} = {axis.model.Q * MM:.4f} mm")
        print(f"  F*_{label} = {f.statistic:.4f} (dof {f.dof_lack}, {f.dof_error}; "
              f"critical {f.critical:.4f}, p = {f.p_value:.3g})")
        print("  " + t.sentence)
        print("  " + f.sentence)
    return 0


if __name__ == "__main__":
    sys.exit(main())
