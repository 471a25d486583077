"""Property-based fuzzing of the arm readers: tracker CSV (and the pose files of ``predict``),
measurement CSV, calibration.json, URDF path.

Every drawn input either reads (with values a reader can stand behind: finite, in range, the
shapes the data say) or raises :class:`CalibrationError` naming the file, and the row and column
of a bad cell; a column the tracker reader does not read is named in a warning; through the CLI
(``manipcal.__main__.main`` in-process, no subprocess), exit 0 or 2 with one error line, the
input unchanged, nothing left behind (tests/fuzzing.py). The equivalent forms of a file (BOM,
CRLF, ``;`` with decimal commas, tabs, quotes, blank lines) read exactly as the plain file. The
``test_*_found_by_fuzzing`` cases are what the fuzzing found, kept as plain regression tests.

Profiles (registered in conftest.py): ``ci``, the default, derandomized (the same inputs on every
run), about 20 s; ``long`` on demand, 10 times the inputs, random each run::

    HYPOTHESIS_PROFILE=long python -m pytest tests/test_fuzz_*.py --hypothesis-show-statistics

(the statistics give the inputs each property got, and the exit statuses of the CLI runs).
"""
from __future__ import annotations

import copy
import csv
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import event, given, note
from hypothesis import strategies as st

from fuzzing import (DAMAGING, EQUIVALENT, EXTREME_NUMBERS, NOT_NUMBERS, encode, examples, misspellings, run_cli,
                     scratch, table_mutations)
from manipcal.errors import CalibrationError, CalibrationWarning

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"
#: Rows of the tracker file the fuzzing starts from: more than the 17 poses the geometric model
#: of one station needs (6 + 3 + 6 x 7 = 51 parameters, 3 equations a pose), so that dropping a
#: few rows still leaves a file `calibrate` can take.
N_ROWS = 24


@pytest.fixture(scope="module")
def robot():
    from manipcal.arm.robot import load_robot
    return load_robot("iiwa7")


@pytest.fixture(scope="module")
def tracker_rows():
    with open(EXAMPLE, newline="") as fh:
        return list(csv.reader(fh))[: N_ROWS + 1]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_arm")


def _read_tracker(path, robot):
    from manipcal.io.tracker import read_tracker_csv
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
    from manipcal.io.tracker import LIMIT_TOLERANCE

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
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                got = _read_tracker(path, robot)
            except CalibrationError as exc:
                assert str(path) in str(exc), str(exc)
            else:
                _sane_tracker(got, robot, raw.count(b"\n") + raw.count(b"\r") + 1)
                if form in EQUIVALENT and form != "semicolon_decimal_comma":
                    said = " ".join(str(w.message) for w in caught if issubclass(w.category, CalibrationWarning))
                    _unread_columns_are_named(rows, said)
        assert path.read_bytes() == raw


#: Every column name the tracker reader reads (iiwa7: 7 joints).
_TRACKER_NAMES = ({f"q{j}" for j in range(1, 8)} | {f"q{j}_deg" for j in range(1, 8)} | {f"dir{j}" for j in range(1, 8)}
                  | {"x", "y", "z", "station", "temp_c", "rx", "ry", "rz", "x_true", "y_true", "z_true"})


def _unread_columns_are_named(rows, said):
    """A column the reader did not read (a misspelt name, or none) is named in a warning: a
    misspelt ``station`` dropped in silence merged two stations (issue 26)."""
    for k, name in enumerate(c.strip() for c in rows[0]):
        values = [r[k] for r in rows[1:] if k < len(r) and r[k].strip()]
        if not name and values:
            assert f"column {k + 1} has no name" in said, (k, said)
        elif name and name not in _TRACKER_NAMES:
            assert repr(name) in said, (name, said)


@st.composite
def _damaged_tracker(draw, rows):
    rows, done = draw(table_mutations(rows, max_mutations=2, min_mutations=0))
    if len(rows) > 1 and draw(st.booleans()):          # an extreme value in a numeric cell
        r, c = draw(st.integers(1, len(rows) - 1)), draw(st.integers(0, 24))
        if c < len(rows[r]):
            rows[r][c] = draw(st.sampled_from(EXTREME_NUMBERS))
            done.append(("extreme", r, c))
    return rows, done, draw(st.sampled_from(EQUIVALENT + DAMAGING))


@given(data=st.data())
@examples(0.5)
def test_calibrate_cli_on_damaged_tracker_files(tracker_rows, root, data):
    """``manipcal calibrate`` on a damaged tracker file: exit 0 with a calibration that loads, or
    exit 2 with one line; the input unchanged, no output left after a failure."""
    from manipcal.arm.calibration import load_calibration

    rows, done, form = data.draw(_damaged_tracker(tracker_rows))
    note(f"{done} {form}")
    with scratch(root) as d:
        path, out = d / "t.csv", d / "out"
        path.write_bytes(encode(rows, form))
        rc, _, err = run_cli(["calibrate", str(path), "--effects", "joint_offset", "--no-plots", "--out", str(out)],
                             [path], [out])
        event(f"exit {rc}")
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
    rows, done = data.draw(table_mutations(tracker_rows, min_mutations=0))
    form = data.draw(st.sampled_from(EQUIVALENT + DAMAGING))
    note(f"{done} {form}")
    with scratch(root) as d:
        path, out = d / "poses.csv", d / "pred.csv"
        path.write_bytes(encode(rows, form))
        rc, _, err = run_cli(["predict", str(calibration), str(path), "--out", str(out)], [path, calibration],
                             [out, d / "pred.outside.csv"])
        event(f"exit {rc}")
        if rc == 0:
            pred = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
            assert pred.shape[1] == 3 and len(pred) >= 1 and np.all(np.isfinite(pred))
        else:
            assert str(path) in err or str(calibration) in err, err


# --- measurement CSV: several points per pose, plane and socket contacts ---------------------------

@pytest.fixture(scope="module")
def measurement_rows(tracker_rows):
    """A measurement file of the example's poses: two points on 14 rows (the second 0.1 m off the
    first, unseen on every fourth row), plane contacts on 6 rows (3 per plane, the fewest a plane
    takes) and socket contacts on 4."""
    head = tracker_rows[0]
    qi = [head.index(f"q{j}") for j in range(1, 8)]
    xi = [head.index(c) for c in "xyz"]
    rows = [[f"q{j}" for j in range(1, 8)] + ["x1", "y1", "z1", "x2", "y2", "z2", "station", "plane", "socket"]]
    for k, r in enumerate(tracker_rows[1:]):
        q = [r[i] for i in qi]
        p = [float(r[i]) for i in xi]
        if k < 14:
            second = ["", "", ""] if k % 4 == 3 else [repr(v + 100.0) for v in p]
            rows.append(q + [repr(v) for v in p] + second + ["0", "", ""])
        elif k < 20:
            rows.append(q + [""] * 6 + ["0", "AB"[k % 2], ""])
        else:
            rows.append(q + [""] * 6 + ["0", "", "S" + "12"[k % 2]])
    return rows


def _read_measurement(path, robot):
    from manipcal.io.measurement_csv import read_measurement_csv
    return read_measurement_csv(path, robot)


def _sane_measurement(data, robot):
    assert data.models and len(data.models) == len(data.rows) == len(data.index)
    for m, rows in zip(data.models, data.rows):
        poses = m.poses
        assert poses.n == len(rows) >= 1 and poses.q.shape == (poses.n, robot.n_joints)
        assert np.all(np.isfinite(poses.q)) and np.all(np.diff(rows) > 0)
        if m.kind in ("markers", "point"):
            pts = np.asarray(m.p_meas).reshape(poses.n, -1, 3)
            seen = ~np.isnan(pts[..., 0])
            assert np.all(np.isfinite(pts[seen])) and np.all(seen.any(axis=1))
        else:
            idx = m.plane if m.kind == "plane" else m.socket
            assert np.all((idx >= 0) & (idx < len(m.ids))) and all(str(i).strip() for i in m.ids)


@given(form=st.sampled_from(EQUIVALENT))
@examples(0.5)
def test_measurement_equivalent_forms_read_alike(robot, measurement_rows, root, form):
    with scratch(root) as d:
        plain, other = d / "plain.csv", d / "other.csv"
        plain.write_bytes(encode(measurement_rows, "plain"))
        other.write_bytes(encode(measurement_rows, form))
        a, b = _read_measurement(plain, robot), _read_measurement(other, robot)
    assert [m.kind for m in a.models] == [m.kind for m in b.models]
    for ma, mb, ra, rb in zip(a.models, b.models, a.rows, b.rows):
        np.testing.assert_array_equal(ma.poses.q, mb.poses.q)
        np.testing.assert_array_equal(ra, rb)
        if ma.kind == "markers":
            np.testing.assert_array_equal(ma.p_meas, mb.p_meas)


@given(data=st.data())
@examples(1.5)
def test_measurement_any_damage_reads_or_names_the_file(robot, measurement_rows, root, data):
    rows, done = data.draw(table_mutations(measurement_rows))
    form = data.draw(st.sampled_from(EQUIVALENT + DAMAGING))
    note(f"{done} {form}")
    with scratch(root) as d:
        path = d / "m.csv"
        raw = encode(rows, form, data.draw(st.floats(0, 1)))
        path.write_bytes(raw)
        try:
            got = _read_measurement(path, robot)
        except CalibrationError as exc:
            assert str(path) in str(exc), str(exc)
        else:
            _sane_measurement(got, robot)
        assert path.read_bytes() == raw


@given(row=st.integers(1, 14), column=st.sampled_from(["x1", "y1", "z2", "q3"]), value=st.sampled_from(NOT_NUMBERS))
@examples(0.5)
def test_measurement_bad_point_cell_is_named_by_row_and_column(robot, measurement_rows, root, row, column, value):
    rows = [list(r) for r in measurement_rows]
    c = rows[0].index(column)
    if not value.strip() and (column != "q3"):
        value = "abc"           # a blank point cell is a point partly blank: its own message
    if not rows[row][c]:
        return                  # the unseen second point of every fourth row
    rows[row][c] = value
    with scratch(root) as d:
        path = d / "m.csv"
        path.write_bytes(encode(rows, "plain"))
        with pytest.raises(CalibrationError) as exc:
            _read_measurement(path, robot)
    msg = str(exc.value)
    assert str(path) in msg and f"row {row}," in msg and f"column '{column}'" in msg, msg


@given(data=st.data())
@examples(0.2)
def test_calibrate_cli_on_damaged_measurement_files(measurement_rows, root, data):
    """``manipcal calibrate`` on a damaged measurement file: exit 0 or 2 with one line, the input
    unchanged, no output left after a failure."""
    rows, done = data.draw(table_mutations(measurement_rows, max_mutations=2, min_mutations=0))
    form = data.draw(st.sampled_from(EQUIVALENT + DAMAGING))
    note(f"{done} {form}")
    with scratch(root) as d:
        path, out = d / "m.csv", d / "out"
        path.write_bytes(encode(rows, form))
        rc, _, err = run_cli(["calibrate", str(path), "--out", str(out)], [path], [out])
        event(f"exit {rc}")
        if rc == 2:
            assert str(path) in err or "argument" in err, err


# --- calibration.json ---------------------------------------------------------------------------------

def _json_paths(node, path=()):
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, path + (k,))
    elif isinstance(node, list):
        for k, v in enumerate(node[:4]):        # the first few items of a long list: enough kinds
            yield from _json_paths(v, path + (k,))


_JSON_VALUES = st.one_of(
    st.sampled_from([None, True, False, 0, -1, 1, 3, 10**30, 10**400, 0.5, -0.0, 1e308, -1e308, 5e-324,
                     math.nan, math.inf, -math.inf, "", "3", "abc", "nan", "iiwa7", "ur10", "flange", [], [1.0], {},
                     {"name": "x"}, [[1.0, 2.0]]]).map(copy.deepcopy),     # fresh: a later damage may change it
    st.text(max_size=5), st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def _damaged_json(draw, doc):
    """``doc`` with 1-3 damages at drawn places of its tree: a value of another kind, a key
    dropped, renamed or misspelt, a list item dropped or repeated."""
    doc = json.loads(json.dumps(doc))
    done = []
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _json_paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        kind = draw(st.sampled_from(["value", "value", "value", "drop", "rename", "repeat"]))
        if kind == "value":
            parent[key] = draw(_JSON_VALUES)
        elif kind == "drop":
            del parent[key]
        elif kind == "rename" and isinstance(parent, dict):
            parent[draw(st.sampled_from(misspellings(key)))] = parent.pop(key)
        elif kind == "repeat" and isinstance(parent, list):
            parent.insert(key, json.loads(json.dumps(parent[key])))
        done.append((kind, path))
    return doc, done


@pytest.fixture(scope="module")
def poses(robot, tracker_rows, root):
    path = root / "poses.csv"
    path.write_bytes(encode(tracker_rows, "plain"))
    return _read_tracker(path, robot)


def _json_bytes(doc, form, cut):
    text = json.dumps(doc, indent=1)          # NaN and Infinity as Python writes them
    if form == "plain":
        return text.encode()
    if form == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    if form == "crlf":
        return text.replace("\n", "\r\n").encode()
    if form == "truncate":
        return text.encode()[: int(len(text) * cut)]
    return encode([["x"]], form)


@given(data=st.data())
@examples(1.5)
def test_calibration_json_any_damage_loads_or_names_the_file(calibration, poses, root, data):
    """A damaged calibration.json: a calibration whose predictions of the example's poses are
    finite (or a CalibrationError when predicting: a file the reader could not tell from a good
    one), or an error naming the file."""
    from manipcal.arm.calibration import load_calibration

    doc, done = data.draw(_damaged_json(json.loads(calibration.read_text())))
    form = data.draw(st.sampled_from(("plain",) * 6 + ("bom", "crlf", "truncate") + DAMAGING))
    note(f"{done} {form}")
    with scratch(root) as d:
        path = d / "calibration.json"
        raw = _json_bytes(doc, form, data.draw(st.floats(0, 1)))
        path.write_bytes(raw)
        try:
            cal = load_calibration(path)
        except CalibrationError as exc:
            assert str(path) in str(exc), str(exc)
        else:
            p = cal.predict(poses.q, station=poses.station, temp_c=poses.temp_c, direction=poses.direction)
            assert p.shape == (poses.n, 3) and np.all(np.isfinite(p)), done
        assert path.read_bytes() == raw


@given(data=st.data())
@examples(0.5)
def test_predict_cli_on_damaged_calibration_json(calibration, root, tracker_rows, data):
    """``manipcal predict`` with a damaged calibration.json: exit 0 with finite predictions, or 2."""
    doc, done = data.draw(_damaged_json(json.loads(calibration.read_text())))
    note(f"{done}")
    with scratch(root) as d:
        cal, poses_csv, out = d / "calibration.json", d / "poses.csv", d / "pred.csv"
        cal.write_text(json.dumps(doc))
        poses_csv.write_bytes(encode(tracker_rows, "plain"))
        rc, _, err = run_cli(["predict", str(cal), str(poses_csv), "--out", str(out)], [cal, poses_csv],
                             [out, d / "pred.outside.csv"])
        event(f"exit {rc}")
        if rc == 0:
            pred = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
            assert pred.shape == (N_ROWS, 3) and np.all(np.isfinite(pred))
        else:
            assert str(cal) in err, err


# --- URDF path ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def urdf_text(robot):
    return Path(robot.urdf_path).read_text()


_XML_VALUES = ("nan", "NaN", "inf", "-inf", "1e309", "1e300", "-1e300", "1e-320", "0", "", "abc", "0 0", "0 0 0 0",
               "nan nan nan", "inf 0 0", "1e300 0 0", "0 0 0", "1 0 0", "0 0 1e-30", "revolute", "prismatic",
               "continuous", "fixed", "floating", "planar", "iiwa_link_0", "iiwa_link_7", "flange", "-3.2", "3.2")


@st.composite
def _damaged_urdf(draw, text):
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    done = []
    for _ in range(draw(st.integers(1, 3))):
        elements = [e for e in root.iter() if e is not root]
        e = draw(st.sampled_from(elements))
        parent = next(p for p in root.iter() if e in list(p))
        kind = draw(st.sampled_from(["attr", "attr", "attr", "drop", "repeat", "drop_attr"]))
        if kind in ("attr", "drop_attr") and e.attrib:
            name = draw(st.sampled_from(sorted(e.attrib)))
            if kind == "attr":
                e.set(name, draw(st.sampled_from(_XML_VALUES)))
            else:
                del e.attrib[name]
            done.append((kind, e.tag, name))
        elif kind == "drop":
            parent.remove(e)
            done.append((kind, e.tag))
        elif kind == "repeat":
            parent.append(ET.fromstring(ET.tostring(e)))
            done.append((kind, e.tag))
    return ET.tostring(root, encoding="unicode"), done


def _sane_robot(r):
    n = r.n_joints
    assert n >= 1 and r.lower.shape == r.upper.shape == (n,)
    assert np.all(np.isfinite(r.lower)) and np.all(np.isfinite(r.upper)) and np.all(r.lower <= r.upper)
    for j in range(1, r.model.njoints):
        assert np.all(np.isfinite(r.model.jointPlacements[j].homogeneous))
    t, R = r.tip_poses(np.stack([r.lower, 0.5 * (r.lower + r.upper), r.upper]))
    assert np.all(np.isfinite(t)) and np.all(np.isfinite(R))


@given(data=st.data())
@examples(1.0)
def test_urdf_any_damage_loads_or_names_the_file(urdf_text, root, data):
    """A damaged URDF (an attribute of another kind, an element dropped or repeated, the bytes
    damaged): a robot with finite limits (lower <= upper) and finite placements, or an error
    naming the file."""
    from manipcal.arm.robot import load_robot

    text, done = data.draw(_damaged_urdf(urdf_text))
    form = data.draw(st.sampled_from(("plain",) * 8 + ("bom", "crlf", "truncate", "utf16", "binary", "empty", "nul")))
    note(f"{done} {form}")
    raw = {"plain": text.encode(), "bom": b"\xef\xbb\xbf" + text.encode(), "crlf": text.replace("\n", "\r\n").encode(),
           "truncate": text.encode()[: len(text) // 2], "utf16": text.encode("utf-16"), "binary": bytes(range(256)),
           "empty": b"", "nul": text.replace(">", ">\x00", 1).encode()}[form]
    with scratch(root) as d:
        path = d / "robot.urdf"
        path.write_bytes(raw)
        try:
            got = load_robot(path, "flange")
        except CalibrationError as exc:
            assert str(path) in str(exc), str(exc)
        else:
            _sane_robot(got)
        assert path.read_bytes() == raw


@pytest.mark.parametrize("form", ["bom", "crlf"])
def test_urdf_equivalent_forms_load_alike(robot, urdf_text, root, form):
    from manipcal.arm.robot import load_robot, model_digest

    with scratch(root) as d:
        path = d / "robot.urdf"
        path.write_bytes(b"\xef\xbb\xbf" + urdf_text.encode() if form == "bom"
                         else urdf_text.replace("\n", "\r\n").encode())
        other = load_robot(path, "flange")
    assert model_digest(other) == model_digest(robot)
    np.testing.assert_array_equal(other.lower, robot.lower)


@given(name=st.sampled_from(["", ".", "..", "nothere.urdf", "dir", "poses.csv", "robot urdf.urdf", "røbot.urdf",
                             "IIWA7", "iiwa7 ", "iiwa7.urdf", "link", "robot.urdf/"]))
@examples(0.5)
def test_calibrate_cli_urdf_paths(tracker_rows, urdf_text, root, name):
    """``calibrate --urdf PATH``: folders, missing files, a CSV, names with spaces or non-ASCII
    letters, a robot name misspelt, a broken symbolic link: exit 0 or 2 naming the path."""
    with scratch(root) as d:
        data, out = d / "poses.csv", d / "out"
        data.write_bytes(encode(tracker_rows, "plain"))
        (d / "dir").mkdir()
        (d / "robot urdf.urdf").write_text(urdf_text)
        (d / "røbot.urdf").write_text(urdf_text)
        (d / "link").symlink_to(d / "gone.urdf")
        path = str(d / name) if name and name not in ("IIWA7", "iiwa7 ") else name
        rc, _, err = run_cli(["calibrate", str(data), "--urdf", path, "--tip", "flange", "--effects", "joint_offset",
                              "--no-plots", "--out", str(out)], [data, d / "robot urdf.urdf", d / "røbot.urdf"], [out])
        event(f"exit {rc}")
        if rc == 2:
            assert (f"URDF {path!r}" if not path.strip() else path.strip()) in err, err


def _set(doc, path, value):
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


#: calibration.json files the fuzzing found read wrong (a change to a good file, then what is said).
#: Before: a UnicodeDecodeError (not UTF-8), "Expecting value" (a BOM), an error that named no file
#: (an effect listed twice: "duplicate parameter names"), an IndexError (an effect's joint of 10**30),
#: a Boost.Python.ArgumentError (a tip that is a number), an OverflowError (a value of 10**400), a
#: ValueError (an integer of 5000 digits), a TypeError (joints that are a number).
_BAD_CALIBRATIONS = {
    "utf16": (lambda d: None, "utf16", r"cannot read the calibration \(not UTF-8 text"),
    "effect_twice": (lambda d: d["effects"].insert(0, dict(d["effects"][0])), "plain", r"duplicate parameter names"),
    "joint_huge": (lambda d: _set(d, ("effects", 0, "joint"), 10**30), "plain", r"effects\[0\], 'joint': expected a joint"),
    "joint_zero": (lambda d: _set(d, ("effects", 0, "joint"), 0), "plain", r"effects\[0\], 'joint': expected a joint"),
    "tip_number": (lambda d: _set(d, ("robot", "tip"), 5), "plain", r"robot, 'tip': expected a frame name, got 5"),
    "value_huge_int": (lambda d: _set(d, ("parameters", 0, "value"), 10**400), "plain",
                       r"parameter 'reg_0_x', 'value': expected a finite number"),
    "int_of_5000_digits": (lambda d: _set(d, ("info", "seed"), 10**5000), "plain",
                           r"cannot read the calibration \(Exceeds the limit"),
    "joints_number": (lambda d: _set(d, ("robot", "joints"), 5), "plain", r"robot, 'joints': expected a list"),
    # found by the long profile through ``predict``: the coverage and info sections fed the range
    # checks unchecked (TypeError, ValueError, KeyError, IndexError tracebacks), a registration of
    # 1e308 m wrote infinite predictions with exit 0, an uncertainty factor of 10**400 overflowed
    "driver_joint_none": (lambda d: _set(d, ("coverage", "drivers", 1, "joint"), None), "plain",
                          r"coverage, 'drivers'\[1\], 'joint': expected a joint of the robot"),
    "driver_min_text": (lambda d: _set(d, ("coverage", "drivers", 1, "min"), ""), "plain",
                        r"coverage, 'drivers'\[1\], 'min': expected a finite number"),
    "driver_kind_list": (lambda d: _set(d, ("coverage", "drivers", 1, "kind"), []), "plain",
                         r"coverage, 'drivers'\[1\]: expected"),
    "driver_no_max": (lambda d: d["coverage"]["drivers"][1].pop("max"), "plain",
                      r"coverage, 'drivers'\[1\], 'max': expected a finite number"),
    "info_list": (lambda d: _set(d, ("info",), []), "plain", r"info: expected an object"),
    "joint_range_short": (lambda d: _set(d, ("info", "joint_range_rad"), [[0.0, 1.0]]), "plain",
                          r"info, 'joint_range_rad': expected 7 pairs"),
    "registration_1e308": (lambda d: _set(d, ("parameters", 1, "value"), 1e308), "plain",
                           r"parameters: expected values that put the points within 1e\+06 m"),
    "factor_huge_int": (lambda d: _set(d, ("uncertainty", "factor"), 10**400), "plain",
                        r"uncertainty, 'factor': expected 17 rows of numbers"),
}


@pytest.mark.parametrize("case", sorted(_BAD_CALIBRATIONS))
def test_calibration_json_found_by_fuzzing(calibration, root, case):
    import sys

    from manipcal.arm.calibration import load_calibration

    change, form, message = _BAD_CALIBRATIONS[case]
    doc = json.loads(calibration.read_text())
    change(doc)
    if case == "int_of_5000_digits":
        if not hasattr(sys, "set_int_max_str_digits"):
            pytest.skip("Python < 3.11 has no limit on integer digits")
        old = sys.get_int_max_str_digits()
        sys.set_int_max_str_digits(0)       # to write it; json.loads reads it under the default limit
        try:
            text = json.dumps(doc)
        finally:
            sys.set_int_max_str_digits(old)
    else:
        text = json.dumps(doc)
    with scratch(root) as d:
        path = d / "calibration.json"
        path.write_bytes(text.encode("utf-16") if form == "utf16" else text.encode())
        with pytest.raises(CalibrationError, match=message) as exc:
            load_calibration(path)
        assert str(exc.value).startswith(f"{path}: "), str(exc.value)


def test_calibration_json_with_a_bom_loads(calibration, root):
    from manipcal.arm.calibration import load_calibration

    with scratch(root) as d:
        (d / "calibration.json").write_bytes(b"\xef\xbb\xbf" + calibration.read_bytes())
        np.testing.assert_array_equal(load_calibration(d / "calibration.json").x, load_calibration(calibration).x)


@pytest.mark.parametrize("raw", [lambda t: t.encode("utf-16"), lambda t: bytes(range(256))], ids=["utf16", "binary"])
def test_urdf_that_is_not_utf8_is_named(urdf_text, root, raw):
    """Was a UnicodeDecodeError traceback."""
    from manipcal.arm.robot import load_robot

    with scratch(root) as d:
        (d / "robot.urdf").write_bytes(raw(urdf_text))
        with pytest.raises(CalibrationError, match=r"robot.urdf: cannot read the URDF \(not UTF-8 text"):
            load_robot(d / "robot.urdf", "flange")


def test_tracker_column_without_a_name_is_named(robot, tracker_rows, root):
    """A header cell erased (the station's) dropped its column in silence: every pose went to
    station "0"."""
    rows = [list(r) for r in tracker_rows]
    k = rows[0].index("station")
    rows[0][k] = ""
    with scratch(root) as d:
        (d / "t.csv").write_bytes(encode(rows, "plain"))
        with pytest.warns(CalibrationWarning, match=rf"column {k + 1} has no name in the header row but holds values "
                                                    r"\(row 1: '0'\); not read"):
            _read_tracker(d / "t.csv", robot)


def test_urdf_empty_name_is_said(capsys):
    """``--urdf ''`` said ``error: : no such URDF file``."""
    from manipcal.arm.robot import load_robot

    with pytest.raises(CalibrationError, match=r"^URDF '': an empty name, expected a URDF file or a known robot"):
        load_robot("", "flange")


@pytest.mark.parametrize("column, value, message", [
    ("x", "1.7976931348623157e308", r"row 1, column 'x': 1\.7976931348623157e\+308 mm is more than 1e\+09 mm"),
    ("z_true", "-1e300", r"row 1, column 'z_true': -1e\+300 mm is more than 1e\+09 mm"),
    ("temp_c", "-300", r"row 1, column 'temp_c': -300\.0 deg C is outside \[-273\.15, 1000\] deg C"),
])
def test_tracker_values_beyond_any_tracker_are_named(tracker_rows, root, capsys, column, value, message):
    """A position of 1.8e308 mm was read, and ``calibrate`` ended in an "SVD did not converge"
    traceback (found by the long profile); a temperature below absolute zero was taken."""
    from manipcal.__main__ import main

    rows = [list(r) for r in tracker_rows]
    rows[1][rows[0].index(column)] = value
    with scratch(root) as d:
        (d / "t.csv").write_bytes(encode(rows, "plain"))
        assert main(["calibrate", str(d / "t.csv"), "--effects", "joint_offset", "--no-plots",
                     "--out", str(d / "out")]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and str(d / "t.csv") in err, err


def test_measurement_point_beyond_any_tracker_is_named(robot, measurement_rows, root):
    rows = [list(r) for r in measurement_rows]
    rows[2][rows[0].index("y2")] = "1e300"
    with scratch(root) as d:
        (d / "m.csv").write_bytes(encode(rows, "plain"))
        with pytest.raises(CalibrationError, match=r"m.csv: row 2, column 'y2': 1e\+300 mm is more than 1e\+09 mm"):
            _read_measurement(d / "m.csv", robot)
