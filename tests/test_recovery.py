"""Geometric identification recovers a perturbed robot (issue: recovery test, noise floor).

The true robot differs from the URDF by a random rigid error on every joint placement and the tip
(0.2 mm, 0.2 mrad per component), stands at a random place in front of the tracker, and carries the
reflector at a random offset. Its error-frame parameters in manipcal's chart are e_i = log6(E_i).
Only identifiable combinations can come back: kept + fold @ eliminated.
"""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.arm.model import ArmModel
from manipcal.effects import ErrorFrames, PoseSet, error_frame_names
from manipcal.arm.fitting import calibrate_model
from manipcal.arm.simulate import SimSpec, simulate


def true_vector(model, truth):
    x = []
    for s in model.stations:
        M = truth.base_in_tracker[s]
        x += list(M.translation) + list(pin.log3(M.rotation))
    x += list(truth.tool_in_tip)
    x += [v for E in truth.placements_error for v in pin.log6(E).vector]
    return np.array(x)


@pytest.mark.parametrize("seed", [0, 1])
def test_identifiable_combinations_come_back(iiwa, seed):
    cols, truth = simulate(iiwa, SimSpec(n_poses=300, seed=seed))
    poses = PoseSet(q=cols["q"], station=np.zeros(300, dtype=int))
    model = ArmModel(iiwa, ("0",), (ErrorFrames(tuple(error_frame_names(7, "full"))),))
    x, fit, ident = calibrate_model(model, poses, cols["p"])
    xt = true_vector(model, truth)
    expected = xt[ident.kept] + ident.fold @ xt[ident.eliminated]
    std = np.zeros(len(x))
    std[np.sort(ident.kept)] = fit.std  # the fit orders the free parameters by index
    z = (x[ident.kept] - expected) / std[ident.kept]
    # Gauss-Newton uncertainty from 0.01 mm tracker noise + 2 urad joint jitter: a genuine
    # estimate lies within 5 sigma (p ~ 6e-7 per parameter). The fold is first order: its error is
    # ~|e|^2 ~ (3e-4)^2 = 1e-7, below sigma (~1e-6 here) - checked by the z-scores themselves.
    assert np.max(np.abs(z)) < 5.0, dict(zip(np.array(model.space().names)[ident.kept], np.round(z, 1)))


def test_converges_whatever_the_tracker_placement(iiwa):
    """Kabsch start: a tracker turned upside down and 5 m away changes nothing."""
    errs = []
    for seed in (5, 6, 7):
        cols, truth = simulate(iiwa, SimSpec(n_poses=150, seed=seed))
        R = pin.exp3(np.array([np.pi * 0.9, 0.3, -0.2]))
        p = cols["p"] @ R.T + np.array([5.0, -2.0, 1.0])  # move the whole tracker frame
        poses = PoseSet(q=cols["q"], station=np.zeros(150, dtype=int))
        model = ArmModel(iiwa, ("0",), (ErrorFrames(tuple(error_frame_names(7, "full"))),))
        x, fit, _ = calibrate_model(model, poses, p)
        errs.append(np.sqrt(fit.rss / fit.residual.size))
    # rms per axis of the residual ~ tracker noise 1e-5 m (+ jitter); 2e-5 m leaves room
    assert max(errs) < 2e-5


def test_issue2_noise_floor_800_poses_q3_zero(iiwa):
    """800 poses, 100 for training, 600 held out, q3 = 0 (the seed's experiment): the held-out
    mean error of the geometric calibration is within 15 % of the noise floor (the error of the
    true robot model on the same held-out measurements)."""
    cols, truth = simulate(iiwa, SimSpec(n_poses=800, seed=11, q_fixed={3: 0.0}))
    poses = PoseSet(q=cols["q"], station=np.zeros(800, dtype=int))
    train, test = np.arange(100), np.arange(200, 800)
    model = ArmModel(iiwa, ("0",), (ErrorFrames(tuple(error_frame_names(7, "full"))),))
    x, _, ident = calibrate_model(model, poses.subset(train), cols["p"][train])
    p, _ = model.evaluate(x, poses.subset(test), jacobian=False)
    err = np.linalg.norm(p - cols["p"][test], axis=1).mean()
    floor = np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean()
    assert err < 1.15 * floor, (err, floor)


def test_orientation_measurements_recover_the_probe_rotation(iiwa):
    """With rx, ry, rz the probe's rotation in the tip frame is identified (6 tool parameters) and
    held-out orientations are predicted to the probe's noise."""
    from manipcal.arm.fitting import rotation_residual

    cols, truth = simulate(iiwa, SimSpec(n_poses=300, seed=3))
    poses = PoseSet(q=cols["q"], station=np.zeros(300, dtype=int))
    tr, te = np.arange(200), np.arange(200, 300)
    model = ArmModel(iiwa, ("0",), (ErrorFrames(tuple(error_frame_names(7, "full"))),), orientation=True)
    x, fit, ident = calibrate_model(model, poses.subset(tr), cols["p"][tr], rot_meas=cols["rot"][tr])
    assert all(i in ident.kept for i in range(model.tool_slice.start, model.head_size))  # tool: 6
    R, _ = model.evaluate_orientation(x, poses.subset(te))
    ang = np.linalg.norm(rotation_residual(cols["rot"][te], R), axis=1)
    # noise 5e-5 rad per axis: the angle of a 3-D normal error has mean 1.6 sigma = 8e-5 rad
    assert ang.mean() < 1.5 * 8e-5
    p, _ = model.evaluate(x, poses.subset(te), jacobian=False)
    err = np.linalg.norm(p - cols["p"][te], axis=1).mean()
    floor = np.linalg.norm(truth.p_true[te] - cols["p"][te], axis=1).mean()
    assert err < 1.15 * floor
