"""Consistency on real data (issue 13, point 5): predict applies what calibrate fitted, prismatic
joints in metres, angle-periodic effects kept off them, joint-limit tolerance, model names, and a
report that says when a model is worse than the nominal one."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.diagnosis import search as diagnose_mod
from manipcal.__main__ import print_summary
from manipcal.arm.model import ArmModel
from manipcal.arm.calibration import Calibration, load_calibration
from manipcal.diagnosis.search import diagnose, physical_candidates
from manipcal.effects import Backlash, Compliance, ErrorFrames, JointOffset, PoseSet, Ripple, Transmission
from manipcal.effects.effect import direction_from_order
from manipcal.errors import CalibrationError, CalibrationWarning
from manipcal.pipeline.run import explicit_model_name, parse_effects, poses_from_data, run_calibrate
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec, simulate
from manipcal.io.tracker import TrackerData

REPO = Path(__file__).resolve().parents[1]


def cli(*args, check=True):
    return subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], capture_output=True, text=True,
                          check=check, cwd=REPO)


@pytest.fixture(scope="module")
def tiago():
    return load_robot("tiago")   # joint 1 (torso_lift_joint) is prismatic, [0, 0.35] m


def sim_data(robot, n=150, seed=1, **spec) -> TrackerData:
    """Simulated tracker data without dir columns (calibrate takes the directions from the order)."""
    cols, _ = simulate(robot, SimSpec(n_poses=n, seed=seed, **spec))
    return TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                       direction=None, source="sim.csv", rows=np.arange(1, n + 1))


def write_poses(path, q):
    n = q.shape[1]
    path.write_text(",".join(f"q{j}" for j in range(1, n + 1)) + "\n"
                    + "\n".join(",".join(repr(float(v)) for v in row) for row in q) + "\n")
    return path


# --- predict applies backlash as calibrate did ------------------------------------------------

@pytest.fixture(scope="module")
def backlash_calibration(tmp_path_factory):
    """An iiwa calibration with geometry and backlash@5 (1 mrad: ~0.5 mm at the tip), saved."""
    robot = load_robot("iiwa7")
    rng = np.random.default_rng(3)
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (40, 7))
    effects = (ErrorFrames(((2, 3), (4, 4))), Backlash(5))
    model = ArmModel(robot, ("0",), effects)
    x = np.zeros(len(model.space()))
    x[:6] = [3.0, 0.2, -0.1, 0.1, -0.2, 1.5]      # the base a few metres from the tracker
    x[6:9] = [0.0, 0.0, 0.05]                     # reflector 5 cm beyond the flange
    x[-3:] = [2e-4, -3e-4, 1e-3]                  # e2_rx, e4_ry [rad], backlash5 [rad]
    cal = Calibration(model, x)
    path = tmp_path_factory.mktemp("backlash") / "calibration.json"
    cal.save(path)
    return path, q


def test_predict_takes_directions_from_the_pose_order_for_backlash(backlash_calibration, tmp_path):
    path, q = backlash_calibration
    cal = load_calibration(path)
    by_order = cal.predict(q, direction=direction_from_order(q))
    none = cal.predict(q, direction=np.zeros_like(q))
    # the backlash moves the point by ~1e-3 rad x ~0.3 m: far above any round-off
    assert np.linalg.norm(by_order - none, axis=1).max() > 1e-4
    with pytest.warns(CalibrationWarning, match=r"backlash@5 of this calibration needs approach directions"):
        p_api = cal.predict(q)
    np.testing.assert_allclose(p_api, by_order, atol=1e-15)   # the same computation: round-off only
    res = cli("predict", path, write_poses(tmp_path / "poses.csv", q), "--out", tmp_path / "p.csv")
    p_cli = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1) * 1e-3
    np.testing.assert_allclose(p_cli, by_order, atol=1e-12)   # repr round trip of mm values
    assert "warning: backlash@5 of this calibration needs approach directions" in res.stdout
    assert "taken from the pose order" in res.stdout


def test_predict_without_backlash_does_not_warn(backlash_calibration):
    path, q = backlash_calibration
    cal = load_calibration(path)
    geometric = Calibration(cal.model.with_effects(cal.model.effects[:1]), cal.x[:-1])
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        geometric.predict(q)


# --- prismatic joints: metres, no angle-periodic effects ---------------------------------------

def test_prismatic_joint_parameters_are_in_metres(tiago):
    q = np.random.default_rng(0).uniform(tiago.lower, tiago.upper, (30, 8))
    poses = PoseSet(q=q, station=np.zeros(30, dtype=int), direction=direction_from_order(q))
    effects = (JointOffset(1), Backlash(1), Compliance(1).prepare(tiago, poses), JointOffset(2), Backlash(2))
    cal = Calibration(ArmModel(tiago, ("0",), effects), np.zeros(6 + 3 + 5))
    units = {p["name"]: p["unit"] for p in cal.to_json()["parameters"]}   # calibration.json's
    assert units["offset1"] == "m" and units["backlash1"] == "m" and units["compliance1"] == "m/N"
    assert units["offset2"] == "rad" and units["backlash2"] == "rad"      # revolute joints unchanged
    d = JointOffset(1).describe(np.array([1.5e-3]), tiago, poses)
    assert d["unit"] == "m" and "+1.5000 mm" in d["text"] and "deg" not in d["text"] and "rad" not in d["text"]
    d = Backlash(1).describe(np.array([2e-4]), tiago, poses)
    assert d["unit"] == "m" and "+0.2000 mm" in d["text"] and "arcsec" not in d["text"]
    assert "deg" in JointOffset(2).describe(np.array([1e-3]), tiago, poses)["text"]


def test_angle_periodic_effects_are_not_candidates_on_a_prismatic_joint(tiago):
    q = np.random.default_rng(0).uniform(tiago.lower, tiago.upper, (60, 8))
    poses = PoseSet(q=q, station=np.zeros(60, dtype=int), direction=direction_from_order(q))
    cands, skipped = physical_candidates(tiago, poses, set())
    labels = {c.label for c in cands} | {s["candidate"] for s in skipped}
    assert "transmission@1" not in labels                    # not tried, not even "not applicable"
    assert {"compliance@1", "backlash@1"} <= labels          # a length lost or given way: they apply
    assert "transmission@6" in {c.label for c in cands}      # a revolute joint moving over > 180 deg
    for e in (Transmission(1), Ripple(1)):
        assert "joint 1 (torso_lift_joint) is prismatic" in e.applicable(poses, tiago)
    assert Ripple(6).applicable(poses, tiago) is None


def test_the_diagnosis_prepares_no_angle_periodic_effect_on_the_prismatic_joint(tiago, monkeypatch):
    """The physical ladder and the ripple suggestions (whose candidate list had ripple@1: the
    torso's 0.3 m range read as 18 deg passed the table's span check)."""
    prepared = []
    for cls in (Transmission, Ripple):
        real = cls.prepare

        def spy(self, robot, poses, real=real):
            prepared.append(self.label)
            return real(self, robot, poses)
        monkeypatch.setattr(cls, "prepare", spy)
    data = sim_data(tiago, n=120)
    poses, stations = poses_from_data(data)
    diag = diagnose(tiago, poses, data.p, stations)
    assert "ripple@1" not in prepared and "transmission@1" not in prepared
    assert any(lab.startswith("ripple@") for lab in prepared)   # the suggestions did run
    assert not [r for r in diag.rejected if r["candidate"] in ("transmission@1", "ripple@1")]


def test_explicit_angle_periodic_effect_on_a_prismatic_joint_is_refused(tiago, tmp_path):
    data = sim_data(tiago, n=120)
    for effect in ("transmission@1", "ripple@1"):
        with pytest.raises(CalibrationError, match=rf"--effects {effect}: joint 1 \(torso_lift_joint\) is "
                                                   r"prismatic and \w+ is periodic in a joint angle"):
            run_calibrate(tiago, data, tmp_path / "o", effects=f"geometry,{effect}", plots=False)
    assert not (tmp_path / "o").exists()
    # a bare name means every joint it applies to
    labels = parse_effects("geometry,transmission", 8, tiago.joint_types())
    assert labels == ["geometry"] + [f"transmission@{j}" for j in range(2, 9)]


def test_prismatic_joint_limit_error_is_in_metres(tiago, tmp_path):
    q = np.tile((tiago.lower + tiago.upper) / 2, (3, 1))
    q[1, 0] = 0.36                                           # 10 mm above the torso's 0.35 m
    res = cli("predict", "--help")
    assert "--limit-tolerance" in res.stdout
    poses = write_poses(tmp_path / "poses.csv", q)
    cal = tmp_path / "cal.json"
    Calibration(ArmModel(tiago, ("0",), ()), np.zeros(9)).save(cal)
    res = cli("predict", cal, poses, "--out", tmp_path / "p.csv", check=False)
    assert res.returncode == 2
    assert ("poses.csv: row 2, column 'q1': 0.36 m is beyond the limit of joint 1 (prismatic), [0, 0.35] m, "
            "by 10 mm, more than the limit tolerance of 1 mm") in res.stderr
    assert "deg" not in res.stderr


# --- joint-limit tolerance through the command line ---------------------------------------------

def test_limit_tolerance_on_the_command_line(backlash_calibration, tmp_path):
    path, q = backlash_calibration
    robot = load_robot("iiwa7")
    q = q[:4].copy()
    q[1, 1] = robot.upper[1] + np.deg2rad(0.3)               # 0.3 deg past: within the default 0.5 deg
    q[3, 1] = robot.upper[1] + np.deg2rad(0.2)
    poses = write_poses(tmp_path / "poses.csv", q)
    res = cli("predict", path, poses, "--out", tmp_path / "p.csv")
    assert ("warning: " + str(poses) + ": column 'q2': joint 2 is past its limit [-120, 120] deg in rows 2, 4, "
            "by up to 0.3 deg; accepted (within the limit tolerance of 0.5 deg") in res.stdout
    q[3, 1] = robot.upper[1] + np.deg2rad(0.8)               # 0.8 deg past: an error by default
    write_poses(poses, q)
    res = cli("predict", path, poses, "--out", tmp_path / "p2.csv", check=False)
    assert res.returncode == 2 and "row 4, column 'q2'" in res.stderr and "by 0.8 deg" in res.stderr
    assert not (tmp_path / "p2.csv").exists()
    res = cli("predict", path, poses, "--out", tmp_path / "p3.csv", "--limit-tolerance", "1deg,2mm")
    assert "by up to 0.8 deg; accepted (within the limit tolerance of 1 deg" in res.stdout
    res = cli("predict", path, poses, "--out", tmp_path / "p4.csv", "--limit-tolerance", "1", check=False)
    assert res.returncode == 2 and "--limit-tolerance: '1' is not a value with its unit" in res.stderr


# --- model names ------------------------------------------------------------------------------

def test_explicit_models_are_named_by_what_they_hold(iiwa, tiago, tmp_path):
    data = sim_data(iiwa, n=120, joint_offset={3: 1e-3})
    rep = run_calibrate(iiwa, data, tmp_path / "a", effects="joint_offset", plots=False).report
    assert [m["name"] for m in rep["models"]] == ["nominal", "joint_offset"] and rep["selected"] == "joint_offset"
    rep = run_calibrate(iiwa, data, tmp_path / "b", effects="joint_offset@3,backlash@2", plots=False).report
    assert rep["selected"] == "joint_offset@3 + backlash@2"
    assert explicit_model_name(iiwa, [JointOffset(j) for j in range(1, 8)] + [Transmission(2)], False) \
        == "joint_offset + transmission@2"
    # on the tiago "transmission" is every joint but the prismatic one
    assert explicit_model_name(tiago, [ErrorFrames(((1, 0),))] + [Transmission(j) for j in range(2, 9)], True) \
        == "geometry + transmission"
    assert explicit_model_name(iiwa, [], False) == "nominal"


# --- worse than nominal -------------------------------------------------------------------------

def test_report_says_when_a_model_is_worse_than_the_nominal(iiwa, tmp_path, capsys):
    """On a perfect robot (no geometric error) the nominal model is the true one: the ~30
    geometric parameters fit only the 0.01 mm noise and predict the held-out poses worse
    (measured with this seed: CV 0.0165 -> 0.0171 mm, held-out 0.0182 -> 0.0196 mm)."""
    data = sim_data(iiwa, n=120, seed=0, geometry_m=0.0, geometry_rad=0.0, mass_scatter=0.0)
    out = tmp_path / "o"
    rep = run_calibrate(iiwa, data, out, effects="geometry", plots=False, seed=0).report
    nominal, geometry = rep["models"]
    assert nominal["worse_than_nominal"] is False and nominal["note"] is None
    assert geometry["test_mean_mm"] > nominal["test_mean_mm"] and geometry["worse_than_nominal"] is True
    assert geometry["note"].startswith("worse than the nominal model: held-out mean")
    assert json.loads((out / "report.json").read_text())["models"][1]["worse_than_nominal"] is True
    md = (out / "report.md").read_text()
    assert "- **`geometry` is worse than the nominal model: held-out mean" in md
    print_summary(rep, out)
    text = capsys.readouterr().out
    assert "warning: 'geometry' is worse than the nominal model: held-out mean" in text


def test_models_better_than_the_nominal_are_not_flagged(iiwa, tmp_path, capsys):
    data = sim_data(iiwa, n=120, seed=0)   # 0.2 mm / 0.2 mrad random geometric errors: geometry gains
    rep = run_calibrate(iiwa, data, tmp_path / "o", effects="geometry", plots=False, seed=0).report
    assert [m["worse_than_nominal"] for m in rep["models"]] == [False, False]
    print_summary(rep, tmp_path / "o")
    assert "worse than nominal" not in capsys.readouterr().out
    assert "worse than" not in (tmp_path / "o" / "report.md").read_text()
