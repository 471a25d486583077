"""Trace calibration on real OptiOdom data and the CLI.

Most tests run on the committed slices of the OptiOdom sessions (``optiodom_slices``,
tests/data/README.md: a few whole runs per session), so they run without /work/shared; the
figures they quote were measured on the slices (the full sessions' figures are in
docs/base_results.md). Tests whose point is a full-session figure (the outside reference's
77 / 85 / 87 %, the omni3 diagnosis on 11 runs) read /work/shared and skip without it.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.mobile import session as SS
from manipcal.mobile import trace as T
from manipcal.io.optiodom import read_session

from helpers import checkout_env

REPO = Path(__file__).resolve().parents[1]
OPTIODOM = REPO / ".." / "shared" / "data" / "optiodom"
SQUARE = OPTIODOM / "diff" / "square"


@pytest.fixture(scope="module")
def june_full():
    if not OPTIODOM.is_dir():
        pytest.skip("shared OptiOdom data absent")
    return {sid: read_session(SQUARE / sid)
            for sid in ("230620202317", "230620202042", "230620202144", "230620202258")}


@pytest.fixture(scope="module")
def june(optiodom_slices):
    """The slices of the June squares: 230620202317 (4 runs) and 230620202042 (2 runs)."""
    return {sid: read_session(optiodom_slices / "diff" / "square" / sid)
            for sid in ("230620202317", "230620202042")}


def test_trace_calibration_transfers_to_other_sessions(june):
    cal = june["230620202317"]
    fit = T.calibrate_trace(T.runs_from_session(cal), B.spec_from_session(cal))
    assert fit.eliminated == []
    v = SS.validate(fit.calibrated, june["230620202042"])
    # Measured on the slices: 65.4 % (the full sessions: 77.8 %); four calibration runs give a
    # noisier fit than ten, and two validation runs a noisier figure (the full session's gain
    # is uncertain by +-6-10 points over its six runs). 55 % keeps a margin for round-off.
    assert v["improvement_pct"] > 55.0, v
    own = SS.validate(fit.calibrated, cal)
    assert own["end_after_mm"] < 0.35 * own["end_before_mm"]      # measured 22.7 -> 5.4 mm
    # The fit moves the physical parameters by sub-millimetre amounts, well outside their std.
    d = fit.as_dict()
    assert abs(d["wheelbase"]["value"]) > 5 * d["wheelbase"]["std"]


def test_against_the_reference_baseline(june_full):
    """The outside reference (77 / 85 / 87 %) takes the calibration session's nominal model as
    the baseline of every session; with that baseline the trace fit lands on it."""
    june = june_full
    cal = june["230620202317"]
    nominal = B.spec_from_session(cal)
    fit = T.calibrate_trace(T.runs_from_session(cal), nominal)
    reference = {"230620202042": 77.0, "230620202144": 85.0, "230620202258": 87.0}
    for sid, ref in reference.items():
        v = SS.validate(fit.calibrated, june[sid], cal_nominal=nominal)
        own = SS.validate(fit.calibrated, june[sid], nominal)
        assert v["improvement_vs_cal_nominal_pct"] == pytest.approx(own["improvement_pct"], rel=1e-12)
        # measured 77.8 / 84.8 / 86.8 %; the reference is printed to whole percent (+-0.5) and
        # no plausible wheel geometry beats it by more than 0.41 points (scripts/base_results.py
        # --reference), so 1 point either side holds the fit on the reference's level
        assert abs(v["improvement_vs_cal_nominal_pct"] - ref) < 1.0, (sid, v)
        lo, hi = v["improvement_vs_cal_nominal_ci95_pct"]
        assert lo < ref < hi                  # six runs: the draw of runs spans several points
    # 230620202042 states the calibration session's nominal values: both baselines coincide
    v = SS.validate(fit.calibrated, june["230620202042"], cal_nominal=nominal)
    assert v["end_before_cal_nominal_mm"] == pytest.approx(v["end_before_mm"], rel=1e-12)


@pytest.mark.parametrize("cal_id,val_ids", [
    ("230620202317", ("230620202042", "230620202144", "230620202258")),
    ("231220200029", ("231220200040", "231220200045", "231220200048"))])
def test_both_months_the_chosen_fit_weights_the_end_point_and_ties_umbmark(cal_id, val_ids):
    """Issue 16's figures (docs/base_results.md, ``scripts/base_results.py --months``): chosen
    on the calibration session alone, the trace fit weights the end point 10-30x and lands on
    UMBmark's gains on every validation session. ~10 s a month."""
    if not SQUARE.is_dir():
        pytest.skip("shared OptiOdom data absent")
    cal = read_session(SQUARE / cal_id)
    res = SS.calibrate_session(cal, "trace", diagnose_effects=False)
    um = SS.calibrate_session(cal, "umbmark")
    assert res["setup"]["chosen_on"] == cal_id and res["setup"]["setup"]["end_weight"] >= 10
    for v in val_ids:
        s = read_session(SQUARE / v)
        g, gu = (SS.validate(r["spec"], s)["improvement_pct"] for r in (res, um))
        # measured: June 80.2 / 90.9 / 76.3 % (UMBmark 80.1 / 90.7 / 75.6), December 70.4 /
        # 77.9 / 79.2 % (71.2 / 78.5 / 80.2): within 1.0 point, against +-6-10 points of
        # bootstrap scatter of one session's gain; 1.5 points holds the tie, not a ranking
        assert abs(g - gu) < 1.5, (v, g, gu)


def test_cli_trace_json(optiodom_slices, tmp_path):
    sq = optiodom_slices / "diff" / "square"
    out = tmp_path / "out.json"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"),
                        str(sq / "231220200029"), "--method", "trace", "--json", str(out),
                        "--no-diagnosis", "--validate", str(sq / "231220200048")],
                       capture_output=True, text=True, timeout=120, env=checkout_env())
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


@pytest.mark.parametrize("method,effects", [("umbmark", ["wheelbase", "wheel_diameter"]),
                                            ("straight", ["wheel_diameter", "scale"])])
def test_cli_procedures_name_their_findings(optiodom_slices, tmp_path, method, effects):
    """UMBmark's E_b / E_d and the straight-line F_lat / F_lon as findings, JSON and text."""
    sq = optiodom_slices / "diff" / "square"
    out = tmp_path / "out.json"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"),
                        str(sq / "230620202317"), "--method", method, "--json", str(out)],
                       capture_output=True, text=True, timeout=120, env=checkout_env())
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert [f["effect"] for f in res["findings"]] == effects
    for f in res["findings"]:
        assert f"finding: {f['effect']} wheel={f['wheel']}" in r.stdout
        assert {"value", "unit", "gain_mm", "gain_pct", "evidence"} <= set(f)
    wd = next(f for f in res["findings"] if f["effect"] == "wheel_diameter")
    # the right wheel (spec wheel 1) is the smaller one in every June session (E_d < 1):
    # measured -0.088 mm (umbmark) / -0.041 mm (straight) on the slice
    assert wd["wheel"] == 1 and -0.3e-3 < wd["value"] < 0
    # the corrections' gains add up to the calibration runs' own gain (sequential)
    own = res["calibration"]
    assert sum(f["gain_mm"] for f in res["findings"]) == pytest.approx(
        own["end_before_mm"] - own["end_after_mm"], rel=1e-9)
    if method == "umbmark":
        assert res["findings"][0]["evidence"]["E_b"] == res["factors"]["E_b"]
    else:
        assert res["not_measured"][0]["effect"] == "wheelbase"


def test_cli_bad_session(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "calibrate_base.py"), str(tmp_path),
                        "--method", "trace"], capture_output=True, text=True, timeout=60, env=checkout_env())
    assert r.returncode == 2 and "metadata file missing" in r.stderr


def test_every_differential_method_on_the_june_squares(june):
    """calibrate_session with each method on 230620202317, validated on 230620202042 (slices)."""
    cal = june["230620202317"]
    gains = {}
    for method in ("umbmark", "straight", "trace"):
        res = SS.calibrate_session(cal, method, diagnose_effects=False)
        gains[method] = SS.validate(res["spec"], june["230620202042"])["improvement_pct"]
        if method == "trace":
            # chosen on the calibration runs alone, and the JSON says so
            assert res["setup"]["chosen_on"] == "230620202317" and res["setup"]["scores"]
            assert res["setup"]["setup"]["mode"] == "path"
        if method == "straight":
            assert res["variant"]["deviation"] == "heading"
            assert res["wheelbase_m"] == cal.wheelbase_m          # a straight line cannot see it
    # measured on the slices: umbmark 80.1, straight (heading) 59.4, trace 80.2 % (its setup
    # chosen by CV on the four calibration runs: path residuals with the end point weighted
    # 30, crab and offset; the path residuals of the module defaults give 65.4 %); full
    # sessions 80.1 / 76.5 / 80.2 %. With the chord angle of "Calibration of wheeled mobile
    # robots with differential drive mechanisms: an experimental approach" the straight method
    # made the full June squares worse (-148 %), so 50 % on every method keeps the variants apart
    for method, g in gains.items():
        assert g > 50.0, (method, g)


def test_diagnosis_runs_with_the_residual_chosen_on_the_calibration_session(june, monkeypatch):
    """No figure rests on the trace module's defaults (picked on the June validation squares):
    the diagnosis gets the heading weight chosen by its own held-out path RMS on the calibration
    runs (tuning.diagnosis_residual), and the clocks are aligned before either sees the runs."""
    from manipcal.mobile import diagnose as DG
    from manipcal.mobile import tuning as TU

    seen = {}

    def record(runs, spec, **kw):
        seen.update(kw, names=[r.name for r in runs])
        return DG.Diagnosis([], [], [], None, 0.0, 0.0)

    setup = TU.TraceSetup("path", 1.0, end_weight=3.0)
    monkeypatch.setattr(SS, "diagnose", record)
    # the fit's selection is tested elsewhere (test_base_tuning); a fixed one keeps this fast
    monkeypatch.setattr(TU, "select_setup", lambda runs, spec: TU.Selection(setup, [], "stub", 2))
    res = SS.calibrate_session(june["230620202317"], "trace")
    chosen = res["diagnosis_residual"]
    assert chosen["chosen_on"] == "230620202317" and set(chosen["scores"]) == {"0", "0.1", "1"}
    assert seen["heading_weight"] == chosen["heading_weight"] == float(
        min(chosen["scores"], key=chosen["scores"].get))
    # the path's residual, whatever the fit's end weight (3 here): the diagnosis explains the path
    assert seen["end_weight"] == 1.0 and seen["window"] == TU.WINDOW and seen["mode"] == "path"
    assert len(seen["names"]) == 4 and set(res["clock_lags_ms"]) == {r.name for r in june["230620202317"].runs}
    # measured on the slice: -23 to +25 ms, none beyond one sample (50 ms)
    assert res["clock_aligned_runs"] == []


def test_validate_reports_radial_error_statistics(june):
    s = june["230620202042"]
    cal = T.calibrate_trace(T.runs_from_session(june["230620202317"]),
                            B.spec_from_session(june["230620202317"])).calibrated
    v = SS.validate(cal, s)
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
    assert v["stats_after"]["skewness_z"] is None      # two runs: no z score (n >= 4)


def test_umbmark_and_straight_refuse_an_omni_base(optiodom_slices):
    s = read_session(optiodom_slices / "omni3" / "square" / "221220201934")
    for method in ("umbmark", "straight"):
        with pytest.raises(CalibrationError, match=r"needs a differential drive"):
            SS.calibrate_session(s, method)


def test_omni3_trace_fits_the_tracked_point_not_mounting_angles(optiodom_slices):
    """The omni3 mocap body sits ~4 cm off the wheels' centre; fitted mounting angles fake it.
    On the slices (4 calibration runs, 2 validation runs)."""
    folder = optiodom_slices / "omni3" / "square"
    cal, other = read_session(folder / "221220201934"), read_session(folder / "221220201953")
    nom = B.spec_from_session(cal)
    runs = T.runs_from_session(cal)
    fit = T.calibrate_trace(runs, nom)
    d = fit.as_dict()
    # measured (-34.2, -27.0) mm on the slice (full session (-29.5, -27.5) mm), std ~0.5 mm:
    # tens of sigma from zero
    assert np.hypot(d["ref_x"]["value"], d["ref_y"]["value"]) > 0.02
    mounts = T.calibrate_trace(runs, nom, T.physical_mask(nom, omni_mount=True))
    g_new = SS.validate(fit.calibrated, other)["improvement_pct"]
    g_old = SS.validate(T.calibrate_trace(runs, nom, T.physical_mask(nom, omni_mount=True) &
                                         ~B.param_space(nom).mask("reference_offset")).calibrated,
                       other)["improvement_pct"]
    # measured on the slices 87.1 % against 78.2 % with mounting angles in place of the offset
    # (full sessions 81.5 / 69.2 %); own runs 19.7 mm mean end error (full: 27.7 mm)
    assert g_new > 75.0 and g_new > g_old + 6.0, (g_new, g_old)
    assert SS.validate(fit.calibrated, cal)["end_after_mm"] < 30.0
    assert mounts.fit.rss <= fit.fit.rss * (1 + 1e-9)     # more parameters fit at least as well


def test_omni3_diagnosis_names_the_tracked_point_offset():
    """With reference_offset among its default candidates the base diagnosis names what the
    omni3 trace calibration fits: the mocap body ~4 cm off the wheels' centre (and the third
    wheel's mounting angle). As a session calibration runs it: clocks aligned, the residual
    chosen on this calibration session (tuning.diagnosis_residual: heading weight 0 here).
    ~30 s. Full session only: on the four-run slice the jackknife over four folds is too wide
    for the 4-sigma rule and nothing is named."""
    from manipcal.mobile import clocks as C
    from manipcal.mobile import tuning as TU
    from manipcal.mobile.diagnose import diagnose

    folder = OPTIODOM / "omni3" / "square" / "221220201934"
    if not folder.is_dir():
        pytest.skip("shared OptiOdom data absent")
    s = read_session(folder)
    nom = B.spec_from_session(s)
    runs = C.align_clocks(T.runs_from_session(s, nom))[0]
    res = TU.diagnosis_residual(runs, nom)
    d = diagnose(runs, nom, **{k: res[k] for k in ("mode", "window", "heading_weight", "end_weight")})
    named = {f["effect"]: f for f in d.findings}
    assert set(named) == {"wheel_mount_angle", "reference_offset"}, d.findings
    # measured (-27.7, -33.5) mm, 43 mm from the centre (the trace fit: (-29.5, -27.5), 40 mm);
    # its jackknife std is ~0.5 mm, so 30 mm is far below either and far from zero
    assert np.hypot(*named["reference_offset"]["value"]) > 0.03
    assert named["wheel_mount_angle"]["wheel"] == 3
    # the self-check the session report runs: each effect's CV before it is the one after the one
    # before, the last one's after is the final figure (one number per model, on real data)
    from manipcal.diagnosis.selfcheck import check_base_findings

    cv = {"nominal": d.cv_nominal_mm, "final": d.cv_final_mm}
    assert check_base_findings(d.findings, cv) == {"ok": True, "compared": 2 * len(d.findings) + 1}


def test_the_base_self_check_refuses_a_chain_that_contradicts_itself():
    from manipcal.errors import SelfCheckError
    from manipcal.diagnosis.selfcheck import check_base_findings

    f = [{"effect": "wheel_diameter", "gain_mm": 2.0, "evidence": {"cv_before_mm": 10.0, "cv_after_mm": 8.0}},
         {"effect": "wheelbase", "gain_mm": 3.0, "evidence": {"cv_before_mm": 8.0, "cv_after_mm": 5.0}}]
    assert check_base_findings(f, {"nominal": 10.0, "final": 5.0})["ok"]
    with pytest.raises(SelfCheckError, match="final CV error 4.9"):
        check_base_findings(f, {"nominal": 10.0, "final": 4.9})
    f[1]["evidence"]["cv_before_mm"] = 7.0
    with pytest.raises(SelfCheckError, match="wheelbase: its CV error before 7"):
        check_base_findings(f, {"nominal": 10.0, "final": 5.0})


def test_evidence_plots_show_the_runs_the_diagnosis_saw(monkeypatch, tmp_path):
    """The evidence of a finding is drawn on the runs the diagnosis was run on: clocks aligned
    (December's run-02 cut by 2 samples, its ground truth 1.2 samples ahead). The plots were
    drawn on the session's runs as recorded."""
    if not SQUARE.is_dir():
        pytest.skip("shared OptiOdom data absent")
    import manipcal.report.html as RH
    import manipcal.viz.arm as V
    from manipcal.cli import base as MC
    from manipcal.mobile import clocks as C
    from manipcal.report import evidence_base as EB

    real = SS.calibrate_session
    used = {}

    def calibrate(session, method, spec=None, **kw):     # fast: no CV, no diagnosis, one finding
        res = real(session, method, spec, **{**kw, "tune": False, "diagnose_effects": False})
        used["runs"] = C.align_clocks(T.runs_from_session(session, res["nominal"]))[0]
        res["findings"] = [{"effect": "wheelbase", "wheel": None, "value": 1e-3, "unit": "m",
                            "evidence": {}, "gain_mm": 1.0}]
        return res

    seen = {}
    monkeypatch.setattr(SS, "calibrate_session", calibrate)
    monkeypatch.setattr(EB, "write_base_evidence", lambda folder, runs, *a, **k: seen.setdefault("runs", runs) and [])
    monkeypatch.setattr(V, "plot_base_paths", lambda *a, **k: None)
    monkeypatch.setattr(V, "plot_end_points", lambda *a, **k: None)
    monkeypatch.setattr(RH, "write_base_report_html", lambda folder, *a, **k: folder / "report.html")
    from manipcal.__main__ import main
    assert main(["base", str(SQUARE / "231220200029"), "--plots", str(tmp_path / "p")]) == 0
    lengths = [len(r.pose) for r in seen["runs"]]
    assert lengths == [len(r.pose) for r in used["runs"]], lengths
    assert lengths[1] == len(read_session(SQUARE / "231220200029").runs[1].pose) - 2
