"""Atomic outputs: a run's set of files replaces the output folder whole, or not at all."""
from __future__ import annotations

import os

import pytest

from manipcal.io import files as mio
from manipcal.errors import CalibrationError


def _state(folder):
    """{relative path: bytes} of every file under ``folder``, hidden ones included."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _write_set(tmp, fail_after=None):
    for k, name in enumerate(["calibration.json", "report.json", "report.md"]):
        if k == fail_after:
            raise RuntimeError("injected failure")
        (tmp / name).write_text(f"new {name}")
    (tmp / "meshes").mkdir()
    (tmp / "meshes" / "link2.stl").write_text("new mesh")


NEW_SET = {"calibration.json": b"new calibration.json", "report.json": b"new report.json",
           "report.md": b"new report.md", "meshes/link2.stl": b"new mesh"}


@pytest.fixture
def earlier_run(tmp_path):
    """A manipcal output folder of an earlier run, with files the new set does not have."""
    out = tmp_path / "out"
    with mio.output_folder(out, command="calibrate") as tmp:
        (tmp / "meshes").mkdir()
        (tmp / "calibration.json").write_text("old calibration")
        (tmp / "report.html").write_text("old page")
        (tmp / "error_histogram.png").write_text("old plot")
        (tmp / "meshes" / "link1.stl").write_text("old mesh")
    return out


def _files(folder):
    return {k: v for k, v in _state(folder).items() if k != mio.OUTPUT_MARKER}


def _siblings(folder):
    """What a run left beside ``folder`` (its temporary folders are ``.NAME.manipcal-*``)."""
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}."))


def test_the_set_replaces_the_earlier_one_as_a_whole(earlier_run):
    """No file of the earlier run stays beside the new ones (report.html and a plot did)."""
    with mio.output_folder(earlier_run, command="calibrate") as tmp:
        _write_set(tmp)
    assert _files(earlier_run) == NEW_SET
    assert mio.output_set_files(earlier_run) == ["calibration.json", "meshes", "report.json", "report.md"]
    assert not _siblings(earlier_run)


@pytest.mark.parametrize("fail_after", [0, 1, 2])
def test_a_failure_while_writing_leaves_the_earlier_set(earlier_run, fail_after):
    before = _state(earlier_run)
    with pytest.raises(RuntimeError, match="injected"):
        with mio.output_folder(earlier_run, command="calibrate") as tmp:
            _write_set(tmp, fail_after)
    assert _state(earlier_run) == before and not _siblings(earlier_run)


def test_a_failure_on_a_fresh_folder_leaves_no_folder(tmp_path):
    with pytest.raises(RuntimeError):
        with mio.output_folder(tmp_path / "a" / "out", command="calibrate") as tmp:
            _write_set(tmp, 2)
    assert not (tmp_path / "a").exists()            # nor the parent it made


def test_a_folder_that_is_not_a_manipcal_output_is_refused_unless_forced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("the user's own file")
    with pytest.raises(CalibrationError, match=r"--out .*mine: not empty and not a manipcal output folder "
                                               r"\(it holds notes.txt\).*--force"):
        with mio.output_folder(out, command="calibrate") as tmp:
            _write_set(tmp)
    assert _state(out) == {"notes.txt": b"the user's own file"}
    with mio.output_folder(out, command="calibrate", force=True) as tmp:
        _write_set(tmp)
    assert _files(out) == NEW_SET


def test_a_file_added_to_an_output_folder_is_not_lost_unless_forced(earlier_run):
    (earlier_run / "notes.txt").write_text("added by the user")
    before = _state(earlier_run)
    with pytest.raises(CalibrationError, match=r"holds notes.txt, which the earlier manipcal run there did not write"):
        with mio.output_folder(earlier_run, command="calibrate") as tmp:
            _write_set(tmp)
    assert _state(earlier_run) == before
    # put there while the run was writing: checked again before the swap
    (earlier_run / "notes.txt").unlink()
    with pytest.raises(CalibrationError, match=r"holds late.txt"):
        with mio.output_folder(earlier_run, command="calibrate") as tmp:
            _write_set(tmp)
            (earlier_run / "late.txt").write_text("written during the run")
    assert (earlier_run / "late.txt").exists() and not _siblings(earlier_run)


def test_a_folder_holding_an_input_is_refused_even_forced(earlier_run):
    data = earlier_run / "meshes" / "link1.stl"
    for force in (False, True):
        with pytest.raises(CalibrationError, match=r"holds the input DATA .*link1.stl.*never overwrites an input"):
            with mio.output_folder(earlier_run, command="calibrate", force=force, inputs={"DATA": data}) as tmp:
                _write_set(tmp)
    assert data.read_text() == "old mesh"


def test_the_current_folder_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CalibrationError, match=r"the current folder or holds it"):
        with mio.output_folder(".", command="calibrate", force=True) as tmp:
            _write_set(tmp)


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two_renames"])
def test_a_failure_while_swapping_keeps_the_earlier_set(earlier_run, monkeypatch, exchange):
    """The last step renames; refused (a permission, a busy folder), the earlier set stays whole."""
    before, rename = _state(earlier_run), os.rename

    def refused(*a, **k):
        raise PermissionError(13, "Permission denied", str(earlier_run))

    def flaky(src, dst):
        if str(dst) == str(earlier_run) and ".manipcal-new-" in str(src):   # the new set into place
            refused()
        rename(src, dst)

    if exchange:
        monkeypatch.setattr(mio, "_exchange", refused)
    else:
        monkeypatch.setattr(mio, "_exchange", lambda a, b: False)
        monkeypatch.setattr(mio.os, "rename", flaky)
    with pytest.raises(PermissionError):
        with mio.output_folder(earlier_run, command="calibrate") as tmp:
            _write_set(tmp)
    monkeypatch.undo()
    assert _state(earlier_run) == before and not _siblings(earlier_run)


def _dead_pid():
    """The id of a process that has ended."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_what_a_killed_run_left_is_cleared_by_the_next(earlier_run):
    """A run killed between the two renames of the fallback swap leaves the earlier set moved aside
    (``.out.manipcal-old-PID-*``) and no ``out``; one killed while writing leaves its temporary
    folder. The next run into ``out`` puts the earlier set back first, then removes the rest."""
    pid = _dead_pid()
    before = _state(earlier_run)
    aside = earlier_run.parent / f".out.manipcal-old-{pid}-x1"
    os.rename(earlier_run, aside)
    (earlier_run.parent / f".out.manipcal-new-{pid}-x2").mkdir()
    (earlier_run.parent / f".out.manipcal-new-{pid}-x2" / "report.md").write_text("half a run")
    mine = earlier_run.parent / f".out.manipcal-new-{os.getpid()}-x3"     # a live run's: not touched
    mine.mkdir()
    mio.check_output_set(earlier_run)                                 # the check alone changes nothing
    assert not earlier_run.exists()
    with pytest.raises(RuntimeError):
        with mio.output_folder(earlier_run, command="calibrate") as tmp:
            raise RuntimeError("a failure in the block")
    assert _state(earlier_run) == before                              # the earlier set is back
    assert _siblings(earlier_run) == [mine.name]


def test_calibrate_failing_midway_leaves_the_earlier_run_whole(tmp_path, monkeypatch):
    """The tracker path (manipcal calibrate) writes its set through output_folder: a failure after
    calibration.json and predictions.csv are written (in report_markdown) leaves the earlier run's
    files as they were, and on a fresh folder no folder at all (an empty one was left before)."""
    from pathlib import Path

    from manipcal.report import markdown as report
    from manipcal.__main__ import main

    example = Path(__file__).resolve().parents[1] / "examples" / "iiwa7_tracker.csv"
    out = tmp_path / "out"
    argv = ["calibrate", str(example), "--effects", "geometry", "--no-plots", "--out"]
    assert main(argv + [str(out)]) == 0
    before = _state(out)
    assert {"calibration.json", "report.json", "report.md", "predictions.csv"} <= set(before)

    def broken(*a, **k):
        raise RuntimeError("injected failure in report_markdown")

    monkeypatch.setattr(report, "report_markdown", broken)
    for folder in (out, tmp_path / "fresh"):
        with pytest.raises(RuntimeError, match="injected"):
            main(argv + [str(folder), "--seed", "1"])
    assert _state(out) == before
    assert not (tmp_path / "fresh").exists()


@pytest.mark.parametrize("umask", [0o022, 0o027], ids=["umask022", "umask027"])
def test_atomic_files_get_the_mode_of_the_umask(tmp_path, umask):
    """As ``open(path, "w")`` would make them (they kept the temporary file's 0o600)."""
    old = os.umask(umask)
    try:
        mio.write_text_atomic(tmp_path / "a.txt", "a")
        mio.write_csv_atomic(tmp_path / "b.csv", ["x"], [["1"]])
        with mio.output_folder(tmp_path / "out", command="test") as tmp:
            mio.write_text_atomic(tmp / "c.json", "{}")
        assert mio.default_mode() == 0o666 & ~umask
        assert mio.default_mode(folder=True) == 0o777 & ~umask
    finally:
        os.umask(old)
    for p in (tmp_path / "a.txt", tmp_path / "b.csv", tmp_path / "out" / "c.json"):
        assert p.stat().st_mode & 0o777 == 0o666 & ~umask, p


def test_a_folder_named_as_the_output_file_is_named_in_the_error(tmp_path):
    """Not the temporary file's name ("/x/.out.csv.k2j3.tmp: Is a directory")."""
    (tmp_path / "out.csv").mkdir()
    with pytest.raises(IsADirectoryError) as exc:
        mio.write_text_atomic(tmp_path / "out.csv", "a")
    assert exc.value.filename == str(tmp_path / "out.csv") and "is a folder" in exc.value.strerror
    assert os.listdir(tmp_path) == ["out.csv"]
