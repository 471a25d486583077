"""Clock lag of the ground truth against the ticks (manipcal.mobile.clocks), on the
independent procedure simulator (mobile/simulate_base.py) with a known lag."""
import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.mobile import clocks as C
from manipcal.mobile import trace as T
from manipcal.mobile import tuning as TU
from manipcal.mobile.simulate import NoiseModel, simulate_run, true_spec
from manipcal.mobile.papers.sweeper import plan_square

DT = 0.05                                   # s: simulate_run's cycle, the OptiOdom 20 Hz
LAGS_S = (0.0, 0.5, -0.08, 0.06, 0.1, -0.03)  # one run 10 samples late, as the position-based
#                                              estimate read December's 231220200029 run 2


def _spec():
    return B.BaseSpec("sim_diff", "diff", (B.Wheel("right", 0.0, -0.1, 0.0, 0.084, "fixed"),
                                           B.Wheel("left", 0.0, 0.1, 0.0, 0.084, "fixed")),
                      ticks_per_rad=43.7 * 64 / (2 * np.pi))


def _runs(spec, truth, seed, lags_s=LAGS_S):
    rng = np.random.default_rng(seed)
    progs = [plan_square(spec, 1.0, d) for d in (1, -1) * 3]
    sims = [simulate_run(p, truth, rng, lag_s=a, name=f"sim/run-{i}")
            for i, (p, a) in enumerate(zip(progs, lags_s))]
    return [T.RunData(s.name, s.dphi, s.pose) for s in sims]


@pytest.mark.parametrize("seed", [0, 1])
def test_clock_lags_recover_a_known_lag_without_a_geometry(seed):
    """The heading is linear in the cumulative wheel angles whatever the geometry, so the lag
    comes back with the default 0.5 % slip and hidden wheel errors, and no spec is given."""
    spec = _spec()
    truth = true_spec(spec, [0.3e-3, -0.1e-3], 0.8e-3)
    runs = _runs(spec, truth, seed)
    est = C.clock_lags(runs)
    # convention of trace.sync_offsets: a > 0 when the ground truth leads, so a lag of the
    # ground truth is -lag_s / dt. Measured within 0.021 sample (seeds 0-3) (slip perturbs the heading
    # rate by 0.5 % a cycle, the mocap 0.5 mrad); 0.05 sample is 2.5 ms
    np.testing.assert_allclose(est, -np.array(LAGS_S) / DT, atol=0.05)


def test_position_based_offset_mixes_the_geometry_into_the_lag():
    """Why the lag is read from the heading: the position-based sync_offsets at the nominal
    geometry of a robot with hidden wheel errors reports a lag where there is none."""
    spec = _spec()
    truth = true_spec(spec, [0.3e-3, -0.1e-3], 0.8e-3)
    runs = _runs(spec, truth, 0, lags_s=(0.0,) * 6)
    pos = T.sync_offsets(spec, np.zeros(len(B.param_space(spec))), runs)
    head = C.clock_lags(runs)
    # measured (seeds 0-3) |head| <= 0.021 sample; the position-based offsets at the nominal
    # geometry are 3.9-6.4 samples, alternating with the direction of the square (the wheel
    # errors bend the path, and a time shift is the nearest thing to a bend it can offer)
    assert np.max(np.abs(head)) < 0.1, head
    assert np.max(np.abs(pos)) > 5 * np.max(np.abs(head)) and np.max(np.abs(pos)) > 0.5, pos


@pytest.mark.parametrize("seed", [0, 1])
def test_alignment_removes_the_lag_bias_of_the_path_fit(seed):
    """The decision: a 0.5 s lag in one run of six biases the path fit's geometry by about
    0.25 mm; aligned, the fit recovers the hidden errors to the slip level."""
    spec = _spec()
    truth = true_spec(spec, [0.3e-3, -0.1e-3], 0.8e-3)
    runs = _runs(spec, truth, seed)
    aligned, lags = C.align_clocks(runs)
    assert [r is a for r, a in zip(runs, aligned)] == [True, False, False, False, False, True]
    setup = TU.TraceSetup("path", 0.1)

    def geometry_error(rr):
        d = T.calibrate_trace(rr, spec, setup.mask(spec), **setup.fit_kwargs()).calibrated
        return np.abs(np.r_[d.diameters - truth.diameters, d.wheelbase - truth.wheelbase])

    raw, fixed = geometry_error(runs), geometry_error(aligned)
    # measured (seeds 0-3): 190-290 um unaligned on every parameter, 0-46 um aligned (the
    # wheelbase's slip scatter is the larger); 150 / 80 um keep a margin on either side
    assert np.all(raw > 150e-6), raw
    assert np.all(fixed < 80e-6), fixed


def test_alignment_leaves_the_unresolved_alone():
    spec = _spec()
    run = _runs(spec, spec, 3)[0]
    straight = T.RunData("straight", np.ones((50, 2)), np.column_stack(
        [np.arange(50) * 1e-3, np.zeros(50), np.zeros(50)]))
    lags = C.clock_lags([straight, run])
    assert np.isnan(lags[0])                    # no turn: nothing to time
    out, used = C.align_clocks([straight, run], [np.nan, 0.9])
    assert out[0] is straight and out[1] is run  # NaN and |lag| <= MIN_LAG: unchanged
    moved = C.align_clocks([run], [4.0])[0][0]
    # the ground truth moved 4 samples later onto the tick clock: tick sample j >= 4 gets the
    # ground truth of j - 4, the first 4 tick samples (no ground truth on their clock) are cut
    np.testing.assert_allclose(moved.pose, run.pose[:-4])
    np.testing.assert_array_equal(moved.dphi, run.dphi[4:])
    early = C.align_clocks([run], [-2.5])[0][0]       # ground truth late: the end is cut
    np.testing.assert_array_equal(early.dphi, run.dphi[:-3])
    np.testing.assert_allclose(early.pose, 0.5 * (run.pose[2:-1] + run.pose[3:]))
    with pytest.raises(CalibrationError, match="2 lags for 1 runs"):
        C.align_clocks([run], [1.0, 2.0])
    with pytest.raises(CalibrationError, match="too few"):
        C.clock_lags([T.RunData("tiny", np.zeros((2, 2)), np.zeros((2, 3)))])


def test_bad_runs_are_refused_naming_the_run_and_the_row():
    """A NaN in the ground truth gave a lag of -11.6 samples (a lstsq over NaN rows, then the
    alignment resampled the run by it); ticks and ground truth of different lengths gave numpy's
    'fp and xp are not of the same length' (clock_lags) or a run with 150 tick rows and 200 poses
    (align_clocks)."""
    spec = _spec()
    run = _runs(spec, spec, 3)[0]
    pose = run.pose.copy()
    pose[50, 2] = np.nan
    nan = T.RunData("s/run-01", run.dphi, pose)
    with pytest.raises(CalibrationError, match=r"s/run-01: ground truth row 50 column theta"):
        C.clock_lags([nan])
    with pytest.raises(CalibrationError, match=r"s/run-01: ground truth row 50"):
        C.align_clocks([nan], [3.0])
    short = T.RunData("s/run-02", run.dphi[:-5], run.pose)
    for call in (lambda: C.clock_lags([short]), lambda: C.align_clocks([short], [3.0])):
        with pytest.raises(CalibrationError, match=rf"s/run-02: {len(run.pose) - 5} tick rows and "
                                                   rf"{len(run.pose)} ground-truth rows"):
            call()


@pytest.mark.parametrize("lag_s", [-0.075, 0.075])
def test_alignment_of_a_run_that_moves_from_its_first_sample(lag_s):
    """Five of the six runs of the December squares 231220200029 and every omni3 run tick from
    their first sample: there a ground truth 1.5 samples ahead of the ticks has no value for the
    first 1.5 samples on the tick clock. Holding its first pose there (as the alignment did) put
    the start pose 4.8 mm off, the start pose of the whole odometry; the aligned run is cut to the
    samples both clocks cover instead."""
    spec = _spec()
    sim = simulate_run(plan_square(spec, 1.0, 1), spec, np.random.default_rng(0),
                       noise=NoiseModel(mocap_m=0.0, mocap_rad=0.0), lag_s=lag_s, still_s=0.0,
                       ramp_s=0.05, name="sim/moving")
    run = T.RunData(sim.name, sim.dphi, sim.pose)
    assert np.any(run.dphi[1] != 0)                 # moving from the first sample
    a = -lag_s / DT
    (aligned,), _ = C.align_clocks([run], [a])
    n = len(run.pose)
    cut = int(np.ceil(abs(a)))                       # samples the other clock does not cover
    assert len(aligned.pose) == len(aligned.dphi) == n - cut
    keep = np.arange(cut, n) if a > 0 else np.arange(0, n - cut)
    np.testing.assert_array_equal(aligned.dphi, run.dphi[keep])
    e = aligned.pose - sim.pose_true[keep]
    # no mocap noise: what is left is the linear interpolation over one sample, |s''| dt^2 / 8
    # on the 0.05 s speed ramp to 0.096 m/s (1.9 m/s^2: 0.6 mm; measured 0.66 mm at a corner)
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 1e-3, np.max(np.hypot(e[:, 0], e[:, 1]))
    # the start pose, which every later odometry pose inherits: measured 0.003 / 0.28 mm (the
    # ramp's start inside the interpolated sample); holding the first pose put it 4.7 mm off
    start = T.start_pose(aligned) - sim.pose_true[keep[0]]
    assert np.hypot(start[0], start[1]) < 0.5e-3, start


def test_a_lag_at_the_edge_of_the_search_is_not_resolved():
    """A run 1 s late (20 samples) searched within +-12 samples: the best lag sits at the bound,
    where the true minimum may lie beyond; it was returned as a resolved lag of 12 samples (and
    the run shifted by it). Now NaN, so the run is left as recorded."""
    spec = _spec()
    truth = true_spec(spec, [0.3e-3, -0.1e-3], 0.8e-3)
    runs = _runs(spec, truth, 0, lags_s=(0.0, 1.0))
    est = C.clock_lags(runs)
    assert abs(est[0]) < 0.05            # the on-time run: within the 0.05 sample of the test above
    assert np.isnan(est[1])
    assert np.isfinite(C.clock_lags(runs[1:], max_lag=30.0)[0])   # a wider search resolves it
