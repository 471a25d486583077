"""End-point error statistics: "Calibration of wheeled mobile robots with differential drive
mechanisms: an experimental approach", eq. (18)-(22), "Localization of redundant robotic systems
with wheeled mobile base: Theory and experiment", Table 4."""
import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import metrics as M

# The differential-drive paper, Table III: mean radial error before / after [mm] and the printed
# improvement [%].
TABLE_III = [
    (38.6, 4.8, 87.57), (35.3, 3.8, 89.24), (37.3, 7.1, 80.97), (43.0, 7.4, 82.79),
    (50.3, 5.6, 88.87), (47.4, 5.6, 88.19), (53.6, 6.2, 88.43), (51.1, 7.4, 85.52),
    (54.9, 6.2, 88.71), (42.2, 6.8, 83.89), (48.1, 6.1, 87.32), (47.5, 8.1, 82.95),
]
# The omni-base paper, Table 4: mean error before / after [mm] and the improvements of Sec. VII [%].
TABLE_4 = {"k12": (40.35, 8.40, 79.18), "k13": (30.78, 7.81, 74.63),
           "k23": (35.74, 8.23, 76.97), "k123": (15.32, 1.61, 89.49)}


def test_radial_error_eq18():
    np.testing.assert_allclose(M.radial_error([[3.0, 4.0], [0.0, -2.0]]), [5.0, 2.0])
    np.testing.assert_allclose(M.radial_error([[3.0, 4.0, 0.3]]), [5.0])   # heading ignored
    with pytest.raises(CalibrationError, match=r"shape \(n, 2\) or \(n, 3\), got \(2,\)"):
        M.radial_error([1.0, 2.0])


@pytest.mark.parametrize("before, after, printed", TABLE_III)
def test_improvement_index_reproduces_differential_drive_paper_table3(before, after, printed):
    # The means are printed to 0.1 mm: rounding each by up to 0.05 mm moves the index
    # 100 (1 - AF / BF) by at most 100 (0.05 / BF + 0.05 AF / BF^2), below 0.2 points.
    bound = 100 * (0.05 / before + 0.05 * after / before ** 2)
    assert M.improvement_index([before], [after]) == pytest.approx(printed, abs=bound)


@pytest.mark.parametrize("path", sorted(TABLE_4))
def test_improvement_index_reproduces_omni_base_paper_table4(path):
    before, after, printed = TABLE_4[path]
    # means printed to 0.01 mm, improvements to 0.01 %: rounding alone, < 0.02 points
    bound = 100 * (0.005 / before + 0.005 * after / before ** 2) + 0.005
    assert M.improvement_index([before], [after]) == pytest.approx(printed, abs=bound)


def test_skewness_kurtosis_eq21_22_and_spss_standard_errors():
    rng = np.random.default_rng(0)
    r = rng.gamma(2.0, 1.0, size=10)
    n = len(r)
    d = r - r.mean()
    m2, m3, m4 = (np.mean(d ** k) for k in (2, 3, 4))
    g1, g2 = m3 / m2 ** 1.5, m4 / m2 ** 2 - 3.0   # eq. (22), (21): population moments
    # the library goes through scipy.stats; these are the formulas written out (round-off)
    assert M.skewness(r) == pytest.approx(g1, rel=1e-12)
    assert M.kurtosis(r) == pytest.approx(g2, rel=1e-12)
    # SPSS's printed standard errors for n = 10 (3 decimals in its output)
    assert M.skewness_se(10) == pytest.approx(0.687, abs=5e-4)
    assert M.kurtosis_se(10) == pytest.approx(1.334, abs=5e-4)
    s = M.error_stats(r)
    # the z scores use SPSS's bias-corrected G1, G2 (Joanes and Gill 1998, "Comparing measures of
    # sample skewness and kurtosis", their G1 and G2)
    G1 = g1 * np.sqrt(n * (n - 1)) / (n - 2)
    G2 = ((n + 1) * g2 + 6) * (n - 1) / ((n - 2) * (n - 3))
    assert s.skewness_z * M.skewness_se(10) == pytest.approx(G1, rel=1e-12)
    assert s.kurtosis_z * M.kurtosis_se(10) == pytest.approx(G2, rel=1e-12)
    assert s.std_m == pytest.approx(np.std(r, ddof=1)) and s.n == 10
    assert M.skewness(np.ones(5)) == 0.0 and M.kurtosis(np.ones(5)) == 0.0
    flat = M.error_stats(np.ones(5))    # no spread: no shape, both z scores 0
    assert flat.skewness_z == 0.0 and flat.kurtosis_z == 0.0


def test_normality_criteria_accept_normal_and_reject_heavy_tails():
    rng = np.random.default_rng(1)
    normal = M.error_stats(np.abs(10 + rng.standard_normal(200)))
    assert normal.normal_moments and normal.normal_z_scores
    # a cubed Student t with 3 degrees of freedom: kurtosis in the hundreds
    heavy = M.error_stats(rng.standard_t(3, size=200) ** 3)
    assert not heavy.normal_moments and not heavy.normal_z_scores
    tiny = M.error_stats([1.0, 2.0, 4.0])                  # too few values for the z scores
    assert np.isnan(tiny.kurtosis_z) and not tiny.normal_z_scores


def test_validate_before_after():
    true = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 0.0]])
    before = true + [[0.03, 0.04], [0.0, 0.05], [0.05, 0.0], [0.03, -0.04]]   # 5 cm each
    after = true + [[0.006, 0.008], [0.0, 0.01], [0.01, 0.0], [0.006, -0.008]]  # 1 cm each
    v = M.validate(true, before, after)
    assert v.before.mean_m == pytest.approx(0.05) and v.after.mean_m == pytest.approx(0.01)
    assert v.improvement_pct == pytest.approx(80.0)
    np.testing.assert_allclose(v.errors_before_m, true - before)
    with pytest.raises(CalibrationError, match=r"three arrays of one shape"):
        M.validate(true, before[:3], after)


def test_improvement_interval_is_paired_and_covers_the_index():
    rng = np.random.default_rng(3)
    before = 0.02 + 0.01 * rng.random(6)
    # after = 20 % of before, run by run: every resample has exactly 80 % (pairing kept)
    lo, hi = M.improvement_interval(before, 0.2 * before)
    assert lo == pytest.approx(80.0) and hi == pytest.approx(80.0)
    after = 0.004 + 0.004 * rng.random(6)
    lo, hi = M.improvement_interval(before, after)
    assert lo < M.improvement_index(before, after) < hi
    assert (lo, hi) == M.improvement_interval(before, after)          # seeded: reproducible
    # the percentile interval of eq. (19) over paired resamples, drawn here by hand: another
    # stream of draws, so the ends agree to the bootstrap's own scatter (sd 0.03 / 0.06 point at
    # 4000 draws of these 6 runs, measured over 40 seeds); 0.3 point is 5 sd of the upper end
    idx = np.random.default_rng(11).integers(0, 6, size=(4000, 6))
    g = 100.0 * (1.0 - after[idx].mean(axis=1) / before[idx].mean(axis=1))
    np.testing.assert_allclose((lo, hi), np.percentile(g, [2.5, 97.5]), atol=0.3)
    lo99, hi99 = M.improvement_interval(before, after, level=0.99)
    assert lo99 <= lo and hi99 >= hi
    with pytest.raises(CalibrationError, match=r"paired runs expected"):
        M.improvement_interval(before, after[:5])
    with pytest.raises(CalibrationError, match=r"level must be in \(0, 1\)"):
        M.improvement_interval(before, after, level=95)


def test_bad_inputs():
    with pytest.raises(CalibrationError, match=r"improvement_index \(before\)"):
        M.improvement_index([], [1.0])
    with pytest.raises(CalibrationError, match=r"mean error before calibration is zero"):
        M.improvement_index([0.0, 0.0], [1.0])
    with pytest.raises(CalibrationError, match=r"at least 2 values"):
        M.error_stats([1.0])
    with pytest.raises(CalibrationError, match=r"needs n >= 4"):
        M.kurtosis_se(3)
