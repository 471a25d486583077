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

#: 022 (the common default: -rw-r--r--) and 027 (-rw-r-----): both differ from the temporary
#: file's -rw------- that the outputs had whatever the umask.
UMASKS = [0o022, 0o027]


@pytest.mark.parametrize("umask", UMASKS, ids=["umask022", "umask027"])
def test_single_file_outputs_have_the_permissions_of_the_umask(cal, tmp_path, capsys, umask):
    """simulate, plan, predict and compensate write files as ``open`` would under the umask (they
    came out -rw------- whatever the umask: the temporary file's mode)."""
    old = os.umask(umask)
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
    assert modes == {name: oct(0o666 & ~umask) for name in modes}


@pytest.mark.parametrize("umask", UMASKS, ids=["umask022", "umask027"])
def test_base_outputs_have_the_permissions_of_the_umask(optiodom_slices, tmp_path, capsys, umask):
    """``base --json --plots``: the JSON, the plots, the evidence CSVs and report.html."""
    old = os.umask(umask)
    try:
        assert run(["base", optiodom_slices / "diff" / "square" / "230620202042", "--method", "umbmark",
                    "--json", tmp_path / "base.json", "--plots", tmp_path / "plots"], capsys)[0] == 0
    finally:
        os.umask(old)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert {"base.json", "report.html", "base_paths.png", "base_evidence_wheelbase.csv"} <= {p.name for p in files}
    assert {p.name: oct(p.stat().st_mode & 0o777) for p in files} == {p.name: oct(0o666 & ~umask) for p in files}


# --- garbage with exit 0 -----------------------------------------------------------------------

def test_a_misspelt_station_column_is_reported(tmp_path, capsys):
    """``Station`` for ``station``: the column was dropped in silence (the stations merged: an
    845 mm nominal error, exit 0); now a warning names it and the column it should be."""
    header, rows = _rows()
    header = ["Station" if h == "station" else h for h in header]
    code, out, _ = run(["calibrate", _write(tmp_path / "t.csv", header, rows), "--effects", "geometry",
                        "--no-plots", "--out", tmp_path / "o"], capsys)
    assert code == 0
    warned = [line for line in out.splitlines() if line.startswith("warning:") and "'Station'" in line]
    assert warned == [f"warning: {tmp_path / 't.csv'}: column 'Station' (did you mean 'station'?) not read: not a "
                      "column of the format (q1..q7 [rad; m for a prismatic joint] (or q1_deg..q7_deg), x, y, z [mm]; "
                      "optional station, temp_c, rx, ry, rz [deg], dir1..dir7); rename it to be read, or drop it"]


def test_radians_in_degree_columns_are_refused(tmp_path, capsys):
    """The example's radians under q1_deg..q7_deg ran to a 689 mm nominal error, exit 0."""
    header, rows = _rows()
    header = [f"{h}_deg" if h[:1] == "q" and h[1:].isdigit() else h for h in header]
    line = refused(["calibrate", _write(tmp_path / "t.csv", header, rows), "--no-plots", "--out", tmp_path / "o"],
                   capsys)
    assert "every value of the degree columns q1_deg..q7_deg is within +-6.28 (a full turn in radians" in line
    assert line.endswith("looks like radians; name the columns q1..qN (radians)")
    assert not (tmp_path / "o").exists()


def test_a_ur5_file_calibrated_as_a_ur10_is_implausible(tmp_path, capsys):
    """The error frames absorbed the other robot's links and the report named "geometry joint 2:
    -0.1871 m" as a finding (exit 0); now the run is refused, saying the robot or the units are
    probably wrong, and writes nothing."""
    assert run(["simulate", "--urdf", "ur5", "--poses", "200", "--out", tmp_path / "ur5.csv"], capsys)[0] == 0
    line = refused(["calibrate", tmp_path / "ur5.csv", "--urdf", "ur10", "--no-plots", "--out", tmp_path / "o"],
                   capsys)
    assert f"{tmp_path / 'ur5.csv'}: implausible for the robot 'ur10' (tip tool0): the nominal model misses the " \
           "measured points by 260.8 mm (CV mean" in line
    assert "the fit needs e2_tz = -0.1871 m (187 prior sigmas of 0.001 m)" in line
    assert "The robot (--urdf, --tip) or the units of the file are probably wrong" in line
    assert not (tmp_path / "o").exists()


def _scaled_session(src, dst, column, factor):
    """A copy of session ``src`` with one column of its run files scaled (1: x, 2: y, 3: theta)."""
    shutil.copytree(src, dst)
    for f in dst.glob("*_run-*.csv"):
        a = np.loadtxt(f, delimiter=",", ndmin=2)
        a[:, column] *= factor
        np.savetxt(f, a, delimiter=",", fmt="%.9g")
    return dst


@pytest.mark.parametrize("method", ["umbmark", "trace"])
def test_a_base_session_with_its_ground_truth_in_mm_is_implausible(optiodom_slices, tmp_path, capsys, method):
    """x, y in mm: UMBmark gave a 0.03 m wheelbase and findings with negative gains (exit 0)."""
    src = optiodom_slices / "diff" / "square" / "230620202042"
    session = _scaled_session(src, tmp_path / src.name, slice(1, 3), 1000.0)
    line = refused(["base", session, "--method", method, "--json", tmp_path / "b.json"], capsys)
    assert line.startswith(f"manipcal base: error: {session}: implausible: the ground truth travels 5990 m, the "
                           "wheel ticks at the nominal geometry ('optiodom_diff') 5.982 m, 1e+03 times as much")
    assert "x, y in mm? the run files want metres" in line
    assert not (tmp_path / "b.json").exists()


def test_a_validated_session_with_its_heading_in_degrees_is_implausible(optiodom_slices, tmp_path, capsys):
    square = optiodom_slices / "diff" / "square"
    bad = _scaled_session(square / "230620202317", tmp_path / "230620202317", 3, 180.0 / np.pi)
    line = refused(["base", square / "230620202042", "--method", "umbmark", "--validate", bad], capsys)
    assert f"--validate {bad}: implausible: the ground truth turns" in line
    # 180/pi = 57.3 times the heading, and this session's ticks turn 0.4 % less than its ground truth
    assert "57.5 times as much" in line and "theta in degrees? the run files want radians" in line


def test_a_calibrated_wheelbase_far_beyond_its_prior_is_implausible():
    """The check of the result (the mm session's UMBmark wheelbase, 0.031 m on a 0.2 m base)."""
    from dataclasses import replace

    from manipcal.errors import CalibrationError
    from manipcal.mobile.model import load_spec
    from manipcal.diagnosis.plausibility import check_base_calibration

    nominal = load_spec("optiodom_diff")
    shrink = 0.030938 / nominal.wheelbase
    cal = replace(nominal, wheels=tuple(replace(w, x=w.x * shrink, y=w.y * shrink) for w in nominal.wheels))
    with pytest.raises(CalibrationError, match=r"S: --method umbmark: implausible: the calibration gives wheelbase "
                                               r"0.03094 m for the nominal 0.2 m \(34 prior sigmas\)"):
        check_base_calibration(nominal, cal, "S: --method umbmark")
    ok = replace(nominal, wheels=tuple(replace(w, diameter=w.diameter - 4.5e-3) for w in nominal.wheels))
    check_base_calibration(nominal, ok, "S")     # the omni fits' 4.5 mm: a correction


@pytest.fixture
def urdf_cal(tmp_path):
    """A calibration folder holding the robot.urdf it was calibrated with (put there after the run:
    an output folder is replaced as a whole, so an input in it is refused)."""
    folder, src = tmp_path / "D", tmp_path / "U"
    src.mkdir()
    shutil.copyfile(REPO / "urdf" / "iiwa7.urdf", src / "robot.urdf")
    assert main(["calibrate", str(EXAMPLE), "--urdf", str(src / "robot.urdf"), "--tip", "flange",
                 "--effects", "geometry", "--no-plots", "--out", str(folder)]) == 0
    shutil.move(src / "robot.urdf", folder / "robot.urdf")   # the recorded path is gone: the one beside it
    return folder


@pytest.mark.parametrize("edit, refuse", [
    (('rgba="1.0 0.42 0.04 1.0"', 'rgba="1.0 0.5 0.04 1.0"'), False),                   # a colour: no kinematics
    (('<origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>\n    <axis xyz="0 0 1"/>',
      '<origin xyz="0 0 0.001" rpy="1.5707963267948966 0 0"/>\n    <axis xyz="0 0 1"/>'), True),   # 1 mm
    (('<mass value="', '<mass value="1'), True),                                          # a link 10 kg heavier
])
def test_an_edited_robot_urdf_in_the_calibration_folder(urdf_cal, tmp_path, capsys, edit, refuse):
    """``predict`` used the edited URDF with parameters fitted on the old one, with no word; now an
    edit of the chain or the masses is refused (the parameters correct the URDF as it was:
    predictions through an edited one are wrong by the edit), a cosmetic one is not."""
    folder = urdf_cal
    text = (folder / "robot.urdf").read_text()
    assert text.count(edit[0]) >= 1
    (folder / "robot.urdf").write_text(text.replace(edit[0], edit[1], 1))
    argv = ["predict", folder / "calibration.json", EXAMPLE, "--out", tmp_path / "pred.csv"]
    if not refuse:
        assert run(argv, capsys)[0] == 0
        return
    line = refused(argv, capsys)
    assert line == (f"manipcal predict: error: {folder / 'calibration.json'}: robot: the URDF {folder / 'robot.urdf'} "
                    "is not the one this calibration was fitted on: its joints' placements or axes, or its links' "
                    "masses or inertias, differ (their SHA-256 is stored in the file's 'robot', 'model_sha256'); the "
                    "parameters correct the URDF as it was: restore it, or calibrate again with the edited one")
    assert not (tmp_path / "pred.csv").exists()


def test_a_calibration_folder_moved_with_its_urdf_uses_that_urdf(urdf_cal, tmp_path, capsys):
    """The URDF recorded at calibration time is gone; the one of its name beside calibration.json
    is the one that moved with it (not a robot.urdf of today's working folder)."""
    moved = tmp_path / "moved"
    shutil.move(urdf_cal, moved)
    assert run(["predict", moved / "calibration.json", EXAMPLE, "--out", tmp_path / "pred.csv"], capsys)[0] == 0


def test_a_calibration_without_the_urdf_digest_still_loads(urdf_cal, tmp_path):
    """Files written before model_sha256 existed (format versions 1-3) load as they did."""
    import json

    from manipcal.arm.calibration import load_calibration

    d = json.loads((urdf_cal / "calibration.json").read_text())
    del d["robot"]["model_sha256"]
    (tmp_path / "calibration.json").write_text(json.dumps(d))
    shutil.copyfile(urdf_cal / "robot.urdf", tmp_path / "robot.urdf")   # the URDF beside it, as in urdf_cal
    assert load_calibration(tmp_path / "calibration.json").model.robot.n_joints == 7


# --- messages that mislead ----------------------------------------------------------------------

def test_many_stations_are_named_not_the_geometric_model(tmp_path, capsys):
    """200 stations in 300 rows: the registrations are what the poses cannot pay for (the message
    blamed "the geometric model" and never named the stations)."""
    header, rows = _rows()
    k = header.index("station")
    rows = [r[:k] + [f"S{i % 200}"] + r[k + 1:] for i, r in enumerate(rows[:300])]
    line = refused(["calibrate", _write(tmp_path / "st.csv", header, rows), "--no-plots", "--out", tmp_path / "o"],
                   capsys)
    assert ("300 poses give 900 position equations, fewer than the 1245 parameters to identify: 45 of the "
            "geometric model (tool and error frames) and 1200 for the registrations of 200 tracker stations") in line
    assert "column 'station': 'S0', 'S1', 'S2', 'S3', 'S4', ...; 1.5 poses per station" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["simulate", "plan"])
def test_a_folder_given_as_an_output_file_is_named(tmp_path, capsys, command):
    """Not the temporary file's name (``.poses.csv.x8f2.tmp: Is a directory``); plan's summary
    (poses.json) a folder leaves no poses.csv either."""
    if command == "simulate":
        (tmp_path / "sim.csv").mkdir()
        argv, folder = ["simulate", "--poses", "5", "--out", tmp_path / "sim.csv"], tmp_path / "sim.csv"
    else:
        (tmp_path / "poses.json").mkdir()
        argv = ["plan", "--poses", "3", "--candidates", "100", "--out", tmp_path / "poses.csv"]
        folder = tmp_path / "poses.json"
    assert refused(argv, capsys) == f"manipcal {command}: error: argument --out: {folder} is a folder; expected a file name"
    assert os.listdir(tmp_path) == [folder.name] and not os.listdir(folder)


def test_omni_method_on_a_differential_session(optiodom_slices, capsys):
    """The message names the method and the session's drive, not an internal function
    ("omni_calibration: needs omni wheels")."""
    session = optiodom_slices / "diff" / "square" / "230620202042"
    line = refused(["base", session, "--method", "omni"], capsys)
    assert line == (f"manipcal base: error: {session}: method 'omni' needs an omni base (omni wheels); the session "
                    "is 'diff' (spec 'optiodom_diff', wheels fixed, fixed): use --method trace, umbmark or straight")


def test_inspect_a_missing_folder(tmp_path, capsys):
    """It said "neither a calibrate output nor a folder with a base calibration JSON"."""
    line = refused(["inspect", tmp_path / "nothere"], capsys)
    assert line.startswith(f"manipcal inspect: error: {tmp_path / 'nothere'}: no such folder (")


def test_inspect_given_the_calibration_file_names_its_folder(cal, capsys):
    line = refused(["inspect", cal / "calibration.json"], capsys)
    assert f"{cal / 'calibration.json'}: a file, expected a folder; its folder is {cal} (" in line


def test_validate_does_not_swallow_the_session_silently(optiodom_slices, capsys):
    """``base --validate A B SESSION``: --validate takes all three; the message says so (argparse
    said only "the following arguments are required: session")."""
    a, b = (optiodom_slices / "diff" / "square" / s for s in ("230620202317", "230620202042"))
    line = refused(["base", "--validate", a, b], capsys)
    assert line == (f"manipcal base: error: argument session: missing; --validate took every folder after it ({a} "
                    f"{b}): put the session to calibrate on first: manipcal base SESSION --validate {a} {b}")


@pytest.mark.parametrize("version, shown", [('"3"', "'3' (str)"), ("true", "True (bool)"), ("3.0", "3.0 (float)")])
def test_a_version_that_is_not_an_integer(cal, tmp_path, capsys, version, shown):
    """``"version": "3"`` was "version 3, this manipcal reads versions 1, 2, 3" (and ``true`` was
    read as version 1)."""
    import json

    d = json.loads((cal / "calibration.json").read_text())
    d["version"] = json.loads(version)
    bad = tmp_path / "calibration.json"
    bad.write_text(json.dumps(d))
    line = refused(["predict", bad, EXAMPLE, "--out", tmp_path / "pred.csv"], capsys)
    assert line == f"manipcal predict: error: {bad}: 'version': expected an integer (1, 2, 3), got {shown}: a hand-edited file?"


@pytest.mark.parametrize("which", ["metadata", "run-01"])
def test_a_session_separated_by_semicolons(optiodom_slices, tmp_path, capsys, which):
    """A spreadsheet's ';' export: said "metadata key 'type' missing or empty" (or "expected 6
    columns, got 1" for a run)."""
    src = optiodom_slices / "diff" / "square" / "230620202042"
    session = tmp_path / src.name
    shutil.copytree(src, session)
    f = session / f"{src.name}_{which}.csv"
    f.write_text(f.read_text().replace(",", ";"))
    line = refused(["base", session], capsys)
    first = f.read_text().splitlines()[0]
    assert line == (f"manipcal base: error: {f}: row 1: {first!r} is separated by ';'; the OptiOdom files are "
                    "','-separated (no header, '.' as decimal mark): write them with ','")
