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


@pytest.mark.parametrize("name", ["tiago", "iiwa7_omni"])
def test_hidden_arm_geometry_on_a_mobile_session(name):
    """A random error of the arm's geometry (0.2 mm / 0.2 mrad per error-frame component) on a
    mobile session: named as the arm's geometry, not as odometry, tilt or compliance."""
    import numpy as np

    from manipcal.mobile_arm.diagnosis import diagnose_session
    from manipcal.mobile_arm.model import load_mobile
    from manipcal.mobile_arm.problem import MobileArmModel
    from manipcal.mobile_arm.simulate import MobileTruth, observations_of, simulate_session

    mm = load_mobile(name)
    sim = simulate_session(mm, MobileTruth(geometry_m=2e-4), stations=10, poses_per_station=30, seed=0)
    tr, te = observations_of(mm, sim, range(8)), observations_of(mm, sim, range(8, 10))
    res = diagnose_session(MobileArmModel(mm), tr, seed=0)
    # the mount comes with it: the parts of joint 1's error frame that commute with joint 1 (for
    # a revolute joint the turn about and the shift along its axis; for the TIAGo's prismatic
    # torso every shift and the turn about it) are the mount's own, and the mount is climbed first
    assert set(res.named) == {"mount", "geometry"}, res.named
    p, _ = res.model.evaluate(res.x, te, jacobian=False)
    held = np.mean(np.linalg.norm(p - te.p_meas, axis=1))
    floor = np.mean(np.linalg.norm(sim.p_true[te.sample] - te.p_meas, axis=1))
    assert held <= 1.10 * floor, (held, floor)      # the bound (the floor's own scatter ~7 %)
