"""Bad session input through the commands: refused or flagged with the row and the reason, and
nothing lost (the input never modified, no partial output, every row accounted for)."""
import json

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.mobile_arm.session import find_stations, read_session_csv


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    s = tmp_path_factory.mktemp("sess") / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--poses", "60", "--n-stations", "4",
                 "--out", str(s)]) == 0
    return s.read_text().splitlines()


def _edited(tmp_path, lines, fn):
    lines = list(lines)
    fn(lines)
    f = tmp_path / "bad.csv"
    f.write_text("\n".join(lines) + "\n")
    return f


def _set(lines, row, col, value):
    head = lines[0].split(",")
    cells = lines[row].split(",")
    cells[head.index(col)] = value
    lines[row] = ",".join(cells)


def _refused(tmp_path, f, capsys, pattern):
    before = f.read_bytes()
    out = tmp_path / "cal"
    assert main(["calibrate", str(f), "--urdf", "tiago", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(f) in err
    import re
    assert re.search(pattern, err), err
    assert f.read_bytes() == before and not out.exists()      # nothing written, the input as it was


def test_non_monotonic_t_refused_by_calibrate(tmp_path, session, capsys):
    f = _edited(tmp_path, session, lambda ls: _set(ls, 200, "t", ls[198].split(",")[0]))
    _refused(tmp_path, f, capsys, r"row 200, column 't'.*expected t increasing")


def test_gap_in_the_wheel_log_refused_by_calibrate(tmp_path, session, capsys):
    # 2 s of log missing while the base drives (the first drive starts at row 2)
    f = _edited(tmp_path, session, lambda ls: ls.__delitem__(slice(20, 120)))
    _refused(tmp_path, f, capsys, r"row 20, column 't'.*gap in the wheel log")
    f = _edited(tmp_path, session, lambda ls: _set(ls, 50, "w1", ""))
    _refused(tmp_path, f, capsys, r"row 50, column 'w1'.*gap in the wheel log")


def test_slipping_wheels_flag_the_station_with_its_rows_and_keep_every_row(tmp_path, session):
    s = tmp_path / "s.csv"
    s.write_text("\n".join(session) + "\n")
    st = find_stations(read_session_csv(s, 2, 8))
    lines = list(session)
    head = lines[0].split(",")
    # station 3's points 25 mm off the odometry (the wheels slipped on the way there and back)
    for k in st.sample[st.station == 2]:
        cells = lines[k + 1].split(",")
        cells[head.index("y")] = f"{float(cells[head.index('y')]) - 25.0:.5f}"
        lines[k + 1] = ",".join(cells)
    s.write_text("\n".join(lines) + "\n")
    out = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(out), "--no-plots"]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    (flag,) = doc["flagged_stations"]
    a, b = st.spans[2]
    # the station, its file rows (the data rows are numbered from 1 after the header) and why
    assert flag["station"] == 3 and flag["rows"] == [a + 1, b + 1]
    assert 20.0 < flag["mean_error_mm"] < 30.0 and "slipped" in flag["reason"]
    report = (out / "report.md").read_text()
    assert f"station 3 (rows {a + 1}-{b + 1})" in report
    # nothing lost: predict still gives the tool point at every row, the flagged station's too
    pred = tmp_path / "p.csv"
    assert main(["predict", str(out / "calibration.json"), str(s), "--out", str(pred)]) == 0
    assert len(pred.read_text().splitlines()) == len(lines)
    assert doc["named"] == []          # the slip is not taken for a robot effect
