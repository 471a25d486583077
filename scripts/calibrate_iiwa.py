#!/usr/bin/env python3
"""Calibrate a KUKA LBR iiwa 7 from a tracker CSV: the iiwa defaults of ``python -m manipcal calibrate``.

    python scripts/calibrate_iiwa.py tracker.csv [--out DIR] [--seed S] [--effects ...]

Without ``--effects`` it runs the diagnosis: what the nominal model gets wrong, the named
causes, the held-out gain; ``DIR`` receives report.md/json, calibration.json, calibrated.urdf,
predictions.csv and plots. Needs the installed package (``pip install -e .`` in the checkout).
"""
import sys

from manipcal.__main__ import main

if __name__ == "__main__":
    argv = sys.argv[1:]
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0)
    sys.exit(main(["calibrate", "--urdf", "iiwa7", "--tip", "flange"] + argv))
