"""The hidden-effect scenarios of a simulated mobile manipulator (tests and benchmarks).

Each case hides one effect (or two) in a simulated session of ``train`` stations and ``test``
new ones the base drives to afterwards; the diagnosis runs on the training stations alone. The
held-out error is that of the calibrated model on the new stations, whose base poses come from
the odometry alone; the noise floor is the truth's error there (the tracker noise).
"""
from __future__ import annotations

import numpy as np

from .diagnosis import diagnose_session
from .model import load_mobile
from .problem import MobileArmModel
from .simulate import MobileTruth, observations_of, simulate_session

__all__ = ["SHOULDER", "COMPLIANCE", "CASES", "case_truth", "expected", "run_case"]

CASES = ("wheel_diameter", "wheelbase", "mount", "base_tilt", "compliance", "tilt+compliance", "none")

#: The arm joint carrying the most gravity: the TIAGo's arm 2 (torso-first order), the iiwa's 2.
SHOULDER = {"tiago": 3, "iiwa7_omni": 2}
#: Compliance sized to move the tool point by about 0.5 mm at the joint's RMS gravity torque and
#: typical lever (manipcal.arm.simulate.lever_and_torque: TIAGo 15.6 N m x 0.51 m, iiwa 34 N m x 0.66 m).
COMPLIANCE = {"tiago": 6.4e-5, "iiwa7_omni": 2.2e-5}


def _truths(name: str, seed: int) -> dict:
    """Every case's truth, by case name: a single cause is named after its field of
    :class:`~manipcal.mobile_arm.simulate.MobileTruth`."""
    mm = load_mobile(name)
    rng = np.random.default_rng(100 + seed)
    u = rng.normal(size=(2, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    tilt = (1e-4, 1e-4)          # 1 mrad per 10 N m
    comp = {SHOULDER[name]: COMPLIANCE[name]}
    single = [dict(wheel_diameter={1: 0.005 * mm.spec.diameters[0]}), dict(wheelbase=0.01 * mm.spec.wheelbase),
              dict(mount=np.concatenate([2e-3 * u[0], 2e-3 * u[1]])), dict(base_tilt=tilt), dict(compliance=comp)]
    out = {next(iter(kw)): MobileTruth(**kw) for kw in single}
    out["tilt+compliance"] = MobileTruth(base_tilt=tilt, compliance=comp)
    out["none"] = MobileTruth()
    return out


def case_truth(name: str, case: str, seed: int) -> MobileTruth:
    """The hidden truth of ``case`` (:data:`CASES`) on robot ``name`` for ``seed``."""
    return _truths(name, seed)[case]


def expected(name: str, case: str) -> set:
    """The labels the diagnosis must name on ``case``: those the truth hides."""
    return case_truth(name, case, 0).labels()


def run_case(name: str, case: str, seed: int, train: int = 8, test: int = 2, poses: int = 30):
    """(named labels, held-out mean error [m], noise floor [m], result)."""
    mm = load_mobile(name)
    sim = simulate_session(mm, case_truth(name, case, seed), stations=train + test, poses_per_station=poses,
                           seed=seed)
    obs_tr = observations_of(mm, sim, range(train))
    obs_te = observations_of(mm, sim, range(train, train + test))
    res = diagnose_session(MobileArmModel(mm), obs_tr, seed=seed)
    p, _ = res.model.evaluate(res.x, obs_te, jacobian=False)
    held = float(np.mean(np.linalg.norm(p - obs_te.p_meas, axis=1)))
    p_true = sim.p_true[obs_te.sample]
    floor = float(np.mean(np.linalg.norm(p_true - obs_te.p_meas, axis=1)))
    return set(res.named), held, floor, res


