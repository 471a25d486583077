"""u95: the radius that holds the measured point with 95 % probability is honest (issue 15).

Simulated iiwas calibrated by the default ``calibrate`` on 100 poses, u95 checked on 600 held-out
poses of the same robot: the share of measured points within their u95 must be 90-99 % (the
issue's band; the binomial standard deviation of a 95 % share on 600 points is 0.9 %).
"""
import json

import numpy as np
import pytest
import scipy.stats

from manipcal.arm.calibration import load_calibration
from manipcal.errors import CalibrationError
from manipcal.pipeline.run import run_calibrate
from manipcal.arm.simulate import SimSpec, simulate
from manipcal.io.tracker import TrackerData
from manipcal.arm.uncertainty import radius_quantile

N_TRAIN, N_TEST = 100, 600


@pytest.mark.parametrize("scale", [(1.0, 1.0, 1.0), (1.0, 0.3, 0.1), (1.0, 1e-3, 1e-3), (1.0, 1.0, 0.0)])
def test_radius_quantile_holds_95_percent(scale):
    """Gaussian errors of isotropic, flat, rank-one and planar covariances: the Welch-Satterthwaite
    radius covers 95 % within 0.5 % (exact for the isotropic and rank-one ones; 200000 draws give a
    sampling sd of 0.05 %)."""
    rng = np.random.default_rng(0)
    R = scipy.stats.special_ortho_group.rvs(3, random_state=1)
    C = R @ np.diag(np.square(scale)) @ R.T * 1e-8
    e = rng.multivariate_normal(np.zeros(3), C, size=200_000)
    r = radius_quantile(C[None])[0]
    assert np.mean(np.linalg.norm(e, axis=1) <= r) == pytest.approx(0.95, abs=0.005)
    if scale == (1.0, 1.0, 1.0):   # isotropic: the chi-square(3) quantile, 7.815 sigma^2
        assert r ** 2 == pytest.approx(scipy.stats.chi2.ppf(0.95, 3) * 1e-8)


def _data(cols, idx):
    return TrackerData(q=cols["q"][idx], p=cols["p"][idx], station=cols["station"][idx], temp_c=cols["temp_c"][idx],
                       rot=None, direction=cols["direction"][idx], source="sim", rows=np.arange(1, len(idx) + 1))


@pytest.fixture(scope="module", params=["compliant", "geometric"])
def calibrated(request, iiwa, tmp_path_factory):
    # compliant: joints 2 and 4 sag ~0.3 mm at their lever (as benchmarks/real_data_diagnosis.py sizes them)
    kw = {"compliance": {2: 1.6e-5, 4: 4e-5}} if request.param == "compliant" else {}
    cols, _ = simulate(iiwa, SimSpec(n_poses=N_TRAIN + N_TEST, seed=7, **kw))
    out = tmp_path_factory.mktemp(request.param)
    res = run_calibrate(iiwa, _data(cols, np.arange(N_TRAIN)), out, test_fraction=0, plots=False)
    return res, cols, out


def test_u95_coverage_is_honest_on_held_out_poses(calibrated):
    res, cols, out = calibrated
    cal = load_calibration(out / "calibration.json")     # what predict --uncertainty reads
    te = np.arange(N_TRAIN, N_TRAIN + N_TEST)
    p = cal.predict(cols["q"][te], direction=cols["direction"][te])
    u = cal.u95(cols["q"][te], direction=cols["direction"][te])
    covered = np.mean(np.linalg.norm(p - cols["p"][te], axis=1) <= u)
    assert 0.90 <= covered <= 0.99, covered
    # the file keeps what u95 needs: the same radii as the calibration in memory (9 digits stored)
    assert np.allclose(u, res.calibration.u95(cols["q"][te], direction=cols["direction"][te]), rtol=1e-6)
    # the noise the fit shows: the simulated tracker's 0.01 mm per axis, 2 urad joint jitter and
    # what the model leaves of the true masses' scatter (measured 1.16e-5 m compliant, seed 7)
    assert 0.9e-5 < cal.uncertainty["sigma_m"] < 1.3e-5


def test_u95_grows_outside_the_fitted_torque_range(calibrated, iiwa):
    """Poses beyond the training poses' joint-2 range: the compliance is extrapolated, and the
    parameter part of u95 grows with the torque lever (never shrinks below the noise part)."""
    res, cols, _ = calibrated
    cal = res.calibration
    q = np.zeros((2, iiwa.n_joints))
    q[1, 1] = np.radians(119.0)          # joint 2 near its limit, the arm nearly horizontal
    u = cal.u95(q)
    sigma = cal.uncertainty["sigma_m"]
    assert np.all(u >= np.sqrt(scipy.stats.chi2.ppf(0.95, 3)) * sigma * (1 - 1e-9))
    assert u[1] > u[0]


class _ConstantResidual:
    """A learned residual model stub: the same offset [m, base frame] at every pose."""

    def __init__(self, offset):
        self.offset = np.asarray(offset, dtype=float)

    def predict(self, q):
        return np.broadcast_to(self.offset, (len(q), 3)).copy()


def test_heldout_u95_scores_the_prediction_with_its_learned_residual(calibrated):
    """heldout_u95 compares what the calibration predicts, learned residual included: points
    measured exactly where it predicts have no error (before, the residual was left out and
    these scored its 1 mm)."""
    import dataclasses

    from manipcal.arm.uncertainty import heldout_u95

    res, cols, _ = calibrated
    cal = dataclasses.replace(res.calibration, learned=_ConstantResidual([1e-3, 0.0, 0.0]))
    te = np.arange(N_TRAIN, N_TRAIN + 20)
    poses = cal.poses(cols["q"][te], None, None, cols["direction"][te])
    p_meas = cal.predict(cols["q"][te], direction=cols["direction"][te])
    check = heldout_u95(cal, poses, p_meas)
    assert check["error_mm"]["max"] < 1e-9        # mm: round-off of the same prediction
    assert check["covered_share"] == 1.0


def test_predict_uncertainty_cli_and_old_files(calibrated, tmp_path):
    from manipcal.__main__ import main

    _, cols, out = calibrated
    poses = tmp_path / "poses.csv"
    poses.write_text("q1,q2,q3,q4,q5,q6,q7\n" + "\n".join(",".join(repr(float(v)) for v in q)
                                                        for q in cols["q"][:5]) + "\n")
    pred = tmp_path / "pred.csv"
    assert main(["predict", str(out / "calibration.json"), str(poses), "--out", str(pred), "--uncertainty"]) == 0
    lines = pred.read_text().splitlines()
    assert lines[0] == "x,y,z,u95_mm" and len(lines) == 6
    assert all(0.0 < float(ln.split(",")[3]) < 1.0 for ln in lines[1:])    # mm: a few 0.01 mm here
    # a version-2 file (no uncertainty section) still loads and predicts; u95 says why not
    d = json.loads((out / "calibration.json").read_text())
    d["version"] = 2
    del d["uncertainty"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(d))
    cal = load_calibration(old)
    cal.predict(cols["q"][:2])
    with pytest.raises(CalibrationError, match="no uncertainty"):
        cal.u95(cols["q"][:2])
    assert main(["predict", str(old), str(poses), "--out", str(tmp_path / "p2.csv"), "--uncertainty"]) == 2
    assert not (tmp_path / "p2.csv").exists()


def test_report_checks_u95_on_the_held_out_poses(iiwa, tmp_path):
    """120 poses: a quarter held out (blocks of 10); report.json, report.md and predictions.csv
    carry u95 of the training-pose fit, report.md checks it against the held-out errors."""
    import csv

    cols, _ = simulate(iiwa, SimSpec(n_poses=120, seed=8, compliance={2: 1.6e-5}))
    res = run_calibrate(iiwa, _data(cols, np.arange(120)), tmp_path, plots=False)
    check = res.report["u95"]
    assert check["n"] == res.calibration.info["n_test_report"] == 30   # no outlier among them
    assert sum(t["n"] for t in check["by_u95"]) == 30
    # 30 points: a 95 % share has a binomial sd of 4 %; 80 % is 3.7 sd below it
    assert 0.8 <= check["covered_share"] <= 1.0
    md = (tmp_path / "report.md").read_text()
    assert "## How far a prediction can be off (u95)" in md and f"{check['covered_share']:.1%}" in md
    with open(tmp_path / "predictions.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    u = np.array([float(r["u95_mm"]) for r in rows])
    assert len(u) == 120 and np.all((u > 0.02) & (u < 0.2))   # mm: ~2.8 x the 0.01 mm noise
