"""Calibrate a wheeled base on an OptiOdom session: ``manipcal base`` (manipcal.cli.base).

    python scripts/calibrate_base.py SESSION_DIR --method umbmark|straight|omni|trace \
        --json out.json [--validate DIR ...] [--spec optiodom_diff|X.toml] [--double-square]

Kept for the commands in docs/; ``manipcal base --help`` lists the options. Needs the installed
package (``pip install -e .`` in the checkout).
"""
import sys

from manipcal.__main__ import main

if __name__ == "__main__":
    sys.exit(main(["base", *sys.argv[1:]]))
