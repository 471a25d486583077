"""Other example-robot-data arms through the same command line: simulate a hidden effect, calibrate,
find it (name and joint) and predict held-out poses at the noise floor.

Each case is two CLI runs (``simulate`` then ``calibrate`` with the diagnosis), ~5-10 s each.
"""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

#: (robot, tip, hidden effect, its joint, its value [rad/(N m)]). The compliances sag the tip by
#: ~1 mm (panda: joint 2 up to ~1.7 mrad; ur5: joint 3 up to ~0.7 mrad; kinova: joint 2 up to
#: ~2 mrad; tiago: joint 3, its arm's second joint behind the prismatic torso, up to ~1.3 mrad),
#: 50-100x the tracker noise. The Kinova's joints 1, 4 and 6 are URDF ``continuous`` joints,
#: read as revolute ones (manipcal.arm.robot.load_robot).
CASES = [
    ("panda", "panda_link8", "compliance", 2, 3e-5),
    ("ur5", "tool0", "compliance", 3, 4e-5),
    ("kinova", "j2s6s200_end_effector", "compliance", 2, 1e-4),
    ("tiago", "arm_tool_link", "compliance", 3, 5e-5),
]
N_POSES = 400


def cli(*args):
    return subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], capture_output=True, text=True,
                          check=True, cwd=REPO)


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def calibrated(request, tmp_path_factory):
    robot, tip, effect, joint, value = request.param
    tmp = tmp_path_factory.mktemp(robot)
    data = tmp / "sim.csv"
    cli("simulate", "--urdf", robot, "--tip", tip, "--effect", f"{effect}@{joint}={value}",
        "--poses", N_POSES, "--seed", 1, "--out", data)
    out = tmp / "out"
    cli("calibrate", data, "--urdf", robot, "--tip", tip, "--out", out, "--no-plots")
    report = json.loads((out / "report.json").read_text())
    return request.param, data, out, report


def noise_floor_mm(data: Path, out: Path) -> float:
    """Mean distance between measured and noise-free simulated points over the held-out rows [mm]:
    what a perfect model would score (tracker noise 0.01 mm per axis + joint jitter)."""
    with open(data, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(out / "predictions.csv", newline="") as fh:
        split = [r["split"] for r in csv.DictReader(fh)]
    d = [np.linalg.norm([float(r[c]) - float(r[f"{c}_true"]) for c in "xyz"])
         for r, s in zip(rows, split) if s == "test"]
    return float(np.mean(d))


def test_hidden_effect_is_named(calibrated):
    (robot, _, effect, joint, value), _, _, report = calibrated
    physical = [f for f in report["findings"] if f["effect"] not in ("geometry", "joint_offset")]
    assert physical, f"{robot}: no physical finding, selected {report['selected']}"
    assert {(f["effect"], f["joint"]) for f in physical} == {(effect, joint)}, physical
    assert f"{effect}@{joint}" in report["selected"]
    main = next(f for f in physical if f["unit"] == "rad/(N m)")
    # The equivalent compliance is quoted against the URDF's gravity torque; the simulated robot's
    # masses scatter +-15 % (sd) per link around the URDF's, so the ratio is within ~+-25 %.
    assert main["value"] == pytest.approx(value, rel=0.25)


def test_heldout_error_at_noise_floor(calibrated):
    (robot, *_), data, out, report = calibrated
    floor = noise_floor_mm(data, out)
    models = {m["name"]: m for m in report["models"]}
    selected = models[report["selected"]]
    # Fitting ~30-45 parameters on 300 training poses adds ~sqrt(p / 3N) ~ 2-4 % to the floor; the
    # rest of the 25 % margin covers the 100-pose sample of the held-out mean. Geometry alone is
    # 9-27x the floor, the nominal model 40-60x: the margin separates them from the right model.
    assert selected["test_mean_mm"] < 1.25 * floor, (robot, selected, floor)
    assert models["nominal"]["test_mean_mm"] > 10 * floor
    assert models["geometry"]["test_mean_mm"] > 3 * floor


def test_calibrated_urdf_reloads_with_the_geometric_model(calibrated):
    """calibrated.urdf, read back by load_robot (continuous joints included), puts the reflector
    where the calibration's geometric part does."""
    import manipcal
    from manipcal.effects import PoseSet
    from manipcal.arm.robot import load_robot

    (robot, *_), data, out, _ = calibrated
    cal = manipcal.load_calibration(out / "calibration.json")
    keep = [(e, sl) for e, sl in zip(cal.model.effects, cal.model.effect_slices())
            if e.name in ("geometry", "joint_offset")]
    x_geo = np.concatenate([cal.x[: cal.model.head_size]] + [cal.x[sl] for _, sl in keep])
    geo_model = cal.model.with_effects([e for e, _ in keep])
    back = load_robot(out / "calibrated.urdf", "reflector")
    n = back.n_joints
    q = np.random.default_rng(0).uniform(back.lower, back.upper, (20, n))
    p_model, _ = geo_model.evaluate(x_geo, PoseSet(q=q, station=np.zeros(20, dtype=int)),
                                    jacobian=False, frame="base")
    np.testing.assert_allclose(back.tip_positions(q), p_model, atol=1e-9)   # as tests/test_cli.py


def test_continuous_joints_are_read_as_revolute(tmp_path):
    from manipcal.arm.robot import CONTINUOUS_RANGE, load_robot

    urdf = tmp_path / "two.urdf"
    urdf.write_text("""<robot name="two">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><origin xyz="0 0 0.1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <axis xyz="0 1 0"/><origin xyz="0.3 0 0"/><limit lower="-1" upper="2" effort="1" velocity="1"/></joint>
</robot>""")
    before = urdf.read_text()
    r = load_robot(urdf, "l2")
    assert urdf.read_text() == before                    # the input file is not touched
    assert r.n_joints == 2 and r.joint_types() == ["revolute", "revolute"]
    np.testing.assert_allclose(r.lower, [-CONTINUOUS_RANGE, -1.0])   # no limits: one turn each way
    np.testing.assert_allclose(r.upper, [CONTINUOUS_RANGE, 2.0])     # stated limits are kept
    # one angle per joint, the same motion: a quarter turn of j1 takes l2's origin to y = 0.3
    np.testing.assert_allclose(r.tip_positions([[np.pi / 2, 0.0]])[0], [0.0, 0.3, 0.1], atol=1e-12)
