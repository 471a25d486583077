"""urdf/sweeper.urdf against the seed's gripper kinematics (M. Habibnejad Korayem and A. Nakhaei,
"Design and performance tests of a mobile mechanical manipulator", eq. 1-6).

Pinocchio 4.1 and <mimic>: ``pin.buildModelFromUrdf(path, root)`` (``mimic=False``, the default)
turns the mimicking ``gripper1_level_joint`` into an ordinary revolute joint with its own q, so
the caller must set it to ``-phi3`` to honour the parallelogram; ``mimic=True`` turns it into a
``JointModelMimic`` with no q of its own, driven by ``arm_joint``. Both are tested.
"""
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from manipcal.mobile.papers.sweeper_stats import (SWEEPER_GEOMETRY, geometry_from_toml,
                                           gripper_positions_from_seed)

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / "urdf" / "sweeper.urdf"
TOML = REPO / "mobile" / "robots" / "sweeper.toml"

# Both codes are closed-form trigonometry on ~0.5 m lengths: agreement is at round-off (~1e-16 m);
# 1e-9 m is the brief's requirement and far above it.
ATOL = 1e-9


def _load(mimic):
    return pin.buildModelFromUrdf(str(URDF), pin.JointModelPlanar(), mimic)


def _configuration(model, x, y, heading, arm_angle, wheel_angles=(0.0, 0.0)):
    """q for a base pose, an arm angle and wheel angles; the parallelogram honoured."""
    q = pin.neutral(model)
    root = model.joints[model.getJointId("root_joint")]
    q[root.idx_q:root.idx_q + 4] = [x, y, np.cos(heading), np.sin(heading)]
    q[model.joints[model.getJointId("arm_joint")].idx_q] = arm_angle
    level = model.joints[model.getJointId("gripper1_level_joint")]
    if level.nq == 1:  # mimic=False: an independent joint, set it by hand
        q[level.idx_q] = -arm_angle
    for name, angle in zip(("wheel_left_joint", "wheel_right_joint"), wheel_angles):
        wheel = model.joints[model.getJointId(name)]
        q[wheel.idx_q:wheel.idx_q + 2] = [np.cos(angle), np.sin(angle)]
    return q


def _gripper_placements(model, q):
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return (data.oMf[model.getFrameId("gripper1")], data.oMf[model.getFrameId("gripper2")])


def test_mimic_handling_in_pinocchio():
    plain, mimic = _load(False), _load(True)
    # base (4) + arm (1) + two continuous wheels (2 each), plus the level joint without mimic
    assert plain.nq == 10 and mimic.nq == 9
    assert mimic.joints[mimic.getJointId("gripper1_level_joint")].shortname() == "JointModelMimic"
    assert plain.joints[plain.getJointId("gripper1_level_joint")].nq == 1
    for name in ("wheel_left_joint", "wheel_right_joint"):
        assert plain.joints[plain.getJointId(name)].shortname() == "JointModelRUBY"  # continuous


@pytest.mark.parametrize("mimic", [False, True])
def test_grippers_match_seed_eq_1_to_6(mimic):
    model = _load(mimic)
    rng = np.random.default_rng(0)
    n = 200
    x, y = rng.uniform(-3.0, 3.0, (2, n))
    heading = rng.uniform(-np.pi, np.pi, n)
    arm_angle = rng.uniform(-1.2, np.pi / 2, n)  # the joint limits of arm_joint
    wheels = rng.uniform(-np.pi, np.pi, (n, 2))  # wheel angles must not move the grippers
    p1_seed, p2_seed = gripper_positions_from_seed(x, y, heading, arm_angle, SWEEPER_GEOMETRY)
    for i in range(n):
        g1, g2 = _gripper_placements(
            model, _configuration(model, x[i], y[i], heading[i], arm_angle[i], wheels[i]))
        np.testing.assert_allclose(g1.translation, p1_seed[i], rtol=0, atol=ATOL)
        np.testing.assert_allclose(g2.translation, p2_seed[i], rtol=0, atol=ATOL)
        # the parallelogram keeps both grippers level: their orientation is the base yaw
        base_yaw_in_world = pin.utils.rotate("z", heading[i])
        np.testing.assert_allclose(g1.rotation, base_yaw_in_world, rtol=0, atol=ATOL)
        np.testing.assert_allclose(g2.rotation, base_yaw_in_world, rtol=0, atol=ATOL)


def test_without_the_mimic_constraint_the_gripper_tilts():
    """The test above can fail: forgetting the level joint tilts gripper 1 by the arm angle."""
    model = _load(False)
    q = _configuration(model, 0.0, 0.0, 0.0, 0.5)
    q[model.joints[model.getJointId("gripper1_level_joint")].idx_q] = 0.0
    g1, _ = _gripper_placements(model, q)
    tilt = np.arccos(np.clip(g1.rotation[2, 2], -1.0, 1.0))
    assert tilt == pytest.approx(0.5, abs=ATOL)


def test_urdf_and_toml_agree_with_the_geometry():
    """One set of numbers in three places: URDF, sweeper.toml and SWEEPER_GEOMETRY."""
    g = geometry_from_toml(TOML)
    for field in ("wheel_radius", "half_track", "gear_ratio", "step_angle", "k", "b", "h",
                  "gripper2_z"):
        assert getattr(g, field) == pytest.approx(getattr(SWEEPER_GEOMETRY, field), abs=1e-12), field
    # the seed's own numbers (r = 75 mm, l = 88 mm, 4:1, 1.8 deg)
    assert (g.wheel_radius, g.half_track, g.gear_ratio) == pytest.approx((0.075, 0.088, 4.0))
    assert np.degrees(g.step_angle) == pytest.approx(1.8)

    model = _load(True)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    for name, side in (("wheel_left_joint", 1.0), ("wheel_right_joint", -1.0)):
        axle_in_base = data.oMi[model.getJointId(name)].translation
        np.testing.assert_allclose(axle_in_base, [0.0, side * g.half_track, g.wheel_radius],
                                   atol=1e-12)  # exact decimals in the file
    mass = sum(inertia.mass for inertia in model.inertias)
    assert mass == pytest.approx(5.0, abs=0.5)  # Table 1: 5 kg, printed to the kilogram


def test_one_spec_reader_for_the_sweeper_and_every_base(tmp_path):
    """The Sweeper's wheels are a BaseSpec read by the base-spec reader; its own keys add the arm."""
    from manipcal.errors import CalibrationError
    from manipcal.mobile.model import load_spec

    g = geometry_from_toml(TOML)
    assert g.base == load_spec(TOML)
    assert g.base == SWEEPER_GEOMETRY.base            # the seed's wheels, written once in the code
    text = TOML.read_text()
    bad = tmp_path / "lopsided.toml"
    bad.write_text(text.replace("y_m = 0.088", "y_m = 0.090"))
    with pytest.raises(CalibrationError, match=r"lopsided.toml: the Sweeper model needs equal wheel "
                                               r"diameters and wheels at y = \+-l"):
        geometry_from_toml(bad)
    bad.write_text(text.replace("h_m = 0.150", "height = 0.150"))
    with pytest.raises(CalibrationError, match=r"lopsided.toml: missing key 'h_m' in \[arm\]"):
        geometry_from_toml(bad)
    bad.write_text(text.replace("diameter_m = 0.150\nkind", "kind", 1))
    with pytest.raises(CalibrationError, match=r"lopsided.toml: wheel 1: missing key 'diameter_m'"):
        geometry_from_toml(bad)
    bad.write_text("name = [")
    with pytest.raises(CalibrationError, match=r"lopsided.toml: cannot read TOML spec"):
        geometry_from_toml(bad)
