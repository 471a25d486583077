"""Time offset between ground truth and ticks (trace.sync_offsets) on a simulated base."""
import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.mobile import trace as T
from manipcal.mobile.simulate import NoiseModel, simulate_runs
from manipcal.mobile.papers.sweeper import plan_square


def _spec():
    return B.BaseSpec("sim_diff", "diff", (B.Wheel("right", 0.0, -0.1, 0.0, 0.084, "fixed"),
                                           B.Wheel("left", 0.0, 0.1, 0.0, 0.084, "fixed")),
                      ticks_per_rad=43.7 * 64 / (2 * np.pi))


def _shifted(run, lag):
    """Ground truth read ``lag`` samples later (linear interpolation): it leads the ticks."""
    t = np.arange(len(run.pose), dtype=float)
    tq = np.clip(t + lag, 0, len(t) - 1)
    pose = np.stack([np.interp(tq, t, run.pose[:, j]) for j in range(3)], axis=1)
    return T.RunData(run.name, run.dphi, pose)


def test_sync_offsets_recover_a_known_lag():
    spec = _spec()
    # mocap noise on, wheel slip off: a slip random walk of 0.5 % per cycle aliases into the
    # offset by up to 0.5 sample (measured), which would hide what is tested here
    sims = simulate_runs([plan_square(spec, 0.75, d) for d in (1, -1, 1)], spec, seed=4,
                         noise=NoiseModel(slip=0.0))
    runs = [T.RunData(f"sim/run-{i}", s.dphi, s.pose) for i, s in enumerate(sims)]
    x = np.zeros(len(B.param_space(spec)))
    lags = np.array([2.4, -1.7, 0.0])
    est = T.sync_offsets(spec, x, [_shifted(r, a) for r, a in zip(runs, lags)])
    base = T.sync_offsets(spec, x, runs)
    # the simulated streams are aligned up to the mocap noise and sub-cycle tick timing:
    # measured |base| <= 0.063 sample, so 0.15; the shift must come back on top of it to
    # 0.05 sample (measured 0.03: interpolating the track by a fraction of a sample is near exact)
    assert np.all(np.abs(base) < 0.15), base
    np.testing.assert_allclose(est - base, lags, atol=0.05)


def test_sync_offsets_too_short_run():
    spec = _spec()
    run = T.RunData("short", np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(CalibrationError, match=r"short: 5 samples, too few"):
        T.sync_offsets(spec, np.zeros(len(B.param_space(spec))), [run])
