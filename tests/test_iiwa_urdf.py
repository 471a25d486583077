"""The iiwa 7 R800 URDF is the DH chain of the reduced-error-model paper ("Reduced Error Model for
Learning-based Calibration of Serial Manipulators"; Table 1, eq. 1-2) with published inertias.

The DH product is computed here with plain numpy, independently of Pinocchio and of the URDF.
The published model (IFL-CAMP/iiwa_stack, iiwa_description/urdf/iiwa7.xacro, commit
011eb2d2e49a894e264d2da9ef1f8b09fee5a866) is rebuilt in its own link frames so that the
transformation of every centre of mass and inertia into the DH link frames is checked through
the gravity torques it produces.
"""
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

URDF = Path(__file__).resolve().parents[1] / "urdf" / "iiwa7.urdf"

# The reduced-error-model paper, Table 1 (metres, radians).
D = np.array([340.0, 0.0, 400.0, 0.0, 400.0, 0.0, 126.0]) / 1000.0
A = np.zeros(7)
ALPHA = np.array([-1, 1, 1, -1, -1, 1, 0]) * np.pi / 2
LIMIT_DEG = np.array([170, 120, 170, 120, 170, 120, 175], float)
EFFORT_NM = np.array([176, 176, 110, 110, 110, 40, 40], float)
VELOCITY_DEG_S = np.array([98, 98, 100, 130, 140, 180, 180], float)

# Exact to double rounding: the URDF holds the same numbers, and a chain of 7 products of
# unit-norm rotations accumulates a few 1e-16.
POSE_ATOL = 1e-9


def dh_matrix(theta, d, a, alpha):
    """The reduced-error-model paper, eq. (1): A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha), shape (4, 4)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def dh_chain(q):
    """The reduced-error-model paper, eq. (2): the list A_1, A_1 A_2, ..., A_1 ... A_7 for one q of
    shape (7,)."""
    poses, pose = [], np.eye(4)
    for i in range(7):
        pose = pose @ dh_matrix(q[i], D[i], A[i], ALPHA[i])
        poses.append(pose)
    return poses


def rot_z(theta):
    out = np.eye(4)
    out[:2, :2] = [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
    return out


@pytest.fixture(scope="module")
def model():
    return pin.buildModelFromUrdf(str(URDF))


def test_names_and_layout(model):
    assert model.nq == 7
    assert [model.names[j] for j in range(1, 8)] == [f"iiwa_joint_{i}" for i in range(1, 8)]
    assert model.existFrame("flange") and model.existFrame("iiwa_link_0")
    for i in range(1, 8):
        assert model.existFrame(f"iiwa_link_{i}")
    # every joint turns about z of its own frame
    for j in range(1, 8):
        assert model.joints[j].shortname() == "JointModelRZ"


def test_limits_effort_velocity(model):
    # the URDF prints the limits with repr, so they are exact up to one double rounding
    np.testing.assert_allclose(np.rad2deg(model.upperPositionLimit), LIMIT_DEG, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(model.lowerPositionLimit), -LIMIT_DEG, atol=1e-12)
    np.testing.assert_allclose(model.effortLimit, EFFORT_NM, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(model.velocityLimit), VELOCITY_DEG_S, atol=1e-12)


def _configurations(model):
    rng = np.random.default_rng(4)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    qs = list(rng.uniform(lo, hi, size=(50, 7)))
    qs += [lo.copy(), hi.copy(), np.where(np.arange(7) % 2 == 0, lo, hi),
           np.where(np.arange(7) % 2 == 0, hi, lo), np.zeros(7)]
    return qs


def test_flange_equals_dh_product(model):
    data = model.createData()
    flange = model.getFrameId("flange")
    for q in _configurations(model):
        pin.framesForwardKinematics(model, data, q)
        flange_in_root = data.oMf[flange].homogeneous
        np.testing.assert_allclose(flange_in_root, dh_chain(q)[-1], atol=POSE_ATOL,
                                   err_msg=f"q = {q}")


def test_link_frames_are_dh_frames_turned_by_their_joint(model):
    """iiwa_link_i = A_1 ... A_{i-1} Rz(q_i): DH frame i-1 turned by q_i (the frame layout the
    error-frame code relies on)."""
    data = model.createData()
    for q in _configurations(model)[:10]:
        pin.framesForwardKinematics(model, data, q)
        dh = [np.eye(4)] + dh_chain(q)
        for i in range(1, 8):
            link_in_root = data.oMf[model.getFrameId(f"iiwa_link_{i}")].homogeneous
            np.testing.assert_allclose(link_in_root, dh[i - 1] @ rot_z(q[i - 1]),
                                       atol=POSE_ATOL, err_msg=f"link {i}, q = {q}")


def test_straight_up_at_zero(model):
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(7))
    flange_in_root = data.oMf[model.getFrameId("flange")]
    np.testing.assert_allclose(flange_in_root.translation, [0, 0, 1.266], atol=1e-12)
    np.testing.assert_allclose(flange_in_root.rotation, np.eye(3), atol=1e-12)


# --- the published model in its own frames -------------------------------------------------
# IFL-CAMP/iiwa_stack iiwa_description/urdf/iiwa7.xacro: joint origin (xyz m, rpy rad) of
# joint i in link i-1, then the COM (m) in link i, the mass (kg) and the diagonal inertia
# about the COM (kg m^2). Link 0 (fixed base) is left out: it never loads a joint.
_H = np.pi / 2
PUBLISHED = [
    ((0, 0, 0.15), (0, 0, 0), (0, -0.03, 0.12), 4.0, (0.1, 0.09, 0.02)),
    ((0, 0, 0.19), (_H, 0, np.pi), (0.0003, 0.059, 0.042), 4.0, (0.05, 0.018, 0.044)),
    ((0, 0.21, 0), (_H, 0, np.pi), (0, 0.03, 0.13), 3.0, (0.08, 0.075, 0.01)),
    ((0, 0, 0.19), (_H, 0, 0), (0, 0.067, 0.034), 2.7, (0.03, 0.01, 0.029)),
    ((0, 0.21, 0), (-_H, np.pi, 0), (0.0001, 0.021, 0.076), 1.7, (0.02, 0.018, 0.005)),
    ((0, 0.0607, 0.19), (_H, 0, 0), (0, 0.0006, 0.0004), 1.8, (0.005, 0.0036, 0.0047)),
    ((0, 0.081, 0.0607), (-_H, np.pi, 0), (0, 0, 0.02), 0.3, (0.001, 0.001, 0.001)),
]
PUBLISHED_EE = (0, 0, 0.045)  # iiwa_link_ee in iiwa_link_7 (position only)


@pytest.fixture(scope="module")
def published():
    model = pin.Model()
    parent = 0
    for i, (xyz, rpy, com, mass, inertia) in enumerate(PUBLISHED, start=1):
        joint_in_parent = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz, float))
        parent = model.addJoint(parent, pin.JointModelRZ(), joint_in_parent, f"j{i}")
        model.appendBodyToJoint(parent, pin.Inertia(mass, np.array(com, float),
                                                    np.diag(inertia)), pin.SE3.Identity())
    model.addFrame(pin.Frame("ee", parent, 0, pin.SE3(np.eye(3), np.array(PUBLISHED_EE, float)),
                             pin.FrameType.OP_FRAME))
    return model


def test_total_mass_is_published_sum(model):
    published_sum = sum(row[3] for row in PUBLISHED)  # 17.5 kg
    # masses are copied, not transformed: only rounding of the printed values could differ
    assert sum(model.inertias[j].mass for j in range(1, 8)) == pytest.approx(published_sum,
                                                                              abs=1e-12)


def test_gravity_and_flange_equal_published_model(model, published):
    """Same gravity torques and same flange for random q: the COM/inertia transforms into the
    DH link frames are right and the DH table is the published kinematics."""
    data, pdata = model.createData(), published.createData()
    rng = np.random.default_rng(7)
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(30, 7)):
        tau = pin.computeGeneralizedGravity(model, data, q)
        tau_pub = pin.computeGeneralizedGravity(published, pdata, q)
        # both are sums of ~20 products of numbers below 100: a few 1e-14 of rounding
        np.testing.assert_allclose(tau, tau_pub, atol=1e-9, err_msg=f"q = {q}")
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(published, pdata, q)
        np.testing.assert_allclose(data.oMf[model.getFrameId("flange")].translation,
                                   pdata.oMf[published.getFrameId("ee")].translation,
                                   atol=POSE_ATOL)


def test_gravity_torque_at_horizontal_stretched_pose(model):
    """Joint 2 holds the whole stretched arm horizontally (q2 = 90 deg).

    13.5 kg of links 2-7 with COMs between the shoulder and the flange (0 ... 0.93 m): the
    published iiwa_stack model gives 52.9 N m, a CAD-based table (explicit-robotics iiwa7,
    19.4 kg) about 68 N m; the data sheet's joint-2 limit is 176 N m. The bracket below is an
    order-of-magnitude check that would catch a COM on the wrong side of an axis or a mm/m slip.
    """
    data = model.createData()
    q = np.zeros(7)
    q[1] = np.pi / 2
    tau = pin.computeGeneralizedGravity(model, data, q)
    assert 40.0 < abs(tau[1]) < 90.0
    # with the arm tipped towards +x, gravity pulls it further: the holding torque is negative
    assert tau[1] < 0
    # joint 1 axis is vertical, it carries no gravity load
    assert abs(tau[0]) < 1e-12
    # pointing straight up, only the published 0.1-0.3 mm COM offsets of links 2 and 5 act:
    # about 0.013 N m; a COM on the wrong side of an axis would give newtons-metres
    assert np.abs(pin.computeGeneralizedGravity(model, data, np.zeros(7))).max() < 0.05


def test_loads_in_yourdfpy():
    yourdfpy = pytest.importorskip("yourdfpy")
    robot = yourdfpy.URDF.load(str(URDF), load_meshes=False)
    assert robot.actuated_joint_names == [f"iiwa_joint_{i}" for i in range(1, 8)]
