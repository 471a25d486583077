"""Statistics of the Sweeper paper (M. Habibnejad Korayem and A. Nakhaei, "Design and performance
tests of a mobile mechanical manipulator"): the printed figures, the tests' behaviour, the path
plans."""
import importlib.util
import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile.papers.sweeper_stats import (
    SWEEPER_GEOMETRY, analyse_trials, circle_pulses, distance_per_pulse,
    fit_linear_model, group_statistics, gripper_positions_from_seed, lack_of_fit_test,
    left_wheel_path_length, left_wheel_radius, path_radius, read_trials, square_pulses,
    t_test_zero_mean)

REPO = Path(__file__).resolve().parents[1]
CIRCLE = REPO / "mobile" / "trials" / "sweeper_circle.csv"
SQUARE = REPO / "mobile" / "trials" / "sweeper_square.csv"
MM = 1e-3


def _tol(printed: str) -> float:
    """Half a unit of the last printed digit: the rounding of a figure printed as ``printed``."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return 0.5 * 10.0 ** -decimals


def _check_printed(value, printed: str):
    # the tolerance is the rounding of the seed's printed figure, plus round-off
    assert value == pytest.approx(float(printed), abs=_tol(printed) + 1e-9), printed


@pytest.fixture(scope="module")
def circle():
    return analyse_trials(read_trials(CIRCLE))


@pytest.fixture(scope="module")
def square():
    return analyse_trials(read_trials(SQUARE))


# ---- transcription of Tables 2 and 3 --------------------------------------------------------

# The "Ave." rows of the seed's tables, as printed (mm).
AVE = {
    CIRCLE: {"x": "25.92 18 13.17 10 3.08 1.08", "y": "-29.8 -28.8 -30.5 -34.7 -27.8 -29.3"},
    SQUARE: {"x": "-104.1 -190.4 -248.9 -253.8 -345.2 -384.7",
             "y": "-87.67 -95.8 -120 -125.8 -135.1 -183.5"},
}


@pytest.mark.parametrize("path", [CIRCLE, SQUARE], ids=["table2", "table3"])
def test_transcription_reproduces_the_printed_averages(path):
    trials = read_trials(path)
    assert trials.alpha.size == 36 and set(np.bincount(trials.trial)[1:]) == {6}
    for axis in ("x", "y"):
        _, counts, means, _ = group_statistics(trials.alpha, getattr(trials, axis))
        assert counts.tolist() == [6] * 6
        for mean, printed in zip(means / MM, AVE[path][axis].split()):
            # One unit of the last printed digit: the seed sometimes rounds (25.917 -> 25.92)
            # and sometimes truncates (-135.167 -> -135.1, -345.25 -> -345.2).
            unit = 2 * _tol(printed)
            assert mean == pytest.approx(float(printed), abs=unit + 1e-9), (axis, printed)


# ---- the seed's figures ---------------------------------------------------------------------

def test_circle_figures_eq_22_30_31_34(circle):
    x, y = circle.x, circle.y
    _check_printed(x.t_test.statistic, "3.123")      # eq. 22
    _check_printed(y.t_test.statistic, "-30.7")
    _check_printed(x.model.P / MM, "-4.92")           # eq. 30
    _check_printed(x.model.Q / MM, "34")
    _check_printed(y.model.P / MM, "0.033")           # eq. 31
    _check_printed(y.model.Q / MM, "-30.3")
    _check_printed(x.lack_of_fit.statistic, "0.351")  # eq. 34
    _check_printed(y.lack_of_fit.statistic, "0.527")


def test_square_figures_eq_36_to_38(square):
    x, y = square.x, square.y
    _check_printed(x.model.P / MM, "-53.51")          # eq. 36
    _check_printed(x.model.Q / MM, "-67.27")
    _check_printed(y.model.P / MM, "-17.23")          # eq. 37
    _check_printed(y.model.Q / MM, "-64.37")
    _check_printed(x.lack_of_fit.statistic, "1.2425")  # eq. 38
    _check_printed(y.lack_of_fit.statistic, "1.3044")


def test_critical_values_match_the_seeds_tables(circle):
    _check_printed(circle.x.t_test.critical, "2.571")  # Sec. 6-4, t(0.975, 5)
    _check_printed(circle.x.lack_of_fit.critical, "2.69")  # eq. 34, F(0.95, 4, 30)
    assert (circle.x.lack_of_fit.dof_lack, circle.x.lack_of_fit.dof_error) == (4, 30)


def test_decisions_in_data_and_words(circle, square):
    # Sec. 6-4: "our previous assumption is wrong" (zero mean rejected) on both axes, and the
    # linear model accepted on both axes (eq. 35); Sec. 6-5: linear model accepted (eq. 39).
    for axis in (circle.x, circle.y):
        assert axis.t_test.reject and "rejected" in axis.t_test.sentence
    for axis in (circle.x, circle.y, square.x, square.y):
        assert axis.lack_of_fit.linear_ok and "accepted" in axis.lack_of_fit.sentence


def test_lack_of_fit_equals_the_seeds_literal_eq_32(circle):
    """Eq. (32) as printed (factor 6, divisor b (b - 1)) against the general N - b form."""
    trials = read_trials(CIRCLE)
    for values, axis in ((trials.x, circle.x), (trials.y, circle.y)):
        table = np.stack([values[trials.alpha == a] for a in axis.levels])  # (b, 6)
        b = table.shape[0]
        means = table.mean(axis=1)
        fitted = axis.model.Q + axis.model.P * axis.levels
        literal = (6 * np.sum((means - fitted) ** 2 / (b - 2))
                   / np.sum((table - means[:, None]) ** 2 / (b * (b - 1))))
        assert axis.lack_of_fit.statistic == pytest.approx(literal, rel=1e-12)  # round-off


# ---- behaviour on simulated tables ----------------------------------------------------------

def _simulate(rng, mean_of_alpha, sigma, alphas=np.arange(2.0, 8.0), n=6):
    alpha = np.repeat(alphas, n)
    return alpha, mean_of_alpha(alpha) + rng.normal(0.0, sigma, alpha.size)


def test_linear_model_recovered_and_quadratic_error_detected():
    rng = np.random.default_rng(1)
    sigma = 5 * MM
    alpha, values = _simulate(rng, lambda a: 30 * MM - 5 * MM * a, sigma)
    levels, counts, means, _ = group_statistics(alpha, values)
    model = fit_linear_model(levels, means, counts)
    # std error of P: sigma / sqrt(n sum (a - a_bar)^2) = 5 / sqrt(6 * 17.5) = 0.49 mm; 4 of it
    assert model.P == pytest.approx(-5 * MM, abs=4 * 0.49 * MM)
    # std error of Q at a_bar = 4.5: sigma / sqrt(36) and P's times 4.5: ~2.3 mm; 4 of it
    assert model.Q == pytest.approx(30 * MM, abs=4 * 2.3 * MM)
    assert lack_of_fit_test(alpha, values).linear_ok
    # a hidden curvature of 4 mm alpha^2 (spread ~100 mm over the range) must be found
    alpha, curved = _simulate(rng, lambda a: 4 * MM * (a - 4.5) ** 2, sigma)
    test = lack_of_fit_test(alpha, curved)
    assert not test.linear_ok and "rejected" in test.sentence


def test_false_alarm_rates_are_five_percent():
    """Under H0 each 95% test rejects 5% of the time: checks the scipy critical values."""
    rng = np.random.default_rng(2)
    n_sim = 2000
    t_rejects = f_rejects = 0
    for _ in range(n_sim):
        alpha, values = _simulate(rng, lambda a: 10 * MM + 2 * MM * a, 5 * MM)
        f_rejects += not lack_of_fit_test(alpha, values).linear_ok
        t_rejects += t_test_zero_mean(rng.normal(0.0, 1.0, 6)).reject
    # binomial std of a 5% rate over 2000 draws: sqrt(0.05 * 0.95 / 2000) = 0.0049; 3 of it
    assert t_rejects / n_sim == pytest.approx(0.05, abs=0.015)
    assert f_rejects / n_sim == pytest.approx(0.05, abs=0.015)


def test_t_test_detects_a_bias():
    rng = np.random.default_rng(3)
    means = 20 * MM + rng.normal(0.0, 5 * MM, 6)  # bias 4 sigma: t* ~ 4 sqrt(6) ~ 10
    test = t_test_zero_mean(means, label="x")
    assert test.reject and test.sentence.startswith("x: ")
    assert not t_test_zero_mean(np.array([1.0, -1.0, 0.5, -0.5])).reject  # mean exactly 0


def test_t_and_slope_statistics_are_the_textbook_formulas():
    """The library calls scipy (ttest_1samp, linregress); here the formulas are written out."""
    from scipy.stats import t as student_t

    from manipcal.mobile.papers.sweeper import slope_test
    rng = np.random.default_rng(4)
    m = rng.normal(1.0, 2.0, 6)
    test = t_test_zero_mean(m)
    t_star = m.mean() * np.sqrt(6) / m.std(ddof=1)          # eq. (18)-(19)
    assert test.statistic == pytest.approx(t_star, rel=1e-12) and test.dof == 5
    assert test.p_value == pytest.approx(2 * student_t.sf(abs(t_star), 5), rel=1e-10)
    a = np.repeat(np.arange(2.0, 8.0), 3)
    v = 0.5 + 0.2 * a + rng.normal(0.0, 0.3, a.size)
    st = slope_test(a, v)
    sxx = np.sum((a - a.mean()) ** 2)
    P = np.sum((a - a.mean()) * (v - v.mean())) / sxx
    res = v - v.mean() - P * (a - a.mean())
    se = np.sqrt(res @ res / (a.size - 2) / sxx)
    assert st.P == pytest.approx(P, rel=1e-12) and st.se == pytest.approx(se, rel=1e-10)
    assert st.t == pytest.approx(P / se, rel=1e-10) and st.dof == a.size - 2
    assert st.p_value == pytest.approx(2 * student_t.sf(abs(P / se), a.size - 2), rel=1e-8)
    exact = slope_test(a, 1.0 + 2.0 * a)                    # no residual: an infinite t
    assert exact.significant and exact.t == np.inf and exact.p_value == 0.0


# ---- path plans, eq. (9)-(15) ---------------------------------------------------------------

def test_circle_plan_eq_9_to_15():
    alpha = np.arange(2.0, 8.0)
    l, r, beta = 0.088, 0.075, 4.0
    np.testing.assert_allclose(path_radius(alpha), l * (alpha + 1) / (alpha - 1), rtol=1e-14)
    np.testing.assert_allclose(left_wheel_radius(alpha), 2 * l / (alpha - 1), rtol=1e-13)
    np.testing.assert_allclose(left_wheel_path_length(alpha), 4 * np.pi * l / (alpha - 1),
                               rtol=1e-13)
    assert distance_per_pulse() == pytest.approx(r * np.pi / (100 * beta), rel=1e-14)  # eq. 14
    # eq. 15 in the seed's closed form, with l and r in mm as the seed writes it; round-off only
    np.testing.assert_allclose(circle_pulses(alpha),
                               400 * (l / MM) * beta / ((r / MM) * (alpha - 1)), rtol=1e-12)
    assert path_radius(2.0) == pytest.approx(0.264, abs=1e-12)  # 3 l
    with pytest.raises(CalibrationError, match="alpha"):
        path_radius(1.0)


def test_square_plan():
    plan = square_pulses(np.arange(1.0, 7.0))
    np.testing.assert_allclose(plan.side, 0.3 * np.arange(1, 7), rtol=1e-14)
    step = distance_per_pulse()
    np.testing.assert_allclose(plan.side_pulses * step, plan.side, rtol=1e-14)
    # a 90 deg turn on the spot: each wheel rolls a quarter of the circle of radius l
    assert plan.corner_pulses * step == pytest.approx(0.088 * np.pi / 2, rel=1e-14)
    np.testing.assert_allclose(plan.total_pulses, 4 * (plan.side_pulses + plan.corner_pulses))


def test_seed_pulse_counts_do_not_follow_eq_14():
    """Known slip: Sec. 6-1/6-2/7 report 8535 pulses for 1300 mm, 7600 per wheel for 360 deg
    and 1925 for 90 deg; eq. (14) with r = 75 mm, beta = 4, 1.8 deg gives 2207 and 939. The two
    ratios differ (3.87 and 8.1), so no single pulse length reconciles the seed with itself."""
    step = distance_per_pulse(SWEEPER_GEOMETRY)
    straight = 1.300 / step
    turn = 2 * np.pi * SWEEPER_GEOMETRY.half_track / step
    assert round(straight) == 2207 and round(turn) == 939
    assert 8535 / straight == pytest.approx(3.87, abs=0.01)  # ratios to 2 decimals
    assert 7600 / turn == pytest.approx(8.10, abs=0.01)
    assert 1925 * 4 == 7600 + 100  # Sec. 7's 90 deg count is the corrected 360 deg count / 4


def test_gripper_positions_special_poses():
    g = SWEEPER_GEOMETRY
    p1, p2 = gripper_positions_from_seed(1.0, 2.0, np.pi / 2, 0.0)
    # heading +y, arm horizontal: gripper 1 at k + b ahead, at pivot height r + h
    np.testing.assert_allclose(p1, [1.0, 2.0 + g.k + g.b, g.wheel_radius + g.h], atol=1e-15)
    np.testing.assert_allclose(p2, [1.0, 2.0 + g.k, g.gripper2_z], atol=1e-15)
    p1, _ = gripper_positions_from_seed(0.0, 0.0, 0.0, np.pi / 2)  # arm straight up
    np.testing.assert_allclose(p1, [g.k, 0.0, g.wheel_radius + g.h + g.b], atol=1e-15)


# ---- the reader -----------------------------------------------------------------------------

def _write(tmp_path, text):
    path = tmp_path / "trials.csv"
    path.write_text(text)
    return path


def test_reader_converts_mm_and_skips_comments(tmp_path):
    path = _write(tmp_path, "# a comment\nalpha,trial,x_mm,y_mm,extra\n2,1,30.5,-25,z\n"
                            "2,2,27,-27.5,z\n")
    trials = read_trials(path)
    np.testing.assert_allclose(trials.x, [0.0305, 0.027], rtol=1e-15)
    np.testing.assert_allclose(trials.y, [-0.025, -0.0275], rtol=1e-15)
    assert trials.trial.tolist() == [1, 2] and trials.source == str(path)


def test_reader_missing_column(tmp_path):
    with pytest.raises(CalibrationError, match=r"missing column.*y_mm"):
        read_trials(_write(tmp_path, "alpha,trial,x_mm\n2,1,3\n"))


def test_reader_bad_cell_names_row_and_column(tmp_path):
    with pytest.raises(CalibrationError, match=r"row 2, column 'x_mm': 'abc' is not a number"):
        read_trials(_write(tmp_path, "alpha,trial,x_mm,y_mm\n2,1,3,4\n2,2,abc,4\n"))


def test_reader_duplicate_trial(tmp_path):
    with pytest.raises(CalibrationError, match=r"row 2: alpha 2, trial 1 appears twice"):
        read_trials(_write(tmp_path, "alpha,trial,x_mm,y_mm\n2,1,3,4\n2,1,5,4\n"))


def test_reader_counts_comment_lines_as_rows(tmp_path):
    # a comment after the header keeps its row: the number points at the line a spreadsheet shows
    with pytest.raises(CalibrationError, match=r"row 3, column 'y_mm': empty cell, expected a finite number"):
        read_trials(_write(tmp_path, "# a note\nalpha,trial,x_mm,y_mm\n2,1,3,4\n# done\n2,2,3,\n"))


def test_reader_bad_trial_number(tmp_path):
    with pytest.raises(CalibrationError, match=r"column 'trial': expected a positive integer"):
        read_trials(_write(tmp_path, "alpha,trial,x_mm,y_mm\n2,1.5,3,4\n"))


def test_lack_of_fit_needs_replicates_and_three_levels():
    with pytest.raises(CalibrationError, match="at least 3 alpha"):
        lack_of_fit_test(np.array([1.0, 1.0, 2.0, 2.0]), np.array([1.0, 2.0, 3.0, 4.0]))
    with pytest.raises(CalibrationError, match="repeated trials"):
        lack_of_fit_test(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 4.0]))


# ---- the script -----------------------------------------------------------------------------

def _run_script(*argv):
    spec = importlib.util.spec_from_file_location("sweeper_tests",
                                                  REPO / "scripts" / "sweeper_tests.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = io.StringIO()
    with redirect_stdout(out):
        code = module.main(list(argv))
    return code, out.getvalue()


def test_script_json_circle():
    code, out = _run_script("circle", str(CIRCLE), "--json")
    assert code == 0
    result = json.loads(out)
    for axis in ("x", "y"):
        assert {"mean", "t", "P", "Q", "F", "F_crit"} <= set(result[axis])
    _check_printed(result["x"]["t"], "3.123")
    _check_printed(result["y"]["Q"], "-30.3")  # JSON lengths are in mm
    _check_printed(result["x"]["mean"][0], "25.92")


def test_script_text_square_prints_decisions():
    code, out = _run_script("square")
    assert code == 0
    assert "P_x = -53.5071 mm" in out and "F*_y = 1.3044" in out
    assert out.count("is accepted at the 95% level") == 2


def test_circle_plan_against_the_base_odometry():
    """Eq. (9) and (15) against manipcal.mobile.model (rolling constraints, another code):
    right/left wheel rates (alpha, 1) give radius R, and N left / alpha N right pulses turn the
    base by exactly one revolution."""
    from manipcal.mobile import model as base

    spec = base.load_spec(REPO / "mobile" / "robots" / "sweeper.toml")  # wheels: right, left
    M = base.odometry_matrix(spec, np.zeros(len(base.param_space(spec))))
    for alpha in np.arange(2.0, 8.0):
        n_left = circle_pulses(alpha)
        dx, dy, dtheta = M @ (np.array([alpha * n_left, n_left]) / spec.ticks_per_rad)
        # both are exact linear algebra on the same numbers: round-off only
        assert dy == pytest.approx(0.0, abs=1e-12)
        assert dx / dtheta == pytest.approx(path_radius(alpha), rel=1e-12)
        assert dtheta == pytest.approx(2 * np.pi, rel=1e-12)
