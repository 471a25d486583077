"""The mobile manipulator's one model: wheels read off the URDF as the base machinery models them."""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile.model import odometry_matrix, param_space
from manipcal.mobile_arm import load_mobile


def test_tiago_wheels_agree_with_pal():
    # PAL Robotics publishes the TIAGo (PMB-2 base) differential drive as wheel_radius 0.0985 m and
    # wheel_separation 0.4044 m (pmb2_robot, pmb2_controller_configuration/config/
    # mobile_base_controller.yaml; the TIAGo URDF's wheel collision cylinders have the same radius).
    # example-robot-data's URDF must agree to the printed digits (0.1 mm).
    m = load_mobile("tiago")
    left, right = m.spec.wheels
    assert (left.name, right.name) == ("wheel_left_joint", "wheel_right_joint")
    assert left.diameter / 2 == pytest.approx(0.0985, abs=1e-4)
    assert right.diameter / 2 == pytest.approx(0.0985, abs=1e-4)
    assert m.spec.wheelbase == pytest.approx(0.4044, abs=1e-4)
    assert left.y > 0 > right.y and left.kind == right.kind == "fixed"
    assert m.robot.joint_names[0] == "torso_lift_joint" and m.n_joints == 8


def test_tiago_odometry_is_the_differential_drive():
    # both wheels forward by 1 rad: the base moves r forward, no turn; the left one only: it moves
    # r / 2 and turns right (clockwise) by r / b
    m = load_mobile("tiago")
    M = odometry_matrix(m.spec, np.zeros(len(param_space(m.spec))))
    r, b = 0.0985, 0.4044
    # 1e-12: the Pinocchio route and the closed form differ by round-off only
    np.testing.assert_allclose(M @ [1.0, 1.0], [r, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(M @ [1.0, 0.0], [r / 2, 0.0, -r / b], atol=1e-12)


def test_iiwa_omni_platform_as_chosen():
    m = load_mobile("iiwa7_omni")
    assert [w.kind for w in m.spec.wheels] == ["omni"] * 3
    np.testing.assert_allclose(m.spec.diameters, 0.152)
    # centre distance 0.30 m, wheels at -60, 60, 180 deg rolling tangentially (urdf/iiwa7_omni.urdf)
    np.testing.assert_allclose(np.linalg.norm(m.spec.positions, axis=1), 0.30, atol=1e-6)
    ang = np.rad2deg(np.arctan2(m.spec.positions[:, 1], m.spec.positions[:, 0]))
    np.testing.assert_allclose(ang, [-60, 60, 180], atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(m.spec.yaws), ang - 90 - 360 * (ang - 90 < -180), atol=1e-4)
    np.testing.assert_allclose(m.arm_root, [0.10, 0.0, 0.45])
    M = odometry_matrix(m.spec, np.zeros(len(param_space(m.spec))))
    # all wheels +1 rad: a pure turn (clockwise: rolling clockwise-tangential) of r / L; 1e-6: the
    # URDF prints the wheel positions to 6 digits
    np.testing.assert_allclose(M @ [1.0, 1.0, 1.0], [0, 0, -0.076 / 0.30], atol=1e-6)


def test_sweeper_goes_through_the_same_model():
    m = load_mobile("sweeper")
    assert m.spec.wheelbase == pytest.approx(0.176) and m.spec.diameters == pytest.approx([0.15, 0.15])


@pytest.mark.parametrize("name", ["tiago", "iiwa7_omni"])
def test_one_model_and_the_arm_com(name):
    m = load_mobile(name)
    model = m.model
    assert model.joints[1].shortname() == "JointModelPlanar"
    assert model.nq == 4 + m.n_wheels + m.n_joints
    rng = np.random.default_rng(0)
    q = rng.uniform(m.robot.lower, m.robot.upper, size=(3, m.n_joints))
    c = m.arm_com(q)
    # independent: the mass-weighted mean of the arm links' centres, FK on the arm's own model
    arm = m.robot.model
    d = arm.createData()
    for k in range(3):
        pin.forwardKinematics(arm, d, q[k])
        ms = [arm.inertias[j].mass for j in range(1, arm.njoints)]
        cs = [d.oMi[j].act(arm.inertias[j].lever) for j in range(1, arm.njoints)]
        # 1e-12 m: the same sums in another order
        np.testing.assert_allclose(c[k], np.average(cs, axis=0, weights=ms), atol=1e-12)
    tau = m.gravity_moment(q)
    g = m.arm_mass * 9.80665
    np.testing.assert_allclose(tau, np.stack([-g * c[:, 1], g * c[:, 0]], axis=1), rtol=1e-12)


def test_unknown_wheel_is_named():
    from manipcal.mobile_arm.model import MOBILE_ROBOTS  # noqa: F401
    with pytest.raises(CalibrationError, match="no wheel joint named 'nope'"):
        load_mobile("tiago", wheels=("wheel_left_joint", "nope"))
