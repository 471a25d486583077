"""Simulated trials: the Sweeper through the joint path, and the issue's speed session.

**The Sweeper** (``urdf/sweeper.urdf``: the mobile mechanical manipulator of Korayem and
Nakhaei, "Design and performance tests of a mobile mechanical manipulator"). Its seed gives the
wheels (radius 75 mm, wheel-to-centre 88 mm) but not the arm: the forward distance ``k`` of the
arm pivot from the axle midpoint, the pivot height ``h`` and the arm length ``b`` are values
chosen in the URDF. A trial hides the truth's arm dimensions in a mount error (``k``, ``h``, a
few mm), a random geometry error of both arm joints, and a 0.5 % error of wheel 1's diameter;
the session goes through :func:`manipcal.mobile_arm.diagnosis.diagnose_session` as any other,
and :func:`manipcal.mobile_arm.diagnosis.identifiable_parameters` says which parameters of the full candidate model (every
block the diagnosis may try) the data determine, by the pivoted QR of
:func:`manipcal.core.problem.identify` at the fitted point.

The arm's two joints are one parallelogram: the level joint turns by minus the arm joint
(the URDF's mimic), so its poses hold ``q2 = -q1``.
"""
from __future__ import annotations

import numpy as np

from .diagnosis import diagnose_session, fit_mobile, full_candidates, identifiable_parameters, initial_registration
from .model import load_mobile
from .problem import MobileArmModel
from .simulate import MobileTruth, observations_of, simulate_session

__all__ = ["sweeper_truth", "sweeper_poses", "sweeper_trial", "sweeper_trials",
           "speed_session", "SWEEPER_ARM"]

#: The Sweeper's arm dimensions the seed does not give (urdf/sweeper.urdf's k, h, b) and the
#: parameter of the joint model that changes each: the arm's mount on the platform (``mount_x``:
#: the pivot ahead of the axle midpoint, ``mount_z``: its height) and joint 1's error frame along
#: the arm (``e1_tx``: joint 2's placement on the arm, i.e. the arm length).
SWEEPER_ARM = {"k": ("mount_x", "forward distance of the arm pivot from the axle midpoint"),
               "h": ("mount_z", "height of the arm pivot"),
               "b": ("e1_tx", "arm length, pivot to gripper 1")}


def sweeper_truth(seed: int) -> MobileTruth:
    """The hidden truth of a Sweeper trial (module docstring): ``k`` and ``h`` off by 3 mm
    each (signs by the seed), the arm's geometry errors of 0.5 mm / 0.5 mrad per component,
    wheel 1's diameter 0.5 % (0.75 mm) large."""
    rng = np.random.default_rng(200 + seed)
    s = rng.choice([-1.0, 1.0], 2)
    mount = np.array([3e-3 * s[0], 0.0, 3e-3 * s[1], 0.0, 0.0, 0.0])
    return MobileTruth(wheel_diameter={1: 0.005 * 0.15}, mount=mount, geometry_m=5e-4)


def sweeper_poses(mm, n: int, rng) -> np.ndarray:
    """``n`` arm poses of the Sweeper: the arm joint uniform over 80 % of its range, the level
    joint at minus it (the parallelogram)."""
    r = mm.robot
    lo, hi = max(r.lower[0], -r.upper[1]), min(r.upper[0], -r.lower[1])
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * 0.8
    q1 = rng.uniform(mid - half, mid + half, n)
    return np.column_stack([q1, -q1])


def sweeper_trial(seed: int, train: int = 8, test: int = 2, poses: int = 20) -> dict:
    """One Sweeper trial (module docstring).

    Returns
    -------
    dict
        ``named``, ``held_out_mm`` and ``floor_mm`` (2 new stations), ``identifiability``
        (:func:`identifiable_parameters` of the full candidate model on the training stations),
        ``truth``.
    """
    mm = load_mobile("sweeper")
    rng = np.random.default_rng(300 + seed)
    truth = sweeper_truth(seed)
    sim = simulate_session(mm, truth, stations=train + test, poses_per_station=poses, seed=seed,
                           q_poses=sweeper_poses(mm, (train + test) * poses, rng))
    obs_tr = observations_of(mm, sim, range(train))
    obs_te = observations_of(mm, sim, range(train, train + test))
    res = diagnose_session(MobileArmModel(mm), obs_tr, seed=seed)
    p, _ = res.model.evaluate(res.x, obs_te, jacobian=False)
    held = float(np.mean(np.linalg.norm(p - obs_te.p_meas, axis=1)))
    floor = float(np.mean(np.linalg.norm(sim.p_true[obs_te.sample] - obs_te.p_meas, axis=1)))
    full = MobileArmModel(mm, tuple(full_candidates(mm, obs_tr)))
    x = initial_registration(full, np.zeros(len(full.space())), obs_tr)
    free = np.zeros(len(x), bool)
    free[:9] = True
    x = fit_mobile(full, obs_tr, x, free)
    return {"seed": seed, "named": res.named, "held_out_mm": held * 1e3, "floor_mm": floor * 1e3,
            "identifiability": identifiable_parameters(full, x, obs_tr), "truth": truth.as_dict()}


def sweeper_trials(seeds) -> dict:
    """:func:`sweeper_trial` for each seed, and the parameters determined in every trial."""
    trials = [sweeper_trial(s) for s in seeds]
    det = set.intersection(*[set(t["identifiability"]["determined"]) for t in trials])
    names = trials[0]["identifiability"]["determined"] + trials[0]["identifiability"]["not_determined"]
    dims = {}
    for dim, (param, what) in SWEEPER_ARM.items():
        every = all(param in t["identifiability"]["determined"] for t in trials)
        # what an undetermined dimension acts as: the parameters it folds into with a factor
        # near 1 in some trial (the fold's other entries are conditioning noise; which of two
        # equivalent parameters is kept depends on the fitted point)
        into = set.union(*[{k for k, v in t["identifiability"]["folds_into"].get(param, {}).items()
                                   if abs(abs(v) - 1.0) < 0.05} for t in trials])
        dims[dim] = {"parameter": param, "meaning": what, "determined": every, "acts_as": sorted(into)}
    return {"trials": trials, "determined_in_every_trial": [n for n in names if n in det],
            "not_determined_in_any_trial": [n for n in names if all(
                n in t["identifiability"]["not_determined"] for t in trials)],
            "arm_dimensions": dims}


def speed_session(stations: int = 10, poses: int = 300, minutes: float = 20.0, rate_hz: float = 50.0,
                  seed: int = 0, robot: str = "tiago"):
    """The issue's speed session: ``stations`` stations, ``poses`` poses in all, ``minutes`` of
    log at ``rate_hz``, a TIAGo with tilt and shoulder compliance hidden (the slowest case of the
    diagnosis: two physical effects named). The arm's move and hold times are set so that the
    log lasts ``minutes`` (the drives between stations take their own time)."""
    from .scenarios import case_truth
    mm = load_mobile(robot)
    truth = case_truth(robot, "tilt+compliance", seed)
    per = poses // stations
    probe = simulate_session(mm, truth, stations=stations, poses_per_station=per, seed=seed, rate_hz=rate_hz,
                             hold_s=0.4, move_s=1.0)
    drive_s = float(np.sum(probe.station == -1)) / rate_hz
    arm_s = max(minutes * 60.0 - drive_s, 0.0) / poses
    return mm, simulate_session(mm, truth, stations=stations, poses_per_station=per, seed=seed, rate_hz=rate_hz,
                                hold_s=0.4 * arm_s / 1.4, move_s=1.0 * arm_s / 1.4)
