"""Inspect a base calibration: static meshcat page and/or the two PNG plots.

    python scripts/inspect_base.py SESSION_DIR CALIBRATION_JSON [--html page.html] [--plots DIR]

CALIBRATION_JSON is written by ``manipcal base SESSION_DIR --json``; SESSION_DIR is
the OptiOdom session it was fitted on. ``--plots DIR`` writes ``base_paths.png`` and
``base_end_points.png`` there.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from manipcal.errors import CalibrationError
from manipcal.viz.arm import ViewerMissing


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("session", type=Path)
    ap.add_argument("calibration", type=Path)
    ap.add_argument("--html", type=Path, help="write the static 3-D page here")
    ap.add_argument("--plots", type=Path, help="write base_paths.png and base_end_points.png in this folder")
    a = ap.parse_args(argv)
    from manipcal.viz import base as V

    try:
        if a.html:
            info = V.base_scene(a.session, a.calibration, a.html)
            print(f"wrote {a.html}: session {info['session']} ({info['method']}), {info['n_runs']} runs, mean end "
                  f"error {info['end_before_mm']:.1f} -> {info['end_after_mm']:.1f} mm")
        if a.plots:
            doc, session, nominal, calibrated = V.load_base_calibration(a.session, a.calibration)
            V.plot_base_paths(session, nominal, calibrated, a.plots / "base_paths.png")
            res = V.plot_end_points(session, nominal, calibrated, a.plots / "base_end_points.png")
            print(f"wrote {a.plots}/base_paths.png, base_end_points.png; E_max,syst "
                  f"{1e3 * res['before']['e_max_syst']:.1f} -> {1e3 * res['after']['e_max_syst']:.1f} mm")
    except (CalibrationError, ViewerMissing) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
