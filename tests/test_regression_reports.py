"""The two simulated tracker files on which the report contradicted itself (../shared/data/regressions).

On ``iiwa_compliant_100.csv`` the decisions quoted compliance@4 at 0.9432 -> 0.8988 mm while the
models table gave that model 0.0779 mm, and compliance@4+mass was left out on a figure the table
contradicted; on ``iiwa_compliant_planned20.csv`` (20 planned poses) compliance@4 was left out
at +1.5 % and the run ended at 10.7x the noise floor, with geometry + compliance@2 at 0.475 mm CV.
The default run on each must now print one number per model and find both compliances.
"""
import json

import pytest

from manipcal.__main__ import main


def default_run(shared_data, name, tmp_path, *extra):
    path = shared_data / "regressions" / name
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--urdf", "iiwa7", "--no-plots", "--out", str(out), *extra]) == 0
    return json.loads((out / "report.json").read_text())


def agree(rep) -> None:
    rows = {m["name"]: m for m in rep["models"]}
    for d in rep["decisions"]:
        if d["figures"] != "full fit":
            continue
        for side, key in (("model_before", "cv_before_mm"), ("model_after", "cv_after_mm")):
            if d[side] in rows:
                # one computation printed twice: equal to round-off (the self-check's 1 % is far above)
                assert d[key] == pytest.approx(rows[d[side]]["cv_mean_mm"], rel=1e-9), (d["effect"], key)


@pytest.mark.parametrize("name, extra", [("iiwa_compliant_100.csv", ()),
                                         ("iiwa_compliant_planned20.csv", ("--test-fraction", "0"))])
def test_the_regression_files_report_one_number_per_model(shared_data, tmp_path, name, extra):
    rep = default_run(shared_data, name, tmp_path, *extra)
    assert rep["self_check"]["ok"]
    agree(rep)
    sel = next(m for m in rep["models"] if m["name"] == rep["selected"])
    assert {"compliance@2", "compliance@4"} <= set(sel["effects"])
    status = {d["effect"]: d["status"] for d in rep["decisions"]}
    assert status["compliance@2"] == status["compliance@4"] == "named"
    # the contradicted figures: compliance@4's CV was printed as 0.8988 mm beside the table's 0.0779 mm
    # (100 poses); the planned run stopped at geometry + compliance@2, 0.475 mm CV. Measured now: 0.0315
    # and 0.1386 mm after compliance@4; both far below the old figures, on the table's own numbers
    c4 = next(d for d in rep["decisions"] if d["effect"] == "compliance@4")
    assert c4["cv_after_mm"] < 0.2 and c4["cv_after_mm"] < 0.5 * c4["cv_before_mm"]
