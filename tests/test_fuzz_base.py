"""Property-based fuzzing of the base readers: the session time series (``ID_run-NN.csv``), the
OptiOdom session folder (``ID_metadata.csv`` and its runs) and the base spec TOML.

Every drawn input either reads (with values a reader can stand behind: finite, positive where a
length is, the shapes the metadata say) or raises :class:`CalibrationError` naming the file (and
the row and column of a bad cell); through ``manipcal base``, exit 0 or 2 with one line, the
session unchanged, nothing left behind (tests/fuzzing.py). The equivalent forms of a run file
(BOM, CRLF, CR, quotes, blank lines, padded cells) read exactly as the plain file.

Profiles (registered in conftest.py): ``ci``, the default, derandomized (the same inputs on every
run); ``long`` on demand, 10 times the inputs, random each run::

    HYPOTHESIS_PROFILE=long python -m pytest tests/test_fuzz_*.py --hypothesis-show-statistics
"""
from __future__ import annotations

import copy
import json
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import event, given, note
from hypothesis import strategies as st

from fuzzing import (DAMAGING, EXTREME_NUMBERS, NOT_NUMBERS, encode, examples, misspellings, run_cli, scratch,
                     table_mutations)
from manipcal.errors import CalibrationError, CalibrationWarning

REPO = Path(__file__).resolve().parents[1]
#: Rows of a run file the fuzzing starts from (a run of the simulated square has 361).
RUN_ROWS = 40
#: The forms of a run file that hold the same table: OptiOdom files are ','-separated with '.'
#: decimals, so ';' and tabs are not among them (they must be refused with a message).
RUN_EQUIVALENT = ("plain", "bom", "crlf", "cr", "blank_lines_around", "quoted", "spaces_around_cells",
                  "no_final_newline")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_base")


@pytest.fixture(scope="module")
def session(root):
    """A simulated OptiOdom diff square session (4 runs, metadata as OptiOdom writes it)."""
    from helpers import true_diff_spec, write_square_session

    return write_square_session(root / "sessions", true_diff_spec())


def _cells(path):
    return [line.split(",") for line in Path(path).read_text().splitlines()]


def _copy_session(src: Path, dst_root: Path) -> Path:
    dst = dst_root / src.name
    shutil.copytree(src, dst)
    return dst


# --- session time series: one run file ------------------------------------------------------------

def _sane_run(run, n_wheels):
    T = len(run.t)
    assert T >= 2 and run.pose.shape == (T, 3) and run.ticks.shape == (T, n_wheels)
    assert np.all(np.isfinite(run.t)) and np.all(np.isfinite(run.pose)) and np.all(np.isfinite(run.ticks))
    assert np.all(np.diff(run.t) > 0)


@given(form=st.sampled_from(RUN_EQUIVALENT))
@examples(0.2)
def test_run_equivalent_forms_read_alike(session, root, form):
    from manipcal.io.optiodom import read_run

    rows = _cells(next(session.glob("*_run-01.csv")))[:RUN_ROWS]
    with scratch(root) as d:
        plain, other = d / "x_run-01.csv", d / "y_run-01.csv"
        plain.write_bytes(encode(rows, "plain"))
        other.write_bytes(encode(rows, form))
        a, b = read_run(plain, 2), read_run(other, 2)
    for name in ("t", "pose", "ticks"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@given(row=st.integers(1, RUN_ROWS), column=st.integers(1, 6), value=st.sampled_from(NOT_NUMBERS),
       form=st.sampled_from(RUN_EQUIVALENT))
@examples(0.5)
def test_run_bad_cell_is_named_by_row_and_column(session, root, row, column, value, form):
    """A cell that is not a finite number is an error naming the file, its row and its column
    (columns of a file without a header are numbered from 1)."""
    from manipcal.io.optiodom import read_run

    rows = _cells(next(session.glob("*_run-01.csv")))[:RUN_ROWS]
    if not value.strip() and column == 6:
        value = "abc"         # an empty last cell is padding (dropped), not a bad cell
    rows[row - 1][column - 1] = value
    with scratch(root) as d:
        path = d / "s_run-01.csv"
        path.write_bytes(encode(rows, form))
        with pytest.raises(CalibrationError) as exc:
            read_run(path, 2)
    msg = str(exc.value)
    row += 2 if form == "blank_lines_around" else 0    # its two leading blank lines are counted
    assert str(path) in msg and f"row {row}," in msg and f"column {column}:" in msg, msg


@given(data=st.data())
@examples(1.5)
def test_run_any_damage_reads_or_names_the_file(session, root, data):
    from manipcal.io.optiodom import read_run

    rows = _cells(next(session.glob("*_run-01.csv")))[:RUN_ROWS]
    rows, done = data.draw(table_mutations(rows, header=False))
    form = data.draw(st.sampled_from(RUN_EQUIVALENT + DAMAGING))
    cut = data.draw(st.floats(0, 1))
    n_wheels = data.draw(st.sampled_from([2, 2, 2, 3, 1]))
    note(f"{done} {form} n_wheels={n_wheels}")
    with scratch(root) as d:
        path = d / "s_run-07.csv"
        raw = encode(rows, form, cut)
        path.write_bytes(raw)
        try:
            run = read_run(path, n_wheels)
        except CalibrationError as exc:
            assert str(path) in str(exc), str(exc)
        else:
            _sane_run(run, n_wheels)
            assert run.name == "run-07"
        assert path.read_bytes() == raw


# --- OptiOdom session: the metadata and the folder ------------------------------------------------

_META_KEYS = ("type", "ngear", "encRes", "Li", "Di", "N", "L")


@st.composite
def _damaged_metadata(draw, rows, min_mutations=1):
    """Metadata rows with 1-3 damages: a value of another kind, a key misspelt, dropped,
    repeated, an extra value or one value less, or any generic table damage."""
    rows = [list(r) for r in rows]
    done = []
    for _ in range(draw(st.integers(min_mutations, 3))):
        keyed = [k for k, r in enumerate(rows) if r and r[0] in _META_KEYS]
        if not keyed:
            break
        k = draw(st.sampled_from(keyed))
        kind = draw(st.sampled_from(["value", "value", "extreme", "misspell", "drop", "repeat", "extra", "fewer",
                                     "table"]))
        if kind in ("value", "extreme") and len(rows[k]) < 2:
            rows[k].append("")              # a key whose values were all dropped: give it one
        if kind == "value":
            rows[k][draw(st.integers(1, max(1, len(rows[k]) - 1)))] = draw(st.sampled_from(NOT_NUMBERS + (
                "diff", "omni3", "omni4", "tricyc", "Diff", "mecanum", "0", "-1", "2.5")))
        elif kind == "extreme":
            rows[k][draw(st.integers(1, max(1, len(rows[k]) - 1)))] = draw(st.sampled_from(EXTREME_NUMBERS))
        elif kind == "misspell":
            rows[k][0] = draw(st.sampled_from(misspellings(rows[k][0])))
        elif kind == "drop":
            del rows[k]
        elif kind == "repeat":
            rows.insert(k, list(rows[k]))
        elif kind == "extra":
            rows[k].append(draw(st.sampled_from(("0.084", "1", "", "x"))))
        elif kind == "fewer" and len(rows[k]) > 1:
            rows[k] = rows[k][:-1]
        elif kind == "table":
            rows, more = draw(table_mutations(rows, header=False, max_mutations=1))
            done += more
        done.append((kind, k))
    return rows, done


def _sane_session(s, n_runs):
    from manipcal.io.optiodom import _KNOWN_TYPES, MAX_METRES

    assert s.kind in _KNOWN_TYPES
    for v in (s.gear_ratio, s.enc_res, s.wheelbase_m):
        assert math.isfinite(v) and v > 0
    assert np.all(np.isfinite(s.wheel_diameters_m)) and np.all(s.wheel_diameters_m > 0)
    assert np.all(s.wheel_diameters_m <= MAX_METRES["Di"]) and s.wheelbase_m <= MAX_METRES["Li"]
    assert s.side_m is None or (math.isfinite(s.side_m) and 0 < s.side_m <= MAX_METRES["L"])
    assert len(s.runs) == n_runs
    for r in s.runs:
        _sane_run(r, s.n_wheels)


@given(data=st.data())
@examples(1.0)
def test_session_damaged_metadata_reads_or_names_the_file(session, root, data):
    from manipcal.io.optiodom import read_session

    rows = [r for r in _cells(next(session.glob("*_metadata.csv")))]
    rows, done = data.draw(_damaged_metadata(rows))
    form = data.draw(st.sampled_from(("plain",) * 10 + ("bom", "crlf", "no_final_newline") + DAMAGING))
    note(f"{done} {form}")
    with scratch(root) as d:
        s = _copy_session(session, d)
        meta = s / f"{s.name}_metadata.csv"
        meta.write_bytes(encode(rows, form, data.draw(st.floats(0, 1))))
        before = {p.name: p.read_bytes() for p in s.iterdir()}
        try:
            got = read_session(s)
        except CalibrationError as exc:
            assert str(s) in str(exc), str(exc)
        else:
            _sane_session(got, 4)
        assert {p.name: p.read_bytes() for p in s.iterdir()} == before


#: Values a metadata key may be given instead of its own.
_META_VALUES = NOT_NUMBERS + EXTREME_NUMBERS + ("diff", "omni3", "omni4", "tricyc", "Diff", "mecanum", "-1", "2.5",
                                               "84", "200", "4.0", "1,2")


@given(key=st.sampled_from(_META_KEYS), value=st.sampled_from(_META_VALUES), column=st.integers(1, 2))
@examples(1.0)
def test_session_one_metadata_value_reads_or_names_the_key(session, root, key, value, column):
    """One value of one key replaced by a value of another kind or size: a sane session, or an
    error naming the metadata file and the key."""
    from manipcal.io.optiodom import read_session

    rows = _cells(next(session.glob("*_metadata.csv")))
    row = next(r for r in rows if r[0] == key)
    row[min(column, len(row) - 1)] = value
    with scratch(root) as d:
        s = _copy_session(session, d)
        meta = s / f"{s.name}_metadata.csv"
        meta.write_bytes(encode(rows, "plain"))
        try:
            got = read_session(s)
        except CalibrationError as exc:
            assert str(s) in str(exc), str(exc)
            if str(meta) in str(exc) and "separated by" not in str(exc):   # the key, or the one it contradicts
                assert "key '" in str(exc), str(exc)
        else:
            _sane_session(got, 4)


@pytest.mark.parametrize("n", ["inf", "1e309", "2.5", "0"])
def test_session_run_count_that_is_no_count_is_named(session, root, n):
    """``N`` of inf was an OverflowError traceback; 2.5 was read as 2 runs."""
    from manipcal.io.optiodom import read_session

    with scratch(root) as d:
        s = _copy_session(session, d)
        meta = s / f"{s.name}_metadata.csv"
        meta.write_text(meta.read_text().replace("N,4", f"N,{n}"))
        with pytest.raises(CalibrationError, match=rf"{meta}: key 'N', column 2: expected a whole number of runs"):
            read_session(s)


@given(data=st.data())
@examples(1.0)
def test_session_damaged_folder_reads_or_names_the_file(session, root, data):
    """Run files damaged, dropped, added, renamed, empty; the metadata file missing."""
    from manipcal.io.optiodom import read_session

    with scratch(root) as d:
        s = _copy_session(session, d)
        runs = sorted(s.glob("*_run-*.csv"))
        kind = data.draw(st.sampled_from(["damage_run", "damage_run", "drop_run", "extra_run", "rename_run",
                                          "no_metadata", "metadata_folder", "run_folder"]))
        k = data.draw(st.integers(0, len(runs) - 1))
        note(f"{kind} {k}")
        if kind == "damage_run":
            rows, done = data.draw(table_mutations(_cells(runs[k])[:RUN_ROWS], header=False))
            form = data.draw(st.sampled_from(RUN_EQUIVALENT + DAMAGING))
            note(f"{done} {form}")
            runs[k].write_bytes(encode(rows, form, data.draw(st.floats(0, 1))))
        elif kind == "drop_run":
            runs[k].unlink()
        elif kind == "extra_run":
            shutil.copy(runs[k], s / f"{s.name}_run-{data.draw(st.sampled_from(['05', '5', '00', 'x', '99']))}.csv")
        elif kind == "rename_run":
            runs[k].rename(s / data.draw(st.sampled_from([f"{s.name}_run-{k + 1}.csv", f"{s.name}_Run-{k + 1:02d}.csv",
                                                          f"{s.name}_run-{k + 1:02d}.CSV", f"x_run-{k + 1:02d}.csv"])))
        elif kind == "no_metadata":
            (s / f"{s.name}_metadata.csv").unlink()
        elif kind == "metadata_folder":
            (s / f"{s.name}_metadata.csv").unlink()
            (s / f"{s.name}_metadata.csv").mkdir()
        else:
            runs[k].unlink()
            runs[k].mkdir()
        before = {p.name: p.read_bytes() for p in s.iterdir() if p.is_file()}
        try:
            got = read_session(s)
        except CalibrationError as exc:
            assert str(s) in str(exc), str(exc)
        else:
            _sane_session(got, len(got.runs))
            assert len(got.runs) >= 1
        assert {p.name: p.read_bytes() for p in s.iterdir() if p.is_file()} == before


def _base_argv(s, out, method):
    return ["base", str(s), "--method", method, "--json", str(out)] + (
        ["--no-tuning", "--no-diagnosis"] if method == "trace" else [])


@given(data=st.data())
@examples(0.5)
def test_base_cli_on_damaged_sessions(session, root, data):
    """``manipcal base`` on a session with damaged metadata or a damaged run: exit 0 with a JSON of
    finite, positive wheel diameters and wheelbase, or exit 2 with one line; the session unchanged,
    no JSON left after a failure."""
    with scratch(root) as d:
        s = _copy_session(session, d)
        if data.draw(st.booleans()):   # no damage at all, a few times: the run must then work
            rows, done = data.draw(_damaged_metadata(_cells(s / f"{s.name}_metadata.csv"), min_mutations=0))
            target = s / f"{s.name}_metadata.csv"
        else:
            target = sorted(s.glob("*_run-*.csv"))[data.draw(st.integers(0, 3))]
            rows, done = data.draw(table_mutations(_cells(target), header=False, max_mutations=2, min_mutations=0))
        form = data.draw(st.sampled_from(RUN_EQUIVALENT + DAMAGING))
        target.write_bytes(encode(rows, form))
        method = data.draw(st.sampled_from(["umbmark", "umbmark", "straight", "trace"]))
        note(f"{target.name} {done} {form} {method}")
        out = d / "base.json"
        rc, _, err = run_cli(_base_argv(s, out, method), [s], [out])
        event(f"exit {rc}")
        note(err)
        if rc == 0:
            res = json.loads(out.read_text())
            assert all(math.isfinite(v) and v > 0 for v in res["wheel_diameters_m"] + [res["wheelbase_m"]])
        else:
            assert str(s) in err or "argument" in err, err


# --- base spec TOML ---------------------------------------------------------------------------------

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)      # a TOML basic string is a JSON string for these characters
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(doc: dict) -> str:
    """TOML of a spec document: top-level keys, then each ``[[wheels]]`` table (a ``wheels`` that
    is not a list of tables is written inline)."""
    lines = []
    wheels = doc.get("wheels")
    tables = isinstance(wheels, list) and wheels and all(isinstance(w, dict) for w in wheels)
    for k, v in doc.items():
        if k != "wheels" or not tables:
            lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    for w in wheels if tables else []:
        lines.append("\n[[wheels]]")
        lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in w.items()]
    return "\n".join(lines) + "\n"


def spec_doc(name: str) -> dict:
    import tomllib

    with open(REPO / "mobile" / "robots" / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


#: Values of another kind or size than a spec key wants.
_TOML_VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324, 0.0, -0.0, -0.1, 1e-12, 84.0, 1e6]),
    st.sampled_from([0, -1, 10**18, -(10**18), 2**63 - 1, 1]),
    st.sampled_from(["", "0.1", "abc", "nan", "fixed", "omni", "diff", "mecanum", "Fixed", "0,084"]),
    st.booleans(), st.lists(st.floats(allow_nan=True), max_size=3),
    st.builds(lambda: {"a": 1.0}), st.builds(lambda: [{}]))    # fresh objects: a later damage may change them


@st.composite
def _damaged_spec(draw, names=("optiodom_diff", "optiodom_omni3"), min_mutations=1):
    doc = spec_doc(draw(st.sampled_from(names)))
    done = []
    for _ in range(draw(st.integers(min_mutations, 3))):
        wheels = doc.get("wheels")
        in_wheel = isinstance(wheels, list) and wheels and isinstance(wheels[0], dict) and draw(st.booleans())
        table = draw(st.sampled_from([w for w in wheels if isinstance(w, dict)] or [doc])) if in_wheel else doc
        if not table:
            continue
        key = draw(st.sampled_from(sorted(table)))
        kind = draw(st.sampled_from(["value", "value", "drop", "misspell", "wheels"]))
        if kind == "value":
            table[key] = draw(_TOML_VALUES)
        elif kind == "drop":
            del table[key]
        elif kind == "misspell":
            table[draw(st.sampled_from(misspellings(key)))] = table.pop(key)
        elif isinstance(wheels, list):
            what = draw(st.sampled_from(["drop", "repeat", "none", "scalar", "empty"]))
            if what == "drop" and wheels:
                wheels.pop(draw(st.integers(0, len(wheels) - 1)))
            elif what == "repeat" and wheels:
                wheels.append(copy.deepcopy(wheels[0]))      # a table, or whatever a damage put there
            elif what == "none":
                doc.pop("wheels")
            elif what == "scalar":
                doc["wheels"] = draw(st.sampled_from([3, "right,left", 0.1]))
            else:
                doc["wheels"] = []
            key = f"wheels:{what}"
        done.append((kind, key))
    return doc, done


def _sane_spec(spec):
    assert spec.n_wheels >= 2 and spec.drive in ("diff", "omni3", "omni4", "omni")
    for w in spec.wheels:
        assert all(math.isfinite(v) for v in (w.x, w.y, w.yaw, w.diameter)), w
        assert w.diameter > 0 and w.kind in ("fixed", "omni")
    assert spec.ticks_per_rad is None or (math.isfinite(spec.ticks_per_rad) and spec.ticks_per_rad > 0)
    assert math.isfinite(spec.wheelbase) and spec.wheelbase > 0


@given(data=st.data())
@examples(1.5)
def test_spec_toml_any_damage_reads_or_names_the_file(root, data):
    """A damaged spec: a sane BaseSpec or an error naming the file; a key that no spec has (a
    misspelt one) is never dropped in silence: an error or a warning names it."""
    from manipcal.mobile.model import load_spec

    doc, done = data.draw(_damaged_spec())
    form = data.draw(st.sampled_from(("plain", "plain", "plain", "bom", "crlf") + DAMAGING))
    note(f"{done} {form}\n{toml_text(doc)}")
    misspelt = [k for kind, k in done if kind == "misspell"]
    with scratch(root) as d:
        path = d / "spec.toml"
        raw = toml_text(doc).encode() if form in ("plain", "bom", "crlf") else encode([["x"]], form)
        if form == "bom":
            raw = b"\xef\xbb\xbf" + raw
        elif form == "crlf":
            raw = raw.replace(b"\n", b"\r\n")
        path.write_bytes(raw)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                got = load_spec(path)
            except CalibrationError as exc:
                assert str(path) in str(exc), str(exc)
            else:
                _sane_spec(got)
                said = " ".join(str(w.message) for w in caught if issubclass(w.category, CalibrationWarning))
                for key in misspelt:
                    wrong = [k for k in doc if k not in spec_doc("optiodom_diff")] + [
                        k for w in doc.get("wheels", []) if isinstance(w, dict) for k in w
                        if k not in ("name", "x_m", "y_m", "yaw_rad", "yaw_deg", "diameter_m", "kind")]
                    for k in wrong:
                        assert repr(k) in said, (k, said)
        assert path.read_bytes() == raw


@pytest.mark.parametrize("form", ["bom", "crlf"])
def test_spec_toml_equivalent_forms_read_alike(root, form):
    """A spec saved with a BOM (Windows Notepad) or CRLF line ends is the same spec."""
    from manipcal.mobile.model import load_spec

    path = REPO / "mobile" / "robots" / "optiodom_omni3.toml"
    with scratch(root) as d:
        other = d / "omni3.toml"
        raw = path.read_bytes()
        other.write_bytes(b"\xef\xbb\xbf" + raw if form == "bom" else raw.replace(b"\n", b"\r\n"))
        a, b = load_spec(path), load_spec(other)
    assert a.wheels == b.wheels and a.ticks_per_rad == b.ticks_per_rad


@pytest.mark.parametrize("raw", [b"\xff\xfe" + 'drive = "diff"'.encode("utf-16-le"), bytes(range(256))], ids=["utf16", "binary"])
def test_spec_toml_that_is_not_utf8_is_named(root, raw):
    """A spec in UTF-16 or binary: an error naming the file (was a UnicodeDecodeError traceback)."""
    from manipcal.mobile.model import load_spec

    with scratch(root) as d:
        (d / "spec.toml").write_bytes(raw)
        with pytest.raises(CalibrationError, match=r"spec.toml: cannot read TOML spec: not UTF-8 text"):
            load_spec(d / "spec.toml")


@given(data=st.data())
@examples(0.5)
def test_base_cli_with_damaged_spec(session, root, data):
    """``manipcal base SESSION --spec X.toml`` with a damaged spec: exit 0 or 2, nothing left."""
    doc, done = data.draw(_damaged_spec(("optiodom_diff",), min_mutations=0))
    note(f"{done}\n{toml_text(doc)}")
    with scratch(root) as d:
        spec, out = d / "spec.toml", d / "base.json"
        spec.write_text(toml_text(doc))
        rc, _, err = run_cli(["base", str(session), "--method", "umbmark", "--spec", str(spec), "--json", str(out)],
                             [session, spec], [out])
        event(f"exit {rc}")
        note(err)
        if rc == 2:
            assert str(spec) in err or str(session) in err, err


#: Specs the fuzzing found read wrong, each with what is now said (the optiodom_diff spec changed
#: at one key). Before: a TypeError or AttributeError traceback (wheels not tables, a table for a
#: number), a ValueError traceback (an empty string for a number), a NaN ticks_per_rad taken, a
#: misspelt yaw_deg read as yaw 0, a lone gear_ratio dropped in silence, a LinAlgError (1e300 m).
_BAD_SPECS = {
    "wheels_scalar": (lambda d: d.update(wheels=3), r"key 'wheels': expected \[\[wheels\]\] tables"),
    "wheels_string": (lambda d: d.update(wheels="right,left"), r"key 'wheels': expected \[\[wheels\]\] tables"),
    "counts_empty_string": (lambda d: d.update(encoder_counts_per_motor_turn=""),
                            r"key 'encoder_counts_per_motor_turn': expected a number \[counts\], got ''"),
    "counts_nan": (lambda d: d.update(encoder_counts_per_motor_turn=math.nan),
                   r"key 'encoder_counts_per_motor_turn': expected a positive number"),
    "counts_table": (lambda d: d.update(encoder_counts_per_motor_turn={"a": 1.0}), r"expected a number \[counts\]"),
    "gear_alone": (lambda d: d.pop("encoder_counts_per_motor_turn"),
                   r"key 'gear_ratio' without 'encoder_counts_per_motor_turn'"),
    "yaw_misspelt": (lambda d: d["wheels"][0].update(yaw_degs=d["wheels"][0].pop("yaw_rad")),
                     r"wheel 1: unknown key 'yaw_degs' \(did you mean 'yaw_deg'\?\)"),
    "yaw_twice": (lambda d: d["wheels"][1].update(yaw_deg=0.0), r"wheel 2: both 'yaw_rad' and 'yaw_deg'"),
    "x_huge": (lambda d: d["wheels"][0].update(x_m=1e300), r"too large to compute with"),
    "x_inf": (lambda d: d["wheels"][0].update(x_m=math.inf), r"wheel 1: key 'x_m': expected a finite number"),
    "kind_number": (lambda d: d["wheels"][0].update(kind=1), r"wheel 1: key 'kind': expected a string"),
}


@pytest.mark.parametrize("case", sorted(_BAD_SPECS))
def test_spec_toml_found_by_fuzzing(root, case):
    from manipcal.mobile.model import load_spec

    change, message = _BAD_SPECS[case]
    doc = spec_doc("optiodom_diff")
    change(doc)
    with scratch(root) as d:
        (d / "spec.toml").write_text(toml_text(doc))
        with pytest.raises(CalibrationError, match=message) as exc:
            load_spec(d / "spec.toml")
        assert str(d / "spec.toml") in str(exc.value)


def test_spec_toml_unknown_top_level_key_is_named(root):
    """A misspelt ``ticks_per_rad`` was dropped in silence (the spec then had no ticks per radian)."""
    from manipcal.mobile.model import load_spec

    doc = spec_doc("optiodom_diff")
    doc["ticks_per_radian"] = 445.0
    with scratch(root) as d:
        (d / "spec.toml").write_text(toml_text(doc))
        with pytest.warns(CalibrationWarning, match=r"'ticks_per_radian' \(did you mean 'ticks_per_rad'\?\) not read"):
            load_spec(d / "spec.toml")


def test_procedure_errors_name_the_session(session, root, capsys):
    """``base --method umbmark`` on a session whose run stops half-way said ``umbmark: run 2 turns
    by -179.9 deg in total`` without naming the session."""
    from manipcal.__main__ import main

    with scratch(root) as d:
        s = _copy_session(session, d)
        run = sorted(s.glob("*_run-*.csv"))[1]
        lines = run.read_text().splitlines()
        run.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
        assert main(["base", str(s), "--method", "umbmark"]) == 2
        err = capsys.readouterr().err
        assert f"error: {s}: umbmark: run 2 turns by" in err, err
