"""The old way against the new on the same simulated sessions, the Sweeper's trials, the speed session.

**The old way** (what a user does today with two tools):

1. the base is calibrated from its own driving runs (:func:`manipcal.mobile.trace.calibrate_trace`,
   the base machinery's trace fit: wheel diameters and wheelbase, the runs' ground truth a
   motion-capture track of the platform); the runs are :func:`base_runs`, driven by the same
   true wheels as the session;
2. the arm is calibrated with a free registration per station, the base standing still
   (:func:`manipcal.diagnosis.search.diagnose` on the training stations' poses, one tracker
   station per base station): the tool and the arm's effects;
3. to predict at a new station the two are composed: the platform pose from the odometry of
   step 1 integrated along the session's wheel log, the arm of step 2; the room's registration
   and the arm's mount on the platform (the one link between the stations' registrations and
   the odometry) are fitted on the training points with everything else held.

**The new way** is the joint calibration (:func:`manipcal.mobile_arm.diagnosis.diagnose_session`).
Both are scored on the same held-out new stations, and their base parameters against the truth.
"""
from __future__ import annotations

import numpy as np

from ..effects.wheels import Wheelbase, WheelDiameter
from ..mobile import model as B
from ..mobile.trace import RunData, calibrate_trace
from .diagnosis import diagnose_session, fit_mobile, initial_registration
from ..effects.platform import Mount, OdometryBlock
from .model import load_mobile
from .problem import MobileArmModel
from .scenarios import case_truth
from .simulate import drive_path, station_poses, wheels_for, observations_of, simulate_session

__all__ = ["base_runs", "old_way", "old_and_new", "base_errors", "BASE_RUNS", "MOCAP_M", "MOCAP_RAD"]

#: The base's own calibration runs: 4 runs of 4 legs each (turn, straight, turn between random
#: goals in the session's 6 m room), some 60 m driven in all.
BASE_RUNS = (4, 4)
#: Motion-capture noise of the platform's track [m], [rad] per sample (the base machinery's
#: simulated default, :class:`manipcal.mobile.simulate.NoiseModel`).
MOCAP_M, MOCAP_RAD = 5e-4, 5e-4


def base_runs(mm, model: MobileArmModel, x: np.ndarray, seed: int, runs=BASE_RUNS, rate_hz: float = 50.0,
              mocap=(MOCAP_M, MOCAP_RAD)):
    """The base's own driving runs with a motion-capture track, driven by the true wheels of
    ``model`` at ``x`` (the session's truth); ``mocap`` the track's noise per sample [m], [rad].

    Returns
    -------
    list of RunData
        Wheel rotations per sample [rad] and the tracked pose [m, m, rad] (noisy).
    """
    from ..effects.wheels import WheeledModel
    rng = np.random.default_rng(10_000 + seed)
    odo = [(e, sl) for e, sl in zip(model.effects, model.effect_slices()) if isinstance(e, OdometryBlock)]
    wm = WheeledModel(mm.spec, [e.effect for e, _ in odo])
    xb = np.concatenate([x[sl] for _, sl in odo]) if odo else np.zeros(0)
    M_true = B.odometry_matrix(mm.spec, xb, model=wm)
    out = []
    n_runs, legs = runs
    for r in range(n_runs):
        goals = station_poses(legs, rng, 6.0)
        pose, d = np.zeros(3), [np.zeros((1, 3))]
        for g in goals:
            step = drive_path(pose, g, 1.0 / rate_hz)
            d.append(step)
            pose = B.integrate(np.vstack([np.zeros((1, 3)), step]), pose)[-1]
        d = np.vstack(d)
        true = B.integrate(d, np.zeros(3))
        dphi = wheels_for(mm.spec, M_true, d)
        dphi[0] = 0.0
        noise = np.column_stack([rng.normal(0, mocap[0], (len(d), 2)), rng.normal(0, mocap[1], len(d))])
        out.append(RunData(f"base-run-{r + 1}", dphi, true + noise))
    return out


def _odometry_effects(mm):
    return [OdometryBlock(WheelDiameter(i)) for i in range(1, mm.n_wheels + 1)] + [OdometryBlock(Wheelbase())]


def old_way(mm, runs, obs_tr, seed: int = 0):
    """The old way (module docstring) on the training stations.

    Returns
    -------
    model : MobileArmModel
        Mount, every wheel's diameter and the wheelbase, the arm's effects.
    x : ndarray
    base : dict
        The trace fit's wheel parameters by name (``wheel_diameter1``, ..., ``wheelbase``) [m].
    arm_named : list of str
        What the arm's diagnosis named.
    """
    from ..diagnosis.search import diagnose
    from ..effects.effect import PoseSet

    space = B.param_space(mm.spec)
    tf = calibrate_trace(runs, mm.spec, space.mask(["wheel_diameter", "wheelbase"]))
    base = {n: float(tf.x_full[space.names.index(n)])
            for n in [f"wheel_diameter{i}" for i in range(1, mm.n_wheels + 1)] + ["wheelbase"]}
    K = int(obs_tr.station.max()) + 1
    diag = diagnose(mm.robot, PoseSet(q=obs_tr.q, station=obs_tr.station), obs_tr.p_meas,
                    tuple(f"s{k + 1}" for k in range(K)), seed=seed, ripple=False)
    step = diag.selected
    arm_fx = list(step.model.effects)
    model = MobileArmModel(mm, tuple([Mount(), *_odometry_effects(mm), *arm_fx]))
    W = mm.n_wheels
    x = np.zeros(len(model.space()))
    x[6:9] = step.x[6 * K: 6 * K + 3]                       # the arm's tool
    x[15:15 + W + 1] = [base[e.space().names[0]] for e in model.effects[1:W + 2]]
    x[15 + W + 1:] = step.x[6 * K + 3:]                      # the arm's effects, in their order
    free = np.zeros(len(x), bool)
    free[:6] = True
    free[9:15] = True                                        # registration and mount
    x = initial_registration(model, x, obs_tr)
    x = fit_mobile(model, obs_tr, x, free)
    named = [d["effect"] for d in diag.decisions if d["status"] == "named"]
    return model, x, base, named


def base_errors(model: MobileArmModel, x: np.ndarray, truth_model: MobileArmModel, x_true: np.ndarray, mm) -> dict:
    """Estimated minus true wheel parameter [m] (``wheel_diameter1..W``, ``wheelbase``): a
    parameter a model lacks counts as zero (nominal)."""
    def values(m, xx):
        out = {f"wheel_diameter{i}": 0.0 for i in range(1, mm.n_wheels + 1)}
        out["wheelbase"] = 0.0
        for e, s in zip(m.effects, m.effect_slices()):
            if isinstance(e, OdometryBlock):
                for n, v in zip(e.space().names, xx[s]):
                    out[n] = float(v)
        return out
    est, tru = values(model, x), values(truth_model, x_true)
    return {n: est[n] - tru[n] for n in est}


def _held(model, x, obs):
    p, _ = model.evaluate(x, obs, jacobian=False)
    d = np.linalg.norm(p - obs.p_meas, axis=1)
    return float(d.mean()), [float(d[obs.station == k].mean()) for k in np.unique(obs.station)]


def old_and_new(name: str, case: str, seed: int, train: int = 8, test: int = 2, poses: int = 30) -> dict:
    """Both ways on the session of :func:`manipcal.mobile_arm.scenarios.run_case` (same seed,
    same stations).

    Returns
    -------
    dict
        ``robot, case, seed, floor_mm`` and per way (``old``, ``new``): ``held_out_mm`` (mean
        over the new stations' points), ``per_station_mm``, ``base_error_mm`` (estimate minus
        truth per wheel parameter), ``named``.
    """
    mm = load_mobile(name)
    sim = simulate_session(mm, case_truth(name, case, seed), stations=train + test, poses_per_station=poses,
                           seed=seed)
    obs_tr = observations_of(mm, sim, range(train))
    obs_te = observations_of(mm, sim, range(train, train + test))
    floor = float(np.mean(np.linalg.norm(sim.p_true[obs_te.sample] - obs_te.p_meas, axis=1)))
    runs = base_runs(mm, sim.model, sim.x, seed)
    m_old, x_old, _, named_old = old_way(mm, runs, obs_tr, seed)
    res = diagnose_session(MobileArmModel(mm), obs_tr, seed=seed)
    out = {"robot": name, "case": case, "seed": seed, "floor_mm": floor * 1e3}
    for way, (m, x, named) in {"old": (m_old, x_old, named_old), "new": (res.model, res.x, res.named)}.items():
        h, per = _held(m, x, obs_te)
        out[way] = {"held_out_mm": h * 1e3, "per_station_mm": [v * 1e3 for v in per],
                    "base_error_mm": {k: v * 1e3 for k, v in base_errors(m, x, sim.model, sim.x, mm).items()},
                    "named": list(named)}
    return out
