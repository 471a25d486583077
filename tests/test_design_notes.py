"""A calibration that goes ahead on poses where some joint never moves, or barely, says which
joints and what cannot be identified because of them (issue 26, "Degenerate designs": the
joints that never move were named only when the design was refused; a run that went ahead
fitted an "offset" of a joint held at one angle, and said nothing).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.arm.simulate import SimSpec, random_commands, simulate
from manipcal.diagnosis.design import MIN_SPAN_RAD, still_joint_notes
from manipcal.effects import PoseSet
from manipcal.io.tracker import TrackerData, write_tracker_csv

N = 80


@pytest.fixture(scope="module")
def still_file(iiwa, tmp_path_factory):
    """80 random iiwa poses, joint 3 held at 0.3 rad, joint 6 within +-0.5 deg of 0.2 rad."""
    q = random_commands(iiwa, N, np.random.default_rng(1))
    q[:, 2] = 0.3
    q[:, 5] = 0.2 + np.radians(0.5) * np.random.default_rng(2).uniform(-1, 1, N)
    cols, _ = simulate(iiwa, SimSpec(n_poses=N, seed=0), q=q)
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=cols["temp_c"], rot=cols["rot"],
                       direction=cols["direction"], source="", rows=np.arange(1, N + 1))
    path = tmp_path_factory.mktemp("still") / "still.csv"
    write_tracker_csv(path, data)
    return path


def test_calibrate_warns_and_reports_the_joints_that_do_not_move(still_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["calibrate", str(still_file), "--no-plots", "--out", str(out)]) == 0
    warned = [line for line in capsys.readouterr().out.splitlines() if line.startswith("warning: ")]
    never = [w for w in warned if "joint 3 never moves (at 17.19 deg in all 80 poses)" in w]
    little = [w for w in warned if "joint 6 moves over only" in w and "(less than 5 deg)" in w]
    assert len(never) == 1 and len(little) == 1, warned
    assert str(still_file) in never[0]
    for effect in ("transmission@3", "backlash@3", "ripple@3"):    # the effects of its motion
        assert f"{effect} cannot be identified" in never[0], never[0]
    assert not any("joint 4" in w for w in warned)                 # a joint that moves is not named

    notes = json.loads((out / "report.json").read_text())["identifiability"]["design_notes"]
    assert [(n["joint"], n["moves"]) for n in notes] == [(3, "never"), (6, "little")]
    n3, n6 = notes
    assert n3["span"] == 0.0 and n3["value"] == pytest.approx(np.degrees(0.3), abs=1e-9)
    assert set(n3["effects_not_identifiable"]) == {"transmission@3", "backlash@3", "ripple@3"}
    # the geometry it costs: components of the frames on either side of joint 3 (after joints 2
    # and 3), identifiable when joint 3 moves, found by the diagnosis's own identifiability
    lost = n3["geometry_not_identifiable"]
    assert lost and all(name.split("_")[0] in ("e2", "e3") for name in lost), lost
    assert n6["span"] == pytest.approx(np.degrees(np.ptp(np.loadtxt(still_file, delimiter=",", skiprows=1,
                                                                     usecols=5))), rel=1e-6)
    assert set(n6["effects_not_identifiable"]) >= {"transmission@6", "ripple@6"}
    md = (out / "report.md").read_text()
    assert "**Joints the poses do not move.**" in md and n3["text"] in md and n6["text"] in md


def test_the_lost_components_are_those_the_motion_identifies(iiwa, still_file):
    """The names come from the diagnosis's own choice of the geometry on the poses as measured
    against a copy where the joint moves: here the copy's is checked to be what it says."""
    from manipcal.io.tracker import read_tracker_csv

    data = read_tracker_csv(still_file, iiwa.n_joints, iiwa.lower, iiwa.upper)
    poses = PoseSet(q=data.q, station=np.zeros(N, dtype=int), direction=data.direction)
    seen = []

    def geometry(p, rot):
        seen.append(np.ptp(p.q[:, 2]))
        return {"e2_tx", "e3_rx"} if np.ptp(p.q[:, 2]) > 1.0 else {"e3_rx"}

    (n3, n6) = still_joint_notes(iiwa, poses, geometry)
    assert n3["geometry_not_identifiable"] == ["e2_tx"] and n6["geometry_not_identifiable"] == []
    # the measured poses once, then one copy per joint named, joint 3 spread over its limits there
    assert seen[0] == 0.0 and seen[1] == pytest.approx(iiwa.upper[2] - iiwa.lower[2], rel=1e-12)


def test_no_note_when_every_joint_moves(iiwa):
    q = random_commands(iiwa, 60, np.random.default_rng(0))
    assert np.ptp(q, axis=0).min() > MIN_SPAN_RAD
    assert still_joint_notes(iiwa, PoseSet(q=q, station=np.zeros(60, dtype=int))) == []


def test_measurement_calibrate_warns_of_a_joint_that_never_moves(tmp_path, capsys):
    from helpers import MARKERS, TIAGO_TIP as TIP, write_points

    from manipcal.arm.robot import load_robot
    from manipcal.measurements.simulate import simulate_markers

    robot = load_robot("tiago", TIP)
    cols, _ = simulate_markers(robot, SimSpec(n_poses=40, seed=8, q_fixed={2: 0.4}), MARKERS, hidden=0.0)
    assert np.ptp(cols["q"][:, 1]) == 0.0
    path = tmp_path / "markers.csv"
    write_points(path, cols["q"], cols["markers"])
    out = tmp_path / "o"
    assert main(["calibrate", str(path), "--urdf", "tiago", "--tip", TIP, "--out", str(out)]) == 0
    warned = [line for line in capsys.readouterr().out.splitlines() if line.startswith("warning: ")]
    assert any("joint 2 never moves" in w for w in warned), warned
    notes = json.loads((out / "report.json").read_text())["identifiability"]["design_notes"]
    assert [n["joint"] for n in notes] == [2]
