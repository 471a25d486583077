"""Convert a motion-capture marker export + a joint-state log to manipcal's several-points CSV.

    python scripts/import_mocap.py MARKERS.csv JOINTS.csv OUT.csv [--unit mm|m] [--max-gap S]
                                   [--joints NAME,NAME,...] [--force]

MARKERS: ``time, m1_x, m1_y, m1_z, m2_x, ...`` (unit in the header, ``m1_x_mm``, or ``--unit``;
blank = not seen). JOINTS: ``time`` and one column per joint (all of them in order, or those of
``--joints``). OUT: ``q1..qN, x1, y1, z1, ..., xK, yK, zK`` [mm], written atomically, never over an input and over an existing file only with
``--force``; frames are
matched to the joint log by time (linear interpolation). See :mod:`manipcal.io.mocap`.
"""
from __future__ import annotations

import argparse
import sys

from manipcal.cli.common import check_overwrite
from manipcal.errors import CalibrationError
from manipcal.io.mocap import import_mocap


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("markers", help="marker CSV: time, m1_x, m1_y, m1_z, ...")
    parser.add_argument("joints", help="joint-state CSV: time, q1, ..., qN")
    parser.add_argument("out", help="several-points CSV to write")
    parser.add_argument("--unit", choices=("mm", "m"), help="marker unit when the header does not name it")
    parser.add_argument("--max-gap", type=float, help="longest joint-sample interval bridged [s] "
                        "(default: 3 median intervals)")
    parser.add_argument("--joints", dest="joint_names", help="joint columns in chain order, comma-separated")
    parser.add_argument("--force", action="store_true", help="write over an existing OUT (never over an input)")
    args = parser.parse_args(argv)
    try:
        check_overwrite("OUT", [args.out], {"MARKERS": args.markers, "JOINTS": args.joints}, force=args.force)
        s = import_mocap(args.markers, args.joints, args.out, unit=args.unit, max_gap_s=args.max_gap,
                         joints=args.joint_names.split(",") if args.joint_names else None)
    except CalibrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.out}: {s['rows']} poses, {s['markers']} markers, {s['joints']} joints"
          + (f"; {s['unmatched']} frames outside the joint log left out" if s["unmatched"] else "")
          + (f"; {s['unseen']} frames with no marker seen left out" if s["unseen"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
