"""``python -m manipcal calibrate`` and ``predict`` on a 4-marker file of the Tiago arm (issue 14).

The Tiago's chain starts with its prismatic torso lift (8 joints). 300 simulated poses
(0.2 mm / 0.2 mrad random geometry, 0.01 mm noise per axis), 4 markers on the wrist's tool link,
20 % hidden. The calibration holds out a quarter of the rows; its held-out marker error must be
within NEAR_FLOOR of the noise floor of those markers, and ``predict`` must write the four points.
"""
import csv
import json

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.measurements.simulate import simulate_markers
from manipcal.pipeline.run import split_blocks
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec

from helpers import MARKERS, TIAGO_TIP, write_points

NEAR_FLOOR = 1.25   # as tests/test_measure_recovery.py


@pytest.fixture(scope="module")
def tiago_file(tmp_path_factory):
    robot = load_robot("tiago", TIAGO_TIP)
    spec = SimSpec(n_poses=300, seed=8)
    cols, _ = simulate_markers(robot, spec, MARKERS, hidden=0.2)
    path = tmp_path_factory.mktemp("tiago") / "markers.csv"
    write_points(path, cols["q"], cols["markers"])
    return path, cols, spec


def test_calibrate_and_predict_four_markers(tiago_file, tmp_path):
    path, cols, spec = tiago_file
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(out), "--no-plots"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["kinds"] == ["markers"] and report["points_per_pose"] == 4
    assert not report["unobservable_directions"]   # a tracker measures lengths and registers itself
    _, test = split_blocks(300, 0.25, 0)            # the CLI's default split (seed 0)
    floor = np.linalg.norm(cols["markers"] - cols["markers_true"], axis=2)[test]
    ratio = report["held_out"]["markers"]["mean_mm"] / (np.nanmean(floor) * 1e3)
    assert ratio < NEAR_FLOOR, ratio
    # u95 of the training fit on the ~240 held-out markers: 95 % claimed, binomial sd 1.4 %
    assert report["u95"]["n"] == np.count_nonzero(~np.isnan(floor)) and report["u95"]["covered_share"] > 0.9
    pred = tmp_path / "pred.csv"
    assert main(["predict", str(out / "calibration.json"), str(path), "--out", str(pred)]) == 0
    with open(pred, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == [f"{c}{k}" for k in range(1, 5) for c in "xyz"]
    p = np.array([[float(v) for v in r] for r in rows[1:]]).reshape(-1, 4, 3) * 1e-3
    err = np.linalg.norm(p - cols["markers_true"], axis=2)[test]
    # every marker, hidden ones too, against the truth: the model error alone, below the noise
    assert np.mean(err) < np.nanmean(floor), (np.mean(err), np.nanmean(floor))


def test_predict_uncertainty_of_markers(tiago_file, tmp_path):
    """``predict --uncertainty`` on a marker calibration: u95_mm, the largest of the markers' 95 %
    radii, holds the measured markers of the held-out rows about as often as it claims."""
    path, cols, _ = tiago_file
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(out), "--no-plots"]) == 0
    pred = tmp_path / "pred.csv"
    assert main(["predict", str(out / "calibration.json"), str(path), "--out", str(pred), "--uncertainty"]) == 0
    with open(pred, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][-1] == "u95_mm" and len(rows[0]) == 13
    vals = np.array([[float(v) for v in r] for r in rows[1:]])
    p, u = vals[:, :12].reshape(-1, 4, 3) * 1e-3, vals[:, 12] * 1e-3
    _, test = split_blocks(300, 0.25, 0)
    err = np.nanmax(np.linalg.norm(p - cols["markers"], axis=2), axis=1)[test]   # the worst seen marker
    # 0.01 mm noise per axis: u95 ~ sqrt(7.81) x 0.01 mm = 0.028 mm plus the fit's share; the
    # largest of up to 4 markers' errors is covered somewhat less often than one marker's
    # (calibration.json is fitted on these rows too): at least 80 % of 80 rows
    assert 0.02e-3 < np.median(u) < 0.05e-3, np.median(u)
    assert np.mean(err <= u[test]) > 0.8, np.mean(err <= u[test])


def test_contact_options_on_a_tracker_file_are_usage_errors(tmp_path, capsys):
    """--tool0 / --socket-distance with a plain x, y, z tracker file were silently ignored."""
    from pathlib import Path
    example = Path(__file__).resolve().parents[1] / "examples" / "iiwa7_tracker.csv"
    for opt in (["--tool0", "1,2,3"], ["--socket-distance", "a,b,100"]):
        assert main(["calibrate", str(example), "--out", str(tmp_path / "o")] + opt) == 2
        err = capsys.readouterr().err
        assert opt[0] in err and "plane or socket rows" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("opt, why", [(["--orientation"], "rx, ry, rz"), (["--no-orientation"], "rx, ry, rz"),
                                      (["--copy-meshes"], "calibrated.urdf"), (["--effects", "geometry,learned"],
                                                                               "tracker points")])
def test_options_meaningless_on_a_measurement_file_are_usage_errors(tiago_file, tmp_path, capsys, opt, why):
    """Options that mean nothing on a measurement file are refused with the reason (they were
    silently ignored once); --effects, --error-model and --no-plots work there
    (tests/test_measure_options.py)."""
    path = tiago_file[0]
    assert main(["calibrate", str(path), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")] + opt) == 2
    err = capsys.readouterr().err
    assert opt[0] in err and "measurement CSV" in err and why in err, err
    assert not (tmp_path / "o").exists()


def test_bad_files_exit_2_naming_the_row(tiago_file, tmp_path, capsys):
    path, cols, _ = tiago_file
    pts = cols["markers"].copy()
    pts[4, 2, 1] = np.nan   # marker 3 of data row 5 partly blank
    bad = tmp_path / "bad.csv"
    write_points(bad, cols["q"], pts)
    assert main(["calibrate", str(bad), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    assert "row 5: point 3 is partly blank (y3)" in capsys.readouterr().err
    pts = cols["markers"].copy()
    pts[7] = np.nan          # no point seen in row 8
    write_points(bad, cols["q"], pts)
    assert main(["calibrate", str(bad), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    assert "row 8: no point seen" in capsys.readouterr().err
    write_points(bad, cols["q"], cols["markers"] * 1e-3)   # metres written as mm
    assert main(["calibrate", str(bad), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    assert "looks like metres" in capsys.readouterr().err
    with open(path) as fh:   # K inconsistent: drop z4
        rows = list(csv.reader(fh))
    j = rows[0].index("z4")
    with open(bad, "w", newline="") as fh:
        csv.writer(fh).writerows([[c for i, c in enumerate(r) if i != j] for r in rows])
    assert main(["calibrate", str(bad), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    assert "no column z4" in capsys.readouterr().err
    assert not (tmp_path / "o" / "calibration.json").exists()


def test_mixed_file_markers_planes_sockets(tmp_path):
    """One iiwa file mixing 4-marker rows, contacts with 3 planes and with 4 sockets (blocks of 10
    rows of each kind), a known socket distance on the command line."""
    from manipcal.measurements.simulate import simulate_planes, simulate_sockets

    robot = load_robot("iiwa7")
    spec = SimSpec(n_poses=300, seed=9)
    planes = [((0, 0, 1), 0.3), ((1, 0, 0), 0.5), ((0, 1, 1), 0.4)]
    sockets = np.array([[0.5, 0.0, 0.3], [0.4, 0.3, 0.4], [0.5, -0.3, 0.5], [0.3, 0.2, 0.7]])
    mk, truth = simulate_markers(robot, spec, MARKERS, hidden=0.2)
    pl, _ = simulate_planes(robot, spec, planes)
    so, _ = simulate_sockets(robot, spec, sockets)
    kind = (np.arange(300) // 10) % 3
    n = robot.n_joints
    path = tmp_path / "mixed.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([f"q{j + 1}" for j in range(n)] + [f"{c}{k + 1}" for k in range(4) for c in "xyz"]
                   + ["plane", "socket"])
        for i in range(300):
            if kind[i] == 0:
                pts = ["" if np.isnan(v) else f"{v:.6f}" for v in mk["markers"][i].ravel() * 1e3]
                w.writerow([repr(float(v)) for v in mk["q"][i]] + pts + ["", ""])
            elif kind[i] == 1:
                w.writerow([repr(float(v)) for v in pl["q"][i]] + [""] * 12 + ["ABC"[pl["plane"][i]], ""])
            else:
                w.writerow([repr(float(v)) for v in so["q"][i]] + [""] * 12 + ["", "abcd"[so["socket"][i]]])
    D_mm = float(np.linalg.norm(sockets[0] - sockets[1])) * 1e3
    tool0 = ",".join(f"{v:.3f}" for v in (truth.tool_in_tip + 1e-3) * 1e3)   # the probe's drawing, 1 mm off
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--out", str(out), "--socket-distance", f"a,b,{D_mm:.4f}",
                 "--tool0", tool0, "--no-plots"]) == 0   # the plots: tests/test_measure_options.py
    report = json.loads((out / "report.json").read_text())
    assert report["kinds"] == ["markers", "plane", "socket"]
    assert report["unobservable_directions"] == ["the turn about joint 1's axis (sockets)"]
    _, test = split_blocks(300, 0.25, 0)
    floors = {"markers": np.nanmean(np.linalg.norm(mk["markers"] - mk["markers_true"], axis=2)[test[kind[test] == 0]]),
              "plane": np.mean(np.abs(pl["contact_error"][test[kind[test] == 1]])),
              "socket": np.mean(np.linalg.norm(so["contact_error"][test[kind[test] == 2]], axis=1))}
    for k, f in floors.items():
        assert report["held_out"][k]["mean_mm"] < NEAR_FLOOR * f * 1e3, (k, report["held_out"][k], f)
    cal = json.loads((out / "calibration.json").read_text())
    assert set(cal["info"]["measure"]["sockets"]) == set("abcd") and set(cal["info"]["measure"]["planes"]) == set("ABC")
    # what each kind identifies alone and together (tests/test_measure_identifiability.py has the
    # reasons): planes and sockets alone miss the scale; together with markers nothing is missing
    # but the sockets' turn about joint 1
    by = report["identifiable_by_kind"]
    assert "the overall scale (no known length)" in by["plane"]["unobservable"]
    assert by["socket"]["unobservable"] == ["the turn about joint 1's axis (sockets)"]   # a distance is known
    assert by["together"]["identifiable"] > max(by[k]["identifiable"] for k in ("markers", "plane", "socket"))
    # the diagnosis's report, as a tracker run writes it: the geometric findings, every decision,
    # the selected model, and the report.md of the shared writers (no report.html: --no-plots)
    assert report["selected"] == report["models"][-1]["name"] and report["findings"] and report["decisions"]
    assert {d["effect"]: d["status"] for d in report["decisions"]}["geometry"] == "named"
    assert "## What the model holds, and why" in (out / "report.md").read_text()
    assert "## Measurement kinds" in (out / "report.md").read_text()
    assert report["report_html"] is None and not (out / "report.html").exists() and (out / "predictions.csv").is_file()
    # manipcal inspect on it: the measured points are each row's reference (a marker, a contact's
    # plane or socket point)
    from manipcal.viz.arm import load_arm_inspection
    insp = load_arm_inspection(out)
    assert len(insp.q) == 300 and np.all(np.isfinite(insp.calibrated))


def test_row_numbers_count_blank_lines_as_a_spreadsheet(tiago_file, tmp_path, capsys):
    path, cols, _ = tiago_file
    pts = cols["markers"].copy()
    pts[4, 2, 1] = np.nan   # data row 5 partly blank; a blank line above it makes it row 6
    bad = tmp_path / "bad.csv"
    write_points(bad, cols["q"], pts)
    lines = bad.read_text().splitlines()
    bad.write_text("\n".join(lines[:3] + [""] + lines[3:]) + "\n")
    assert main(["calibrate", str(bad), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    assert "row 6: point 3 is partly blank (y3)" in capsys.readouterr().err


@pytest.mark.parametrize("cell", ["nan", "inf", "-inf"])
def test_non_finite_coordinate_is_an_error_naming_row_and_column(tiago_file, tmp_path, cell):
    """A 'nan' or 'inf' cell is not a point left blank: it was read as a silent NaN (the point
    half-unseen) or an infinite coordinate before."""
    from manipcal.errors import CalibrationError
    from manipcal.io.measurement_csv import read_measurement_csv
    path, _, _ = tiago_file
    with open(path) as fh:
        rows = list(csv.reader(fh))[:12]
    j = rows[0].index("y2")
    r = next(k for k in range(1, 12) if rows[k][j] != "")
    rows[r][j] = cell
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    with pytest.raises(CalibrationError, match=rf"row {r}, column 'y2': '{cell}' is not a finite number"):
        read_measurement_csv(bad, load_robot("tiago", TIAGO_TIP))


def test_one_point_file_with_contact_rows(tmp_path):
    """An ``x, y, z`` file (one point per pose) whose plane rows leave the point blank, as the
    format says: the joint reader refused the blank x of the contact row before."""
    from manipcal.io.measurement_csv import read_measurement_csv
    robot = load_robot("tiago", TIAGO_TIP)
    q = ",".join(["0.1"] * robot.n_joints)
    path = tmp_path / "one.csv"
    path.write_text(",".join(f"q{j + 1}" for j in range(robot.n_joints)) + ",x,y,z,plane\n"
                    + q + ",100,200,300,\n" + q + ",,,,A\n")
    data = read_measurement_csv(path, robot)
    assert [m.kind for m in data.models] == ["point", "plane"]
    assert [r.tolist() for r in data.rows] == [[1], [2]]


@pytest.mark.parametrize("text", ["A,B,inf", "A,B,nan", "A,B,0", "A,A,100"])
def test_socket_distance_must_be_finite_positive(text):
    """``--socket-distance A,B,inf`` was accepted (float('inf')): an infinite known length."""
    from manipcal.errors import CalibrationError
    from manipcal.measurements.socket import parse_socket_distance
    with pytest.raises(CalibrationError, match="expected two different sockets and a finite positive distance"):
        parse_socket_distance(text, ["A", "B"])
    assert parse_socket_distance("B,A,250", ["A", "B"]) == (1, 0, 0.25)


def test_semicolon_measurement_file_is_recognised(tmp_path):
    """A ';'-separated file (decimal commas) with x1.. columns goes to the measurement layer: the
    header was split on ',' only, so it fell through to the one-point tracker reader."""
    from manipcal.io.measurement_csv import is_measurement_csv
    path = tmp_path / "semi.csv"
    path.write_text("\nq1;q2;x1;y1;z1;x2;y2;z2\n0,1;0,2;100,5;200;300;;;\n")
    assert is_measurement_csv(path)
    path.write_text("q1,q2,x,y,z\n0.1,0.2,100,200,300\n")
    assert not is_measurement_csv(path)


def test_a_gross_held_out_row_is_flagged_and_left_out_of_the_held_out_figures(tiago_file, tmp_path):
    """As on tracker data (manipcal.pipeline.run.run_calibrate): the rows the final fit on all rows
    flags as gross outliers are listed in ``outliers`` (train or held out) and left out of the
    held-out figures; a held-out row 35 mm off was neither flagged nor left out."""
    from manipcal.pipeline.measure import run_measure_calibrate
    path, cols, _ = tiago_file
    _, test = split_blocks(300, 0.25, 0)
    bad = int(test[3])
    markers = cols["markers"].copy()
    markers[bad] += 0.02                                  # every marker of that pose 35 mm off (20 mm per axis)
    bad_file = tmp_path / "bad.csv"
    write_points(bad_file, cols["q"], markers)
    report = run_measure_calibrate(load_robot("tiago", TIAGO_TIP), bad_file, tmp_path / "out", ripple=False, plots=False)
    assert {"row": bad + 1, "split": "held out"}.items() <= next(
        o for o in report["outliers"] if o["row"] == bad + 1).items(), report["outliers"]
    # the other held-out markers: 0.01 mm noise per axis, the largest of ~240 well under 0.1 mm
    assert report["held_out"]["markers"]["max_mm"] < 0.1, report["held_out"]
    assert report["held_out"]["markers"]["n"] == np.count_nonzero(~np.isnan(markers[np.setdiff1d(test, [bad]), :, 0]))


@pytest.mark.parametrize("kind, need", [("plane", "at least 3 are needed"), ("socket", "at least 1 is needed")])
def test_a_contact_left_without_training_rows_names_the_file_and_rows(tiago_file, tmp_path, capsys, kind, need):
    """Planes and sockets are fitted on the training rows: one whose contacts all fall in the
    held-out share is an error naming the file, the plane or socket, its rows and the split (it
    said "plane 'P' has 0 contacts; at least 3 are needed", "socket 'P' has no contact", of 3)."""
    path, cols, _ = tiago_file
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    _, test = split_blocks(len(rows) - 1 + 3, 0.25, 0)
    at = 10 * sorted(set(test // 10))[2]                     # a held-out block's first 3 rows
    q_cols = rows[0].index("x1")
    contacts = [r[:q_cols] + [""] * (len(r) - q_cols) + ["P"] for r in rows[1:4]]
    body = [r + [""] for r in rows[1:]]
    body[at:at] = contacts
    bad = tmp_path / "plane.csv"
    with open(bad, "w", newline="") as fh:
        csv.writer(fh).writerows([rows[0] + [kind]] + body)
    assert main(["calibrate", str(bad), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert (f"{bad}: {kind} 'P': its 3 contacts (rows {at + 1}, {at + 2}, {at + 3}) are all held out "
            f"for the report (0 in the training rows); {need}") in err, err
