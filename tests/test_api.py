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


@pytest.fixture(scope="module")
def marker_run(tmp_path_factory):
    """A simulated 4-marker iiwa file (joint 2 compliant, 120 rows: a quarter held out), its
    result through the API and the command line's outputs of the same file."""
    from manipcal.__main__ import main
    from manipcal.arm.simulate import SimSpec
    from manipcal.measurements.simulate import simulate_markers
    from helpers import MARKERS, write_points

    tmp = tmp_path_factory.mktemp("markers")
    robot = manipcal.load_robot("iiwa7")
    cols, _ = simulate_markers(robot, SimSpec(n_poses=120, seed=3, compliance={2: 2e-6}), MARKERS, hidden=0.2)
    path = tmp / "markers.csv"
    write_points(path, cols["q"], cols["markers"])
    res = manipcal.calibrate(path, robot, effects="geometry,compliance@2", ripple=False)
    assert main(["calibrate", str(path), "--effects", "geometry,compliance@2", "--out", str(tmp / "cli"),
                 "--no-plots", "-q"]) == 0
    return path, res, json.loads((tmp / "cli" / "report.json").read_text())


def test_a_measurement_file_gives_the_same_typed_result(marker_run, tmp_path, monkeypatch):
    path, res, cli = marker_run
    monkeypatch.chdir(tmp_path)
    assert isinstance(res, manipcal.Result) and list(tmp_path.iterdir()) == []   # nothing written
    assert res.selected == "geometry + compliance@2" and res.report["kinds"] == ["markers"]
    # the views are report.json's entries, field for field, and the command line's figures
    for view, entry in zip(res.models, res.to_json()["models"]):
        assert view.name == entry["name"] and view.test_mean_mm == entry["test_mean_mm"]
        assert view.cv_mean_mm == entry["cv_mean_mm"]
    assert [(f.effect, f.joint, f.gain_mm) for f in res.findings] == [(f["effect"], f["joint"], f["gain_mm"])
                                                                       for f in res.to_json()["findings"]]
    assert "compliance@2" in {f.label for f in res.findings}
    assert [o.row for o in res.outliers] == [o["row"] for o in res.to_json()["outliers"]]
    for key in ("models", "findings", "selected", "outliers", "u95", "held_out", "identifiable_by_kind"):
        assert cli[key] == json.loads(json.dumps(res.to_json()[key])), key
    assert res.calibration.predict(np.zeros((1, 7))).shape == (1, 3)
    # writing gives the same figures on disk
    res.write(tmp_path / "out", plots=False)
    on_disk = json.loads((tmp_path / "out" / "report.json").read_text())
    assert on_disk == json.loads(json.dumps(res.to_json()))
    assert {p.name for p in (tmp_path / "out").iterdir()} >= {"calibration.json", "report.json", "report.md",
                                                               "predictions.csv"}


def test_options_of_the_other_kind_of_file_are_refused(marker_run):
    path, _, _ = marker_run
    with pytest.raises(CalibrationError, match="orientation is for a tracker CSV"):
        manipcal.calibrate(path, "iiwa7", orientation=True)
    with pytest.raises(CalibrationError, match="options of a measurement CSV"):
        manipcal.calibrate(EXAMPLE, "iiwa7", ripple=False)
