"""One contract over every registered effect and every measurement model.

The effects are read from the one registry (:func:`manipcal.effects.effect.registered_effects`),
the measurement models from the subclasses of
:class:`manipcal.measurements.model.Measurement`, so a new effect or model is tested by being
defined: a hand-written list cannot miss one (the arm Jacobian test's list had no ripple).

Per arm effect: its own example on the iiwa (and the UR10), the analytic Jacobian against central
differences, the JSON round trip (same label, parameters and prediction), ``describe``, the
prior's shape, the self-description the rest of the code reads instead of matching the name, and
simulate-then-recover: points predicted with the effect at three prior sigmas plus tracker noise,
calibrated from the nominal, predict new poses to the noise. Per wheel effect: the same on a
wheeled base's trace problem. Per measurement model: its composed Jacobian.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import odometry_runs

import manipcal.effects  # noqa: F401  (registers the arm's and the wheels' effects)
import manipcal.effects.platform  # noqa: F401  (registers the platform's)
from manipcal.arm.fitting import calibrate_model
from manipcal.arm.model import ArmModel
from manipcal.arm.robot import load_robot
from manipcal.effects.effect import PoseSet, effect_class, effect_from_json, registered_effects
from manipcal.measurements import Problem
from manipcal.measurements.model import Measurement

ARM = registered_effects("arm")
WHEEL = registered_effects("wheel")
ROBOTS = Path(__file__).resolve().parents[1] / "mobile" / "robots"

#: Central differences of step h on points of ~1 m: truncation ~h^2 |f'''| ~ 1e-12, round-off
#: ~eps / h ~ 1e-10, both far below 1e-7 relative to the column's largest entry.
H = 1e-6
JAC_RTOL = 1e-7
#: Tracker noise of the simulated data [m] (a laser tracker's 10-20 um).
NOISE_M = 2e-5



def _assert_recovered(err: np.ndarray, shown: np.ndarray, n_params: int, n_poses: int) -> None:
    """Simulate-then-recover: the calibrated model's errors ``err`` [m] at new points within the
    bound, and the effect visible (``shown``, the errors without it [m]).

    Least squares of P parameters on 3N coordinates of noise s predicts a new point to about
    s sqrt(3) sqrt(P / 3N) (the hat matrix's mean leverage P / 3N per coordinate, three of them);
    twice that allows for one draw's spread and the norm's tail. The effect itself moves the points
    5x the noise."""
    bound = 2 * NOISE_M * np.sqrt(3) * np.sqrt(n_params / (3 * n_poses))
    assert err.mean() < bound, (err.mean(), bound, shown.mean())
    assert shown.mean() > 5 * NOISE_M, shown.mean()

def _poses(robot, n: int, seed: int) -> PoseSet:
    """Poses spread over 80 % of the joint ranges, a temperature spread of 12 K, each joint
    approached from both sides (every effect's driver varies)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower * 0.8, robot.upper * 0.8, (n, robot.n_joints))
    direction = np.where(np.arange(n)[:, None] % 2 == 0, 1.0, -1.0) * np.ones((1, robot.n_joints))
    return PoseSet(q=q, station=np.zeros(n, dtype=int), temp_c=20.0 + rng.uniform(-6.0, 6.0, n),
                   direction=direction)


def _truth(model: ArmModel, block: slice, effect, seed: int) -> np.ndarray:
    """A parameter vector: a registration of centimetres and tenths of a radian, the effect's
    block at three prior sigmas (1 mm / 1 mrad where it has no finite prior)."""
    rng = np.random.default_rng(seed)
    x = np.zeros(len(model.space()))
    x[:6] = rng.normal(0.0, [0.05, 0.05, 0.05, 0.2, 0.2, 0.2])
    sigma = np.asarray(effect.prior_sigma(), dtype=float)
    sigma = np.where(np.isfinite(sigma), sigma, 1e-3)
    x[block] = 3.0 * sigma * rng.choice([-1.0, 1.0], len(sigma))
    return x


def _block(model: ArmModel, effect) -> slice:
    names = model.space().names
    own = [i for i, nm in enumerate(names) if nm in set(effect.space_on(model.robot).names)]
    return slice(own[0], own[-1] + 1)


@pytest.fixture(scope="module")
def robots():
    return {"iiwa7": load_robot("iiwa7"), "ur10": load_robot("ur10")}


def test_the_registry_holds_every_effect_once_with_its_family():
    every = registered_effects()
    assert set(ARM) | set(WHEEL) | set(registered_effects("platform")) == set(every)
    # the arm's effects the diagnosis tries, the wheels' the bases name, the platform's
    assert {"geometry", "joint_offset", "compliance", "transmission", "backlash", "thermal", "ripple"} <= set(ARM)
    assert {"wheel_diameter", "wheelbase", "scale"} <= set(WHEEL)
    assert {"mount", "base_tilt"} <= set(registered_effects("platform"))
    for name, cls in every.items():
        assert effect_class(name) is cls and cls.name == name


@pytest.mark.parametrize("robot_name", ["iiwa7", "ur10"])
@pytest.mark.parametrize("name", sorted(ARM))
def test_arm_effect_meets_the_contract(robots, robot_name, name):
    robot = robots[robot_name]
    cls = ARM[name]
    # 240 poses: enough for a joint-angle table of 4 deg knots over most of a joint's range to be
    # determined everywhere (a knot without poses under it is left to the prior, at zero)
    poses = _poses(robot, 240, seed=1)
    effect = cls.example(robot)
    assert effect.applicable(poses, robot) is None, effect.applicable(poses, robot)
    effect = effect.prepare(robot, poses)
    assert effect.name == name and effect.label.startswith(name)
    space = effect.space_on(robot)
    sigma = effect.prior_sigma()
    assert np.shape(sigma) == (len(space),) and np.all(sigma > 0)
    # what the rest of the code reads instead of matching the name
    assert set(cls.inputs) <= {"temp_c", "direction"}
    assert cls.range_driver in (None, "joint", "gravity_torque", "temperature")
    assert (cls.beyond_range is None) == (cls.range_driver is None)
    assert not (cls.range_driver and not cls.driver)
    assert isinstance(cls.on_link, bool)
    for rname, joints in cls.scenario_joints.items():   # the joints a scenario hides it at
        assert joints and all(1 <= j <= robots[rname].n_joints for j in joints), (rname, joints)
    # a refinement (a compliance's mass part) is the same effect at the same joint, and refines
    refined = effect.refinement(np.ones(len(space)))
    if refined is not None:
        assert refined.name == name and refined.joint == effect.joint and refined.refines
        assert refined.label != effect.label and refined.refinement() is None
    assert not effect.refines

    model = ArmModel(robot, ("A",), (effect,))
    block = _block(model, effect)
    x = _truth(model, block, effect, seed=2)

    # the analytic Jacobian against central differences
    maps = model.maps(poses)
    _, J = model.evaluate(x, poses, maps)
    Jfd = np.empty_like(J)
    for i in range(len(x)):
        dx = np.zeros(len(x))
        dx[i] = H
        Jfd[:, :, i] = (model.evaluate(x + dx, poses, maps, jacobian=False)[0]
                        - model.evaluate(x - dx, poses, maps, jacobian=False)[0]) / (2 * H)
    scale = np.maximum(1.0, np.abs(Jfd).max(axis=(0, 1)))   # compliance columns: ~1e2 m N m/rad
    err = np.abs(J - Jfd).max(axis=(0, 1)) / scale
    assert err.max() < JAC_RTOL, f"{model.space().names[int(np.argmax(err))]}: {err.max():.2e}"

    # JSON round trip: the same effect, predicting the same points
    back = effect_from_json(json.loads(json.dumps(effect.to_json())))
    assert back.label == effect.label and back.space_on(robot).names == space.names
    p = model.evaluate(x, poses, jacobian=False)[0]
    p_back = ArmModel(robot, ("A",), (back,)).evaluate(x, poses, jacobian=False)[0]
    np.testing.assert_allclose(p_back, p, rtol=0, atol=1e-12)   # a float's JSON text is exact

    d = effect.describe(x[block], robot, poses)
    assert {"value", "unit", "text"} <= set(d) and d["text"]

    # simulate, then recover: calibrated from the nominal on noisy points, the model predicts new
    # poses (inside the fitted ranges) to the noise, and the effect was visible to begin with
    rng = np.random.default_rng(3)
    p_meas = p + rng.normal(0.0, NOISE_M, p.shape)
    x_fit, _, _ = calibrate_model(model, poses, p_meas)
    new = _poses(robot, 60, seed=4)
    lo, hi = poses.q.min(axis=0), poses.q.max(axis=0)
    new = PoseSet(q=np.clip(new.q, lo, hi), station=new.station,
                  temp_c=np.clip(new.temp_c, poses.temp_c.min(), poses.temp_c.max()), direction=new.direction)
    truth_new = model.evaluate(x, new, jacobian=False)[0]
    err_fit = np.linalg.norm(model.evaluate(x_fit, new, jacobian=False)[0] - truth_new, axis=1)
    x_off = x.copy()
    x_off[block] = 0.0
    shown = np.linalg.norm(model.evaluate(x_off, new, jacobian=False)[0] - truth_new, axis=1)
    _assert_recovered(err_fit, shown, len(x), poses.n)


@pytest.mark.parametrize("name", sorted(WHEEL))
def test_wheel_effect_meets_the_contract(name):
    """On the trace problem of a simulated omni base (every wheel effect applies to it): the
    Jacobian of the effect's columns against differences, then a hidden error of three prior
    sigmas: fitted on the identifiable parameters, the odometry of new runs follows the truth."""
    from manipcal.core.problem import fit, identify, jacobian_error
    from manipcal.effects import wheels as BE
    from manipcal.mobile import model as B
    from manipcal.mobile import trace as T

    spec = B.load_spec(ROBOTS / "optiodom_omni3.toml")
    effects = BE.effects_of(spec, [name])
    assert effects and all(e.name == name and e.label.startswith(name) for e in effects)
    # what the rest of the code reads instead of matching the name
    cls = WHEEL[name]
    assert cls.driver in ("", "heading", "wheel distance", "distance")
    assert set(cls.quantities) <= {"forward", "lateral", "heading"}
    assert bool(cls.quantities) == bool(cls.driver) and bool(cls.driver_unit) == bool(cls.driver)
    assert isinstance(cls.folded, bool) and isinstance(cls.tied_on_fixed, bool)
    full = B.param_space(spec)
    mask = np.array([p.effect == name for p in full])
    sigma = np.concatenate([e.prior_sigma() for e in effects])
    assert sigma.shape == (int(mask.sum()),) and np.all(sigma > 0)
    x_true = np.zeros(len(full))
    x_true[mask] = 3.0 * np.where(np.isfinite(sigma), sigma, 1e-3) * np.resize([1.0, -1.0], int(mask.sum()))
    prob = T.TraceProblem(spec, odometry_runs(spec, x_true, 4, seed=0)[0], mask)
    z0 = np.zeros(int(mask.sum()))
    # jacobian_error's step 1e-7 on residuals of metres: truncation ~1e-14, round-off ~2e-9
    # relative; 1e-6 leaves room for both
    assert jacobian_error(prob, z0 + 1e-4) < 1e-6
    free = np.zeros(len(z0), dtype=bool)
    free[identify(prob, z0).kept] = True   # what the runs determine (wheel positions: not all)
    z, _ = fit(prob, z0, free)
    err, shown = [], []
    for run, truth in zip(*odometry_runs(spec, x_true, 2, seed=1)):
        fitted = B.odometry(spec, prob.x_full(z), run.dphi, truth[0])
        nominal = B.odometry(spec, np.zeros(len(full)), run.dphi, truth[0])
        err.append(np.linalg.norm(fitted[:, :2] - truth[:, :2], axis=1))
        shown.append(np.linalg.norm(nominal[:, :2] - truth[:, :2], axis=1))
    err, shown = np.concatenate(err), np.concatenate(shown)
    # 4 runs of 300 samples at 0.2 mm pin the determined parameters: the new runs' paths follow
    # the truth to a tenth of what the hidden error moves them (and to under a millimetre)
    assert err.mean() < 0.1 * shown.mean() and err.mean() < 1e-3, (err.mean(), shown.mean())


def _measurement_kinds() -> dict[str, type]:
    out, todo = {}, list(Measurement.__subclasses__())
    while todo:
        cls = todo.pop()
        todo += cls.__subclasses__()
        if cls.kind:
            out[cls.kind] = cls
    return out


def test_every_measurement_model_is_known():
    assert set(_measurement_kinds()) == {"point", "markers", "plane", "socket"}


@pytest.mark.parametrize("kind", sorted(_measurement_kinds()))
def test_measurement_model_meets_the_contract(robots, kind):
    """The composed Jacobian of the model's rows (arm and nuisance parameters) against central
    differences, at a point away from zero; the rows' pose and observation groups match the
    residual (the hidden-effect recoveries per kind are tests/test_measure_recovery.py)."""
    from manipcal.effects import Compliance, ErrorFrames, JointOffset, error_frame_names

    robot = robots["iiwa7"]
    rng = np.random.default_rng(0)
    poses = _poses(robot, 12, seed=5)
    poses = PoseSet(q=poses.q, station=poses.station)
    effects = (JointOffset(2), ErrorFrames(tuple(error_frame_names(robot.n_joints))),
               Compliance(3, "all").prepare(robot, poses))
    arm = ArmModel(robot, ("0",), effects, orientation=True)
    model = _measurement_kinds()[kind].example(poses, rng)
    prob = Problem(arm, (model,))
    z = rng.normal(0.0, 1e-3, len(prob.space()))
    z[:6] = rng.normal(0.0, 0.5, 6)                      # a real registration rotation
    for sl in prob.slices():
        z[sl] = rng.normal(0.0, 0.1, sl.stop - sl.start)   # offsets of cm, planes tilted 0.1 rad
    r, J = prob.evaluate(z)
    Jfd = np.empty_like(J)
    for i in range(len(z)):
        dz = np.zeros(len(z))
        dz[i] = H
        Jfd[:, i] = (prob.evaluate(z + dz, False)[0] - prob.evaluate(z - dz, False)[0]) / (2 * H)
    # truncation and round-off as above, relative to the largest entry
    assert np.abs(J - Jfd).max() < 1e-6 * max(1.0, np.abs(Jfd).max())
    pose_of, obs_of = model.row_groups()
    assert pose_of.shape == obs_of.shape == r.shape


def test_the_simulator_hides_every_effect_that_says_how():
    """An effect's ``hidden`` names fields the simulated robot has, and the effects the simulator
    hides are those the hidden-effect scenarios draw joints for (tests/test_diagnose_hidden.py
    runs them through the diagnosis)."""
    from manipcal.arm.simulate import IIWA_HIDDEN_JOINTS, SimSpec

    fields = set(SimSpec.__dataclass_fields__)
    hidden = {n: c.hidden(3e-4, 0.5, 50.0, 0.4) for n, c in ARM.items()}
    hidden = {n: h for n, h in hidden.items() if h is not None}
    assert set(hidden) == set(IIWA_HIDDEN_JOINTS)
    for name, how in hidden.items():
        assert how["field"] in fields and set(how) - {"field", "size"} <= fields, (name, how)
        assert how["size"] > 0, (name, how)


@pytest.mark.parametrize("name", sorted(registered_effects("platform")))
def test_platform_effect_meets_the_contract(name):
    """On a simulated TIAGo session (8 stations in driving order, 12 poses each): the analytic
    Jacobian of the joint model with the block against central differences, the JSON round trip,
    ``describe``, the prior's shape and the traits read instead of the name, then a hidden block
    of three prior sigmas: calibrated from the nominal on 6 stations, the model predicts the 2
    stations the base drives to next to the noise."""
    from manipcal.core.problem import jacobian_error
    from manipcal.effects.platform import platform_from_json, robot_part
    from manipcal.mobile_arm.diagnosis import fit_mobile, initial_registration
    from manipcal.mobile_arm.model import load_mobile
    from manipcal.mobile_arm.problem import MobileArmModel, MobileProblem
    from manipcal.mobile_arm.simulate import MobileTruth, observations_of, simulate_session

    mm = load_mobile("tiago")
    sim = simulate_session(mm, MobileTruth(), stations=8, poses_per_station=12, seed=5)
    obs = observations_of(mm, sim)
    cls = registered_effects("platform")[name]
    effect = cls.example(mm, obs)
    assert effect.name == name and effect.label.startswith(name) and robot_part(effect) not in ("", "arm")
    sigma = effect.prior_sigma()
    assert np.shape(sigma) == (len(effect.space()),) and np.all(sigma > 0)
    model = MobileArmModel(mm, (effect,))
    block = model.effect_slices()[0]
    x = sim.x[:9].copy()
    x = np.concatenate([x, 3.0 * sigma * np.resize([1.0, -1.0], len(sigma))])
    # central differences at 1e-7 on metre-sized residuals: round-off ~1e-9 (jacobian_error); 1e-7: a factor 100
    assert jacobian_error(MobileProblem(model, obs), x) < 1e-7

    back = platform_from_json(json.loads(json.dumps(effect.to_json())))
    assert back == effect and back.space().names == effect.space().names
    p = model.evaluate(x, obs, jacobian=False)[0]
    np.testing.assert_allclose(MobileArmModel(mm, (back,)).evaluate(x, obs, jacobian=False)[0], p, rtol=0, atol=1e-12)
    d = effect.describe(x[block])
    assert {"value", "unit", "text"} <= set(d) and d["text"]

    rng = np.random.default_rng(3)
    p_meas = p + rng.normal(0.0, NOISE_M, p.shape)
    from dataclasses import replace
    measured = replace(obs, p_meas=p_meas)
    train, new = measured.subset(obs.station < 6), measured.subset(obs.station >= 6)
    x0 = initial_registration(model, np.zeros(len(x)), train)
    x_fit = fit_mobile(model, train, x0, max_nfev=100)
    truth_new = p[obs.station >= 6]
    err = np.linalg.norm(model.evaluate(x_fit, new, jacobian=False)[0] - truth_new, axis=1)
    x_off = x.copy()
    x_off[block] = 0.0
    shown = np.linalg.norm(model.evaluate(x_off, new, jacobian=False)[0] - truth_new, axis=1)
    # (measured here: 1.0-1.2e-5 m against the bound's 1.6-1.8e-5 m)
    _assert_recovered(err, shown, len(x), train.n)
