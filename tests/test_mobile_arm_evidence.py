"""Evidence plots per named cause in a mobile manipulator's report: the odometry's error against
the distance or turn driven since the start, the tilt's against the arm's gravity moment."""
import csv
import json

import numpy as np

from manipcal.__main__ import main


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_evidence_plot_per_named_cause(tmp_path):
    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--truth", "wheel_diameter@1=0.000985",
                 "--truth", "base_tilt=1e-4,1e-4", "--poses", "120", "--n-stations", "6", "--out", str(s)]) == 0
    out = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(out)]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    assert sorted(doc["named"]) == ["base_tilt", "wheel_diameter@1"]
    assert sorted(e["effect"] for e in doc["evidence"]) == ["base_tilt", "wheel_diameter@1"]
    report = (out / "report.md").read_text()
    for e in doc["evidence"]:
        assert (out / e["plot"]).stat().st_size > 10_000 and e["plot"] in report

    odo = _rows(out / "evidence_wheel_diameter_1.csv")
    drv = np.array([float(r["driver"]) for r in odo])
    pt, fit = (np.array([float(r[c]) for r in odo]) for c in ("point", "fitted"))
    # the distance driven since the start grows along the session's rows ...
    assert np.all(np.diff(drv) >= 0) and drv[-1] > 10.0
    # ... and the points lie on the fitted displacement: tracker noise (0.01 mm per axis) against
    # a displacement of up to metres
    assert np.max(np.abs(pt - fit)) < 1e-4 and fit.max() > 0.1

    tilt = _rows(out / "evidence_base_tilt.csv")
    assert len(tilt) == 2 * len(odo)                 # the roll panel's rows, then the pitch panel's
    for half in (tilt[:len(odo)], tilt[len(odo):]):
        m = np.array([float(r["driver"]) for r in half])
        pt, fit = (np.array([float(r[c]) for r in half]) for c in ("point", "fitted"))
        # the fitted line is 1 mrad per 10 N m (the hidden compliance, recovered to 2 %) ...
        slope = np.polyfit(m, fit, 1)[0]
        assert abs(slope - 1e-4) < 2e-6
        # ... and the points scatter about it by the noise over the lever arm (0.01 mm at ~1 m:
        # 1e-5 rad), against a tilt spanning mrad
        assert np.median(np.abs(pt - fit)) < 3e-5 and np.ptp(fit) > 1e-3
