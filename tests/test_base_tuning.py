"""The trace fit's hyper-parameters chosen on the calibration runs alone
(:mod:`manipcal.mobile.tuning`), on runs of the independent simulator of
tests/helpers.py (``simulate_base``, used by test_base_hidden)."""
from __future__ import annotations

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.mobile import trace as T
from manipcal.mobile import tuning as TU

from helpers import sim_diff_spec, simulate_base, twists_diff

PATH, END = TU.TraceSetup("path", 0.1), TU.TraceSetup("end", 0.1)
D_TRUE = np.array([0.4e-3, 0.0])      # m: the right wheel 0.5 % large


def _lagged(run, lag):
    """The ground truth ``lag`` samples behind the ticks (linear interpolation): what the
    OptiOdom diff squares show run by run (-2.7 to +1.7 samples, trace.sync_offsets). The runs
    end at rest, so the end points do not move."""
    t = np.arange(len(run.pose), dtype=float)
    pose = np.column_stack([np.interp(np.clip(t - lag, 0, t[-1]), t, run.pose[:, j]) for j in range(3)])
    return T.RunData(run.name, run.dphi, pose)


@pytest.mark.parametrize("seed", [11, 12])
def test_the_criterion_sees_what_time_offsets_do_to_the_path_fit(seed):
    """The selection scores the end-point error: with per-run time offsets the path residuals'
    fit transfers worse than an end-point fit, and the CV says so (end-point residuals are not
    among the default candidates, tuning.MODES, but the criterion must see the difference)."""
    spec = sim_diff_spec()
    rng = np.random.default_rng(seed)
    runs = [_lagged(r, a) for r in simulate_base(seed, spec, twists_diff, d_diameter=D_TRUE)
            for a in [rng.uniform(-3, 3)]]
    sel = TU.select_setup(runs, spec, setups=[PATH, END], n_folds=3)
    assert sel.setup == END, sel.scores
    cv = {s["mode"]: s["cv_end_mm"] for s in sel.scores}
    # the lags bias the path residuals while the robot moves (3 samples at 0.3 m/s: 45 mm):
    # measured CV 19.66 / 19.42 mm (path) against 12.74 / 11.72 mm (end), ratio 1.54 / 1.66
    assert cv["path"] > 1.5 * cv["end"], cv
    assert sel.chosen_on == "sim" and sel.n_folds == 3


def test_without_time_offsets_neither_residual_is_much_better():
    spec = sim_diff_spec()
    sel = TU.select_setup(simulate_base(13, spec, twists_diff, d_diameter=D_TRUE), spec,
                          setups=[PATH, END], n_folds=3)
    cv = [s["cv_end_mm"] for s in sel.scores]
    # measured 5.17 / 5.23 mm (seeds 11, 12: 4.48 / 4.74, 3.62 / 3.77): within 15 %
    assert max(cv) < 1.15 * min(cv), sel.scores


def test_end_point_fit_holds_the_mean_diameter():
    """Closed runs do not see a common scale: the end-point fit keeps the mean diameter and
    finds the mismatch (half the 0.4 mm on each wheel)."""
    spec = sim_diff_spec()
    runs = simulate_base(11, spec, twists_diff, d_diameter=D_TRUE)
    fit = T.calibrate_trace(runs, spec, END.mask(spec), **END.fit_kwargs())
    dD = fit.x_full[:2]
    assert dD.sum() == pytest.approx(0.0, abs=1e-15)
    assert fit.space.names == ["wheel_diameter1", "wheelbase"]
    # measured +0.198 mm. An end-point fit has 3 residuals a run against the path fit's ~100,
    # so its slip scatter is some 5x the path fit's 4 um (hidden-diameter Monte Carlo): 50 um
    # is over 2 sigma of that guess and a quarter of the effect
    assert dD[0] == pytest.approx(D_TRUE[0] / 2, abs=50e-6)
    # the held direction is the one a closed run cannot see: the wheelbase follows the mean
    # diameter (turn rate ~ D / b), -0.2 m x 0.2 mm / 84 mm = -0.48 mm for the true mean
    # being 0.2 mm larger than the held one; measured -0.41 mm, 0.15 mm is the wheelbase's
    # own scatter in the hidden-wheelbase Monte Carlo (35 um) times four
    assert fit.x_full[2] == pytest.approx(-0.2 * D_TRUE[0] / 2 / 0.084, abs=0.15e-3)


def test_candidates_and_bad_input():
    diff = TU.candidate_setups(sim_diff_spec())
    assert len(diff) == len(TU.MODES) * len(TU.HEADING_WEIGHTS) * len(TU.END_WEIGHTS) * 4
    assert {s.end_weight for s in diff} == set(TU.END_WEIGHTS)
    assert {ex for s in diff for ex in s.extra} == {"crab", "reference_offset"}
    spec = sim_diff_spec()
    m = TU.TraceSetup("path", 0.1, ("crab", "reference_offset")).mask(spec)
    space = B.param_space(spec)
    assert m[space.index("ref_x")] and m[space.index("wheel1_yaw")]
    with pytest.raises(CalibrationError, match="at least 2 runs"):
        TU.select_setup(simulate_base(1, spec, twists_diff, n_runs=1), spec, setups=[PATH])


def test_reported_folds_are_the_folds_used():
    """group_folds clips k to at least 2: asked for 1 fold, the selection runs 2 and must say 2
    (it reported min(n_folds, n_runs) = 1)."""
    spec = sim_diff_spec()
    sel = TU.select_setup(simulate_base(14, spec, twists_diff, n_runs=3), spec, setups=[PATH], n_folds=1)
    assert sel.n_folds == 2 == len(TU._folds(3, 1))


def test_end_weight_scales_the_end_residual_and_its_jacobian():
    """``end_weight`` multiplies each run's last path residual (rows and Jacobian); the Jacobian
    stays the derivative of the residual (central differences)."""
    spec = sim_diff_spec()
    runs = simulate_base(15, spec, twists_diff, n_runs=2)
    rng = np.random.default_rng(0)
    x = 1e-4 * rng.standard_normal(len(B.param_space(spec)))
    r1, J1 = T.residuals(spec, x, runs, with_jac=True)
    r5, J5 = T.residuals(spec, x, runs, with_jac=True, end_weight=5.0)
    ends = np.zeros(r1.size, dtype=bool)
    stop = 0
    for run in runs:              # samples every WINDOW and the last; 3 rows (x, y, heading) each
        n = len(run.pose)
        stop += 3 * (len(range(T.WINDOW, n, T.WINDOW)) + ((n - 1) % T.WINDOW != 0))
        ends[stop - 3:stop] = True
    np.testing.assert_allclose(r5[ends], 5.0 * r1[ends], rtol=1e-12)
    np.testing.assert_array_equal(r5[~ends], r1[~ends])
    np.testing.assert_allclose(J5[ends], 5.0 * J1[ends], rtol=1e-12)
    h = 1e-7                   # m or rad; the odometry is smooth in the parameters at 1e-4
    for j in range(J5.shape[1]):
        e = np.zeros_like(x)
        e[j] = h
        fd = (T.residuals(spec, x + e, runs, end_weight=5.0)
              - T.residuals(spec, x - e, runs, end_weight=5.0)) / (2 * h)
        # central differences: truncation ~h^2 times the third derivative (measured 3.3e-5 at h =
        # 1e-6, 3.3e-3 at 1e-5), round-off of the integrated trace ~1.3e-13 / h (1.3e-6 at h = 1e-7,
        # 1.3e-5 at 1e-8, in every column: a small column, the wheels' yaw, met it at 1.36e-6 against
        # a bound of 1e-6); at h = 1e-7 both are below 1.4e-6, so 1e-5 absolute (7x), or 1e-6 of a
        # large column
        np.testing.assert_allclose(J5[:, j], fd, atol=max(1e-5, 1e-6 * np.abs(fd).max()))


@pytest.mark.parametrize("seed", [11, 12])
def test_the_criterion_prefers_the_weighted_end_point_when_the_path_is_biased(seed):
    """The same lagged runs as above: weighting the end point within the path residuals
    (tuning.END_WEIGHTS) wins the CV over the path alone, as the end-point fit does."""
    spec = sim_diff_spec()
    rng = np.random.default_rng(seed)
    runs = [_lagged(r, a) for r in simulate_base(seed, spec, twists_diff, d_diameter=D_TRUE)
            for a in [rng.uniform(-3, 3)]]
    heavy = TU.TraceSetup("path", 0.1, end_weight=30.0)
    sel = TU.select_setup(runs, spec, setups=[PATH, heavy], n_folds=3)
    cv = {s["end_weight"]: s["cv_end_mm"] for s in sel.scores}
    assert sel.setup == heavy, sel.scores
    # measured 12.75 / 11.71 mm (end weight 30) against 19.66 / 19.42 mm (path alone), ratio
    # 0.65 / 0.60, and the end-point fit 12.74 / 11.72 mm: 0.8 keeps a margin on the ratio
    assert cv[30.0] < 0.8 * cv[1.0], cv


def test_diagnosis_residual_is_chosen_by_the_diagnosis_score():
    spec = sim_diff_spec()
    runs = simulate_base(16, spec, twists_diff, d_diameter=D_TRUE)
    d = TU.diagnosis_residual(runs, spec, n_folds=3)
    assert d["mode"] == "path" and d["end_weight"] == 1.0 and d["window"] == TU.WINDOW
    assert d["chosen_on"] == "sim" and set(d["scores"]) == {f"{h:g}" for h in TU.HEADING_WEIGHTS}
    assert d["scores"][f"{d['heading_weight']:g}"] == min(d["scores"].values())
    with pytest.raises(CalibrationError, match="at least 2 runs"):
        TU.diagnosis_residual(runs[:1], spec)


def test_end_weight_outside_the_path_residual_is_refused():
    """end_weight weights the end point among the path samples; a NaN made every residual of the
    fit NaN, and with the segment or end residuals it was silently ignored."""
    spec = sim_diff_spec()
    runs = simulate_base(15, spec, twists_diff, n_runs=2)
    x = np.zeros(len(B.param_space(spec)))
    for bad in (np.nan, np.inf, 0.0, -2.0):
        with pytest.raises(CalibrationError, match="end_weight .* expected a finite number > 0"):
            T.residuals(spec, x, runs, end_weight=bad)
    for mode in ("segment", "end"):
        with pytest.raises(CalibrationError, match=f"end_weight 3 .* '{mode}' residuals"):
            T.TraceProblem(spec, runs, mode=mode, end_weight=3.0)
        T.residuals(spec, x, runs, mode=mode, end_weight=1.0)       # the default stays accepted
