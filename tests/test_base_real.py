"""Trace calibration on real OptiOdom data (skipped without /work/shared) and the CLI."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import base as B, trace as T
from manipcal.mobile.optiodom import read_session

REPO = Path(__file__).resolve().parents[1]
OPTIODOM = REPO / ".." / "shared" / "data" / "optiodom"
SQUARE = OPTIODOM / "diff" / "square"


@pytest.fixture(scope="module")
def june():
    if not OPTIODOM.is_dir():
        pytest.skip("shared OptiOdom data absent")
    return {sid: read_session(SQUARE / sid)
            for sid in ("230620202317", "230620202042", "230620202144", "230620202258")}


def test_trace_calibration_transfers_to_other_sessions(june):
    cal = june["230620202317"]
    fit = T.calibrate_trace(T.runs_from_session(cal), B.spec_from_session(cal))
    assert fit.eliminated == []
    gains = {sid: T.validate(fit.calibrated, s)["improvement_pct"]
             for sid, s in june.items() if sid != "230620202317"}
    # Measured 77.8 / 94.3 / 85.5 %; the outside trace fit reached 77 / 85 / 87 %. A 70 %
    # floor on each and 83 % (theirs) on the mean keeps a margin for platform round-off.
    assert min(gains.values()) > 70.0, gains
    assert np.mean(list(gains.values())) > 83.0, gains
    # The fit moves the physical parameters by sub-millimetre amounts, well outside their std.
    d = fit.as_dict()
    assert abs(d["wheelbase"]["value"]) > 5 * d["wheelbase"]["std"]


def test_against_the_reference_baseline(june):
    """The outside reference (77 / 85 / 87 %) takes the calibration session's nominal model as
    the baseline of every session; with that baseline the trace fit lands on it."""
    cal = june["230620202317"]
    nominal = B.spec_from_session(cal)
    fit = T.calibrate_trace(T.runs_from_session(cal), nominal)
    reference = {"230620202042": 77.0, "230620202144": 85.0, "230620202258": 87.0}
    for sid, ref in reference.items():
        v = T.validate(fit.calibrated, june[sid], cal_nominal=nominal)
        own = T.validate(fit.calibrated, june[sid], nominal)
        assert v["improvement_vs_cal_nominal_pct"] == pytest.approx(own["improvement_pct"], rel=1e-12)
        # measured 77.8 / 84.8 / 86.8 %; the reference is printed to whole percent (+-0.5) and
        # no plausible wheel geometry beats it by more than 0.41 points (scripts/base_results.py
        # --reference), so 1 point either side holds the fit on the reference's level
        assert abs(v["improvement_vs_cal_nominal_pct"] - ref) < 1.0, (sid, v)
        lo, hi = v["improvement_vs_cal_nominal_ci95_pct"]
        assert lo < ref < hi                  # six runs: the draw of runs spans several points
    # 230620202042 states the calibration session's nominal values: both baselines coincide
    v = T.validate(fit.calibrated, june["230620202042"], cal_nominal=nominal)
    assert v["end_before_cal_nominal_mm"] == pytest.approx(v["end_before_mm"], rel=1e-12)


def test_cli_trace_json(june, tmp_path):
    out = tmp_path / "out.json"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"),
                        str(SQUARE / "231220200045"), "--method", "trace", "--json", str(out),
                        "--no-diagnosis", "--validate", str(SQUARE / "231220200048")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "wheel_separation_multiplier" in r.stdout
    res = json.loads(out.read_text())
    assert len(res["wheel_diameters_m"]) == 2 and 0.19 < res["wheelbase_m"] < 0.21
    (v,) = res["validation"]
    assert v["session"] == "231220200048" and v["end_after_mm"] < v["end_before_mm"]
    lo, hi = v["improvement_ci95_pct"]
    assert lo <= v["improvement_pct"] <= hi and "improvement_vs_cal_nominal_pct" in v
    assert set(res["ros_diff_drive_controller"]) == {
        "wheel_separation_multiplier", "left_wheel_radius_multiplier", "right_wheel_radius_multiplier"}


def test_cli_bad_session(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"), str(tmp_path),
                        "--method", "trace"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "metadata file missing" in r.stderr


def test_every_differential_method_on_the_june_squares(june):
    """calibrate_session with each method on 230620202317, validated on the other June squares."""
    cal = june["230620202317"]
    gains = {}
    for method in ("umbmark", "straight", "trace"):
        res = T.calibrate_session(cal, method, diagnose_effects=False)
        gains[method] = [T.validate(res["spec"], june[sid])["improvement_pct"]
                         for sid in ("230620202042", "230620202144", "230620202258")]
        if method == "straight":
            assert res["variant"]["deviation"] == "heading"
            assert res["wheelbase_m"] == cal.wheelbase_m          # a straight line cannot see it
    # measured umbmark 80.1 / 90.7 / 75.6, straight (heading) 76.5 / 92.3 / 79.2, trace 77.8 /
    # 94.3 / 85.5 %; with the seed's chord angle the straight method made them worse (-148 %),
    # so 70 % on every session separates the variants with a margin for round-off.
    for method, g in gains.items():
        assert min(g) > 70.0, (method, g)


def test_validate_reports_radial_error_statistics(june):
    s = june["230620202042"]
    cal = T.calibrate_trace(T.runs_from_session(june["230620202317"]),
                            B.spec_from_session(june["230620202317"])).calibrated
    v = T.validate(cal, s)
    rb, ra = np.array(v["radial_before_mm"]), np.array(v["radial_after_mm"])
    assert len(rb) == len(ra) == len(s.runs) == v["stats_after"]["n"]
    assert v["end_before_mm"] == pytest.approx(rb.mean(), rel=1e-12)
    # eq. (19) on the per-run radial errors is the gain of the mean end-point error
    assert v["improvement_pct"] == pytest.approx(100 * (1 - ra.mean() / rb.mean()), rel=1e-12)
    assert v["stats_after"]["std_mm"] == pytest.approx(ra.std(ddof=1), rel=1e-12)
    # the moments from their definitions (population moments, excess kurtosis), and the
    # normality rule |skewness| <= 2 and |kurtosis| <= 2 applied to them
    for key, r in (("stats_before", rb), ("stats_after", ra)):
        d = r - r.mean()
        m2, m3, m4 = (np.mean(d ** k) for k in (2, 3, 4))
        st = v[key]
        assert st["skewness"] == pytest.approx(m3 / m2 ** 1.5, rel=1e-9, abs=1e-12)  # round-off
        assert st["kurtosis"] == pytest.approx(m4 / m2 ** 2 - 3.0, rel=1e-9)
        assert st["normal_moments"] is bool(abs(st["skewness"]) <= 2 and abs(st["kurtosis"]) <= 2)
    # measured on these 6 runs: skewness 0.08 / 0.28, kurtosis -1.82 / -1.32 before / after: both
    # pass the rule, the flatter before-errors by 0.18 on the kurtosis
    assert v["stats_before"]["normal_moments"] and v["stats_after"]["normal_moments"]


def test_umbmark_and_straight_refuse_an_omni_base():
    path = OPTIODOM / "omni3" / "square" / "221220201934"
    if not path.is_dir():
        pytest.skip("shared OptiOdom data absent")
    s = read_session(path)
    for method in ("umbmark", "straight"):
        with pytest.raises(CalibrationError, match=r"needs a differential drive"):
            T.calibrate_session(s, method)


def test_omni3_trace_fits_the_tracked_point_not_mounting_angles():
    """The omni3 mocap body sits ~4 cm off the wheels' centre; fitted mounting angles fake it."""
    folder = OPTIODOM / "omni3" / "square"
    if not folder.is_dir():
        pytest.skip("shared OptiOdom data absent")
    cal, other = read_session(folder / "221220201934"), read_session(folder / "221220201953")
    nom = B.spec_from_session(cal)
    runs = T.runs_from_session(cal)
    fit = T.calibrate_trace(runs, nom)
    d = fit.as_dict()
    # measured (-27.6, -33.3) mm, std ~0.3 mm: tens of sigma from zero
    assert np.hypot(d["ref_x"]["value"], d["ref_y"]["value"]) > 0.02
    mounts = T.calibrate_trace(runs, nom, T.physical_mask(nom, omni_mount=True))
    g_new = T.validate(fit.calibrated, other)["improvement_pct"]
    g_old = T.validate(T.calibrate_trace(runs, nom, T.physical_mask(nom, omni_mount=True) &
                                         ~B.param_space(nom).mask("reference_offset")).calibrated,
                       other)["improvement_pct"]
    # measured 81.5 % against 69.2 % with mounting angles in place of the offset; own runs
    # 27.7 mm against 48.3 mm mean end error
    assert g_new > 75.0 and g_new > g_old + 8.0, (g_new, g_old)
    assert T.validate(fit.calibrated, cal)["end_after_mm"] < 35.0
    assert mounts.fit.rss <= fit.fit.rss * (1 + 1e-9)     # more parameters fit at least as well


def test_omni3_diagnosis_names_the_tracked_point_offset():
    """With reference_offset among its default candidates the base diagnosis names what the
    omni3 trace calibration fits: the mocap body ~4 cm off the wheels' centre (and the third
    wheel's mounting angle). ~25 s."""
    from manipcal.mobile.diagnose import diagnose

    folder = OPTIODOM / "omni3" / "square" / "221220201934"
    if not folder.is_dir():
        pytest.skip("shared OptiOdom data absent")
    s = read_session(folder)
    nom = B.spec_from_session(s)
    d = diagnose(T.runs_from_session(s, nom), nom)
    named = {f["effect"]: f for f in d.findings}
    assert set(named) == {"wheel_mount_angle", "reference_offset"}, d.findings
    # measured (-27.6, -33.3) mm, 43 mm from the centre (the trace fit: (-29.5, -27.5), 40 mm);
    # its jackknife std is ~0.5 mm, so 30 mm is far below either and far from zero
    assert np.hypot(*named["reference_offset"]["value"]) > 0.03
    assert named["wheel_mount_angle"]["wheel"] == 3
