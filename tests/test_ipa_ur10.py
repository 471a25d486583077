"""The real UR10 of the IPA laser-tracker set (docs/ur10_findings.md).

* Always: the committed slices (tests/data/ipa_slice_C.csv, 150 poses of series C;
  ipa_slice_B.csv, 80 poses of series B, same tracker station C): calibrating on the C slice
  must predict the B poses, a different region of the workspace, clearly better than the
  nominal model, and the joint-2 compliance must be what carries it there.
* When /work/shared is present: the full series, 300 random poses of C for training as in
  benchmarks/ipa_ur10.py: the held-out figures of the benchmark (with margins), and the
  structure of the residual that holds C at ~0.44 mm (a function of q1 and q2, not of time).
"""
from pathlib import Path

import numpy as np
import pytest
from sklearn.model_selection import KFold, cross_val_predict
from sklearn.neighbors import KNeighborsRegressor

from manipcal.arm.calibration import Calibration
from manipcal.io.ipa import import_ipa
from manipcal.arm.learned import base_residual
from manipcal.pipeline.run import poses_from_data, run_calibrate
from manipcal.arm.robot import load_robot
from manipcal.io.tracker import read_tracker_csv

HERE = Path(__file__).resolve().parent
IPA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ipa-robot-accuracy"


@pytest.fixture(scope="module")
def ur10():
    return load_robot("ur10", "tool0")


def read(robot, path):
    return read_tracker_csv(path, robot.n_joints, robot.lower, robot.upper)


def fit(robot, data, out, effects, orientation=False) -> tuple[Calibration, Calibration]:
    """Nominal and the model of ``effects``, both fitted on all of ``data``."""
    res = run_calibrate(robot, data, out, effects=effects, test_fraction=0.0, plots=False, orientation=orientation)
    nominal, sel = res.diagnosis.steps[0], res.diagnosis.steps[-1]
    return Calibration(nominal.model, nominal.x), Calibration(sel.model, sel.x)


def mean_error_mm(cal: Calibration, data) -> float:
    p = cal.predict(data.q, station=data.station)
    return float(np.linalg.norm(p - data.p, axis=1).mean() * 1e3)


@pytest.fixture(scope="module")
def slices(ur10, tmp_path_factory):
    """The slices and the calibrations fitted on the C slice: nominal, geometry, + compliance@2."""
    C, B = read(ur10, HERE / "data" / "ipa_slice_C.csv"), read(ur10, HERE / "data" / "ipa_slice_B.csv")
    tmp = tmp_path_factory.mktemp("slices")
    nominal, geo = fit(ur10, C, tmp / "g", "geometry")
    _, comp = fit(ur10, C, tmp / "c", "geometry,compliance@2")
    return C, B, nominal, geo, comp


def test_slice_calibration_predicts_series_b(slices):
    C, B, nominal, geo, comp = slices
    b_nom, b_geo, b_comp = (mean_error_mm(c, B) for c in (nominal, geo, comp))
    # measured: nominal 1.73 mm, geometry 1.56, geometry + compliance@2 1.03 on the 80 B poses.
    # B lies outside C's range of q2 (C: -186..-90 deg, B: -138..5): only a model of the sag
    # extrapolates there, so the compliance must remove a third of the geometric model's error
    # (the 20 % asked leaves room for a different slice), and the whole a clear share of the
    # nominal error (0.60 measured, 0.75 asked).
    assert b_comp < 0.75 * b_nom, (b_nom, b_comp)
    assert b_comp < 0.8 * b_geo, (b_geo, b_comp)
    # the compliance is physical: the arm sags (positive compliance), 1e-5..2e-5 rad/(N m) on the
    # full data (stiffness 50-100 kN m/rad)
    sl = dict(zip([e.label for e in comp.model.effects], comp.model.effect_slices()))
    assert 3e-6 < comp.x[sl["compliance@2"]][0] < 5e-5


def test_slice_orientations_help_extrapolation(ur10, slices, tmp_path):
    C, B, _, _, pos = slices
    _, ori = fit(ur10, C, tmp_path / "o", "geometry,compliance@2", orientation=True)
    # measured 1.03 -> 0.87 mm on B: the probe orientations fix the rotational error parameters
    # that C's positions leave loose; 0.95 asks for a gain well above the slices' sampling noise
    # (the same comparison on the full data: 0.82 -> 0.64 mm)
    assert mean_error_mm(ori, B) < 0.95 * mean_error_mm(pos, B)


@pytest.fixture(scope="module")
def full(ur10, tmp_path_factory):
    if not IPA.is_dir():
        pytest.skip(f"{IPA} is absent: full IPA checks skipped")
    tmp = tmp_path_factory.mktemp("ipa")
    import_ipa(IPA / "Series_C" / "measurements_random_poses.csv", tmp / "C.csv")
    import_ipa(IPA / "Series_B" / "measurements_joint_configurations.csv", tmp / "B.csv", station="C")
    C, B = read(ur10, tmp / "C.csv"), read(ur10, tmp / "B.csv")
    train = np.sort(np.random.default_rng(0).choice(C.n, 300, replace=False))  # the benchmark's draw
    held = np.setdiff1d(np.arange(C.n), train)
    nominal, geo = fit(ur10, C.subset(train), tmp / "g", "geometry")
    return C, B, train, held, tmp, nominal, geo


def test_full_series_heldout(ur10, full):
    C, B, train, held, tmp, nominal, geo = full
    _, best = fit(ur10, C.subset(train), tmp / "o", "geometry,compliance@2", orientation=True)
    Ch = C.subset(held)
    # benchmarks/ipa_ur10.py, seed 0: nominal C 0.908 / B 1.814; geometry 0.442 / 1.415;
    # geometry + compliance@2 with orientations 0.437 / 0.639. C is a 2,473-pose mean (its
    # sampling error ~0.005 mm): 0.02 mm margins. B varies with the draw (0.50-0.64 over five):
    # 0.75 is the upper end with margin, and still half the geometric model's error.
    assert mean_error_mm(nominal, Ch) == pytest.approx(0.908, abs=0.02)
    assert mean_error_mm(geo, Ch) < 0.46
    assert mean_error_mm(best, Ch) < 0.46
    assert mean_error_mm(geo, B) > 1.2
    assert mean_error_mm(best, B) < 0.75


def test_full_series_residual_is_a_function_of_q1_q2(ur10, full):
    """What holds C at 0.44 mm: a ripple of joints 1 and 2, not drift, not noise."""
    C, _, train, held, tmp, _, geo = full
    Ch = C.subset(held)
    poses, _ = poses_from_data(Ch, geo.model.stations)
    r = base_residual(geo.model, geo.x, poses, Ch.p) * 1e3  # (N, 3) mm
    e0 = np.linalg.norm(r, axis=1).mean()

    def knn(X):
        X = (X - X.mean(0)) / X.std(0)
        pred = cross_val_predict(KNeighborsRegressor(8, weights="distance"), X, r,
                                 cv=KFold(5, shuffle=True, random_state=0))
        return np.linalg.norm(r - pred, axis=1).mean()

    # measured: 0.442 mm -> 0.241 from (q1, q2) nearest neighbours; 0.482 from q3 alone (no
    # information: kNN only adds its own noise). The residual is a smooth function of q1, q2.
    assert knn(Ch.q[:, :2]) < 0.7 * e0
    assert knn(Ch.q[:, 2:3]) > 0.95 * e0
    # and not of time: consecutive rows of the file (measurement order) are uncorrelated
    # (measured +0.009; |corr| < 0.1 is far from the 0.64 of neighbours in joint space)
    rows = Ch.rows
    nxt = np.flatnonzero(np.isin(rows + 1, rows))
    idx = np.searchsorted(rows, rows[nxt] + 1)
    corr = np.mean([np.corrcoef(r[nxt, k], r[idx, k])[0, 1] for k in range(3)])
    assert abs(corr) < 0.1
