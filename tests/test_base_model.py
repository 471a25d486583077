"""Base model: Pinocchio placement, rolling constraints, odometry and its analytic Jacobians."""
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B

ROBOTS = Path(__file__).resolve().parents[1] / "mobile" / "robots"


@pytest.fixture(params=["optiodom_diff", "optiodom_omni3"])
def spec(request):
    return B.load_spec(ROBOTS / f"{request.param}.toml")


def _x(spec, seed=0, size=1e-3):
    return np.random.default_rng(seed).normal(0.0, size, len(B.param_space(spec)))


def test_closed_form_constraints_equal_pinocchio_jacobians(spec):
    x = _x(spec)
    A, W = B.constraint_matrices(spec, x)
    A_pin, W_pin = B.constraint_matrices_from_model(B.build_model(spec, x), spec)
    # Same geometry through two routes (closed form vs frame Jacobians): round-off only.
    np.testing.assert_allclose(A, A_pin, atol=1e-12)
    np.testing.assert_allclose(W, W_pin, atol=1e-12)


def test_differential_is_eq1_to_3_of_the_differential_drive_paper():
    spec = B.load_spec(ROBOTS / "optiodom_diff.toml")
    M = B.odometry_matrix(spec, np.zeros(len(B.param_space(spec))))
    r, b = 0.042, 0.2
    # eq. (1)-(3): v = (D_R phi_R + D_L phi_L)/4, omega = (D_R phi_R - D_L phi_L)/(2 l), l = b/2
    np.testing.assert_allclose(M, [[r / 2, r / 2], [0, 0], [r / b, -r / b]], atol=1e-15)


def test_omni3_matches_optiodom_jacobian():
    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    M = B.odometry_matrix(spec, np.zeros(len(B.param_space(spec)))) / 0.051
    L = 0.195
    J = np.array([[-1 / np.sqrt(3), 1 / np.sqrt(3), 0], [-1 / 3, -1 / 3, 2 / 3],
                  [-1 / (3 * L)] * 3])
    # The TOML positions are written to 9 digits: 1e-8 relative.
    np.testing.assert_allclose(M, J, atol=1e-8)


def test_trajectory_jacobian_against_central_differences(spec):
    rng = np.random.default_rng(2)
    dphi = rng.normal(0.0, 0.2, (200, spec.n_wheels)).cumsum(axis=0) * 0.05
    start = np.array([0.3, -0.2, 0.7])
    x = _x(spec, 3)
    pose, dpose = B.odometry(spec, x, dphi, start, with_jac=True)
    h = 1e-6  # as above; positions reach ~1 m, derivatives ~10-100, so 1e-7 absolute
    fd = np.stack([(B.odometry(spec, x + h * e, dphi, start) - B.odometry(spec, x - h * e, dphi, start))
                   / (2 * h) for e in np.eye(len(x))], axis=2)
    assert np.abs(dpose).max() > 1.0  # the check is not vacuous
    np.testing.assert_allclose(dpose, fd, atol=1e-7)


def test_pure_rotation_and_straight_line_diff():
    spec = B.load_spec(ROBOTS / "optiodom_diff.toml")
    x = np.zeros(len(B.param_space(spec)))
    n = 100
    turn = np.tile([np.pi / 2 * 0.1 / 0.042 / n, -np.pi / 2 * 0.1 / 0.042 / n], (n + 1, 1))
    pose = B.odometry(spec, x, turn, np.zeros(3))
    # wheel arc (pi/2) * b/2 on each wheel turns the base by pi/2 on the spot
    np.testing.assert_allclose(pose[-1], [0, 0, np.pi / 2], atol=1e-12)
    straight = np.full((n + 1, 2), 1.0 / 0.042 / n)
    pose = B.odometry(spec, x, straight, np.array([1.0, 2.0, np.pi / 2]))
    np.testing.assert_allclose(pose[-1], [1.0, 3.0, np.pi / 2], atol=1e-12)


def test_apply_folds_parameters_without_touching_the_spec(spec):
    x = np.zeros(len(B.param_space(spec)))
    space = B.param_space(spec)
    x[space.index("wheel_diameter1")] = 1e-3
    x[space.index("wheelbase")] = 2e-3
    new = B.apply(spec, x)
    assert new.diameters[0] == pytest.approx(spec.diameters[0] + 1e-3)
    assert new.wheelbase == pytest.approx(spec.wheelbase + 2e-3, abs=1e-9)
    assert spec.wheelbase == pytest.approx(B.load_spec(ROBOTS / f"{spec.name}.toml").wheelbase)
    zero = np.zeros(len(x))
    np.testing.assert_allclose(B.odometry_matrix(new, zero), B.odometry_matrix(spec, x), atol=1e-12)


def test_bad_specs(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\ndrive = "tank"\n')
    with pytest.raises(CalibrationError, match="key 'drive'"):
        B.load_spec(p)
    p.write_text('name = "x"\ndrive = "diff"\n[[wheels]]\nx_m = 0.0\ny_m = 0.1\ndiameter_m = 0.1\n'
                 '[[wheels]]\nx_m = 0.0\ny_m = 0.1\ndiameter_m = 0.1\n')
    with pytest.raises(CalibrationError, match="wheels coincide"):
        B.load_spec(p)
    p.write_text('name = "x"\ndrive = "omni"\n[[wheels]]\nx_m = 0.0\ny_m = 0.1\ndiameter_m = 0.1\n'
                 'kind = "omni"\n[[wheels]]\nx_m = 0.0\ny_m = -0.1\ndiameter_m = 0.1\nkind = "omni"\n')
    with pytest.raises(CalibrationError, match="rank 2 < 3"):
        B.load_spec(p)
    p.write_text('name = "x"\ndrive = "diff"\n[[wheels]]\nx_m = 0.0\ndiameter_m = 0.1\n')
    with pytest.raises(CalibrationError, match="wheel 1: missing key 'y_m'"):
        B.load_spec(p)


def test_model_structure(spec):
    import pinocchio as pin
    model = B.build_model(spec)
    assert isinstance(model.joints[1].extract(), pin.JointModelPlanar)
    assert model.nv == 3 + spec.n_wheels
    for i, w in enumerate(spec.wheels, start=1):
        M = model.jointPlacements[model.getJointId(f"wheel{i}")]
        np.testing.assert_allclose(M.translation, [w.x, w.y, w.diameter / 2], atol=1e-15)
