"""Degenerate designs are refused with the reason, never a traceback (issue 26, "Tracebacks").

300 rows of one pose gave ``ValueError: need at least one array to concatenate``, two poses
repeated alternately ``could not broadcast input array from shape (220,0)``; a joint measured at
two angles only (300 otherwise random poses) crashed the same way in the ripple table.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.effects import PoseSet
from manipcal.effects.ripple import Ripple
from manipcal.errors import CalibrationError
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec, random_commands, simulate
from manipcal.io.tracker import TrackerData, write_tracker_csv

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "iiwa7_tracker.csv"


def _rows_of_example(pick):
    with open(EXAMPLE, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], [rows[1 + k] for k in pick]


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


@pytest.mark.parametrize("pick, distinct", [(lambda k: 0, 1), (lambda k: k % 2, 2)],
                         ids=["300_identical", "two_alternating"])
def test_calibrate_refuses_too_few_distinct_poses(tmp_path, capsys, pick, distinct):
    header, rows = _rows_of_example([pick(k) for k in range(300)])
    path = _write(tmp_path / "poses.csv", header, rows)
    before = path.read_bytes()
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert f"poses.csv: 300 poses but only {distinct} distinct" in err[0], err
    assert "51 parameters (45 of the geometric model (tool and error frames), 6 for the registration)" in err[0] and "need at least 17 distinct poses" in err[0], err
    if distinct == 1:
        assert "no joint moves" in err[0], err
    assert path.read_bytes() == before and not out.exists()


def test_the_message_names_the_joints_that_never_move():
    from manipcal.io.tracker import check_distinct_poses, distinct_poses

    rng = np.random.default_rng(0)
    q = np.zeros((40, 7))
    q[:20, 1], q[:20, 3] = rng.uniform(-1, 1, (2, 20))  # joints 2 and 4 move, the others never
    q[20:] = q[:20]                                       # 20 distinct poses, each twice
    with pytest.raises(CalibrationError, match=r"p.csv: 40 poses but only 20 distinct.*joints 1, 3, 5, 6, 7 "
                                               r"never move, so neither their offsets.*need at least 23"):
        check_distinct_poses("p.csv", q, None, 69)
    check_distinct_poses("p.csv", q, None, 60)        # 20 distinct poses: 60 equations, enough
    # a pose seen from two stations is two poses (two registrations)
    assert distinct_poses(q, np.where(np.arange(40) < 20, "A", "B")) == 40
    # a repeat within the tolerance (1e-5 rad, 10 um at 1 m) is the same pose
    assert distinct_poses(np.vstack([q[:20], q[:20] + 1e-7])) == 20


def test_measurement_calibrate_refuses_one_repeated_pose(tmp_path, capsys):
    from helpers import MARKERS, TIAGO_TIP, write_points

    from manipcal.measurements.simulate import simulate_markers

    robot = load_robot("tiago", TIAGO_TIP)
    cols, _ = simulate_markers(robot, SimSpec(n_poses=30, seed=8), MARKERS, hidden=0.0)
    path = tmp_path / "markers.csv"
    write_points(path, np.repeat(cols["q"][:1], 300, 0), np.repeat(cols["markers"][:1], 300, 0))
    assert main(["calibrate", str(path), "--urdf", "tiago", "--tip", TIAGO_TIP, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "markers.csv: 300 poses but only 1 distinct" in err[0], err
    assert not (tmp_path / "o").exists()


def _two_angle_file(tmp_path):
    """300 random iiwa poses, joint 5 at -1 or +1 rad only (two wrist set-ups)."""
    robot = load_robot("iiwa7")
    q = random_commands(robot, 300, np.random.default_rng(1))
    q[:, 4] = np.where(np.arange(300) % 2, -1.0, 1.0)
    cols, _ = simulate(robot, SimSpec(n_poses=300, seed=0), q=q)
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=cols["temp_c"], rot=cols["rot"],
                       direction=cols["direction"], source="", rows=np.arange(1, 301))
    path = tmp_path / "two_angles.csv"
    write_tracker_csv(path, data)
    return robot, data, path


def test_ripple_needs_knots_with_poses(tmp_path):
    robot, data, _ = _two_angle_file(tmp_path)
    poses = PoseSet(q=data.q, station=np.zeros(300, dtype=int))
    why = Ripple(5).applicable(poses, robot)
    assert why is not None and "joint 5 takes 2 distinct values" in why and "fewer than the 4" in why, why
    assert Ripple(4).applicable(poses, robot) is None       # a joint spread over its range: a table


def test_calibrate_on_a_joint_at_two_angles_runs(tmp_path, capsys):
    """The diagnosis leaves joint 5's ripple out (it offered it and crashed); asked for, it is refused."""
    _, _, path = _two_angle_file(tmp_path)
    assert main(["calibrate", str(path), "--no-plots", "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "calibration.json").is_file()
    capsys.readouterr()
    assert main(["calibrate", str(path), "--no-plots", "--effects", "geometry,ripple@5",
                 "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "--effects ripple@5: joint 5 takes 2 distinct values" in err, err
