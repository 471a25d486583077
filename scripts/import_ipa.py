"""Convert an IPA UR10 measurement file to manipcal's canonical tracker CSV.

    python scripts/import_ipa.py SRC.csv OUT.csv [--station NAME] [--force]

SRC is a ``Series_X/measurements_*.csv`` of the IPA robot-accuracy data set (``;`` separator,
``,`` decimals); OUT is written atomically, never over SRC, and over an existing file only with
``--force``. The station defaults to the
series letter; series B and C share one tracker set-up, so ``--station C`` on both lets one
base-to-tracker registration serve them.
"""
from __future__ import annotations

import argparse
import sys

from manipcal.cli.common import check_overwrite
from manipcal.errors import CalibrationError
from manipcal.io.ipa import import_ipa


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("src", help="IPA measurements_*.csv")
    parser.add_argument("out", help="canonical tracker CSV to write")
    parser.add_argument("--station", help="tracker station name (default: the series letter)")
    parser.add_argument("--force", action="store_true", help="write over an existing OUT (never over SRC)")
    args = parser.parse_args(argv)
    try:
        check_overwrite("OUT", [args.out], {"SRC": args.src}, force=args.force)
        n = import_ipa(args.src, args.out, station=args.station)
    except CalibrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.out}: {n} poses")
    return 0


if __name__ == "__main__":
    sys.exit(main())
