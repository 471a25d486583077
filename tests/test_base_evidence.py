"""Base evidence plots (issue 19, manipcal.report.evidence_base): for a wheel finding, what the
odometry without it leaves against the effect's driver, the fitted effect drawn through.

A differential base is simulated with a hidden wheelbase error (the independent simulator of
tests/helpers.py, ``simulate_base``: 1 kHz truth, random wheel slip 0.2 % per cycle, ticks, 0.5 mm / 0.5 mrad mocap
noise), the wheelbase alone is fitted (manipcal.mobile.trace.calibrate_trace), and the CSV the
plot is drawn from is read back.
"""
import csv
import dataclasses

import numpy as np
import pytest

from manipcal.mobile import trace as T
from manipcal.mobile.diagnose import candidates
from manipcal.report.evidence_base import base_evidence_data, write_base_evidence

from helpers import sim_diff_spec, simulate_base, twists_diff

D_WHEELBASE = 2e-3   # m: 1 % of the 0.2 m wheel separation


def _wheelbase_finding(runs, spec):
    (cand,) = candidates(spec, ("wheelbase",))
    fit = T.calibrate_trace(runs, spec, cand.mask)
    return {"effect": "wheelbase", "wheel": None, "value": float(fit.x_full[cand.mask][0]),
            "evidence": {"std": float(fit.std[0])}}


def test_hidden_wheelbase_points_follow_the_fitted_line(tmp_path):
    spec = sim_diff_spec()
    runs = simulate_base(31, spec, twists_diff, d_wheelbase=D_WHEELBASE)
    f = _wheelbase_finding(runs, spec)
    assert abs(f["value"] - D_WHEELBASE) < 0.2 * D_WHEELBASE, f   # the fit finds the hidden error
    # held-out runs: the same base driving another simulated session (its own slip and noise)
    held = [dataclasses.replace(r, name="other/" + r.name) for r in simulate_base(33, spec, twists_diff,
                                                                               d_wheelbase=D_WHEELBASE)[:3]]
    names = write_base_evidence(tmp_path, runs, spec, [f], held)
    assert names == ["base_evidence_wheelbase.png"] and (tmp_path / names[0]).is_file()
    with open(tmp_path / "base_evidence_wheelbase.csv", newline="") as fh:
        all_rows = list(csv.DictReader(fh))
    rows = [r for r in all_rows if r["split"] == "train"]
    assert {r["run"] for r in rows} == {r.name for r in runs}
    assert {r["run"] for r in all_rows if r["split"] == "held out"} == {r.name for r in held}
    drv, point, fitted, sd = (np.array([float(r[k]) for r in rows]) for k in ("driver", "point", "fitted", "fitted_sd"))
    # the band: the value's sd scaling the curve (linear in the value to first order)
    assert np.allclose(sd, np.abs(fitted) * f["evidence"]["std"] / abs(f["value"]))
    hp, hf = (np.array([float(r[k]) for r in all_rows if r["split"] == "held out"]) for k in ("point", "fitted"))
    # the held-out runs follow the same line (the same physics, other slip and noise): as below
    assert np.corrcoef(hp, hf)[0, 1] > 0.99
    # A 1 % longer wheelbase makes the odometry over-turn by 1 % of the heading turned: each run
    # turns 4 x 90 deg + 360 deg = 12.6 rad, a 126 mrad heading error at its end, against
    # 0.5 mrad mocap heading noise and the slip's random walk (0.2 % of each wheel's step: ~1e-4
    # rad a cycle at the spot turns' 0.05 rad a cycle, sqrt(300 cycles) -> ~2 mrad over a run):
    # the points lie on the line, correlation > 0.99 (seen 0.9996 / 0.9989 for seeds 31 / 33 at a
    # mean |signal| of ~49 mrad), and what they leave about it is below 6 mrad RMS (seen 1.7 / 3.1
    # mrad; 6 is twice the worse, far below the 49 mrad signal).
    r = np.corrcoef(point, fitted)[0, 1]
    assert r > 0.99, r
    assert np.sqrt(np.mean((point - fitted) ** 2)) < 6e-3
    # the fitted effect is the line through the origin, heading error = -(dL / L) * heading turned
    # (the odometry of the nominal, shorter, wheelbase turns too far): slope within 20 % as the value
    slope = np.sum(fitted * drv) / np.sum(drv ** 2)
    assert abs(slope + D_WHEELBASE / 0.2) < 0.2 * D_WHEELBASE / 0.2, slope


def test_every_base_effect_has_a_plot_and_no_finding_none():
    from manipcal.mobile.diagnose import BASE_EFFECTS
    from manipcal.effects.effect import registered_effects

    # the wheels' effects say what their plot is drawn against and what its panels are
    plotted = {n for n, c in registered_effects("wheel").items() if c.driver}
    assert plotted == set(BASE_EFFECTS)
    assert all(registered_effects("wheel")[n].quantities for n in plotted)
    spec = sim_diff_spec()
    assert base_evidence_data(simulate_base(32, spec, twists_diff)[:1], spec, []) == []


def test_hidden_reference_offset_points_follow_the_fitted_lines(tmp_path):
    # the tracked point sits at REF in the base frame, not at its centre: the ground truth of the
    # independent simulator moved by R(heading) REF (written here, not through manipcal.mobile.model)
    ref = np.array([0.03, -0.02])   # m
    spec = sim_diff_spec()
    runs = []
    for r in simulate_base(34, spec, twists_diff)[:3]:
        pose = r.pose.copy()
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        pose[:, 0] += c * ref[0] - s * ref[1]
        pose[:, 1] += s * ref[0] + c * ref[1]
        runs.append(dataclasses.replace(r, pose=pose))
    (cand,) = candidates(spec, ("reference_offset",))
    fit = T.calibrate_trace(runs, spec, cand.mask)
    f = {"effect": "reference_offset", "wheel": None, "value": fit.x_full[cand.mask].tolist(),
         "evidence": {"std": fit.std.tolist()}}
    names = write_base_evidence(tmp_path, runs, spec, [f])
    assert names == ["base_evidence_reference_offset.png"]
    with open(tmp_path / "base_evidence_reference_offset.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["quantity"] for r in rows} == {"forward", "lateral"}
    for q, slope_true in (("forward", -ref[1]), ("lateral", ref[0])):
        drv, point, fitted = (np.array([float(r[k]) for r in rows if r["quantity"] == q])
                              for k in ("driver", "point", "fitted"))
        # In the base frame the offset point moves by (-ref_y, ref_x) per radian turned: a line
        # through the origin against the heading turned, 12.6 rad a run (4 x 90 deg + 360 deg),
        # i.e. 0.25-0.38 m at the end, against 0.5 mm mocap noise and the slip's few mm: the
        # points on the fitted line (correlation > 0.99), whose slope is the offset within 5 %
        # (the decomposition takes each step in the heading of its own trajectory, second order)
        assert np.corrcoef(point, fitted)[0, 1] > 0.99, q
        assert np.sum(fitted * drv) / np.sum(drv ** 2) == pytest.approx(slope_true, rel=0.05), q


def test_crab_angle_is_drawn_against_the_distance_driven(tmp_path, monkeypatch):
    """The common crab angle of fixed wheels (``wheel_mount_angle``, wheel None) is plotted
    against the distance driven (base_evidence_data's driver); the axis said "wheel None"."""
    import manipcal.report.evidence_base as EB

    spec = sim_diff_spec()
    runs = simulate_base(35, spec, twists_diff)[:2]
    labels = []
    monkeypatch.setattr(EB, "save_png", lambda fig, path, **kw: labels.extend(
        ax.get_xlabel() for ax in fig.axes))
    f = {"effect": "wheel_mount_angle", "wheel": None, "value": 4e-3}
    assert write_base_evidence(tmp_path, runs, spec, [f]) == ["base_evidence_wheel_mount_angle.png"]
    assert labels and all(lab.startswith("distance driven [m]") for lab in labels), labels
