"""scripts/import_mocap.py and manipcal.io.mocap on files generated here.

The joint log is linear in time on each interval, so the linear interpolation the importer
does is exact up to round-off; the markers are read back as written (mm, six decimals).
"""
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.io.mocap import import_mocap
from helpers import one_error_line, precious_file, script_main  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(5)
K, N_JOINTS = 4, 7


def write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def joint_log(path, t):
    """q_j(t) = 0.1 j + 0.5 t: linear, so interpolation is exact."""
    q = 0.1 * np.arange(1, N_JOINTS + 1)[None, :] + 0.5 * t[:, None]
    write(path, ["time"] + [f"q{j}" for j in range(1, N_JOINTS + 1)], [[repr(float(a))] + [repr(float(v)) for v in r] for a, r in zip(t, q)])
    return q


def marker_table(path, t, p_mm, header_unit="_mm"):
    header = ["time"] + [f"m{k + 1}_{c}{header_unit}" for k in range(p_mm.shape[1]) for c in "xyz"]
    rows = [[repr(float(a))] + ["" if np.isnan(v) else f"{v:.6f}" for v in r.ravel()] for a, r in zip(t, p_mm)]
    return write(path, header, rows)


def frames(n=30, hidden=0.2):
    t = 0.1 + 0.02 * np.arange(n) + 0.004   # 50 Hz capture, 4 ms off the joint samples
    p = RNG.uniform(-800.0, 800.0, (n, K, 3))   # a capture volume in mm
    hide = RNG.random((n, K)) < hidden
    hide[:, 0] = False                           # one marker always seen
    p[hide] = np.nan
    return t, p


def read_out(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_round_trip(tmp_path):
    tj = np.arange(0.0, 1.0, 0.01)               # 100 Hz joint log
    joint_log(tmp_path / "joints.csv", tj)
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p)
    s = import_mocap(tmp_path / "markers.csv", tmp_path / "joints.csv", tmp_path / "out.csv")
    assert (s["rows"], s["markers"], s["joints"], s["unmatched"]) == (len(t), K, N_JOINTS, 0)
    header, rows = read_out(tmp_path / "out.csv")
    assert header == [f"q{j}" for j in range(1, N_JOINTS + 1)] + [f"{c}{k}" for k in range(1, K + 1) for c in "xyz"]
    q = np.array([[float(c) for c in r[:N_JOINTS]] for r in rows])
    np.testing.assert_allclose(q, 0.1 * np.arange(1, N_JOINTS + 1) + 0.5 * t[:, None], atol=1e-12)  # round-off
    pts = np.array([[np.nan if c == "" else float(c) for c in r[N_JOINTS:]] for r in rows]).reshape(len(t), K, 3)
    np.testing.assert_allclose(pts, p, atol=1e-6)   # six decimals in, six out
    assert np.array_equal(np.isnan(pts), np.isnan(p))


def test_unit_from_option_and_metres(tmp_path):
    tj = np.arange(0.0, 1.0, 0.01)
    joint_log(tmp_path / "joints.csv", tj)
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p * 1e-3, header_unit="")
    import_mocap(tmp_path / "markers.csv", tmp_path / "joints.csv", tmp_path / "out.csv", unit="m")
    _, rows = read_out(tmp_path / "out.csv")
    assert float(rows[0][N_JOINTS]) == pytest.approx(p[0, 0, 0], abs=1e-3)   # m in, mm out


def test_frames_outside_the_joint_log_are_counted(tmp_path):
    joint_log(tmp_path / "joints.csv", np.arange(0.0, 0.4, 0.01))   # ends before the last frames
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p)
    s = import_mocap(tmp_path / "markers.csv", tmp_path / "joints.csv", tmp_path / "out.csv")
    assert s["unmatched"] == int(np.sum(t > 0.39)) and s["rows"] == len(t) - s["unmatched"]


def test_a_gap_in_the_joint_log_is_not_bridged(tmp_path):
    tj = np.concatenate([np.arange(0.0, 0.3, 0.01), np.arange(0.5, 1.0, 0.01)])
    joint_log(tmp_path / "joints.csv", tj)
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p)
    s = import_mocap(tmp_path / "markers.csv", tmp_path / "joints.csv", tmp_path / "out.csv")
    assert s["unmatched"] == int(np.sum((t > tj[29]) & (t < 0.5)))


@pytest.mark.parametrize("case,message", [
    ("partly_blank", "row 3: marker 'm2' is partly blank (m2_y_mm)"),
    ("missing_axis", "marker 'm3' has no column m3_z"),
    ("metres_said_mm", "looks like metres"),
    ("mm_said_m", "looks like millimetres"),
    ("no_unit", "the marker unit is not named"),
    ("unit_conflict", "the header says mm, the option says m"),
    ("time_back", "row 5: time"),
    ("no_match", "no frame matches the joint log"),
    ("infinite", "row 4, column 'm2_x_mm': 'inf' is not a finite number"),
])
def test_bad_input_is_a_clear_error(tmp_path, case, message):
    tj = np.arange(0.0, 1.0, 0.01)
    joint_log(tmp_path / "joints.csv", tj if case != "no_match" else tj + 10.0)
    t, p = frames()
    unit, kw = "_mm", {}
    if case == "partly_blank":
        p[2, 1] = [1.0, np.nan, 2.0]
    if case == "metres_said_mm":
        p = p * 1e-3
    if case == "mm_said_m":
        unit = "_m"
    if case == "no_unit":
        unit = ""
    if case == "unit_conflict":
        kw["unit"] = "m"
    if case == "time_back":
        t[4] = t[2]
    if case == "infinite":   # was read as an infinite coordinate and written out
        p[3, 1, 0] = np.inf
    path = marker_table(tmp_path / "markers.csv", t, p, header_unit=unit)
    if case == "missing_axis":   # drop m3_z
        with open(path) as fh:
            rows = list(csv.reader(fh))
        j = rows[0].index("m3_z_mm")
        write(path, [c for i, c in enumerate(rows[0]) if i != j], [[c for i, c in enumerate(r) if i != j] for r in rows[1:]])
    with pytest.raises(CalibrationError) as exc:
        import_mocap(path, tmp_path / "joints.csv", tmp_path / "out.csv", **kw)
    assert message in str(exc.value)
    assert not (tmp_path / "out.csv").exists()   # a failed run leaves no file


def test_script_exits_2_with_one_line_and_never_overwrites_an_input(tmp_path):
    joint_log(tmp_path / "joints.csv", np.arange(0.0, 1.0, 0.01))
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p)
    before = (tmp_path / "joints.csv").read_bytes()
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "import_mocap.py"), str(tmp_path / "markers.csv"),
                        str(tmp_path / "joints.csv"), str(tmp_path / "joints.csv")],
                       capture_output=True, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "never overwrites an input" in r.stderr, r.stderr
    assert (tmp_path / "joints.csv").read_bytes() == before
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "import_mocap.py"), str(tmp_path / "markers.csv"),
                        str(tmp_path / "joints.csv"), str(tmp_path / "out.csv")],
                       capture_output=True, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert r.returncode == 0 and f"{len(t)} poses, {K} markers" in r.stdout, r.stderr


def test_row_numbers_count_blank_lines_as_a_spreadsheet(tmp_path):
    """A blank line before the bad row: the message named the record's position (row 3), not the
    row a spreadsheet shows (row 4) as every other manipcal CSV does."""
    joint_log(tmp_path / "joints.csv", np.arange(0.0, 1.0, 0.01))
    t, p = frames()
    p[2, 1] = [1.0, np.nan, 2.0]
    path = marker_table(tmp_path / "markers.csv", t, p)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:2] + [""] + lines[2:]) + "\n")   # blank line after data row 1
    with pytest.raises(CalibrationError, match=r"row 4: marker 'm2' is partly blank"):
        import_mocap(path, tmp_path / "joints.csv", tmp_path / "out.csv")
    t[4] = t[2]
    p[2, 1] = [1.0, 3.0, 2.0]
    path = marker_table(tmp_path / "markers.csv", t, p)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:2] + [""] + lines[2:]) + "\n")
    with pytest.raises(CalibrationError, match=r"row 6: time"):
        import_mocap(path, tmp_path / "joints.csv", tmp_path / "out.csv")

# --- the script never writes over a file it did not make without --force (issue 26) ----------

def test_import_mocap_needs_force_to_replace_a_file_and_never_writes_over_its_input(tmp_path, capsys):

    main = script_main("import_mocap")
    joint_log(tmp_path / "joints.csv", np.arange(0.0, 1.0, 0.01))
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p)
    out = tmp_path / "points.csv"
    before = precious_file(out)
    args = [str(tmp_path / "markers.csv"), str(tmp_path / "joints.csv"), str(out)]
    assert main(args) == 2
    one_error_line(capsys, str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main(args + ["--force"]) == 0
    assert out.read_text().startswith("q1,") and out.read_text().count("\n") == 1 + len(t)
    joints_before = (tmp_path / "joints.csv").read_bytes()
    assert main(args[:2] + [args[1], "--force"]) == 2
    assert (tmp_path / "joints.csv").read_bytes() == joints_before
    capsys.readouterr()
