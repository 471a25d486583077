"""Atomic outputs: a set of files lands in the output folder whole, or not at all."""
from __future__ import annotations

import os

import pytest

from manipcal import io as mio


def _state(folder):
    """{relative path: bytes} of every file under ``folder``, hidden ones included."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def earlier_run(tmp_path):
    out = tmp_path / "out"
    (out / "meshes").mkdir(parents=True)
    (out / "calibration.json").write_text("old calibration")
    (out / "report.md").write_text("old report")
    (out / "meshes" / "link1.stl").write_text("old mesh")
    (out / "notes.txt").write_text("the user's own file")
    return out


def _write_set(tmp, fail_after=None):
    for k, name in enumerate(["calibration.json", "report.json", "report.md"]):
        if k == fail_after:
            raise RuntimeError("injected failure")
        (tmp / name).write_text(f"new {name}")
    (tmp / "meshes").mkdir()
    (tmp / "meshes" / "link2.stl").write_text("new mesh")


def test_the_set_replaces_the_earlier_one_and_keeps_other_files(earlier_run):
    with mio.atomic_outputs(earlier_run) as tmp:
        _write_set(tmp)
    assert _state(earlier_run) == {"calibration.json": b"new calibration.json", "report.json": b"new report.json",
                                   "report.md": b"new report.md", "meshes/link2.stl": b"new mesh",
                                   "notes.txt": b"the user's own file"}


@pytest.mark.parametrize("fail_after", [0, 1, 2])
def test_a_failure_while_writing_leaves_the_earlier_set(earlier_run, fail_after):
    before = _state(earlier_run)
    with pytest.raises(RuntimeError, match="injected"):
        with mio.atomic_outputs(earlier_run) as tmp:
            _write_set(tmp, fail_after)
    assert _state(earlier_run) == before          # nothing new, nothing lost, no temporary folder


def test_a_failure_on_a_fresh_folder_leaves_no_folder(tmp_path):
    with pytest.raises(RuntimeError):
        with mio.atomic_outputs(tmp_path / "a" / "out") as tmp:
            _write_set(tmp, 2)
    assert not (tmp_path / "a" / "out").exists()


@pytest.mark.parametrize("fail_on", ["meshes", "report.json", "report.md"])
def test_a_failure_while_moving_puts_the_earlier_set_back(earlier_run, monkeypatch, fail_on):
    """The moves are renames; one refused midway (here: the rename of FAIL_ON into place) undoes
    the ones made, the earlier set comes back whole."""
    before, replace, failed = _state(earlier_run), os.replace, []

    def flaky(src, dst):
        if str(dst) == str(earlier_run / fail_on) and not failed:    # once: the undo renames too
            failed.append(dst)
            raise PermissionError(13, "Permission denied", str(dst))
        replace(src, dst)

    monkeypatch.setattr(mio.os, "replace", flaky)
    with pytest.raises(PermissionError):
        with mio.atomic_outputs(earlier_run) as tmp:
            _write_set(tmp)
    monkeypatch.setattr(mio.os, "replace", replace)
    assert failed and _state(earlier_run) == before


def test_calibrate_failing_midway_leaves_the_earlier_run_whole(tmp_path, monkeypatch):
    """The tracker path (manipcal calibrate) writes its set through atomic_outputs: a failure after
    calibration.json and predictions.csv are written (in report_markdown) leaves the earlier run's
    files as they were, and on a fresh folder no folder at all (an empty one was left before)."""
    from pathlib import Path

    from manipcal import report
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
        with mio.atomic_outputs(tmp_path / "out") as tmp:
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
