"""Trace calibration on real OptiOdom data (skipped without /work/shared) and the CLI."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.mobile import base as B, trace as T
from manipcal.mobile.optiodom import read_session

REPO = Path(__file__).resolve().parents[1]
OPTIODOM = REPO / ".." / "shared" / "data" / "optiodom"
SQUARE = OPTIODOM / "diff" / "square"


@pytest.fixture(scope="module")
def june():
    if not OPTIODOM.is_dir():
        pytest.skip("shared OptiOdom data absent")
    return {sid: read_session(SQUARE / sid)
            for sid in ("230620202317", "230620202042", "230620202144", "230620202258")}


def test_trace_calibration_transfers_to_other_sessions(june):
    cal = june["230620202317"]
    fit = T.calibrate_trace(T.runs_from_session(cal), B.spec_from_session(cal))
    assert fit.eliminated == []
    gains = {sid: T.validate(fit.calibrated, s)["improvement_pct"]
             for sid, s in june.items() if sid != "230620202317"}
    # Measured 77.8 / 94.3 / 85.5 %; the outside trace fit reached 77 / 85 / 87 %. A 70 %
    # floor on each and 83 % (theirs) on the mean keeps a margin for platform round-off.
    assert min(gains.values()) > 70.0, gains
    assert np.mean(list(gains.values())) > 83.0, gains
    # The fit moves the physical parameters by sub-millimetre amounts, well outside their std.
    d = fit.as_dict()
    assert abs(d["wheelbase"]["value"]) > 5 * d["wheelbase"]["std"]


def test_cli_trace_json(june, tmp_path):
    out = tmp_path / "out.json"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"),
                        str(SQUARE / "231220200045"), "--method", "trace", "--json", str(out),
                        "--no-diagnosis", "--validate", str(SQUARE / "231220200048")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "wheel_separation_multiplier" in r.stdout
    res = json.loads(out.read_text())
    assert len(res["wheel_diameters_m"]) == 2 and 0.19 < res["wheelbase_m"] < 0.21
    (v,) = res["validation"]
    assert v["session"] == "231220200048" and v["end_after_mm"] < v["end_before_mm"]
    assert set(res["ros_diff_drive_controller"]) == {
        "wheel_separation_multiplier", "left_wheel_radius_multiplier", "right_wheel_radius_multiplier"}


def test_cli_bad_session(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"), str(tmp_path),
                        "--method", "trace"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "metadata file missing" in r.stderr
