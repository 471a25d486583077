"""Unusual and malformed inputs as a new user makes them: nothing lost, nothing silently wrong.

Each case runs in-process through ``manipcal.__main__.main`` (an exception escaping it is the
traceback a user would see, and fails the test). A refusal is exit 2 with one line naming the
file (or option) and the reason; an accepted input that manipcal suspects says so in a
``warning:`` line.
"""
from __future__ import annotations

import csv
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from manipcal.__main__ import main

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"


def run(argv, capsys):
    """(exit status, stdout, stderr) of ``manipcal ARGV``."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:       # argparse's errors exit through the parser
        code = exc.code
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err, out.err
    return code, out.out, out.err


def refused(argv, capsys) -> str:
    """The one error line of a command that must exit 2."""
    code, _, err = run(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2, (argv, code, err)
    assert lines and lines[-1].startswith("manipcal") and "error:" in lines[-1], err
    assert sum("error:" in line for line in lines) == 1, err
    return lines[-1]


def _rows(path=EXAMPLE):
    rows = list(csv.reader(Path(path).open()))
    return rows[0], rows[1:]


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


@pytest.fixture(scope="module")
def cal(tmp_path_factory):
    """A geometry calibration of the example (no plots): calibration.json's folder."""
    out = tmp_path_factory.mktemp("cal") / "cal"
    assert main(["calibrate", str(EXAMPLE), "--effects", "geometry", "--no-plots", "--out", str(out)]) == 0
    return out


# --- permissions --------------------------------------------------------------------------------

def test_single_file_outputs_have_the_permissions_of_the_umask(cal, tmp_path, capsys):
    """simulate, plan, predict and compensate write -rw-r----- under umask 027 (they came out
    -rw------- whatever the umask: the temporary file's mode)."""
    old = os.umask(0o027)
    try:
        assert run(["simulate", "--poses", "20", "--out", tmp_path / "sim.csv"], capsys)[0] == 0
        assert run(["plan", "--poses", "3", "--candidates", "200", "--out", tmp_path / "poses.csv"], capsys)[0] == 0
        assert run(["predict", cal / "calibration.json", tmp_path / "sim.csv", "--out", tmp_path / "pred.csv"],
                   capsys)[0] == 0
        assert run(["compensate", cal / "calibration.json", tmp_path / "sim.csv", "--out", tmp_path / "commands.csv"],
                   capsys)[0] == 0
    finally:
        os.umask(old)
    modes = {p.name: oct(p.stat().st_mode & 0o777) for p in tmp_path.iterdir() if not p.name.startswith(".")}
    assert {"sim.csv", "poses.csv", "poses.json", "pred.csv", "pred.outside.csv", "commands.csv"} <= set(modes)
    assert modes == {name: oct(0o640) for name in modes}
