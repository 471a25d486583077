"""No command writes over a file it read, nor over an existing file without ``--force``; an output
folder holds one run (issue 26, "Inputs lost").

Before: ``calibrate clash/predictions.csv --out clash`` replaced its input with its output,
``inspect D --html D/calibration.json`` the calibration with the page, ``plan`` without ``--out``
the ``poses.csv`` and ``poses.json`` of the current folder, and ``calibrate --no-plots`` into the
folder of an earlier run left that run's ``report.html`` and plots beside the new files.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from manipcal.__main__ import build_parser, main

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"
FAST = ["--effects", "geometry", "--no-plots"]
MARKER = ".manipcal-output.json"


def _state(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A calibrate output folder (with plots: report.html, PNGs) and the data it was made from."""
    d = tmp_path_factory.mktemp("cal")
    shutil.copy(EXAMPLE, d / "ex.csv")
    assert main(["calibrate", str(d / "ex.csv"), "--effects", "geometry", "--out", str(d / "out")]) == 0
    return d


def test_calibrate_never_writes_over_its_input(tmp_path, capsys):
    clash = tmp_path / "clash"
    clash.mkdir()
    shutil.copy(EXAMPLE, clash / "predictions.csv")
    before = _state(clash)
    for force in ([], ["--force"]):           # not even forced: an input is never overwritten
        assert main(["calibrate", str(clash / "predictions.csv"), *FAST, "--out", str(clash), *force]) == 2
        line = _one_error_line(capsys)
        assert f"--out {clash}: holds the input DATA {clash / 'predictions.csv'}" in line, line
        assert _state(clash) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_calibrate_never_replaces_its_urdf(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    from manipcal.arm.robot import load_robot
    urdf = out / "robot.urdf"
    shutil.copy(load_robot("iiwa7").urdf_path, urdf)
    assert main(["calibrate", str(EXAMPLE), *FAST, "--urdf", str(urdf), "--tip", "flange", "--out", str(out),
                 "--force"]) == 2
    assert "holds the input --urdf" in _one_error_line(capsys)
    assert urdf.read_bytes() == Path(load_robot("iiwa7").urdf_path).read_bytes()


def test_a_rerun_replaces_the_earlier_set_as_a_whole(calibrated, tmp_path):
    """``--no-plots`` into the folder of a run with plots: no report.html or PNG of it stays."""
    out = tmp_path / "out"
    shutil.copytree(calibrated / "out", out)
    assert (out / "report.html").exists() and list(out.glob("*.png"))
    assert main(["calibrate", str(calibrated / "ex.csv"), *FAST, "--seed", "3", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([MARKER, "calibrated.urdf", "calibration.json", "predictions.csv", "report.json",
                            "report.md"]), names
    marker = json.loads((out / MARKER).read_text())
    assert marker["written_by"] == "manipcal calibrate" and marker["files"] == [n for n in names if n != MARKER]
    assert json.loads((out / "calibration.json").read_text())["info"]["seed"] == 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]     # nothing left beside it


def test_calibrate_refuses_a_folder_of_other_files_unless_forced(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("months of work")
    assert main(["calibrate", str(EXAMPLE), *FAST, "--out", str(out)]) == 2
    line = _one_error_line(capsys)
    assert "not a manipcal output folder (it holds thesis.tex)" in line and "--force" in line, line
    assert _state(out) == {"thesis.tex": b"months of work"}
    assert main(["calibrate", str(EXAMPLE), *FAST, "--out", str(out), "--force"]) == 0
    assert (out / "calibration.json").exists() and not (out / "thesis.tex").exists()


def test_inspect_never_writes_the_page_over_what_it_shows(calibrated, capsys):
    out = calibrated / "out"
    cal = out / "calibration.json"
    before = cal.read_bytes()
    for force in ([], ["--force"]):
        assert main(["inspect", str(out), "--html", str(cal), *force]) == 2
        line = _one_error_line(capsys)
        assert "--html" in line and "input DIR" in line and "calibration.json" in line, line
        assert cal.read_bytes() == before


def test_inspect_writes_over_an_existing_page_only_with_force(calibrated, tmp_path, capsys):
    pytest.importorskip("meshcat")
    page = tmp_path / "view.html"
    page.write_text("an earlier page")
    assert main(["inspect", str(calibrated / "out"), "--html", str(page)]) == 2
    assert "exists" in _one_error_line(capsys) and page.read_text() == "an earlier page"
    assert main(["inspect", str(calibrated / "out"), "--html", str(page), "--force"]) == 0
    assert page.read_text() != "an earlier page"


def test_plan_default_is_in_its_help_and_kept_without_force(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    help_text = build_parser()._subparsers._group_actions[0].choices["plan"].format_help()
    assert "default poses.csv and poses.json in the current folder" in " ".join(help_text.split())
    argv = ["plan", "--poses", "3", "--candidates", "200", "--criterion", "D"]
    for existing in ("poses.csv", "poses.json"):
        (tmp_path / existing).write_text("the user's own")
        assert main(argv) == 2
        line = _one_error_line(capsys)
        assert f"argument --out: {existing} exists" in line and "--force" in line, line
        assert (tmp_path / existing).read_text() == "the user's own"
        (tmp_path / existing).unlink()
    (tmp_path / "poses.csv").write_text("the user's own")
    assert main(argv + ["--force"]) == 0
    assert (tmp_path / "poses.csv").read_text().startswith("q1,") and (tmp_path / "poses.json").exists()


@pytest.mark.parametrize("cmd", ["predict", "compensate", "simulate"])
def test_file_outputs_are_kept_without_force(cmd, calibrated, tmp_path, capsys):
    out = tmp_path / "o.csv"
    cal, data = str(calibrated / "out" / "calibration.json"), str(calibrated / "ex.csv")
    argv = {"predict": ["predict", cal, data], "compensate": ["compensate", cal, data],
            "simulate": ["simulate", "--poses", "20"]}[cmd] + ["--out", str(out)]
    for existing in ([out] if cmd == "simulate" else [out, tmp_path / "o.outside.csv"]):
        existing.write_text("an earlier file")
        assert main(argv) == 2
        line = _one_error_line(capsys)
        assert f"argument --out: {existing} exists; manipcal writes over a file only with --force" in line, line
        assert existing.read_text() == "an earlier file"
        existing.unlink()
    out.write_text("an earlier file")
    assert main(argv + ["--force"]) == 0
    assert out.read_text() != "an earlier file"


def test_every_command_that_writes_has_force():
    sub = build_parser()._subparsers._group_actions[0].choices
    writes = {name for name, p in sub.items()
              if any(set(a.option_strings) & {"--out", "--html", "--json", "--plots"} for a in p._actions)
              and name != "identifiability"}          # its --json prints, writes no file
    assert writes == {"calibrate", "predict", "compensate", "simulate", "plan", "inspect", "base"}
    for name in writes:
        assert any("--force" in a.option_strings for a in sub[name]._actions), name


def test_base_json_is_kept_without_force(tmp_path, capsys):
    from helpers import true_diff_spec, write_square_session

    session = write_square_session(tmp_path / "sessions", true_diff_spec())
    out = tmp_path / "base.json"
    out.write_text("an earlier file")
    argv = ["base", str(session), "--method", "umbmark", "--json", str(out)]
    assert main(argv) == 2
    assert "argument --json" in _one_error_line(capsys) and out.read_text() == "an earlier file"
    assert main(argv + ["--force"]) == 0
    assert json.loads(out.read_text())["wheelbase_m"] > 0


# --------------------------------------------------------------------------- killed runs

_CHILD = r"""
import os, signal, sys
from pathlib import Path
from manipcal.io import files as mio

out, point = Path(sys.argv[1]), sys.argv[2]
def die(*a, **k):
    os.kill(os.getpid(), signal.SIGKILL)
if point == "between_renames":           # a system without renameat2: the two-rename swap
    mio._exchange = lambda a, b: False
    rename = os.rename
    def second_kills(src, dst):
        if ".manipcal-new-" in str(src):
            die()
        rename(src, dst)
    mio.os.rename = second_kills
if point == "after_swap":
    mio.shutil.rmtree = die              # the earlier set swapped out, not yet removed
if point == "before_swap":
    mio._swap_in = die
with mio.output_folder(out, command="calibrate") as tmp:
    for k in range(4):
        (tmp / f"part{k}.csv").write_text(f"new {k}")
        if point == "in_block" and k == 1:
            die()
"""


@pytest.mark.parametrize("point", ["in_block", "before_swap", "between_renames", "after_swap"])
def test_a_killed_run_leaves_the_earlier_set_or_the_new_one(tmp_path, point):
    """SIGKILL at each step of writing a set: ``out`` holds the earlier set or the new one, whole;
    the next run clears what the killed one left beside it (the two-rename swap, killed between
    its renames, leaves the earlier set aside: the next run puts it back before anything else)."""
    from manipcal.io import files as mio

    out = tmp_path / "out"
    with mio.output_folder(out, command="calibrate") as tmp:
        for k in range(3):
            (tmp / f"old{k}.csv").write_text(f"old {k}")
    old = _state(out)
    new = {f"part{k}.csv": f"new {k}".encode() for k in range(4)}
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-c", _CHILD, str(out), point], env=env, timeout=120)
    assert r.returncode == -signal.SIGKILL
    old = {k: v for k, v in old.items() if k != MARKER}
    if point == "between_renames":           # out missing a moment, the earlier set aside, whole
        (aside,) = [p for p in tmp_path.iterdir() if p.name.startswith(".out.manipcal-old-")]
        assert not out.exists() and {k: v for k, v in _state(aside).items() if k != MARKER} == old
    else:
        seen = {k: v for k, v in _state(out).items() if k != MARKER}
        assert seen == (new if point == "after_swap" else old), (point, seen)
    with mio.output_folder(out, command="calibrate") as tmp:       # the next run: restores, then clears
        seen = {k: v for k, v in _state(out).items() if k != MARKER}
        assert seen == (new if point == "after_swap" else old), (point, seen)
        (tmp / "next.csv").write_text("next")
    assert [p.name for p in tmp_path.iterdir()] == ["out"]           # nothing left beside it
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "next.csv"]


# --------------------------------------------------------------------------- two files, one set

def _fail_placing(monkeypatch, name):
    """``os.replace`` fails when it would put a file named ``name`` in place (a full disk, a
    file system gone read-only between the two files)."""
    from manipcal.io import files as mio

    real = mio.os.replace

    def replace(src, dst, *a, **k):
        if Path(dst).name == name:
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(mio.os, "replace", replace)


def test_plan_failing_between_its_two_files_leaves_the_earlier_pair(iiwa, tmp_path, monkeypatch):
    """poses.csv was replaced, then poses.json failed: the new poses beside the earlier summary."""
    import numpy as np

    from manipcal.arm.plan import Plan, write_plan

    out = tmp_path / "poses.csv"
    write_plan(Plan(np.zeros((2, 7)), {"run": "earlier"}), out, iiwa)
    earlier = _state(tmp_path)
    _fail_placing(monkeypatch, "poses.json")
    with pytest.raises(OSError, match="No space left"):
        write_plan(Plan(np.ones((3, 7)), {"run": "new"}), out, iiwa)
    assert _state(tmp_path) == earlier
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poses.csv", "poses.json"]   # no temporary left
    monkeypatch.undo()
    write_plan(Plan(np.ones((3, 7)), {"run": "new"}), out, iiwa)
    assert json.loads((tmp_path / "poses.json").read_text()) == {"run": "new"}
    assert (tmp_path / "poses.csv").read_text().count("\n") == 4


def test_predict_failing_between_its_two_files_leaves_the_earlier_pair(calibrated, tmp_path, monkeypatch, capsys):
    """pred.csv was replaced, then pred.outside.csv failed: new predictions beside the earlier
    run's list of poses outside the coverage."""
    cal, data = str(calibrated / "out" / "calibration.json"), str(calibrated / "ex.csv")
    out = tmp_path / "pred.csv"
    (tmp_path / "pred.csv").write_text("x,y,z\n1,2,3\n")
    (tmp_path / "pred.outside.csv").write_text("row,driver,unit,value,min,max,excess,effects\n7,q1,rad,9,0,1,8,\n")
    earlier = _state(tmp_path)
    _fail_placing(monkeypatch, "pred.outside.csv")
    assert main(["predict", cal, data, "--out", str(out), "--force"]) == 2
    assert "No space left on device" in _one_error_line(capsys)
    assert _state(tmp_path) == earlier
    monkeypatch.undo()
    assert main(["predict", cal, data, "--out", str(out), "--force"]) == 0
    assert (tmp_path / "pred.csv").read_text() != earlier["pred.csv"].decode()
    assert (tmp_path / "pred.outside.csv").read_text().count("\n") == 1     # the example lies inside its own ranges
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pred.csv", "pred.outside.csv"]


_SET_CHILD = r"""
import os, signal, sys
from pathlib import Path
from manipcal.io import files as mio

folder, point = Path(sys.argv[1]), sys.argv[2]
def die(*a, **k):
    os.kill(os.getpid(), signal.SIGKILL)
real_replace = mio.os.replace
placed = []
def replace(src, dst, *a, **k):
    if str(src).endswith(".new"):                 # a file of the set put in place
        if point == "between_renames" and placed:
            die()
        if point == "during_undo" and placed:
            raise OSError(28, "No space left on device", str(dst))
        placed.append(dst)
    if point == "during_undo" and str(src).endswith(".old"):
        die()                                        # putting the earlier first file back
    return real_replace(src, dst, *a, **k)
mio.os.replace = replace
if point == "at_commit":
    mio._journal = die
real_unlink = mio.os.unlink
def unlink(path, *a, **k):
    if point == "after_renames" and Path(path).name.startswith(".manipcal-set-"):
        die()                                        # every file in place, the journal not yet removed
    return real_unlink(path, *a, **k)
mio.os.unlink = unlink
paths = [folder / "a.csv", folder / "a.json"]
with mio.output_files(*paths, command="test") as tmps:
    tmps[0].write_text("new a.csv")
    if point == "in_block":
        die()
    tmps[1].write_text("new a.json")
"""


@pytest.mark.parametrize("point", ["in_block", "at_commit", "between_renames", "during_undo", "after_renames"])
def test_a_killed_two_file_write_leaves_the_earlier_pair_or_the_new_one(tmp_path, point):
    """SIGKILL at each step of io.output_files: killed before the commit, the earlier pair is in
    place; killed between the two renames (or while undoing them), the journal beside the pair
    says so and the next write into the folder completes it first (the new pair, or the earlier
    one when the run was putting it back); nothing of the killed run is left after that."""
    from manipcal.io import files as mio

    with mio.output_files(tmp_path / "a.csv", tmp_path / "a.json") as (t1, t2):
        t1.write_text("old a.csv")
        t2.write_text("old a.json")
    old = _state(tmp_path)
    new = {"a.csv": b"new a.csv", "a.json": b"new a.json"}
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-c", _SET_CHILD, str(tmp_path), point], env=env, timeout=120)
    assert r.returncode == -signal.SIGKILL
    pair = {k: v for k, v in _state(tmp_path).items() if k in ("a.csv", "a.json")}
    journals = [p.name for p in tmp_path.iterdir() if p.name.startswith(".manipcal-set-") and p.name.endswith(".json")]
    if point in ("between_renames", "during_undo"):     # a mix on disk, with the journal that says so
        assert pair == {"a.csv": b"new a.csv", "a.json": b"old a.json"} and len(journals) == 1, (pair, journals)
    else:
        assert pair == (new if point == "after_renames" else old), (point, pair)
    done = mio.recover_output_files(tmp_path)        # what the next write into the folder does first
    assert _state(tmp_path) == (old if point in ("in_block", "at_commit", "during_undo") else new), point
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.json"]   # nothing of the killed run
    assert done == (["a.json"] if point == "between_renames" else [])
