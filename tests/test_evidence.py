"""Evidence plots (issue 19): every physical finding's plot can fail a test.

The plot of a finding shows, against the effect's driver, the joint-angle change that explains
what the selected model *without* the effect leaves at each pose (the points) and the change the
fitted effect makes (the curve); the CSV beside it holds the plotted data (manipcal.evidence).
Here a compliance is hidden in a simulated iiwa (manipcal.simulate.hidden_effect_scenario: 0.3 mm
at the joint's typical lever arm, 0.01 mm tracker noise per axis, 2 urad joint jitter, true masses
+-15 % off the URDF's), the default pipeline runs, and the CSV is read back.
"""
import csv

import numpy as np
import pytest

from manipcal.pipeline import run_calibrate
from manipcal.simulate import IIWA_HIDDEN_JOINTS, TRACKER_NOISE_M, SimSpec, hidden_effect_scenario, simulate
from manipcal.tracker import TrackerData


def tracker_data(cols, n):
    return TrackerData(q=cols["q"], p=cols["p"], station=np.array(["0"] * n), temp_c=cols["temp_c"], rot=None,
                       direction=cols["direction"], source="sim", rows=np.arange(1, n + 1))


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    get = lambda k: np.array([float(r[k]) for r in rows])   # noqa: E731
    return {k: get(k) for k in ("driver", "point", "fitted", "noise_per_m")}, np.array([r["split"] for r in rows])


@pytest.mark.parametrize("seed", [21, 22])
def test_hidden_compliance_points_lie_on_the_fitted_line(iiwa, tmp_path, seed):
    joint, spec = hidden_effect_scenario(iiwa, "compliance", seed, joints=IIWA_HIDDEN_JOINTS["compliance"])
    cols, _ = simulate(iiwa, spec)
    res = run_calibrate(iiwa, tracker_data(cols, spec.n_poses), tmp_path, seed=seed)
    found = [f for f in res.report["findings"] if f["effect"] == "compliance" and f["joint"] == joint]
    assert found, [(f["effect"], f["joint"]) for f in res.report["findings"]]
    f = found[0]
    assert f["evidence_plot"] == f"evidence_compliance_{joint}.png" and (tmp_path / f["evidence_plot"]).is_file()
    assert f"]({f['evidence_plot']})" in (tmp_path / "report.md").read_text()
    d, split = read_csv(tmp_path / f["evidence_csv"])
    assert set(split) <= {"train", "held out", "outlier"} and (split == "held out").sum() == 100
    ok = split != "outlier"
    # the points scatter about the curve by the tracker noise along the joint's direction divided
    # by the lever arm (noise_per_m = 1 / lever): a sag moving the point by 0.3 mm against
    # 0.01 mm noise gives a signal-to-noise ratio near 30, a correlation of 1 / sqrt(1 + 1/30^2)
    # = 0.9994; 0.99 leaves room for poses near the joint's axis (short lever arms)
    r = np.corrcoef(d["point"][ok], d["fitted"][ok])[0, 1]
    assert r > 0.99, r
    # In metres at the point ((point - fitted) * lever) the deviation is the selected model's
    # residual along the joint's direction: one axis of the 0.01 mm noise, plus the 2 urad joint
    # jitter at a <= 1.3 m lever arm (2.6 um), the mass scatter the model leaves and, on held-out
    # poses, the prediction error of a 35-46 parameter fit on 300 poses (1.05-1.1x the noise):
    # RMS below 1.5x the noise per axis.
    dev_m = (d["point"] - d["fitted"]) / d["noise_per_m"]
    for part in ("train", "held out"):
        rms = np.sqrt(np.mean(dev_m[split == part] ** 2))
        assert rms < 1.5 * TRACKER_NOISE_M, (part, rms)
    # the fitted line is the sag: minus the compliance times the URDF torque (the stiffness part),
    # bent by the mass part where the model holds one (the simulated masses scatter +-15 %, so
    # the sag's slope against the URDF torque may differ from the stiffness alone by that much;
    # measured 1-6 %)
    c = f["value"]
    slope = np.polyfit(d["driver"][ok], d["fitted"][ok], 1)[0]
    assert slope == pytest.approx(-c, rel=0.15)


def test_geometric_only_data_has_no_compliance_evidence(iiwa, tmp_path):
    spec = SimSpec(n_poses=400, seed=31)
    cols, _ = simulate(iiwa, spec)
    res = run_calibrate(iiwa, tracker_data(cols, spec.n_poses), tmp_path, seed=31)
    assert not [f for f in res.report["findings"] if f.get("evidence_plot")]
    assert not [p.name for p in tmp_path.glob("evidence_*") if not p.name.startswith("evidence_geometry.")]
    # the geometry as a whole has its plot: its points on the diagonal (0.2 mm random errors of
    # every placement component against 0.01 mm noise along one direction)
    ge = res.report["geometry_evidence"]
    d, split = read_csv(tmp_path / ge["csv"])
    assert ge["plot"] == "evidence_geometry.png" and (tmp_path / ge["plot"]).is_file()
    assert np.sqrt(np.mean((d["point"] - d["fitted"]) ** 2)) < 1.5 * TRACKER_NOISE_M


# a seed per effect (the first of each effect's seeds in test_diagnose_hidden): the joints drawn
# are 2, 1 and 5, where one seed for all (21) put transmission and backlash both on joint 2
@pytest.mark.parametrize("effect, seed", [("transmission", 11), ("backlash", 51), ("thermal", 41)])
def test_other_hidden_effects_points_lie_on_the_fitted_curve(iiwa, tmp_path, effect, seed):
    joint, spec = hidden_effect_scenario(iiwa, effect, seed, joints=IIWA_HIDDEN_JOINTS[effect])
    cols, _ = simulate(iiwa, spec)
    res = run_calibrate(iiwa, tracker_data(cols, spec.n_poses), tmp_path, seed=seed)
    f = next(f for f in res.report["findings"] if f["effect"] == effect and f["joint"] == joint)
    d, split = read_csv(tmp_path / f["evidence_csv"])
    ok = split != "outlier"
    # the weakest signal, thermal growth over 15 K, spreads the points by ~8x the 0.01 mm noise:
    # a correlation of 1 / sqrt(1 + 1/8^2) = 0.992
    assert np.corrcoef(d["point"][ok], d["fitted"][ok])[0, 1] > 0.98
    # as for the compliance: one axis of the tracker noise at the point, 1.5x for the held-out
    # prediction error and the jitter
    dev_m = (d["point"] - d["fitted"]) / d["noise_per_m"]
    assert np.sqrt(np.mean(dev_m[ok] ** 2)) < 1.5 * TRACKER_NOISE_M
    if effect == "backlash":   # two groups, the fitted value +-b on each
        assert set(d["driver"][ok]) == {-1.0, 1.0}
        b = np.abs(d["fitted"][ok])
        assert np.ptp(b) < 1e-12 * b.max() and np.allclose(d["fitted"][ok] * d["driver"][ok], b)
        # the finding's value is from the fit where it was named, the plot the selected model's
        # final fit (robust weights and prior weight re-chosen at the end): a few % apart at most
        assert b[0] == pytest.approx(abs(f["value"]), rel=0.05)
