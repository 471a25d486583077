"""The Sweeper's experiments (M. Habibnejad Korayem and A. Nakhaei, "Design and performance tests of
a mobile mechanical manipulator", Sec. 6) on a simulated Sweeper with hidden errors.

The TRUE robot (the script's ``HIDDEN``): right wheel 0.4 % larger in diameter (0.6 mm), wheel
separation 0.5 % short (0.88 mm). Noise: the script's ``NOISE`` (placement on the start mark
6 mm, tape 3 mm, slip 0.2 % per cycle), which gives a trial scatter of ~7 mm, the seed's 6.7 mm
(pooled within-alpha deviation of Table 2, x).
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import simulate as SB
from manipcal.mobile.papers import sweeper as S
from manipcal.mobile.model import BaseSpec, Wheel, load_spec, odometry, param_space
from manipcal.mobile.diagnose import diagnose
from manipcal.mobile.papers.sweeper_stats import (analyse_trials, circle_pulses, geometry_from_toml,
                                           read_trials)

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "mobile" / "robots" / "sweeper.toml"


def _script():
    spec = importlib.util.spec_from_file_location("sweeper_sim", REPO / "scripts" / "sweeper_sim.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


W = _script()
NOMINAL, TRUTH = W.robots()


def _sim(programs, seed, noise=W.NOISE):
    return SB.simulate_runs(programs, TRUTH, seed, noise=noise)


# ---- pulse mapping ---------------------------------------------------------------------------

def test_seed_mapping_reproduces_the_straight_count_and_eq14_the_stats_module():
    assert S.plan_straight(NOMINAL).moves[0].pulses == (8535, 8535)
    eq14 = S.pulse_spec(load_spec(SPEC), "eq14")
    # eq. (14) with full steps: 0.589 mm per pulse, 2207 pulses for 1300 mm
    assert S.plan_straight(eq14).moves[0].pulses == (2207, 2207)
    geo = geometry_from_toml(SPEC)
    for a in S.PAPER_CIRCLE_ALPHAS:                    # eq. (15) of sweeper_stats, rounded
        right, left = S.plan_circle(eq14, a).moves[0].pulses
        assert left == round(float(circle_pulses(a, geo)))
        assert right == round(a * float(circle_pulses(a, geo)))


def test_seed_turn_count_is_not_a_spot_turn_with_l_88mm():
    L = S.pulse_length(NOMINAL)
    assert S.plan_turn(NOMINAL).moves[0].pulses == (3630, -3630)
    # 7600 pulses per wheel roll 1158 mm: a spot turn needs l = 184 mm, twice the seed's 88
    l_implied = S.PAPER_TURN_PULSES * L / (2 * np.pi)
    assert l_implied == pytest.approx(0.1842, abs=5e-4)   # rounding of the printed 184.2 mm
    # and the seed's correction: 7.2 deg of 360 is 2 %, 100 pulses of 7600 is 1.3 %
    assert S.PAPER_TURN_EXTRA_RAD / (2 * np.pi) == pytest.approx(0.02)
    assert S.PAPER_TURN_EXTRA_PULSES / S.PAPER_TURN_PULSES == pytest.approx(0.01316, abs=1e-5)


# ---- simulator against independent closed forms ---------------------------------------------

def test_simulator_noise_free_agrees_with_closed_form_and_with_base_odometry():
    rng = np.random.default_rng(0)
    L = S.pulse_length(NOMINAL)
    for a in (2, 7):
        run = SB.simulate_run(S.plan_circle(NOMINAL, a), TRUTH, rng, noise=SB.NO_NOISE)
        exact = S.circle_end_error(a, NOMINAL, TRUTH)[0]
        # the two steppers' pulses interleave (each wheel moves in whole steps), so the path
        # is not exactly one arc: the end differs by about one pulse of travel (0.15 mm)
        np.testing.assert_allclose(run.tape_end[:2] - run.program.target[:2], exact[:2], atol=2 * L)
        assert run.tape_end[2] - 2 * np.pi == pytest.approx(exact[2], abs=1e-9)  # whole pulses
    run = SB.simulate_run(S.plan_square(NOMINAL, 1.3, -1), TRUTH, rng, noise=SB.NO_NOISE)
    x = np.zeros(len(param_space(NOMINAL)))
    x[:2] = TRUTH.diameters - NOMINAL.diameters
    x[2] = TRUTH.wheelbase - NOMINAL.wheelbase
    odo = odometry(NOMINAL, x, run.dphi, run.pose_true[0])
    # 20 Hz midpoint odometry of the true geometry against the 1 kHz SE(2) walk: straight legs
    # and spot turns are exact for both, only the ramps differ, by far less than a micrometre
    np.testing.assert_allclose(odo, run.pose_true, atol=1e-6)


def test_first_order_signature_matches_the_exact_circle():
    a = np.arange(2, 8)
    exact = S.circle_end_error(a, NOMINAL, TRUTH)
    fo = S.circle_signature_first_order(a, S.half_track(NOMINAL), W.HIDDEN["right_diameter"], 0.0,
                                        W.HIDDEN["wheelbase"])
    # relative errors of 0.4-0.5 % and an over-turn of <= 0.09 rad: second-order terms are
    # a few per cent of x (plus the pulse rounding of the plan, < 0.1 mm)
    np.testing.assert_allclose(fo[:, 0], exact[:, 0], rtol=0.03, atol=1e-4)
    np.testing.assert_allclose(fo[:, 1], exact[:, 1], rtol=0.1, atol=1e-4)
    # the signature: x positive, falling, convex; y second order (< 1 mm)
    assert np.all(exact[:, 0] > 0) and np.all(np.diff(exact[:, 0]) < 0)
    assert np.all(np.diff(exact[:, 0], 2) > 0)
    assert np.all(np.abs(exact[:, 1]) < 1e-3)


# ---- the seed's circle finding ----------------------------------------------------------------

def test_circle_reproduces_the_seeds_finding():
    """Seed 1 of the script (docs/sweeper): the line is accepted, P_x < 0 significantly,
    P_y is noise. Over 200 repetitions this happens in 58.5 % of them (docs/sweeper/README.md)."""
    runs = _sim(W.circle_programs(NOMINAL), 1 * 100 + 7)
    res = S.circle_test(runs, NOMINAL)
    x, y = res.analysis.x, res.analysis.y
    assert x.lack_of_fit.linear_ok, x.lack_of_fit.sentence
    assert res.slope_x.P < 0 and res.slope_x.significant, res.slope_x
    assert x.t_test.reject                             # the mean x error is not zero (as the seed)
    # |P_y| within 3 standard errors of zero (y is flat up to noise) and far below |P_x|
    assert abs(res.slope_y.P) < 3 * res.slope_y.se, res.slope_y
    assert abs(res.slope_y.P) < 0.25 * abs(res.slope_x.P)
    assert y.lack_of_fit.linear_ok


def test_circle_means_follow_the_kinematics_over_repetitions():
    exact = S.circle_end_error(np.arange(2, 8), NOMINAL, TRUTH)
    means, accepted, negative = [], 0, 0
    for k in range(10):
        trials = S.trials_from_runs(_sim(W.circle_programs(NOMINAL), 500 + k))
        an, slope = analyse_trials(trials), S.slope_test(trials.alpha, trials.x)
        means.append([an.x.means, an.y.means])
        accepted += an.x.lack_of_fit.linear_ok
        negative += slope.significant and slope.P < 0
    m = np.mean(means, axis=0)                          # (2, 6) over 60 trials per alpha
    # 60 trials of ~7 mm (x) / ~6.5 mm (y) scatter: standard error ~0.9 mm; 3.5 mm is ~4 se
    np.testing.assert_allclose(m[0], exact[:, 0], atol=3.5e-3)
    np.testing.assert_allclose(m[1], exact[:, 1], atol=3.5e-3)
    # Monte Carlo (200 repetitions): slope significant 96 %, line accepted 61.5 %; with
    # these 10 fixed seeds the counts are deterministic, the bounds are ~2 binomial sd below
    assert negative >= 8
    assert accepted >= 3


def test_circle_end_point_fit_recovers_ratio_and_effective_wheelbase():
    res = S.circle_test(_sim(W.circle_programs(NOMINAL), 107), NOMINAL)
    D0 = NOMINAL.diameters[0]
    # the mean diameter is kept (as UMBmark): half the right wheel's 0.6 mm goes to each wheel;
    # a circle sees eps_R - eta only, so the wheelbase absorbs the mean-diameter part:
    # b_eff = b (1 + eta - eps_R / 2)
    half = 0.5 * W.HIDDEN["right_diameter"] * D0
    b_eff = NOMINAL.wheelbase * (1 + W.HIDDEN["wheelbase"] - W.HIDDEN["right_diameter"] / 2)
    # tolerances: 4 standard errors of the fit (0.2 mm and 0.55 mm from its covariance)
    assert res.fit.d_right_m - D0 == pytest.approx(half, abs=4 * res.fit.std_m[0])
    assert res.fit.wheelbase_m == pytest.approx(b_eff, abs=4 * res.fit.std_m[1])


# ---- straight line, turn, UMBmark squares -----------------------------------------------------

def test_straight_line_veers_left_and_the_pre_rotation_cancels_it():
    st = S.straight_test(_sim([S.plan_straight(NOMINAL)] * 20, 11), NOMINAL)
    eps = W.HIDDEN["right_diameter"]
    lam = S.PAPER_STRAIGHT_LENGTH_M * eps / (2 * TRUTH.wheelbase)      # half the arc's turn
    assert st.mean_error_m[1] > 0                      # "in the left side", as the seed
    # 20 runs, placement heading 0.2 deg each: se of lambda ~0.05 deg; 0.2 deg is 4 se
    assert st.lambda_rad == pytest.approx(lam, abs=np.radians(0.2))
    assert st.pre_rotation_rad == -st.lambda_rad and st.pre_rotation_pulses < 0   # clockwise
    # "Calibration of wheeled mobile robots with differential drive mechanisms: an experimental
    # approach" straight-line diameters on the end points: ratio 1.004 within the noise (0.1 % is ~3
    # se of lambda converted by 4 l lambda / L)
    assert st.line.ratio == pytest.approx(1 + eps, abs=1e-3)
    fixed = S.plan_straight(NOMINAL, correction=st.correction)
    after = S.straight_test(_sim([fixed] * 20, 12), NOMINAL)
    # what is left: the true lambda minus the pre-rotation the robot really makes, which is
    # whole pulses (one pulse per wheel turns 1.7 mrad, 2.3 mm at the line's end) of an
    # estimate from 20 noisy runs
    pre = 2 * abs(fixed.moves[0].pulses[0]) * S.pulse_length(NOMINAL) / TRUTH.wheelbase
    left = S.PAPER_STRAIGHT_LENGTH_M * (lam - pre)
    se = after.std_error_m[1] / np.sqrt(after.n_runs)
    assert after.mean_error_m[1] == pytest.approx(left, abs=4 * se), (after.mean_error_m, left, se)
    assert abs(after.mean_error_m[1]) < 0.5 * st.mean_error_m[1]


def test_turn_pulse_correction():
    tt = S.turn_test(_sim([S.plan_turn(NOMINAL)] * 20, 21), NOMINAL)
    N, L = tt.pulses, S.pulse_length(NOMINAL)
    r0 = NOMINAL.diameters.mean() / 2
    true_turn = N * L * (TRUTH.diameters.sum() / 2) / r0 / TRUTH.wheelbase
    # 20 runs, placement + tape heading 0.28 deg each: se 0.06 deg; 0.25 deg is 4 se
    assert tt.mean_error_rad == pytest.approx(true_turn - 2 * np.pi, abs=np.radians(0.25))
    assert tt.mean_error_rad > 0 and tt.extra_pulses < 0   # over-turn: fewer pulses
    after = S.turn_test(_sim([S.plan_turn(NOMINAL, extra_pulses=tt.extra_pulses)] * 20, 22), NOMINAL)
    # 4 se of 20 runs plus the rounding to whole pulses (one pulse per wheel: 2 L / b = 1.7 mrad)
    assert abs(after.mean_error_rad) < 4 * after.std_error_rad / np.sqrt(20) + 2 * L / NOMINAL.wheelbase


def test_umbmark_squares_and_the_seeds_corrections():
    runs = _sim([S.plan_square(NOMINAL, 1.3, d) for d in (1, -1) for _ in range(6)], 31)
    umb = S.square_test(runs, NOMINAL)
    # Borenstein's E_d is D_R / D_L: 1.004 within the noise of 6 runs per direction (2e-4
    # is ~3 se of beta converted); E_b sees the turn error, wheelbase and mean diameter together
    assert umb.E_d == pytest.approx(1 + W.HIDDEN["right_diameter"], abs=4e-4)
    b_eff = NOMINAL.wheelbase * (1 + W.HIDDEN["wheelbase"] - W.HIDDEN["right_diameter"] / 2)
    assert umb.wheelbase_m == pytest.approx(b_eff, abs=0.5e-3)   # 0.5 mm: 4 se of 6+6 squares
    st = S.straight_test(_sim([S.plan_straight(NOMINAL)] * 10, 32), NOMINAL)
    tt = S.turn_test(_sim([S.plan_turn(NOMINAL)] * 10, 33), NOMINAL)
    fixed = _sim([S.plan_square(NOMINAL, 1.3, d, S.Correction(st.lambda_rad, tt.turn_gain))
                  for d in (1, -1) for _ in range(6)], 34)
    before = np.hypot(*S.seed_errors(runs)[:, :2].T).mean()
    after = np.hypot(*S.seed_errors(fixed)[:, :2].T).mean()
    assert after < 0.3 * before, (before, after)     # ~100 mm -> ~10 mm in the script


def test_diagnosis_names_the_hidden_causes():
    runs = _sim([S.plan_square(NOMINAL, 1.3, d) for d in (1, -1, 1, -1)]
                + [S.plan_circle(NOMINAL, a) for a in S.PAPER_CIRCLE_ALPHAS], 909)
    d = diagnose(runs, NOMINAL, n_folds=5)
    found = {(f["effect"], f["wheel"]): f["value"] for f in d.findings}
    assert set(found) == {("wheel_diameter", 1), ("wheelbase", None)}, d.findings
    assert NOMINAL.wheels[0].name == "right"
    # tolerances: about 4 jackknife sd of this simulator (slip 0.2 %: ~15 um and ~70 um)
    assert found[("wheel_diameter", 1)] == pytest.approx(W.HIDDEN["right_diameter"] * 0.150, abs=60e-6)
    assert found[("wheelbase", None)] == pytest.approx(W.HIDDEN["wheelbase"] * 0.176, abs=0.3e-3)


# ---- files and input checks -------------------------------------------------------------------

def test_trials_csv_round_trip(tmp_path):
    runs = _sim([S.plan_circle(NOMINAL, a) for a in (2, 3, 4) for _ in range(2)], 41)
    trials = S.trials_from_runs(runs)
    path = tmp_path / "t.csv"
    S.write_trials_csv(path, trials, "simulated\nsecond line")
    back = read_trials(path)
    np.testing.assert_array_equal(back.alpha, trials.alpha)
    np.testing.assert_array_equal(back.trial, [1, 2, 1, 2, 1, 2])
    np.testing.assert_allclose(back.x, trials.x, atol=5e-6)   # written at 0.01 mm
    np.testing.assert_allclose(back.y, trials.y, atol=5e-6)
    assert not list(tmp_path.glob(".*.tmp"))


def test_input_validation():
    omni = BaseSpec("o", "omni3", tuple(Wheel(f"w{i}", np.cos(a), np.sin(a), a + np.pi / 2, 0.1, "omni")
                                        for i, a in enumerate((0.0, 2.1, 4.2))), 100.0)
    with pytest.raises(CalibrationError, match="differential"):
        SB.simulate_run(S.plan_turn(NOMINAL), omni, np.random.default_rng(0))
    with pytest.raises(CalibrationError, match="differential"):
        S.plan_circle(omni, 2)
    with pytest.raises(CalibrationError, match="mapping"):
        S.pulse_spec(NOMINAL, "half")
    with pytest.raises(CalibrationError, match="direction"):
        S.plan_square(NOMINAL, 1.0, 2)
    with pytest.raises(CalibrationError, match="alpha"):
        S.plan_circle(NOMINAL, 1.0)
    with pytest.raises(CalibrationError, match="d_diameter"):
        SB.true_spec(NOMINAL, [0.001])
    with pytest.raises(CalibrationError, match="one single-move"):
        S.turn_test(_sim([S.plan_square(NOMINAL, 0.3, 1)], 1), NOMINAL)
