"""Calibrate a wheeled base on an OptiOdom session: ``manipcal base`` (manipcal.cli.base).

    python scripts/calibrate_base.py SESSION_DIR --method umbmark|straight|omni|trace \
        --json out.json [--validate DIR ...] [--spec optiodom_diff|X.toml] [--double-square]

Kept for the commands in docs/; ``manipcal base --help`` lists the options.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from manipcal.__main__ import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["base", *sys.argv[1:]]))
