"""End to end through the command line: calibrate, predict, calibrated URDF, bad input."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import manipcal
from manipcal.io.tracker import read_tracker_csv

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"


#: The umask of the calibrate run of the module: 027 gives -rw-r----- files, unlike both a
#: temporary file's -rw------- and the common umask 022's -rw-r--r--.
UMASK = 0o027


def cli(*args, check=True, umask=-1):
    return subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], capture_output=True, text=True,
                          check=check, cwd=REPO, umask=umask)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal")
    before = EXAMPLE.read_bytes()
    res = cli("calibrate", EXAMPLE, "--urdf", "iiwa7", "--out", out, umask=UMASK)
    assert EXAMPLE.read_bytes() == before  # the input is never modified
    return out, res


def test_calibrate_writes_every_output(calibrated):
    out, res = calibrated
    for name in ("calibration.json", "report.json", "report.md", "report.html", "calibrated.urdf", "predictions.csv",
                 "error_histogram.png", "residual_vs_joint.png", "learning_curve.png"):
        assert (out / name).stat().st_size > 0, name
    # no temporary leftovers, in the folder or beside it; the one hidden file is the marker naming the set
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".manipcal-output.json"]
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    report = json.loads((out / "report.json").read_text())
    assert {"models", "findings", "selected"} <= set(report)
    for m in report["models"]:
        assert {"name", "effects", "n_params", "cv_mean_mm", "test_mean_mm", "test_max_mm"} <= set(m)
    for f in report["findings"]:
        assert {"effect", "joint", "value", "unit", "gain_mm", "evidence"} <= set(f)
    # the bundled example hides a compliant joint 2 (examples/README.md): it must be named
    assert any(f["effect"] == "compliance" and f["joint"] == 2 for f in report["findings"])
    assert "selected:" in res.stdout and "compliance at joint 2" in res.stdout


def test_every_output_has_the_permissions_of_the_umask(calibrated):
    """Every file of the run (calibration.json, calibrated.urdf, plots, report.html... and the
    reports written with open()) is -rw-r----- under umask 027: the atomic writes kept their
    temporary file's -rw------- whatever the umask."""
    out, _ = calibrated
    files = [p for p in out.rglob("*") if p.is_file()]
    assert len(files) > 10
    assert {p.name: oct(p.stat().st_mode & 0o777) for p in files} == {p.name: oct(0o666 & ~UMASK) for p in files}


def test_predict_matches_python_api(calibrated, tmp_path):
    out, _ = calibrated
    pred = tmp_path / "pred.csv"
    cli("predict", out / "calibration.json", EXAMPLE, "--out", pred)
    p_cli = np.loadtxt(pred, delimiter=",", skiprows=1) * 1e-3
    cal = manipcal.load_calibration(out / "calibration.json")
    data = read_tracker_csv(EXAMPLE, 7)
    p_api = cal.predict(data.q, station=data.station, temp_c=data.temp_c, direction=data.direction)
    np.testing.assert_allclose(p_cli, p_api, atol=1e-12)  # repr round trip of mm values
    # a calibration fitted on all poses predicts them near the tracker noise (0.01 mm per axis)
    assert np.linalg.norm(p_api - data.p, axis=1).mean() < 3e-5
    res = cli("predict", out / "calibration.json", EXAMPLE, "--out", tmp_path / "again.csv")
    assert "warning" not in res.stdout                 # the fitted poses are inside their range


def test_predict_warns_outside_the_calibrated_range(calibrated, tmp_path):
    out, _ = calibrated
    cal = manipcal.load_calibration(out / "calibration.json")
    lo, hi = np.asarray(cal.info["joint_range_rad"]).T
    robot = cal.model.robot
    q = np.tile((lo + hi) / 2, (3, 1))
    q[1, 3] = min(hi[3] + 0.2, robot.upper[3])          # joint 4 beyond the fitted range,
    assert q[1, 3] > hi[3]                              # still inside the URDF's limits
    poses = tmp_path / "poses.csv"
    poses.write_text("q1,q2,q3,q4,q5,q6,q7\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in q) + "\n")
    res = cli("predict", out / "calibration.json", poses, "--out", tmp_path / "p.csv")
    assert "warning: 1 of 3 poses leave the ranges the calibration was fitted on" in res.stdout
    assert f"  joint 4: 1 poses outside {np.degrees(lo[3]):.4g}..{np.degrees(hi[3]):.4g} deg" in res.stdout
    np.testing.assert_array_equal(cal.outside_range(q).any(axis=1), [False, True, False])
    # the per-pose detail beside the predictions: input row 2, driver q4, its value and range
    side = (tmp_path / "p.outside.csv").read_text().splitlines()
    assert side[0] == "row,driver,unit,value,min,max,excess,effects"
    assert len(side) == 2 and side[1].startswith(f"2,q4,rad,{float(q[1, 3])!r},{float(lo[3])!r},{float(hi[3])!r},")


def test_calibrate_records_the_coverage(calibrated):
    out, _ = calibrated
    data = read_tracker_csv(EXAMPLE, 7)
    stored = json.loads((out / "calibration.json").read_text())
    assert stored["version"] == 3   # 3: the uncertainty section (u95) beside the coverage
    assert {"sigma_m", "free", "factor"} <= set(stored["uncertainty"])
    cov = stored["coverage"]
    assert json.loads((out / "report.json").read_text())["coverage"] == cov
    drivers = {d["name"]: d for d in cov["drivers"]}
    for j in range(7):   # every joint over all poses (the final fit's), exactly
        assert (drivers[f"q{j + 1}"]["min"], drivers[f"q{j + 1}"]["max"]) == (data.q[:, j].min(), data.q[:, j].max())
    # the iiwa's gravity joints: 2, 3, 4 (5 carries < 5 % of joint 2's RMS torque on these poses,
    # joint 1's vertical axis none); the bundled file has a temperature column
    assert [d["name"] for d in cov["drivers"][7:]] == ["tau2", "tau3", "tau4", "temp_c"]
    assert drivers["tau2"]["unit"] == "N m" and drivers["tau2"]["max"] > 10
    md = (out / "report.md").read_text()
    assert "## Coverage" in md and "| `tau2`: joint 2 gravity torque (URDF) |" in md
    # the fitted poses are inside their own coverage: the detail file is the header alone
    assert not manipcal.load_calibration(out / "calibration.json").coverage_report(data.q, data.temp_c).mask.any()


def test_calibrated_urdf_reproduces_geometric_model(calibrated):
    out, _ = calibrated
    cal = manipcal.load_calibration(out / "calibration.json")
    geometric = [e for e in cal.model.effects if e.name in ("geometry", "joint_offset")]
    sl = dict(zip([e.label for e in cal.model.effects], cal.model.effect_slices()))
    keep = np.ones(len(cal.x), dtype=bool)
    for e in cal.model.effects:
        if e not in geometric:
            keep[sl[e.label]] = False
    geo_model = cal.model.with_effects(geometric)
    x_geo = cal.x[keep]
    q = np.random.default_rng(0).uniform(cal.model.robot.lower, cal.model.robot.upper, (50, 7))
    poses = cal.poses(q)
    p_model, _ = geo_model.evaluate(x_geo, poses, jacobian=False, frame="base")
    model = pin.buildModelFromUrdf(str(out / "calibrated.urdf"))
    data = model.createData()
    fid = model.getFrameId("reflector")
    p_urdf = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        p_urdf.append(data.oMf[fid].translation.copy())
    np.testing.assert_allclose(np.array(p_urdf), p_model, atol=1e-9)  # the bound


def test_identifiability_cli_counts():
    assert json.loads(cli("identifiability", "--urdf", "iiwa7", "--model", "full", "--json").stdout)["identifiable"] == 25


def test_bad_urdf_is_named(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    res = cli("calibrate", EXAMPLE, "--urdf", bad, "--out", tmp_path / "o", check=False)
    assert res.returncode == 2 and "broken.urdf" in res.stderr and "cannot read the URDF" in res.stderr
    assert not (tmp_path / "o").exists()


def test_too_few_poses_is_named(tmp_path):
    few = tmp_path / "few.csv"
    lines = EXAMPLE.read_text().splitlines()[:15]
    few.write_text("\n".join(lines) + "\n")
    res = cli("calibrate", few, "--out", tmp_path / "o", check=False)
    assert res.returncode == 2 and "few.csv" in res.stderr and "poses" in res.stderr
    assert not (tmp_path / "o").exists()  # a failed run leaves no files


def test_unknown_effect_is_named(tmp_path):
    res = cli("calibrate", EXAMPLE, "--effects", "geometry,magic", "--out", tmp_path / "o", check=False)
    assert res.returncode == 2 and "magic" in res.stderr


def test_simulate_then_calibrate_explicit_effects(tmp_path):
    csv = tmp_path / "sim.csv"
    cli("simulate", "--urdf", "iiwa7", "--poses", "200", "--seed", "4", "--effect", "transmission@3=5e-4", "--out", csv)
    out = tmp_path / "o"
    cli("calibrate", csv, "--effects", "geometry,transmission@3", "--out", out, "--no-plots")
    rep = json.loads((out / "report.json").read_text())
    nominal, final = rep["models"][0], rep["models"][-1]
    assert final["name"] == "geometry + transmission@3"
    # 0.5 mrad of cyclic error at ~0.5 m is ~0.25 mm; the fit comes to the tracker noise (~0.017 mm)
    assert final["test_mean_mm"] < 0.03 < nominal["test_mean_mm"]


def test_a_short_period_joint_error_is_named_as_a_ripple_table(tmp_path):
    """A cyclic error of joint 2 at harmonics 12, 16, 20 (periods 18-30 deg, like the IPA UR10's)
    is no transmission (3 harmonics) and no geometry: the diagnosis names a ripple table of
    joint 2, which passes the rule and does not worsen the extrapolation score, applies it
    (zero outside the fitted range) and gains on held-out poses."""
    csv = tmp_path / "sim.csv"
    cli("simulate", "--urdf", "iiwa7", "--poses", "400", "--seed", "4", "--effect", "transmission@2=3e-4",
        "--harmonics", "12,16,20", "--out", csv)
    out = tmp_path / "o"
    cli("calibrate", csv, "--urdf", "iiwa7", "--out", out, "--no-plots")
    rep = json.loads((out / "report.json").read_text())
    assert "ripple@2" in rep["selected"]
    named = {d["effect"]: d["status"] for d in rep["decisions"]}
    assert named["ripple@2"] == "named"
    assert not [f for f in rep["findings"] if f["effect"] == "ripple" and f["joint"] != 2]
    geometry = next(m for m in rep["models"] if m["name"] == "geometry")
    # measured 0.247 -> 0.025 mm held out (the noise floor is ~0.017 mm): the table takes out
    # 90 % of what geometry leaves; 80 % is the bound
    assert rep["models"][-1]["test_mean_mm"] < 0.2 * geometry["test_mean_mm"]
