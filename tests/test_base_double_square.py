""""Calibration of wheeled mobile robots with differential drive mechanisms: an experimental
approach", Fig. 8: every differential method calibrates a simulated base, then the unseen double
square (a CCW square then a CW one, back to O; 10 trials) validates it.

The simulator is manipcal.mobile.simulate (its own kinematics: motor pulses, random wheel
slip 0.5 % per cycle, 0.5 mm / 0.5 mrad motion-capture noise); the reference is the odometry of
the TRUE spec, which leaves only slip and noise.
"""
import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile.papers import double_square as DS
from manipcal.mobile.model import BaseSpec, Wheel
from manipcal.mobile.simulate import true_spec


def nominal():
    return BaseSpec("diff", "diff", (Wheel("right", 0.0, -0.1, 0.0, 0.084, "fixed"),
                                     Wheel("left", 0.0, 0.1, 0.0, 0.084, "fixed")),
                    43.7 * 64 / (2 * np.pi))


@pytest.fixture(scope="module")
def both_hidden():
    # right wheel 0.4 % larger than the left, wheelbase 1.5 % longer than nominal
    truth = true_spec(nominal(), [0.000168, -0.000168], 0.003)
    return DS.double_square_validation(nominal(), truth, n_calibration=3, seed=4)


def test_umbmark_and_trace_come_close_to_the_true_parameters(both_hidden):
    ideal = both_hidden.ideal.improvement_pct
    assert ideal > 90                              # the hidden errors dominate slip and noise
    for m in ("umbmark", "trace"):
        v = both_hidden.validations[m]
        # measured within 0.3 points of the ideal (95.4 %); 5 points leave room for the scatter of
        # six calibration squares with 0.5 % slip
        assert v.improvement_pct > ideal - 5, (m, v.improvement_pct, ideal)
        assert v.after.mean_m < v.before.mean_m / 5


def test_straight_line_cannot_fix_a_wheelbase_error(both_hidden):
    # the straight legs carry no turn information: the wheelbase stays nominal and the corners
    # of the double square stay wrong (measured 17 % against 95 % for UMBmark)
    v = both_hidden.validations["straight"]
    assert v.improvement_pct < both_hidden.validations["umbmark"].improvement_pct - 40
    assert both_hidden.specs["straight"].wheelbase == pytest.approx(0.2, abs=1e-12)


def test_straight_line_fixes_unequal_wheels():
    truth = true_spec(nominal(), [0.000168, -0.000168], 0.0)
    r = DS.double_square_validation(nominal(), truth, n_calibration=3, seed=5,
                                    methods=("straight",))
    # only the diameters are wrong: the legs see all of it (measured 88.9 %, the ideal 88.9 %)
    assert r.validations["straight"].improvement_pct > r.ideal.improvement_pct - 10
    d = r.as_dict()
    assert set(d["methods"]) == {"straight"} and "omni" in d["not_run"]
    assert len(d["methods"]["straight"]["radial_after_mm"]) == 10


def test_double_square_plan_and_bad_method():
    prog = DS.plan_double_square(nominal(), 0.75)
    turns = [m for m in prog.moves if m.label == "turn"]
    legs = [m for m in prog.moves if m.label == "straight"]
    assert len(turns) == len(legs) == 8
    # four left turns then four right ones (right wheel forward = left turn)
    assert [np.sign(m.pulses[0]) for m in turns] == [1] * 4 + [-1] * 4
    with pytest.raises(CalibrationError, match=r"does not apply to a differential drive"):
        DS.calibrate_simulated([], nominal(), 0.75, "omni")
