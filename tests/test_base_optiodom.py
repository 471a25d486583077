"""The OptiOdom reader: the committed slices of the real layout, their provenance (skipped
without /work/shared) and malformed files."""
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.io.optiodom import read_session

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared"
OPTIODOM = SHARED / "data" / "optiodom"

META_DIFF = "type,diff,,\nngear,43.7,,\nencRes,64,,\nLi,0.2,,\nDi,0.084,0.084\nThi,,\nN,1,\nL,0.75,\n"


def _write_session(tmp_path, meta=META_DIFF, rows="0,0,0,0,0,0\n0.05,0.001,0,0.002,3,4\n"):
    d = tmp_path / "123"
    d.mkdir()
    (d / "123_metadata.csv").write_text(meta)
    (d / "123_run-01.csv").write_text(rows)
    return d


def test_minimal_session(tmp_path):
    s = read_session(_write_session(tmp_path))
    assert s.kind == "diff" and s.id == "123"
    assert s.wheelbase_m == 0.2 and s.side_m == 0.75
    np.testing.assert_array_equal(s.wheel_diameters_m, [0.084, 0.084])
    (run,) = s.runs
    assert run.name == "run-01"
    np.testing.assert_array_equal(run.ticks[1], [3, 4])  # right, left in file order
    assert s.ticks_per_rad == pytest.approx(43.7 * 64 / (2 * np.pi))


@pytest.mark.parametrize("rows, match", [
    ("0,0,0,0,0,0\n0.05,0.001,0,0.002,3\n", r"row 2: expected 6 columns"),
    ("0,0,0,0,0,0\n0.05,0.001,abc,0.002,3,4\n", r"123_run-01.csv: row 2, column 3: 'abc' is not a number, expected y \[m\]"),
    ("0,0,0,0,0,0\n0.05,nan,0,0.002,3,4\n", r"row 2, column 2: 'nan' is not a finite number"),
    ("0,0,0,0,0,0\n0,0.001,0,0.002,3,4\n", r"row 2, column 1: time"),
])
def test_bad_run_rows(tmp_path, rows, match):
    with pytest.raises(CalibrationError, match=match):
        read_session(_write_session(tmp_path, rows=rows))


def test_repeated_metadata_key_names_row_and_column(tmp_path):
    with pytest.raises(CalibrationError, match=r"123_metadata.csv: row 3, column 1: key 'ngear' repeated"):
        read_session(_write_session(tmp_path, meta=META_DIFF.replace("encRes,64", "ngear,43.7")))


def test_bad_metadata(tmp_path):
    with pytest.raises(CalibrationError, match=r"key 'Di': expected 2 diameters"):
        read_session(_write_session(tmp_path, meta=META_DIFF.replace("Di,0.084,0.084", "Di,0.084")))


def test_run_count_mismatch(tmp_path):
    with pytest.raises(CalibrationError, match=r"N=2 runs, found 1"):
        read_session(_write_session(tmp_path, meta=META_DIFF.replace("N,1", "N,2")))


def test_real_sessions(optiodom_slices):
    """The committed slices read as OptiOdom sessions (tests/data/README.md)."""
    s = read_session(optiodom_slices / "diff" / "square" / "230620202317")
    assert s.kind == "diff" and len(s.runs) == 4 and s.runs[0].ticks.shape[1] == 2
    assert s.side_m == 0.75 and len(s.runs[0].t) == 1813       # whole runs, every sample
    o = read_session(optiodom_slices / "omni3" / "square" / "221220201934")
    assert o.kind == "omni3" and o.n_wheels == 3 and len(o.runs) == 4


def test_slices_reproduce_from_the_full_data(tmp_path):
    """Re-slicing the shared data reproduces the committed files byte for byte, and the kept
    runs equal the source runs to the rounding (1e-5 m / rad, 1 ms)."""
    if not OPTIODOM.is_dir():
        pytest.skip("shared OptiOdom data absent")
    import gzip
    import importlib.util

    data = Path(__file__).resolve().parent / "data"
    spec = importlib.util.spec_from_file_location("mk", data / "make_optiodom_slices.py")
    mk = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mk)
    for f in mk.main(OPTIODOM, tmp_path):
        rel = f.relative_to(tmp_path)
        assert f.read_bytes() == (data / "optiodom" / rel).read_bytes(), rel
    full = read_session(OPTIODOM / "diff" / "square" / "230620202317")
    rows = np.loadtxt(gzip.open(data / "optiodom" / "diff" / "square" / "230620202317" /
                                "230620202317_run-03.csv.gz", "rt"), delimiter=",")
    src = full.runs[5]                                      # run-03 of the slice is source run 6
    np.testing.assert_allclose(rows[:, 1:4], src.pose, atol=5e-6 + 1e-12)
    np.testing.assert_array_equal(rows[:, 4:], src.ticks)


@pytest.mark.parametrize("old, new, key", [("Di,0.084,0.084", "Di,84,84", "Di"), ("Li,0.2", "Li,200", "Li"),
                                           ("L,0.75", "L,750", "L")])
def test_metadata_in_millimetres_is_refused(tmp_path, old, new, key):
    """Lengths in mm were read as metres: an 84 m wheel, and a 'calibration' that scaled it by 1e-3."""
    with pytest.raises(CalibrationError, match=rf"key '{key}': .* looks like millimetres; the format wants metres"):
        read_session(_write_session(tmp_path, meta=META_DIFF.replace(old, new)))
