"""Evidence plots (issue 19): every finding's plot, and every other plot, can fail a test.

The plot of a finding shows, against the effect's driver, the joint-angle change that explains
what the selected model *without* the effect leaves at each pose (the points) and the change the
fitted effect makes (the curve); an error frame's plot shows the same as signed tracker-frame
components against the joints that move the frame; the CSV beside each PNG holds the plotted
data (manipcal.report.evidence, manipcal.report.markdown). Here effects are hidden in a simulated iiwa
(manipcal.arm.simulate.hidden_effect_scenario: 0.3 mm at the joint's typical lever arm, 0.01 mm
tracker noise per axis, 2 urad joint jitter, true masses +-15 % off the URDF's; random 0.2 mm /
0.2 mrad geometry), the default pipeline runs, and the CSVs are read back.
"""
import csv
import logging

import numpy as np
import pytest

from manipcal.pipeline.run import run_calibrate
from manipcal.arm.simulate import IIWA_HIDDEN_JOINTS, TRACKER_NOISE_M, SimSpec, hidden_effect_scenario, simulate
from manipcal.io.tracker import TrackerData


def tracker_data(cols, n):
    return TrackerData(q=cols["q"], p=cols["p"], station=np.array(["0"] * n), temp_c=cols["temp_c"], rot=None,
                       direction=cols["direction"], source="sim", rows=np.arange(1, n + 1))


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def read_csv(path, keys=("driver", "point", "fitted", "noise_per_m")):
    rows = read_rows(path)
    get = lambda k: np.array([float(r[k]) for r in rows])   # noqa: E731
    return {k: get(k) for k in keys}, np.array([r["split"] for r in rows])


def check_plots_listed(report, out):
    """Every PNG written is in report.json's ``plots`` with its CSV beside it, and report.md's plot
    section has one line per plot linking both."""
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert sorted(report["plots"]) == pngs
    md = (out / "report.md").read_text().split("## Plots", 1)[1]
    for p in report["plots"]:
        csv_name = report["plot_data"][p]
        assert csv_name == p[:-4] + ".csv" and (out / csv_name).is_file() and read_rows(out / csv_name), p
        assert f"]({p}) data: [{csv_name}]({csv_name})" in md, p


@pytest.mark.parametrize("seed", [21, 22])
def test_hidden_compliance_points_lie_on_the_fitted_line(hidden_compliance_run, seed):
    joint, res, tmp_path = hidden_compliance_run(seed)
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
    check_plots_listed(res.report, tmp_path)


@pytest.mark.parametrize("seed", [21])
def test_error_plots_show_every_model_as_signed_components(hidden_compliance_run, seed):
    _, res, out = hidden_compliance_run(seed)
    models = [m["name"] for m in res.report["models"]]
    # the histogram's data are the report's held-out figures, model by model
    hist = read_rows(out / "error_histogram.csv")
    for m in res.report["models"]:
        e = [float(r["error_mm"]) for r in hist if r["model"] == m["name"]]
        assert len(e) == 100 and np.mean(e) == pytest.approx(m["test_mean_mm"], rel=1e-9), m["name"]
        assert {r["split"] for r in hist} == {"held out"}
    comp = read_rows(out / "residual_components.csv")
    assert list(dict.fromkeys(r["model"] for r in comp)) == models
    sd = {m: np.std([[float(r[k]) for k in ("dx_mm", "dy_mm", "dz_mm")] for r in comp if r["model"] == m], axis=0)
          for m in models}
    # signed components in the tracker frame: the selected model leaves the 0.01 mm tracker noise
    # on every axis (its held-out prediction error adds 1.05-1.1x, the +-15 % mass scatter a
    # little; 100 poses give the sd to +-7 %): 0.8-1.3x the noise. The nominal model leaves the
    # 0.2 mm geometry and the 0.3 mm sag: above 10x on every axis.
    noise_mm = TRACKER_NOISE_M * 1e3
    sel = sd[res.diagnosis.selected.name]
    assert np.all((0.8 * noise_mm < sel) & (sel < 1.3 * noise_mm)), sel
    assert np.all(sd["nominal"] > 10 * noise_mm), sd["nominal"]


def test_no_plot_is_cut_at_its_edge(hidden_compliance_run):
    """The plots are laid out in inches before their one draw (manipcal.report.figlayout), not measured
    by savefig(bbox_inches="tight"): what they draw (labels, titles, legends below the axes)
    stays off the image's edge, where a layout that left it too little room would cut it."""
    from PIL import Image

    _, res, out = hidden_compliance_run(21)
    assert any(p.startswith("evidence_geometry_") for p in res.report["plots"])   # the many-panel plots too
    for name in res.report["plots"]:
        a = np.asarray(Image.open(out / name).convert("L"))
        border = np.concatenate([a[:2].ravel(), a[-2:].ravel(), a[:, :2].ravel(), a[:, -2:].ravel()])
        assert border.min() == 255, name   # the figure's white, untouched


def test_plots_drawn_by_worker_processes_are_those_drawn_in_one(iiwa, tmp_path, monkeypatch, caplog):
    """The plots and the 3-D scene are drawn by forked worker processes while the learning curve is
    refitted (manipcal.report.forked): every PNG and CSV, the report's plot keys and the progress
    messages are those of the run drawn in one process, byte for byte."""
    from manipcal.report.forked import WORKERS_ENV

    joint, spec = hidden_effect_scenario(iiwa, "compliance", 23, joints=IIWA_HIDDEN_JOINTS["compliance"])
    cols, truth = simulate(iiwa, spec)
    data = tracker_data(cols, spec.n_poses)
    runs = {}
    caplog.set_level(logging.INFO, logger="manipcal")   # the run's step messages
    for workers in ("2", "0"):
        monkeypatch.setenv(WORKERS_ENV, workers)
        caplog.clear()
        res = run_calibrate(iiwa, data, tmp_path / workers, seed=23)
        said = [(r.name, r.getMessage()) for r in caplog.records]
        files = sorted(p.name for p in (tmp_path / workers).iterdir() if p.suffix in (".png", ".csv"))
        runs[workers] = res.report, said, {f: (tmp_path / workers / f).read_bytes() for f in files}
    (rep2, said2, files2), (rep0, said0, files0) = runs["2"], runs["0"]
    assert sorted(files2) == sorted(files0) and len(files0) > 10
    for name in files0:
        assert files2[name] == files0[name], name
    for key in ("plots", "plot_data", "findings", "geometry_evidence"):
        assert rep2.get(key) == rep0.get(key), key
    assert said2 == said0 and any("evidence plot" in m for _, m in said0)   # the workers' messages too


def test_a_plot_failing_in_a_worker_fails_the_run_and_leaves_no_output(iiwa, tmp_path, monkeypatch):
    """A plot that fails in a worker process fails the run with its exception; the output folder
    is not left behind (io.output_folder), and no worker outlives the run to write into it."""
    import multiprocessing as mp

    from manipcal.report import evidence as E
    from manipcal.report.forked import WORKERS_ENV

    def broken(*args, **kwargs):
        raise RuntimeError("the frame plot broke")

    joint, spec = hidden_effect_scenario(iiwa, "compliance", 21, joints=IIWA_HIDDEN_JOINTS["compliance"])
    cols, truth = simulate(iiwa, spec)
    monkeypatch.setenv(WORKERS_ENV, "2")
    monkeypatch.setattr(E, "write_frame_evidence_plot", broken)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="the frame plot broke") as info:
        run_calibrate(iiwa, tracker_data(cols, spec.n_poses), out, seed=21)
    assert not out.exists()
    # the plot and scene workers ended and joined by the run itself (the traceback, kept here,
    # keeps the run's frames alive: nothing is left to the garbage collector)
    assert info.traceback and mp.active_children() == []


def test_geometric_only_data_has_no_compliance_evidence(iiwa, tmp_path):
    spec = SimSpec(n_poses=400, seed=31)
    cols, _ = simulate(iiwa, spec)
    res = run_calibrate(iiwa, tracker_data(cols, spec.n_poses), tmp_path, seed=31)
    assert {f["effect"] for f in res.report["findings"]} <= {"geometry", "joint_offset"}
    assert not list(tmp_path.glob("evidence_compliance*"))
    plotted = {p.name for p in tmp_path.glob("evidence_*.png")}
    assert plotted == {f["evidence_plot"] for f in res.report["findings"]} | {"evidence_geometry.png"}
    check_plots_listed(res.report, tmp_path)
    noise = TRACKER_NOISE_M
    for f in res.report["findings"]:
        if f["effect"] == "geometry":
            # an error frame: per pose and tracker axis, what the model without the frame leaves
            # minus the displacement the fitted frame makes is the selected model's residual, one
            # axis of the 0.01 mm noise (x1.05-1.1 on held-out poses): RMS below 1.5x; and the
            # points follow the fitted values with the correlation the signal-to-noise ratio
            # allows, 1 / sqrt(1 + (noise / RMS fitted)^2), less 0.01 for the held-out poses
            d, split = read_csv(tmp_path / f["evidence_csv"], ("point", "fitted"))
            assert f["evidence_plot"] == f"evidence_geometry_{f['joint']}.png"
            assert np.sqrt(np.mean((d["point"] - d["fitted"]) ** 2)) < 1.5 * noise, f["joint"]
            rms = np.sqrt(np.mean(d["fitted"] ** 2))
            r = np.corrcoef(d["point"], d["fitted"])[0, 1]
            assert r > 1 / np.sqrt(1 + (noise / rms) ** 2) - 0.01, (f["joint"], r, rms)
        else:
            # a joint offset: the fitted value is constant, and the lever^2-weighted mean of the
            # training points is what the fit's normal equation for that offset gives, up to the
            # robust weights and the prior (seen <= 0.1 %; 1 %)
            d, split = read_csv(tmp_path / f["evidence_csv"])
            tr = split == "train"
            w = 1.0 / d["noise_per_m"][tr] ** 2
            assert np.ptp(d["fitted"]) == 0 and d["fitted"][0] == pytest.approx(f["value"], rel=0.05)
            assert np.sum(w * d["point"][tr]) / np.sum(w) == pytest.approx(d["fitted"][0], rel=0.01)
            # in metres at the point, the scatter is one axis of the noise (1.5x as above)
            dev_m = (d["point"] - d["fitted"]) / d["noise_per_m"]
            assert np.sqrt(np.mean(dev_m ** 2)) < 1.5 * noise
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


def test_learned_residual_predicts_what_the_physical_model_leaves(iiwa, tmp_path):
    # a compliance hidden and only the geometry fitted: the learned model (manipcal.arm.learned, the
    # polynomial error frames) takes the sag on; its plot is predicted against measured per axis
    joint, spec = hidden_effect_scenario(iiwa, "compliance", 21, joints=IIWA_HIDDEN_JOINTS["compliance"])
    cols, _ = simulate(iiwa, spec)
    res = run_calibrate(iiwa, tracker_data(cols, spec.n_poses), tmp_path, seed=21, effects="geometry,learned")
    le = res.report["learned_evidence"]
    assert le["plot"] in res.report["plots"] and f"]({le['plot']})" in (tmp_path / "report.md").read_text()
    rows = read_rows(tmp_path / le["csv"])
    assert {r["axis"] for r in rows} == set("xyz")
    for part in ("train", "held out"):
        pt = np.array([float(r["point"]) for r in rows if r["split"] == part])
        ft = np.array([float(r["fitted"]) for r in rows if r["split"] == part])
        # the residual geometry leaves (the sag, ~0.13 mm RMS per axis) against what the learned
        # model predicts: on the training poses it leaves the noise and its own fit error (seen 18
        # um RMS, correlation 0.99), on held-out poses more (seen 55 um, 0.91): 0.8 and half the
        # signal bound both; a model that learned nothing would give a correlation near 0
        assert np.corrcoef(pt, ft)[0, 1] > 0.8, part
        assert np.sqrt(np.mean((pt - ft) ** 2)) < 0.5 * np.sqrt(np.mean(pt ** 2)), part


def test_no_plot_and_no_crash_when_every_pose_is_an_outlier(tmp_path, monkeypatch, caplog):
    """The spread of the fitted values over the non-outlier poses (np.ptp) was taken of an empty
    array (ValueError) when every pose was flagged: the plot is skipped, and said so."""
    from manipcal.report import evidence as E

    n = 6
    ev = {k: np.linspace(0.0, 1e-4, n) for k in ("driver", "point", "fitted", "noise_per_m")}
    ev.update(unit="m", driver_label="tau2 [N m]", quantity_label="sag")
    monkeypatch.setattr(E, "evidence_data", lambda *a, **k: ev)
    monkeypatch.setattr(E, "_pyplot_and_splits", lambda *a: (None, np.full(n, "outlier")))
    caplog.set_level(logging.INFO, logger="manipcal")
    names = E.write_evidence_plots(tmp_path, [{"effect": "compliance", "joint": 2}], None, None, None, None,
                                   None, None, np.arange(0), range(1, n + 1), range(1, n + 1))
    assert names == [] and list(tmp_path.iterdir()) == []
    said = [r.getMessage() for r in caplog.records]
    assert said == ["evidence plot evidence_compliance_2.png not written: every pose is a flagged outlier"]
