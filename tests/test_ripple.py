"""The ripple table learns a cyclic joint error that is not a few harmonics of the angle."""
import numpy as np

from manipcal.arm.calibration import Calibration, load_calibration
from manipcal.effects import PoseSet, Ripple
from manipcal.arm.fitting import calibrate_model
from manipcal.pipeline.run import build_effects, split_blocks
from manipcal.arm.simulate import SimSpec, simulate


def test_ripple_recovers_a_cyclic_error_to_the_noise_floor(iiwa, tmp_path):
    # harmonics 4, 6, 8 of q2 (periods 90, 60, 45 deg) with random phases, 0.3 mrad each:
    # ~0.4 mm at joint 2's lever arm. The 4-degree table approximates sin(8 q) to
    # ~(8 x 0.07 rad)^2 / 8 = 4 %: ~7 um at 0.6 m, inside the 25 %. Over the ~210 deg the joint
    # moves these sines keep a linear trend, which the default table (made for real ripple)
    # removes: the test keeps it (detrend=0; the constant is joint 2's offset).
    cols, truth = simulate(iiwa, SimSpec(n_poses=600, seed=8, transmission={2: 3e-4}, harmonics=(4, 6, 8)))
    poses = PoseSet(q=cols["q"], station=np.zeros(600, dtype=int))
    train, test = split_blocks(600, 0.25, 0)
    nominal, x0, effects = build_effects(iiwa, poses.subset(train), cols["p"][train], ("0",), ["geometry"])
    model = nominal.with_effects(effects + [Ripple(2, detrend=0).prepare(iiwa, poses.subset(train))])
    x, _, _ = calibrate_model(model, poses.subset(train), cols["p"][train],
                              np.concatenate([x0, np.zeros(len(model.space()) - len(x0))]))
    p, _ = model.evaluate(x, poses.subset(test), jacobian=False)
    err = np.linalg.norm(p - cols["p"][test], axis=1).mean()
    floor = np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean()
    assert err < 1.25 * floor, (err, floor)  # the 25 % of the noise floor
    # saved and reloaded, the table predicts the same (repr round trip of the knots)
    cal = Calibration(model, x)
    cal.save(tmp_path / "c.json")
    np.testing.assert_allclose(load_calibration(tmp_path / "c.json").predict(cols["q"][test]),
                               cal.predict(cols["q"][test]), atol=1e-12)


def test_ripple_corrects_nothing_outside_its_range(iiwa):
    q = np.zeros((50, 7))
    q[:, 1] = np.linspace(-0.5, 0.5, 50)
    table = Ripple(2).prepare(iiwa, PoseSet(q=q, station=np.zeros(50, dtype=int)))
    outside = np.zeros((3, 7))
    outside[:, 1] = [-1.0, 0.9, 1.5]  # beyond the last knot by more than one knot spacing
    A = table.joint_map(iiwa, PoseSet(q=outside, station=np.zeros(3, dtype=int)))
    assert np.all(A == 0.0)
