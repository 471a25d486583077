"""The joint parameter vector of a mobile manipulator: its analytic Jacobian and the problem contract."""
import numpy as np
import pytest

from manipcal.effects import Compliance, ErrorFrames, JointOffset, error_frame_names
from manipcal.mobile import model as B
from manipcal.mobile_arm import load_mobile
from manipcal.effects.platform import BaseTilt, Mount, odometry_blocks
from manipcal.mobile_arm.problem import MobileArmModel, MobileProblem, Observations
from manipcal.mobile_arm.simulate import MobileTruth, simulate_session
from manipcal.core.problem import Problem, jacobian_error


def _random_obs(mm, seed=1, T=400, N=30):
    rng = np.random.default_rng(seed)
    dphi = np.zeros((T, mm.n_wheels))
    dphi[1:] = rng.normal(0, 0.05, (T - 1, mm.n_wheels))
    sample = np.sort(rng.choice(np.arange(1, T), N, replace=False))
    q = rng.uniform(mm.robot.lower, mm.robot.upper, (N, mm.n_joints))
    return Observations(q, sample, dphi, mm.gravity_moment(q), np.arange(N) % 3, rng.normal(0, 1, (N, 3))), rng


@pytest.mark.parametrize("name", ["tiago", "iiwa7_omni", "sweeper"])
def test_jacobian_against_finite_differences(name):
    mm = load_mobile(name)
    obs, rng = _random_obs(mm)
    n = mm.n_joints
    fx = [Mount(), *odometry_blocks(mm.spec), BaseTilt(), JointOffset(2),
          ErrorFrames(tuple(error_frame_names(n))), Compliance(min(3, n)).prepare(mm.robot, obs.poses)]
    model = MobileArmModel(mm, tuple(fx))
    z = rng.normal(0, 1e-3, len(model.space()))
    z[model.effect_slices()[-1]] = 1e-5
    z[model.effect_slices()[len(fx) - 4]] = 1e-4      # the tilt, of its test size
    prob = MobileProblem(model, obs)
    assert isinstance(prob, Problem)
    # relative error of a central difference at step 1e-7 on metre-sized residuals: round-off
    # ~1e-9 (manipcal.core.problem.jacobian_error); 1e-7 leaves a factor 100
    assert jacobian_error(prob, z) < 1e-7


def test_cv_groups_are_stations():
    mm = load_mobile("tiago")
    obs, _ = _random_obs(mm)
    prob = MobileProblem(MobileArmModel(mm), obs)
    np.testing.assert_array_equal(prob.cv_groups(), np.repeat(obs.station, 3))
    assert [g.tolist() for g in prob.groups()] == [list(range(9))]


def test_truth_reproduces_the_actual_base_path():
    # the simulated wheels turn as the true (0.5 % larger) wheel demands: the truth's odometry is
    # the actual path, the nominal odometry drifts by about 0.25 % of the distance driven
    mm = load_mobile("tiago")
    sim = simulate_session(mm, MobileTruth(wheel_diameter={1: 0.005 * 0.197}), stations=4, poses_per_station=5)
    dphi = np.vstack([np.zeros((1, 2)), np.diff(sim.w, axis=0)])
    truth_pose, _ = sim.model.base_poses(sim.x, Observations(sim.q[:1], np.arange(len(sim.t)), dphi,
                                                             np.zeros((len(sim.t), 2)), np.zeros(len(sim.t), int),
                                                             np.zeros((len(sim.t), 3))))
    # 1e-9 m: the same midpoint integration of the same displacements
    np.testing.assert_allclose(truth_pose, sim.pose, atol=1e-9)
    nominal = B.odometry(mm.spec, np.zeros(len(B.param_space(mm.spec))), dphi, np.zeros(3))
    drift = np.linalg.norm(nominal[-1, :2] - sim.pose[-1, :2])
    assert drift > 5e-3
