"""Property-based fuzzing of the arm readers: tracker CSV, measurement CSV, calibration.json, URDF.

Every drawn input either reads (with values a reader can stand behind: finite, in range, the
shapes the data say) or raises :class:`CalibrationError` naming the file, and the row and column
of a bad cell; through the CLI, exit 0 or 2 with one line, the input unchanged, nothing left
behind (tests/fuzzing.py). The equivalent forms of a file (BOM, CRLF, ``;`` with decimal commas,
tabs, quotes, blank lines) read exactly as the plain file.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, note, settings
from hypothesis import strategies as st

from fuzzing import (DAMAGING, EQUIVALENT, EXTREME_NUMBERS, NOT_NUMBERS, encode, examples, run_cli, scratch,
                     table_mutations)
from manipcal.errors import CalibrationError

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"
#: Rows of the tracker file the fuzzing starts from: more than the 17 poses the geometric model
#: of one station needs (6 + 3 + 6 x 7 = 51 parameters, 3 equations a pose), so that dropping a
#: few rows still leaves a file `calibrate` can take.
N_ROWS = 24


@pytest.fixture(scope="module")
def robot():
    from manipcal.robot import load_robot
    return load_robot("iiwa7")


@pytest.fixture(scope="module")
def tracker_rows():
    with open(EXAMPLE, newline="") as fh:
        return list(csv.reader(fh))[: N_ROWS + 1]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_arm")


def _read_tracker(path, robot):
    from manipcal.tracker import read_tracker_csv
    return read_tracker_csv(path, robot.n_joints, robot.lower, robot.upper, joint_types=robot.joint_types())


def _same(a, b):
    """Two TrackerData hold the same poses (rows numbered alike)."""
    for name in ("q", "p", "temp_c", "rot", "direction", "p_true", "rows"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)
    np.testing.assert_array_equal(a.station, b.station)


def _sane_tracker(data, robot, n_lines):
    """What a read tracker file must hold, whatever the file was."""
    from manipcal.tracker import LIMIT_TOLERANCE

    n = data.n
    assert n >= 1 and data.q.shape == (n, robot.n_joints) and data.p.shape == (n, 3)
    assert np.all(np.isfinite(data.q)) and np.all(np.isfinite(data.p))
    tol = max(LIMIT_TOLERANCE)
    assert np.all(data.q >= robot.lower - tol) and np.all(data.q <= robot.upper + tol)
    assert np.all(np.diff(data.rows) > 0) and data.rows[0] >= 1 and data.rows[-1] <= n_lines
    assert all(str(s).strip() for s in data.station)
    for extra in (data.temp_c, data.rot, data.p_true):
        assert extra is None or np.all(np.isfinite(extra))
    if data.direction is not None:
        assert np.all(np.isin(data.direction, (-1.0, 0.0, 1.0)))


# --- tracker CSV ----------------------------------------------------------------------------------

@given(form=st.sampled_from(EQUIVALENT), swap=st.permutations(range(25)))
@examples(0.5)
def test_tracker_equivalent_forms_read_alike(robot, tracker_rows, root, form, swap):
    """The same table as a BOM, CRLF, CR, ';' with decimal commas, tabs, quoted, padded, or with its
    columns in another order, reads exactly as the plain file."""
    with scratch(root) as d:
        plain, other = d / "plain.csv", d / "other.csv"
        plain.write_bytes(encode(tracker_rows, "plain"))
        other.write_bytes(encode([[row[k] for k in swap] for row in tracker_rows], form))
        _same(_read_tracker(plain, robot), _read_tracker(other, robot))


@given(row=st.integers(1, N_ROWS), column=st.integers(0, 24), value=st.sampled_from(NOT_NUMBERS),
       form=st.sampled_from(EQUIVALENT))
@examples(1.0)
def test_tracker_bad_cell_is_named_by_row_and_column(robot, tracker_rows, root, row, column, value, form):
    """One cell that is not a finite number (or an empty station) is an error naming the file,
    its data row and its column, in every equivalent form of the file."""
    rows = [list(r) for r in tracker_rows]
    name = rows[0][column]
    if name == "station" and value.strip():
        value = ""                                  # any text is a station name; an empty one is not
    rows[row][column] = value
    with scratch(root) as d:
        path = d / "t.csv"
        path.write_bytes(encode(rows, form))
        if form == "semicolon_decimal_comma" and value.replace(".", ",") != value:
            return                                  # the form rewrote the bad cell itself
        with pytest.raises(CalibrationError) as exc:
            _read_tracker(path, robot)
    msg = str(exc.value)
    assert str(path) in msg and f"row {row}," in msg and f"column '{name}'" in msg, msg


@given(data=st.data())
@examples(1.5)
def test_tracker_any_damage_reads_or_names_the_file(robot, tracker_rows, root, data):
    """Any damage (cells, rows, columns, header names, encodings): a sane read or an error naming
    the file; never another exception."""
    rows, done = data.draw(table_mutations(tracker_rows))
    form = data.draw(st.sampled_from(EQUIVALENT + DAMAGING))
    cut = data.draw(st.floats(0, 1))
    note(f"{done} {form}")
    with scratch(root) as d:
        path = d / "t.csv"
        raw = encode(rows, form, cut)
        path.write_bytes(raw)
        try:
            got = _read_tracker(path, robot)
        except CalibrationError as exc:
            assert str(path) in str(exc), str(exc)
        else:
            _sane_tracker(got, robot, raw.count(b"\n") + raw.count(b"\r") + 1)
        assert path.read_bytes() == raw


@st.composite
def _damaged_tracker(draw, rows):
    rows, done = draw(table_mutations(rows, max_mutations=2))
    if draw(st.booleans()):                            # an extreme value in a numeric cell
        r, c = draw(st.integers(1, len(rows) - 1)), draw(st.integers(0, 24))
        if c < len(rows[r]):
            rows[r][c] = draw(st.sampled_from(EXTREME_NUMBERS))
            done.append(("extreme", r, c))
    return rows, done, draw(st.sampled_from(EQUIVALENT + DAMAGING))


@given(data=st.data())
@examples(0.3)
def test_calibrate_cli_on_damaged_tracker_files(tracker_rows, root, data):
    """``manipcal calibrate`` on a damaged tracker file: exit 0 with a calibration that loads, or
    exit 2 with one line; the input unchanged, no output left after a failure."""
    from manipcal.calibration import load_calibration

    rows, done, form = data.draw(_damaged_tracker(tracker_rows))
    note(f"{done} {form}")
    with scratch(root) as d:
        path, out = d / "t.csv", d / "out"
        path.write_bytes(encode(rows, form))
        rc, _, err = run_cli(["calibrate", str(path), "--effects", "joint_offset", "--no-plots", "--out", str(out)],
                             [path], [out])
        if rc == 0:
            cal = load_calibration(out / "calibration.json")
            assert np.all(np.isfinite(cal.x))
            report = json.loads((out / "report.json").read_text())
            assert all(math.isfinite(m["cv_mean_mm"]) for m in report["models"])
        else:
            assert str(path) in err or "argument" in err, err


# --- predict: the pose file of a calibration --------------------------------------------------------

@pytest.fixture(scope="module")
def calibration(root, tracker_rows):
    from manipcal.__main__ import main

    src = root / "cal_src.csv"
    src.write_bytes(encode(tracker_rows, "plain"))
    assert main(["calibrate", str(src), "--effects", "joint_offset", "--no-plots", "--out", str(root / "cal")]) == 0
    return root / "cal" / "calibration.json"


@given(data=st.data())
@examples(0.5)
def test_predict_cli_on_damaged_pose_files(tracker_rows, root, calibration, data):
    """``manipcal predict`` on a damaged pose file: finite predictions, one per pose read, or exit 2."""
    rows, done = data.draw(table_mutations(tracker_rows))
    form = data.draw(st.sampled_from(EQUIVALENT + DAMAGING))
    note(f"{done} {form}")
    with scratch(root) as d:
        path, out = d / "poses.csv", d / "pred.csv"
        path.write_bytes(encode(rows, form))
        rc, _, err = run_cli(["predict", str(calibration), str(path), "--out", str(out)], [path, calibration],
                             [out, d / "pred.outside.csv"])
        if rc == 0:
            pred = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
            assert pred.shape[1] == 3 and len(pred) >= 1 and np.all(np.isfinite(pred))
        else:
            assert str(path) in err or str(calibration) in err, err
