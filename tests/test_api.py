"""The Python API: manipcal.calibrate returns a typed result, writes nothing until asked, and its
figures are report.json's (one computation)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import manipcal
from manipcal.errors import CalibrationError
from manipcal.pipeline.result import Decision, Finding, ModelRow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "iiwa7_tracker.csv"


@pytest.fixture(scope="module")
def result():
    return manipcal.calibrate(EXAMPLE, "iiwa7")


def test_calibrate_returns_the_typed_result_and_writes_nothing(result, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    again = manipcal.calibrate(str(EXAMPLE), manipcal.load_robot("iiwa7"))   # a path as text, a loaded robot
    assert list(tmp_path.iterdir()) == []                                 # nothing written
    assert again.selected == result.selected and again.to_json() == result.to_json()   # deterministic
    assert all(isinstance(m, ModelRow) for m in result.models) and result.models[0].name == "nominal"
    assert all(isinstance(f, Finding) for f in result.findings) and result.findings
    assert all(isinstance(d, Decision) for d in result.decisions) and result.decisions
    # the example's hidden cause (a compliant joint 2) is found and in the selected model
    assert "compliance@2" in {f.label for f in result.findings}
    assert "compliance@2" in result.selected
    # the views are the report's entries, field for field
    for view, entry in zip(result.decisions, result.to_json()["decisions"]):
        assert view.cv_before_mm == entry["cv_before_mm"] and view.status == entry["status"]
    q = np.zeros((1, 7))
    assert result.calibration.predict(q).shape == (1, 3)


def test_write_gives_the_reports_of_the_same_figures(result, tmp_path):
    before = result.to_json()
    result.write(tmp_path / "out", plots=False)
    on_disk = json.loads((tmp_path / "out" / "report.json").read_text())
    # writing adds the files' keys, and changes no figure
    for key in ("models", "findings", "decisions", "selected", "outliers", "u95", "coverage"):
        assert on_disk[key] == before[key], key
    assert on_disk == json.loads(json.dumps(result.to_json()))
    assert {p.name for p in (tmp_path / "out").iterdir()} >= {"calibration.json", "report.json", "report.md",
                                                               "calibrated.urdf", "predictions.csv"}
    cal = manipcal.load_calibration(tmp_path / "out" / "calibration.json")
    q = np.random.default_rng(0).uniform(-1, 1, (5, 7))
    np.testing.assert_allclose(cal.predict(q), result.calibration.predict(q), rtol=0, atol=1e-12)


def test_the_command_line_writes_the_apis_figures(result, tmp_path):
    from manipcal.__main__ import main

    assert main(["calibrate", str(EXAMPLE), "--out", str(tmp_path / "cli"), "--no-plots", "-q"]) == 0
    cli = json.loads((tmp_path / "cli" / "report.json").read_text())
    for key in ("models", "findings", "decisions", "selected"):
        assert cli[key] == result.to_json()[key], key


def test_a_measurement_file_is_refused_with_the_reason(tmp_path):
    path = tmp_path / "markers.csv"
    path.write_text("q1,q2,q3,q4,q5,q6,q7,x1,y1,z1,x2,y2,z2\n" + "0,0,0,0,0,0,0,1,2,3,4,5,6\n")
    with pytest.raises(CalibrationError, match="measurement CSV"):
        manipcal.calibrate(path, "iiwa7")
