"""``manipcal fleet``: what the units of one robot model share.

    manipcal fleet prior CAL.json [CAL.json ...] --out fleet_prior.json [--force]
    manipcal fleet calibrate DIR [--jobs N] [--out OUT] [--urdf NAME] [--tip FRAME] [--force]

``prior`` estimates the fleet's population from the units' calibrations (empirical Bayes,
:mod:`manipcal.fleet.prior`) and prints the fleet mean as findings; ``calibrate`` calibrates
every unit's tracker CSV of DIR in N processes, then writes the fleet prior and the fleet report
(:mod:`manipcal.fleet.batch`). ``manipcal calibrate --prior fleet_prior.json`` and
``manipcal plan --prior fleet_prior.json`` use the prior for the next unit.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import common as cli


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The ``fleet`` command's own subcommands on ``ap`` (each sets its ``func``)."""
    sub = ap.add_subparsers(dest="fleet_cmd", required=True, metavar="SUBCOMMAND")
    p = sub.add_parser("prior", help="the fleet's population from its units' calibrations (empirical Bayes)")
    p.add_argument("calibrations", nargs="+", metavar="CAL.json",
                   help="calibration.json of every unit (one robot model: the same URDF and tip)")
    p.add_argument("--out", default="fleet_prior.json", help="the fleet prior (default fleet_prior.json)")
    p.add_argument("--force", action="store_true", help="write over an existing --out")
    p.set_defaults(func=cmd_prior)
    c = sub.add_parser("calibrate", help="calibrate every unit's CSV of a folder in parallel, then the fleet prior "
                                         "and the fleet report")
    c.add_argument("dir", type=Path, help="folder of the units' tracker CSVs (one file a unit, *.csv)")
    c.add_argument("--jobs", type=cli.positive_int, default=1, help="processes (default 1)")
    c.add_argument("--out", type=Path, default=None, help="output folder (default DIR_fleet beside DIR)")
    c.add_argument("--urdf", default="iiwa7", help="URDF path or robot name, as for calibrate (default iiwa7)")
    c.add_argument("--tip", default=None, help="tip frame (default: the URDF's last link)")
    c.add_argument("--seed", type=cli.seed, default=0, help="seed of every unit's calibration (default 0)")
    c.add_argument("--plots", action="store_true", help="each unit's plots too (slower; the fleet plot is always drawn)")
    c.add_argument("--force", action="store_true", help="replace an --out that is not a manipcal output")
    c.set_defaults(func=cmd_calibrate)
    for command in sub.choices.values():
        cli.add_verbosity(command)


def cmd_prior(args) -> int:
    """``manipcal fleet prior``."""
    from ..arm.calibration import load_calibration
    from .prior import estimate_fleet, summary

    out = Path(args.out)
    cli.check_overwrite("--out", [out], [("CAL.json", c) for c in args.calibrations], force=args.force)
    cli.check_output(f"--out {out}", out.parent)
    cals = [load_calibration(c) for c in args.calibrations]
    fp = estimate_fleet(cals, args.calibrations)
    fp.save(out)
    print(summary(fp, out))
    return 0


def cmd_calibrate(args) -> int:
    """``manipcal fleet calibrate``."""
    from .batch import calibrate_fleet

    res = calibrate_fleet(args.dir, args.out, urdf=args.urdf, tip=args.tip, jobs=args.jobs, seed=args.seed,
                          plots=args.plots, force=args.force)
    print(res["summary"])
    return 0
