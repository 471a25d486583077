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


def case_truth(name: str, case: str, seed: int) -> MobileTruth:
    mm = load_mobile(name)
    rng = np.random.default_rng(100 + seed)
    u = rng.normal(size=(2, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    tilt = (1e-4, 1e-4)          # 1 mrad per 10 N m
    comp = {SHOULDER[name]: COMPLIANCE[name]}
    return {"wheel_diameter": MobileTruth(wheel_diameter={1: 0.005 * mm.spec.diameters[0]}),
            "wheelbase": MobileTruth(wheelbase=0.01 * mm.spec.wheelbase),
            "mount": MobileTruth(mount=np.concatenate([2e-3 * u[0], 2e-3 * u[1]])),
            "base_tilt": MobileTruth(base_tilt=tilt),
            "compliance": MobileTruth(compliance=comp),
            "tilt+compliance": MobileTruth(base_tilt=tilt, compliance=comp),
            "none": MobileTruth()}[case]


def expected(name: str, case: str) -> set:
    j = SHOULDER[name]
    return {"wheel_diameter": {"wheel_diameter@1"}, "wheelbase": {"wheelbase"}, "mount": {"mount"},
            "base_tilt": {"base_tilt"}, "compliance": {f"compliance@{j}"},
            "tilt+compliance": {"base_tilt", f"compliance@{j}"}, "none": set()}[case]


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


