"""What the property-based fuzzing of manipcal's readers shares (tests/test_fuzz_*.py).

A reader is given a valid file changed by a drawn list of mutations (:func:`table_mutations`, a
byte-level :func:`encodings` form on top) and must either read it, with values a reader can
stand behind, or raise :class:`~manipcal.errors.CalibrationError` naming the file (and the row
and column of a bad cell); the CLI must exit 0 or 2 with one error line, never a traceback, never
change its input and never leave a file behind (:func:`run_cli`).

The hypothesis profiles (``ci``, the default, and ``long``) are registered in ``conftest.py``;
``HYPOTHESIS_PROFILE=long python -m pytest tests/test_fuzz_*.py`` runs the long one, and
``--hypothesis-show-statistics`` prints how many inputs each reader got.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import os
import shutil
import tempfile
from pathlib import Path

from hypothesis import settings
from hypothesis import strategies as st

from manipcal.io.files import OUTPUT_MARKER

#: Cells that are not a finite number, each of a kind a file really holds: float() refuses them,
#: or they are NaN / infinite (1e309 overflows to inf), or empty.
NOT_NUMBERS = ("nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e309", "-1e309", "", " ", "abc", "1.2.3",
               "0x1A", "1e", "--1", "+-1", "None", "null", "TRUE", "#N/A", "#DIV/0!", "1 2", "½", "∞",
               "1.5mm", "3 deg", "'4'", "NULL", "-")
#: Cells that are numbers of extreme size: a reader may take them; the run must then still end
#: in exit 0 (with finite outputs) or exit 2.
EXTREME_NUMBERS = ("1e300", "-1e300", "1e-320", "-1e-320", "1e18", "-1e18", "0", "-0", "1e-9", "123456789012",
                   "4.9e-324", "1.7976931348623157e308")
#: Header names a hand-made file has instead of the right one (case, spaces, look-alike letters).
def misspellings(name: str) -> list[str]:
    """Ways a column name gets misspelt: case, spaces, a look-alike letter, a unit suffix."""
    lookalike = str.maketrans({"x": "х", "y": "у", "z": "ᴢ", "q": "ԛ", "a": "а", "e": "е", "o": "о"})
    return [name.upper(), name.title(), f" {name}", f"{name} ", f"{name}_", f"{name}.1", f"{name}_mm",
            name.translate(lookalike), name.replace("_", " "), name[:-1] or "?", f"\ufeff{name}"]


def snapshot(*paths) -> dict:
    """sha256 of every file under ``paths`` (folders walked), by path."""
    out = {}
    for p in map(Path, paths):
        files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else []
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def listing(folder) -> set:
    """Every entry under ``folder`` (relative paths; empty when absent)."""
    folder = Path(folder)
    return {str(p.relative_to(folder)) for p in folder.rglob("*")} if folder.exists() else set()


@contextlib.contextmanager
def scratch(root):
    """A fresh folder under ``root`` for one drawn input, removed afterwards."""
    d = Path(tempfile.mkdtemp(dir=root))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def run_cli(argv, inputs, outputs):
    """Run ``manipcal.__main__.main(argv)`` in-process and check the contract of every run.

    Parameters
    ----------
    argv : list of str
    inputs : list of path-like
        Files and folders the command reads: unchanged afterwards, whatever the outcome.
    outputs : list of path-like
        Files and folders the command may write, absent before the call: after an exit 2 none
        of them exists, and their folders hold nothing more than before (no temporary files).

    Returns
    -------
    rc : int
        0 or 2 (anything else fails the test; an exception escaping ``main`` is the traceback a
        user would see and propagates).
    stdout, stderr : str
    """
    from manipcal.__main__ import main

    before = snapshot(*inputs)
    for o in map(Path, outputs):
        assert not o.exists(), f"{o} exists before the run"
    parents = {str(Path(o).parent): listing(Path(o).parent) for o in outputs}
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:            # argparse's usage errors
            rc = exc.code
    assert snapshot(*inputs) == before, f"an input was modified by {argv}"
    assert rc in (0, 2), (rc, err.getvalue())
    assert "Traceback" not in err.getvalue(), err.getvalue()
    if rc == 2:     # one error line, after the progress lines ("[   0.1 s] ...") of a run that got that far
        lines = [ln for ln in err.getvalue().strip().splitlines() if not ln.startswith("[")]
        assert len(lines) == 1 and lines[0].startswith("manipcal") and ": error: " in lines[0], err.getvalue()
        for o in map(Path, outputs):
            assert not o.exists(), f"{o} left behind by a failed run: {err.getvalue()}"
        for parent, entries in parents.items():
            assert listing(parent) == entries, f"{parent} changed by a failed run: {err.getvalue()}"
    else:
        for parent in parents:   # no temporary file or folder survives a successful run either
            left = [e for e in listing(parent) if Path(e).name.startswith(".") and Path(e).name != OUTPUT_MARKER]
            assert not left, left
    return rc, out.getvalue(), err.getvalue()


# --- tables -------------------------------------------------------------------------------------

def render(rows, delimiter=",") -> str:
    """CSV text of ``rows`` (lists of cells), quoted where a cell needs it."""
    buf = io.StringIO()
    csv.writer(buf, delimiter=delimiter, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def cell_values():
    """Any cell a damaged file may hold."""
    return st.one_of(st.sampled_from(NOT_NUMBERS), st.sampled_from(EXTREME_NUMBERS),
                     st.text(max_size=6), st.floats(allow_nan=True, allow_infinity=True).map(repr))


@st.composite
def table_mutations(draw, rows, header=True, max_mutations=3, min_mutations=1):
    """``rows`` (a header row first when ``header``) with ``min_mutations``..``max_mutations``
    drawn damages.

    Returns
    -------
    rows : list of list of str
    done : list of tuple
        What was done, for the failure report (``note``).
    """
    rows = [list(r) for r in rows]
    done = []
    first = 1 if header else 0
    for _ in range(draw(st.integers(min_mutations, max_mutations))):
        n_rows, n_cols = len(rows), max(len(r) for r in rows)
        if n_rows <= first or n_cols == 0:
            break                                   # nothing left to damage (header only, no columns)
        kinds = ["cell", "cell", "drop_row", "dup_row", "ragged", "blank_line", "drop_col", "dup_col", "swap_cols"]
        if header:
            kinds += ["rename", "rename", "header_only"]
        kind = draw(st.sampled_from(kinds))
        r = draw(st.integers(first, max(first, n_rows - 1)))
        c = draw(st.integers(0, n_cols - 1))
        if kind == "cell" and c < len(rows[r]):
            rows[r][c] = draw(cell_values())
        elif kind == "drop_row" and n_rows > first + 1:
            del rows[r]
        elif kind == "dup_row":
            rows.insert(r, list(rows[r]))
        elif kind == "ragged":
            if rows[r] and draw(st.booleans()):
                rows[r] = rows[r][:-1]
            else:
                rows[r] = rows[r] + [draw(cell_values())]
        elif kind == "blank_line":
            rows.insert(r, [])
        elif kind == "drop_col":
            rows = [[x for k, x in enumerate(row) if k != c] for row in rows]
        elif kind == "dup_col":
            rows = [row + [row[c]] if c < len(row) else row for row in rows]
        elif kind == "swap_cols":
            c2 = draw(st.integers(0, n_cols - 1))
            for row in rows:
                if max(c, c2) < len(row):
                    row[c], row[c2] = row[c2], row[c]
        elif kind == "rename" and c < len(rows[0]) and rows[0][c]:
            rows[0][c] = draw(st.sampled_from(misspellings(rows[0][c]) + [rows[0][(c + 1) % len(rows[0])], ""]))
        elif kind == "header_only":
            rows = rows[:1]
        else:
            continue
        done.append((kind, r, c))
    return rows, done


#: Byte-level forms of a CSV text. Those in EQUIVALENT are the same table in another dress: a
#: reader must read them exactly as the plain file.
EQUIVALENT = ("plain", "bom", "crlf", "cr", "semicolon_decimal_comma", "tab", "blank_lines_around", "quoted",
              "spaces_around_cells", "no_final_newline")
DAMAGING = ("truncate", "utf16", "latin1", "nul", "empty", "whitespace_only", "binary", "semicolon_decimal_point",
            "comment_line", "mixed_separators")


def encode(rows, form: str, cut: float = 0.5) -> bytes:
    """The bytes of ``rows`` written in ``form`` (one of EQUIVALENT or DAMAGING)."""
    text = render(rows)
    if form == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    if form == "crlf":
        return text.replace("\n", "\r\n").encode()
    if form == "cr":
        return text.replace("\n", "\r").encode()
    if form == "semicolon_decimal_comma":
        return render([[c.replace(".", ",") for c in r] for r in rows], ";").encode()
    if form == "semicolon_decimal_point":
        return render(rows, ";").encode()
    if form == "tab":
        return render(rows, "\t").encode()
    if form == "blank_lines_around":
        return ("\n \n" + text + "\n\n").encode()
    if form == "quoted":
        buf = io.StringIO()
        csv.writer(buf, quoting=csv.QUOTE_ALL, lineterminator="\n").writerows(rows)
        return buf.getvalue().encode()
    if form == "spaces_around_cells":
        return render([[f" {c} " for c in r] for r in rows]).encode()
    if form == "no_final_newline":
        return text.rstrip("\n").encode()
    if form == "truncate":
        b = text.encode()
        return b[: int(len(b) * cut)]
    if form == "utf16":
        return text.encode("utf-16")
    if form == "latin1":
        return text.replace("x", "\xb5", 1).encode("latin-1", errors="replace")
    if form == "nul":
        return text.replace(",", ",\x00", 1).encode()
    if form == "empty":
        return b""
    if form == "whitespace_only":
        return b" \n\t\n\r\n"
    if form == "binary":
        return bytes(range(256)) * 3
    if form == "comment_line":
        return ("# exported by a tracker\n" + text).encode()
    if form == "mixed_separators":
        lines = text.splitlines()
        return "\n".join([lines[0]] + [ln.replace(",", ";") if k % 2 else ln for k, ln in enumerate(lines[1:])]).encode()
    assert form == "plain", form
    return text.encode()


def examples(share: float = 1.0) -> settings:
    """The loaded profile's ``max_examples`` scaled by ``share`` (at least 5): slow properties
    (a CLI run each) take a share of the budget of the fast ones."""
    return settings(max_examples=max(5, int(settings.default.max_examples * share)))
