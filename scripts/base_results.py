"""The real-data table of docs/base_results.md: calibrate on one session, validate on the others.

    python scripts/base_results.py [--data ../shared/data/optiodom]

For each data set (differential square, differential circular, omni3) one calibration session;
every method that applies runs on it (manipcal.mobile.trace.calibrate_session, no diagnosis) and
is validated on every other session of that data set and of the other path type
(trace.validate: mean radial end error with each session's own nominal metadata before, the
calibrated geometry after). A method that cannot run says why. Prints Markdown.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from manipcal.errors import CalibrationError  # noqa: E402
from manipcal.mobile import trace as T  # noqa: E402
from manipcal.mobile.optiodom import read_session  # noqa: E402

#: (label, calibration session folder, validation folders: same path type, other path type)
PLAN = [("differential, square", "diff/square/230620202317", "diff/square", "diff/circular"),
        ("differential, circular", "diff/circular/250620202251", "diff/circular", "diff/square"),
        ("omni3, square", "omni3/square/221220201934", "omni3/square", "omni3/circular"),
        ("omni3, circular", "omni3/circular/221220201701", "omni3/circular", "omni3/square")]


def _sessions(folder: Path):
    return [read_session(d) for d in sorted(folder.iterdir()) if d.is_dir()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT / ".." / "shared" / "data" / "optiodom")
    a = ap.parse_args(argv)
    for label, cal_dir, same, other in PLAN:
        cal = read_session(a.data / cal_dir)
        groups = {"same": [s for s in _sessions(a.data / same) if s.id != cal.id],
                  "other": _sessions(a.data / other)}
        print(f"\n### {label}: calibrated on {cal.id} ({len(cal.runs)} runs)\n")
        print("| method | own runs before -> after [mm] | " + " | ".join(
            s.id for s in groups["same"]) + " | mean gain, same path | mean gain, other path |")
        print("|---" * (len(groups["same"]) + 4) + "|")
        for method in T.METHODS:
            try:
                res = T.calibrate_session(cal, method, diagnose_effects=False)
            except CalibrationError as exc:
                print(f"| {method} | cannot run: {str(exc).replace(str(cal.path) + ': ', '')} |" + " |" * (len(groups["same"]) + 2))
                continue
            own = T.validate(res["spec"], cal)
            cells = [f"{own['end_before_mm']:.1f} -> {own['end_after_mm']:.1f}"]
            gains = {}
            for key, sess in groups.items():
                vs = [T.validate(res["spec"], s) for s in sess]
                gains[key] = np.mean([v["improvement_pct"] for v in vs])
                if key == "same":
                    cells += [f"{v['end_before_mm']:.1f} -> {v['end_after_mm']:.1f} "
                              f"({v['improvement_pct']:.1f} %)" for v in vs]
            cells += [f"{gains['same']:.1f} %", f"{gains['other']:.1f} % ({len(groups['other'])} sessions)"]
            print(f"| {method} | " + " | ".join(cells) + " |")
            ros = T.ros_multipliers(res["spec"], res["nominal"])
            if ros:
                print("|  ros: " + ", ".join(f"{k} {v:.6f}" for k, v in ros.items())
                      + " |" * (len(groups["same"]) + 3))
    return 0


if __name__ == "__main__":
    sys.exit(main())
