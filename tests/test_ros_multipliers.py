"""ros diff_drive_controller multipliers of a differential calibration
(manipcal.mobile.session.ros_multipliers): the left and right wheel by position, whatever the
spec's wheel order."""
import numpy as np
import pytest

from manipcal.mobile import model as B
from manipcal.mobile.session import ros_multipliers


def _diff(d_right, d_left, b, order=("right", "left")):
    wheels = {"right": B.Wheel("right", 0.0, -b / 2, 0.0, d_right, "fixed"),
              "left": B.Wheel("left", 0.0, b / 2, 0.0, d_left, "fixed")}
    return B.BaseSpec("sim_diff", "diff", tuple(wheels[n] for n in order), ticks_per_rad=100.0)


@pytest.mark.parametrize("order", [("right", "left"), ("left", "right")])
def test_multipliers_follow_the_wheels_not_their_order(order):
    nominal, cal = _diff(0.084, 0.084, 0.2, order), _diff(0.0844, 0.0838, 0.201, order)
    ros = ros_multipliers(cal, nominal)
    # exact ratios of the numbers above (float rounding only)
    assert ros["right_wheel_radius_multiplier"] == pytest.approx(0.0844 / 0.084, rel=1e-12)
    assert ros["left_wheel_radius_multiplier"] == pytest.approx(0.0838 / 0.084, rel=1e-12)
    assert ros["wheel_separation_multiplier"] == pytest.approx(0.201 / 0.2, rel=1e-12)


def test_not_a_differential_drive():
    omni = B.BaseSpec("o", "omni", tuple(B.Wheel(f"w{i}", 0.2 * np.cos(a), 0.2 * np.sin(a), a + np.pi / 2,
                                                 0.06, "omni") for i, a in enumerate((0.0, 2.1, 4.2))),
                      ticks_per_rad=100.0)
    assert ros_multipliers(omni, omni) is None
