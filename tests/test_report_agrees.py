"""The report agrees with itself: one number per model, on robots spread over the family.

Each decision's figures (CV error, extrapolation score of the models before and after) are the
models table's figures for the same models, the held-out column is what the calibration's
``predict`` gives, and the learning curve's 100 % point is the held-out figure. The default run
checks this itself (:mod:`manipcal.diagnosis.selfcheck`) and refuses to write a report that fails; these
tests run it over simulated robots of the family and check the same figures again from outside.
"""
import json

import numpy as np
import pytest

from manipcal.diagnosis.search import cv_standard_error
from manipcal.errors import SelfCheckError
from manipcal.pipeline.run import run_calibrate
from manipcal.arm.robot import load_robot
from manipcal.diagnosis.selfcheck import RTOL, check_learning_curve, check_report
from manipcal.arm.simulate import SimSpec, simulate
from manipcal.io.tracker import TrackerData

N_FAMILY = 30


def family_spec(robot, seed: int) -> tuple[SimSpec, int, bool]:
    """A robot of the family: 1-3 compliant joints (5e-6 to 3e-5 rad/(N m)), link masses off by
    up to 30 %, geometry 0.2-1 mm / mrad, joint offsets up to 2 mrad, gear harmonics on one
    joint in three; training poses from 20 to 150 (the CI's share of the family's 20-800: the
    benchmark benchmarks/stability.py runs it all), random or planned. ``(spec, n, planned)``."""
    rng = np.random.default_rng(5000 + seed)
    k = int(rng.integers(1, 4))
    joints = sorted(rng.choice([2, 4, 6], size=k, replace=False).tolist())
    comp = {int(j): float(np.exp(rng.uniform(np.log(5e-6), np.log(3e-5)))) for j in joints}
    geo = float(rng.uniform(2e-4, 1e-3))
    offsets = {j: float(rng.uniform(-2e-3, 2e-3)) for j in range(2, robot.n_joints)}
    trans = {int(rng.integers(1, robot.n_joints + 1)): 5e-5} if rng.uniform() < 1 / 3 else {}
    n = int(rng.choice([20, 30, 50, 100, 150]))
    planned = bool(n <= 30 and rng.uniform() < 0.4)
    spec = SimSpec(n_poses=n, seed=seed, geometry_m=geo, geometry_rad=geo, compliance=comp, joint_offset=offsets,
                   transmission=trans, mass_scatter=float(rng.uniform(0.0, 0.3)))
    return spec, n, planned


def family_data(robot, seed: int) -> TrackerData:
    spec, n, planned = family_spec(robot, seed)
    cols, _ = simulate(robot, spec)
    if planned:
        from manipcal.arm.plan import make_plan

        cols, _ = simulate(robot, spec, q=make_plan(robot, n, seed=seed).q)
    return TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                       direction=cols["direction"], source=f"family{seed}.csv", rows=np.arange(1, n + 1))


def _agree(a: float, b: float) -> bool:
    # one computation printed twice: round-off apart (1e-12); the self-check's own tolerance
    return abs(a - b) <= RTOL * max(abs(a), abs(b))


def assert_agrees(report: dict) -> int:
    """Every full-fit decision's figures are its models' rows; returns how many were compared."""
    rows = {m["name"]: m for m in report["models"]}
    n = 0
    for d in report["decisions"]:
        if d["figures"] != "full fit":
            continue
        if d["status"] != "left out":
            assert d["model_after"] in rows, d
        for side, key, col in (("model_before", "cv_before_mm", "cv_mean_mm"),
                               ("model_after", "cv_after_mm", "cv_mean_mm"),
                               ("model_before", "extrapolation_before_mm", "extrapolation_cv_mm"),
                               ("model_after", "extrapolation_after_mm", "extrapolation_cv_mm")):
            if d[side] in rows and d[key] is not None:
                assert _agree(d[key], rows[d[side]][col]), (d["effect"], key, d[key], rows[d[side]][col])
                n += 1
        assert d["cv_before_mm"] is not None and d["f_test_p"] is not None or d["effect"] != "geometry"
    return n


@pytest.fixture(scope="module")
def iiwa7():
    return load_robot("iiwa7")


@pytest.mark.parametrize("seed", range(N_FAMILY))
def test_default_report_agrees_with_itself_over_the_family(iiwa7, seed, tmp_path):
    data = family_data(iiwa7, seed)
    res = run_calibrate(iiwa7, data, tmp_path, plots=False, test_fraction=0)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["self_check"]["ok"] and rep["self_check"]["compared"] >= 2
    # the decisions that took the model there rest on its figures: at least the geometry's
    assert assert_agrees(rep) >= 2
    # the prior and noise the report quotes are the selected model's own
    assert rep["prior"]["scale_sigmas"] == res.diagnosis.selected.state.prior_scale
    assert rep["prior"]["noise_sigma_mm"] == pytest.approx(res.diagnosis.selected.state.sigma_m * 1e3, rel=1e-12)
    assert "standard error" in rep["rule"]["ties"]
    # every pose in training: calibration.json holds the model the report scores, not a refit of it
    from manipcal.arm.calibration import Calibration

    sel = res.diagnosis.selected
    kw = dict(station=data.station, direction=data.direction)
    gap = np.abs(res.calibration.predict(data.q, **kw) - Calibration(sel.model, sel.x).predict(data.q, **kw)).max()
    # the fit restarted at its optimum: the final fit's own identifiability may free a column the
    # diagnosis held (seed 0: 1.04 um); a tenth of the tracker noise (10 um per axis) bounds it.
    # Before the final fit kept the step's state it moved by the noise re-read from its residuals
    # (planned iiwa, 20 poses: 1.38x -> 1.43x the noise floor)
    assert gap < 1e-5


def test_held_out_and_learning_curve_agree_with_the_table(iiwa7, tmp_path):
    """With poses held out and plots: the held-out column is predict's, and the learning curve's
    100 % point of every model is that model's held-out figure."""
    spec = SimSpec(n_poses=160, seed=4, compliance={2: 1.5e-5, 4: 2e-5})
    cols, _ = simulate(iiwa7, spec)
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                       direction=cols["direction"], source="sim.csv", rows=np.arange(1, 161))
    run_calibrate(iiwa7, data, tmp_path, plots=True)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["self_check"]["ok"] and rep["self_check"]["learning_curve"] == len(rep["models"])
    assert_agrees(rep)
    lc = np.genfromtxt(tmp_path / "learning_curve.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    table = {m["name"]: m["test_mean_mm"] for m in rep["models"]}
    full = [r for r in lc if float(r["share"]) == 1.0 and r["model"] in table]
    assert len(full) == len(rep["models"])
    for r in full:
        assert _agree(float(r["heldout_mean_mm"]), table[r["model"]])


def _report(cv_before=1.0, cv_after=0.5, table_after=0.5, test_mean=0.6):
    return {"selected": "b",
            "models": [{"name": "a", "cv_mean_mm": 1.0, "extrapolation_cv_mm": 1.2, "test_mean_mm": 1.1},
                       {"name": "b", "cv_mean_mm": table_after, "extrapolation_cv_mm": 0.7, "test_mean_mm": test_mean}],
            "decisions": [{"effect": "x", "status": "named", "figures": "full fit", "model_before": "a",
                           "model_after": "b", "cv_before_mm": cv_before, "cv_after_mm": cv_after,
                           "extrapolation_before_mm": 1.2, "extrapolation_after_mm": 0.7}]}


def test_self_check_refuses_a_report_that_contradicts_itself():
    assert check_report(_report(), predicted_mean_mm=0.6) == {"ok": True, "compared": 5}
    # the contradiction of the issue: a decision at 0.9432 mm for a model the table has at 0.0779
    with pytest.raises(SelfCheckError, match="cv_after_mm 0.9432"):
        check_report(_report(cv_after=0.9432, table_after=0.0779))
    # within round-off is one number; 2 % apart (the rule's gain) is two
    check_report(_report(cv_after=0.5 * (1 + RTOL / 10)))
    with pytest.raises(SelfCheckError, match="held-out"):
        check_report(_report(), predicted_mean_mm=0.6 * 1.02)
    with pytest.raises(SelfCheckError, match="not in the models table"):
        rep = _report()
        rep["decisions"][0]["model_after"] = "c"
        check_report(rep)
    with pytest.raises(SelfCheckError, match="learning curve"):
        check_learning_curve(_report(), [{"model": "b", "share": 1.0, "heldout_mean_mm": 0.65}])


def test_a_self_check_failure_is_a_bug_exit_3_and_no_report(iiwa7, tmp_path, monkeypatch):
    """The command line reports a contradiction as an internal error (exit 3), writes nothing."""
    from manipcal import __main__ as cli_main
    from manipcal.pipeline import run as pipeline

    def broken(report, predicted_mean_mm=None):
        raise SelfCheckError("the report would contradict itself: test")

    monkeypatch.setattr(pipeline, "check_report", broken)
    spec = SimSpec(n_poses=40, seed=2)
    cols, _ = simulate(iiwa7, spec)
    csv = tmp_path / "t.csv"
    csv.write_text("q1,q2,q3,q4,q5,q6,q7,x,y,z\n" + "\n".join(
        ",".join([*(repr(float(v)) for v in q), *(repr(float(v)) for v in p * 1e3)]) for q, p in zip(cols["q"], cols["p"]))
        + "\n")
    out = tmp_path / "out"
    code = cli_main.main(["calibrate", str(csv), "--urdf", "iiwa7", "--no-plots", "--out", str(out)])
    assert code == 3
    assert not out.exists() or not any(out.iterdir())


def test_cv_standard_error_is_cluster_robust_over_the_fold_blocks():
    """Paired differences alike within 10-pose blocks (drift): the standard error counts blocks,
    not poses; on independent differences both agree with sd / sqrt(n)."""
    rng = np.random.default_rng(0)
    e_old = rng.uniform(0.5, 1.5, 400)
    iid = rng.normal(0, 1e-3, 400)
    se = cv_standard_error(e_old + iid, e_old)
    # 40 blocks: the estimate of sd / sqrt(n) scatters by ~1/sqrt(2 * 40) = 11 %; 30 % is 3 of those
    assert se == pytest.approx(iid.std(ddof=1) / np.sqrt(400), rel=0.3)
    blocky = np.repeat(rng.normal(0, 1e-3, 40), 10)
    # perfectly correlated within blocks: the mean has the scatter of 40 draws, not 400
    assert cv_standard_error(e_old + blocky, e_old) == pytest.approx(blocky[::10].std(ddof=1) / np.sqrt(40), rel=0.05)
    # leave-one-out sizes (below 60 groups): per group; NaN groups (outliers) are not counted
    d = rng.normal(0, 1e-3, 30)
    e_new = e_old[:30] + d
    e_new[3] = np.nan
    ok = np.isfinite(e_new)
    assert cv_standard_error(e_new, e_old[:30]) == pytest.approx(d[ok].std(ddof=1) / np.sqrt(ok.sum()), rel=1e-9)
