"""Hidden-effect recovery on simulated mobile manipulators: found, named exactly, gained from.

Each case hides one effect (or two) in a simulated session of 8 training stations and 2 new
ones the base drives to afterwards; the diagnosis runs on the training stations alone. The
held-out error is that of the calibrated model on the 2 new stations, whose base poses come
from the odometry alone; the noise floor is the truth's error there (the tracker noise). The
issue's 5 seeds per case are in benchmarks/mobile_manipulator.py; CI runs one.
"""
import pytest

from manipcal.mobile_arm.scenarios import CASES, expected, run_case



@pytest.mark.parametrize("name", ["tiago", "iiwa7_omni"])
@pytest.mark.parametrize("case", CASES)
def test_hidden_effect_named_exactly_and_gained_from(name, case):
    named, held, floor, res = run_case(name, case, seed=0)
    assert named == expected(name, case), [(d["effect"], d["status"], d["why"]) for d in res.diagnosis.decisions]
    # the bound: at most 1.10 x the noise floor on whole new stations (the floor is the
    # mean of 60 distances of 0.01 mm noise: its own scatter is ~7 %, so a model at the floor passes)
    assert held <= 1.10 * floor, (held, floor)
