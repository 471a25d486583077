"""Import of the IPA UR10 laser-tracker files into the canonical tracker CSV.

Run as a script (``python tests/test_import_ipa.py``) to regenerate the committed slices
``tests/data/ipa_slice_{C,B}.csv`` from /work/shared/data/ipa-robot-accuracy.
"""
from __future__ import annotations

import csv
import math
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from manipcal.errors import CalibrationError
from manipcal.io.ipa import (
    CANONICAL_COLUMNS,
    REQUIRED_COLUMNS,
    import_ipa,
    read_ipa_measurements,
    series_from_path,
)
from helpers import one_error_line, precious_file, script_main  # noqa: E402

from helpers import load_script

HERE = Path(__file__).resolve().parent
SHARED = Path(__file__).resolve().parents[1] / ".." / "shared"
IPA = SHARED / "data" / "ipa-robot-accuracy"
SRC = {
    "C": IPA / "Series_C" / "measurements_random_poses.csv",
    "B": IPA / "Series_B" / "measurements_joint_configurations.csv",
}
SLICE = {"C": HERE / "data" / "ipa_slice_C.csv", "B": HERE / "data" / "ipa_slice_B.csv"}
N_ROWS = {"C": 2773, "B": 1495}
N_SLICE = {"C": 150, "B": 80}
# Series B and C share one tracker set-up: both slices carry station "C".
STATION = "C"


def needs_shared(letter):
    if not SRC[letter].exists():
        pytest.skip(f"{SRC[letter]} absent (the IPA data set lives outside the repository)")
    return SRC[letter]


def read_canonical(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def slice_rows(letter, meas):
    """The IPA data rows kept in a slice: C evenly through the file; B 40 goals, each reached in
    its two joint configurations (consecutive rows with the same goal), evenly through the file."""
    if letter == "C":
        return np.unique(np.linspace(1, len(meas), N_SLICE["C"]).round().astype(int)).tolist()
    goal = np.round(np.c_[meas.goal_position_in_base * 1e3, np.rad2deg(meas.goal_rpy_in_base)], 1)
    pair_starts = [k for k in range(len(meas) - 1) if np.array_equal(goal[k], goal[k + 1])]
    pick = np.linspace(0, len(pair_starts) - 1, N_SLICE["B"] // 2).round().astype(int)
    return [int(meas.source_rows[pair_starts[i] + d]) for i in pick for d in (0, 1)]


def write_slices():
    for letter in ("C", "B"):
        rows = slice_rows(letter, read_ipa_measurements(SRC[letter]))
        n = import_ipa(SRC[letter], SLICE[letter], station=STATION, rows=rows)
        print(f"{SLICE[letter]}: {n} rows")


# --- real files (skipped without /work/shared) -----------------------------------------------

def test_real_file_row_count_and_units(tmp_path):
    src = needs_shared("C")
    out = tmp_path / "c.csv"
    assert import_ipa(src, out) == N_ROWS["C"]
    rows = read_canonical(out)
    assert len(rows) == N_ROWS["C"]
    assert list(rows[0])[: len(CANONICAL_COLUMNS)] == list(CANONICAL_COLUMNS)
    assert {r["station"] for r in rows} == {"C"}  # default: the series letter of the folder
    # First data row of the file, copied unit for unit (mm, deg, rad already in the source).
    first = rows[0]
    assert float(first["x"]) == 383.97123 and float(first["y"]) == -3240.7562
    assert float(first["rx"]) == -90.179563 and float(first["q1"]) == -3.14159
    assert float(first["temp_c"]) == 21.68000031
    # Goal converted m -> mm and rad -> deg: 1,4273 m and 1,57005 rad in the file.
    assert float(first["goal_z"]) == pytest.approx(1427.3, abs=1e-9)  # 15-digit text
    assert float(first["goal_roll"]) == pytest.approx(math.degrees(1.57005), abs=1e-9)
    x = np.array([[float(r[c]) for c in ("x", "y", "z")] for r in rows])
    # Tracker stands 2.6-3.4 m from the poses: millimetres, not metres.
    assert np.all(np.linalg.norm(x, axis=1) > 2000)
    q = np.array([[float(r[f"q{j}"]) for j in range(1, 7)] for r in rows])
    assert np.abs(q).max() <= 2 * math.pi + 1e-6  # radians (UR joints span +-360 deg)


def test_script_station_override(tmp_path):
    src = needs_shared("B")
    script = load_script("import_ipa.py")
    out = tmp_path / "b.csv"
    assert script.main([str(src), str(out), "--station", "C"]) == 0
    rows = read_canonical(out)
    assert len(rows) == N_ROWS["B"]
    assert {r["station"] for r in rows} == {"C"}
    assert script.main([str(out), str(out)]) == 2  # refuses to overwrite its input


@pytest.mark.parametrize("letter", ["C", "B"])
def test_committed_slices_reimport_identically(tmp_path, letter):
    src = needs_shared(letter)
    rows = [int(r["source_row"]) for r in read_canonical(SLICE[letter])]
    assert rows == slice_rows(letter, read_ipa_measurements(src))
    out = tmp_path / SLICE[letter].name
    import_ipa(src, out, station=STATION, rows=rows)
    assert out.read_bytes() == SLICE[letter].read_bytes()


# --- committed slices (always run) -----------------------------------------------------------

def ipa_text_from_canonical(rows):
    """Rebuild IPA measurement-file text (';', ',' decimals, m and rad for the goal)."""
    ipa = lambda s: s.replace(".", ",")  # noqa: E731
    header = list(REQUIRED_COLUMNS) + [f"measurement_std_{a}" for a in
                                       ("x", "y", "z", "rx", "ry", "rz")]
    lines = [";".join(header)]
    for r in rows:
        goal = [str(Decimal(r[c]) / 1000) for c in ("goal_x", "goal_y", "goal_z")]
        goal += [repr(math.radians(float(r[c]))) for c in ("goal_roll", "goal_pitch", "goal_yaw")]
        cells = (["2,02011E+13"] + goal + [r[f"q{j}"] for j in range(1, 7)] + [r["temp_c"]]
                 + [r[c] for c in ("x", "y", "z", "rx", "ry", "rz")]
                 + [r[f"std_{a}"] for a in ("x", "y", "z", "rx", "ry", "rz")])
        lines.append(";".join(ipa(c) for c in cells))
    return "\r\n".join(lines) + "\r\n"


@pytest.mark.parametrize("letter", ["C", "B"])
def test_slice_round_trip_through_ipa_format(tmp_path, letter):
    rows = read_canonical(SLICE[letter])
    assert len(rows) == N_SLICE[letter]
    src = tmp_path / f"Series_{letter}" / "measurements.csv"
    src.parent.mkdir()
    src.write_text(ipa_text_from_canonical(rows), newline="")
    out = tmp_path / "again.csv"
    assert import_ipa(src, out, station=STATION) == len(rows)
    # source_row counts the rebuilt file's own rows; everything else must come back as written.
    again = read_canonical(out)
    for a, b in zip(again, rows):
        a.pop("source_row"), b.pop("source_row")
    assert again == rows


def relative_angles_deg(R):
    """Angle of R_k^T R_(k+1) for consecutive poses, degrees: blind to any constant rotation on
    the left (tracker from base) or right (probe in flange)."""
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    return np.rad2deg(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def test_slice_orientation_convention_matches_goal():
    rows = read_canonical(SLICE["C"])
    goal = np.radians([[float(r[c]) for c in ("goal_roll", "goal_pitch", "goal_yaw")] for r in rows])
    meas = np.radians([[float(r[c]) for c in ("rx", "ry", "rz")] for r in rows])
    ref = relative_angles_deg(Rotation.from_euler("xyz", goal).as_matrix())  # ROS roll-pitch-yaw
    good = np.abs(relative_angles_deg(Rotation.from_euler("XYZ", meas).as_matrix()) - ref)
    bad = np.abs(relative_angles_deg(Rotation.from_euler("xyz", meas).as_matrix()) - ref)
    rms = lambda d: np.sqrt(np.mean(d**2))  # noqa: E731
    # The nominal UR10 misses orientations by ~0.08 deg rms per pose (research/ipa_explore.py),
    # so the relative angle of two poses is off by ~0.1 deg rms (0.06 measured, max 0.19) when the
    # convention is right; reading the angles as extrinsic xyz is off by 2.5 deg rms (max 14).
    assert rms(good) < 0.15 and good.max() < 0.6
    assert rms(bad) > 1.0


def test_slices_read_by_the_tracker_reader():
    from manipcal.io.tracker import read_tracker_csv

    for letter, path in SLICE.items():
        rows = read_canonical(path)
        data = read_tracker_csv(path, 6)
        assert len(data.q) == N_SLICE[letter]
        x_mm = np.array([[float(r[c]) for c in ("x", "y", "z")] for r in rows])
        np.testing.assert_allclose(data.p, x_mm / 1000, rtol=1e-15)  # mm -> m, one rounding
        euler = np.array([[float(r[c]) for c in ("rx", "ry", "rz")] for r in rows])
        R = Rotation.from_euler("XYZ", euler, degrees=True).as_matrix()
        np.testing.assert_allclose(data.rot, R, atol=1e-12)  # same convention, float round-off


def test_slice_units_and_station():
    for letter, path in SLICE.items():
        rows = read_canonical(path)
        assert {r["station"] for r in rows} == {STATION}
        src_rows = [int(r["source_row"]) for r in rows]
        assert max(src_rows) <= N_ROWS[letter] and min(src_rows) >= 1
        x = np.array([[float(r[c]) for c in ("x", "y", "z")] for r in rows])
        assert np.all(np.linalg.norm(x, axis=1) > 2000)  # mm: the tracker is ~3 m away
        temp = np.array([float(r["temp_c"]) for r in rows])
        assert np.all((temp > 21.5) & (temp < 22.3))  # the B and C sessions, 21.6-22.25 degC


# --- malformed input -------------------------------------------------------------------------

GOOD_HEADER = ";".join(REQUIRED_COLUMNS)
GOOD_ROW = ";".join(["20200714163904", "0,8", "0,6", "0,9", "1,5708", "1,5708", "1,5708",
                     "-2,1", "-2,0", "-0,8", "-0,2", "0,4", "0,0", "23,68",
                     "1685,2797", "-1665,3456", "-415,81103", "-90,28", "-49,67", "-90,92"])


def write(tmp_path, text, name="Series_A/measurements.csv"):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_minimal_good_file(tmp_path):
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n{GOOD_ROW}\n\n")
    out = tmp_path / "out.csv"
    assert import_ipa(src, out) == 2
    rows = read_canonical(out)
    assert rows[0]["station"] == "A" and rows[0]["timestamp"] == "20200714163904"
    assert float(rows[0]["goal_x"]) == 800.0 and "std_x" not in rows[0]  # series A has no std


def test_missing_column_names_file_and_column(tmp_path):
    header = GOOD_HEADER.replace(";measurement_ry", "")
    row = GOOD_ROW.rsplit(";", 2)[0] + ";" + GOOD_ROW.rsplit(";", 1)[1]
    src = write(tmp_path, f"{header}\n{row}\n")
    with pytest.raises(CalibrationError, match=r"measurements\.csv: header row, column 'measurement_ry': missing .*'measurement_ry'"):
        read_ipa_measurements(src)


def test_handeye_file_is_not_a_measurement_file(tmp_path):
    header = ("flange_x;flange_y;flange_z;flange_qx;flange_qy;flange_qz;flange_qw;"
              "measurement_x;measurement_y;measurement_z;measurement_rx;measurement_ry;"
              "measurement_rz")
    src = write(tmp_path, f"{header}\n" + ";".join(["0,1"] * 13) + "\n",
                "Series_C/calibration_handeye.csv")
    with pytest.raises(CalibrationError, match=r"calibration_handeye\.csv: header row, column 'Timestamp': missing "
                                               r"column\(s\) 'Timestamp', 'Goal x'"):
        import_ipa(src, tmp_path / "out.csv")


def test_text_cell_names_file_row_and_column(tmp_path):
    bad = GOOD_ROW.replace("-415,81103", "n/a")
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n{bad}\n")
    with pytest.raises(CalibrationError,
                       match=r"measurements\.csv: row 2, column 'measurement_z': 'n/a' is not a number, expected"):
        read_ipa_measurements(src)


def test_point_decimal_is_refused(tmp_path):
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW.replace('23,68', '23.68')}\n")
    with pytest.raises(CalibrationError, match=r"row 1, column 'measurement_temperature': '23\.68' is not a number with ',' as decimal mark"):
        read_ipa_measurements(src)


def test_short_row_names_row(tmp_path):
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW.rsplit(';', 1)[0]}\n")
    with pytest.raises(CalibrationError, match=r"row 1: 19 cells, the header has 20"):
        read_ipa_measurements(src)


def test_comma_separated_file_is_refused(tmp_path):
    src = write(tmp_path, "q1,q2,x\n1,2,3\n")
    with pytest.raises(CalibrationError, match="no ';' separator"):
        read_ipa_measurements(src)


def test_header_only_and_empty(tmp_path):
    with pytest.raises(CalibrationError, match="no data rows after the header"):
        read_ipa_measurements(write(tmp_path, GOOD_HEADER + "\n", "a.csv"))
    with pytest.raises(CalibrationError, match="the file is empty"):
        read_ipa_measurements(write(tmp_path, "", "b.csv"))


def test_unknown_series_needs_station(tmp_path):
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n", "misc/poses.csv")
    with pytest.raises(CalibrationError, match="give the station explicitly"):
        import_ipa(src, tmp_path / "out.csv")
    assert import_ipa(src, tmp_path / "out.csv", station="lab1") == 1


def test_refuses_to_overwrite_input(tmp_path):
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n")
    before = src.read_bytes()
    with pytest.raises(CalibrationError, match="output is the input"):
        import_ipa(src, src)
    assert src.read_bytes() == before


def test_unknown_row_selection(tmp_path):
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n")
    with pytest.raises(CalibrationError, match=r"data row\(s\) \[5\] requested"):
        import_ipa(src, tmp_path / "out.csv", rows=[5])


@pytest.mark.parametrize("path, letter", [
    ("x/Series_C/measurements_random_poses.csv", "C"),
    ("x/y/series_b_part.csv", "B"),
    ("measurements_iso_cubes.csv", "D"),
])
def test_series_from_path(path, letter):
    assert series_from_path(path) == letter


if __name__ == "__main__":
    write_slices()

# --- the script never writes over a file it did not make without --force (issue 26) ----------

def test_import_ipa_needs_force_to_replace_a_file_and_never_writes_over_its_input(tmp_path, capsys):

    main = script_main("import_ipa")
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n{GOOD_ROW}\n")
    out = tmp_path / "out.csv"
    before = precious_file(out)
    assert main([str(src), str(out)]) == 2
    one_error_line(capsys, str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main([str(src), str(out), "--force"]) == 0
    assert out.read_text().startswith("q1,") and out.read_text().count("\n") == 3   # header + 2 poses
    src_before = src.read_bytes()
    assert main([str(src), str(src), "--force"]) == 2        # --force never covers an input
    assert src.read_bytes() == src_before
    capsys.readouterr()
