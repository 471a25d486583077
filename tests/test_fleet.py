"""Fleet priors (manipcal.fleet): the shared deviation of a simulated fleet is recovered as its
mean, a fleet of one is refused, fleet_prior.json round-trips and refuses damaged fields."""
from __future__ import annotations

import json

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.arm.calibration import load_calibration
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import simulate
from manipcal.errors import CalibrationError
from manipcal.fleet.prior import estimate_fleet, load_fleet_prior
from manipcal.fleet.simulate import SHARED_OFFSETS, unit_spec
from manipcal.io.tracker import TrackerData, write_tracker_csv
from manipcal.pipeline.run import run_calibrate

#: Units and poses of the test fleet: 6 units of 60 poses, each calibrated with the fleet's effects
#: named (no search: 0.4 s a unit), so the fleet costs ~5 s.
K, N = 6, 60
EFFECTS = "geometry,compliance@2,compliance@4"


def tracker_data(cols, source, idx=None) -> TrackerData:
    idx = np.arange(len(cols["q"])) if idx is None else np.asarray(idx)
    return TrackerData(q=cols["q"][idx], p=cols["p"][idx], station=cols["station"][idx], temp_c=None, rot=None,
                       direction=cols["direction"][idx], source=str(source), rows=np.arange(1, len(idx) + 1))


@pytest.fixture(scope="module")
def robot():
    return load_robot("iiwa7")


@pytest.fixture(scope="module")
def fleet(robot, tmp_path_factory):
    """K calibrations of simulated units of one fleet (seed 0), their files and specs."""
    root = tmp_path_factory.mktemp("fleet")
    files, specs = [], []
    for k in range(K):
        spec = unit_spec(robot, k, N)
        cols, _ = simulate(robot, spec)
        run_calibrate(robot, tracker_data(cols, root / f"unit{k}.csv"), root / f"unit{k}", effects=EFFECTS,
                      plots=False)
        files.append(root / f"unit{k}" / "calibration.json")
        specs.append(spec)
    return files, specs


def test_the_shared_deviation_is_recovered_as_the_fleet_mean(fleet):
    files, specs = fleet
    fp = estimate_fleet([load_calibration(f) for f in files], [str(f) for f in files])
    se = np.sqrt(np.diag(fp.mean_cov))
    mu = dict(zip(fp.names, fp.mean))
    # the hidden shared values: offsets of joints 2 and 4 and the compliances the units scatter around
    shared = {f"offset{j}": v for j, v in SHARED_OFFSETS.items()}
    shared.update({f"compliance{j}": c for j, c in unit_spec(load_robot("iiwa7"), 0, N, spread=0.0).compliance.items()})
    shared["offset3"] = 0.0   # not shared: the fleet's mean is zero there
    for nm, true in shared.items():
        k = fp.names.index(nm)
        # Cov(mu) holds the unit spread over K units and each unit's own uncertainty: 4 standard
        # errors leave a 6e-5 chance per parameter of a false failure when the estimate is honest
        assert abs(mu[nm] - true) < 4 * se[k], (nm, mu[nm], true, se[k])
    named = {f["parameter"] for f in fp.findings()}
    assert {"offset2", "offset4", "compliance2", "compliance4"} <= named
    assert "offset3" not in named
    text = " ".join(f["text"] for f in fp.findings())
    assert "every unit's joint 4 offset is -1.3" in text or "every unit's joint 4 offset is -1.2" in text \
        or "every unit's joint 4 offset is -1.4" in text, text
    # K = 6 against ~45 parameters: the correlations are mostly noise, the shrinkage is strong
    assert fp.shrinkage > 0.5
    assert fp.inflation == pytest.approx(1.31, abs=0.01)   # t_5(0.975) / z(0.975) = 2.571 / 1.960


def test_fleet_prior_command_round_trips_and_a_fleet_of_one_is_refused(fleet, tmp_path, capsys):
    files, _ = fleet
    out = tmp_path / "fleet_prior.json"
    assert main(["fleet", "prior", *map(str, files), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert f"fleet of {K} units" in said and "every unit's joint 2 offset" in said
    fp = load_fleet_prior(out)
    fp0 = estimate_fleet([load_calibration(f) for f in files], [str(f) for f in files])
    # the file keeps 12 significant digits
    np.testing.assert_allclose(fp.mean, fp0.mean, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(fp.covariance, fp0.covariance, rtol=1e-9)
    assert fp.names == fp0.names
    # one unit: refused, exit 2, saying why
    assert main(["fleet", "prior", str(files[0]), "--out", str(tmp_path / "one.json")]) == 2
    err = capsys.readouterr().err
    assert "at least 2 calibrations" in err and "spread is unknown" in err
    assert not (tmp_path / "one.json").exists()
    # an existing --out without --force: refused
    assert main(["fleet", "prior", *map(str, files), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_a_damaged_fleet_prior_is_refused_naming_the_field(fleet, tmp_path):
    files, _ = fleet
    out = tmp_path / "fp.json"
    estimate_fleet([load_calibration(f) for f in files]).save(out)
    d = json.loads(out.read_text())
    d["parameters"][3]["mean"] = "x"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match=r"bad.json: parameters\[3\]: expected .*'mean': a finite number"):
        load_fleet_prior(bad)
    d = json.loads(out.read_text())
    d["covariance"][0][0] = -1.0
    bad.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="covariance: expected a positive-definite covariance"):
        load_fleet_prior(bad)
    with pytest.raises(CalibrationError, match="not a manipcal fleet prior"):
        bad.write_text("{}")
        load_fleet_prior(bad)


def test_calibrations_of_another_robot_are_refused(fleet, tmp_path):
    files, _ = fleet
    panda = load_robot("panda")
    spec = unit_spec(panda, 0, 40)
    cols, _ = simulate(panda, spec)
    run_calibrate(panda, tracker_data(cols, tmp_path / "p.csv"), tmp_path / "p", effects="geometry", plots=False)
    with pytest.raises(CalibrationError, match="a fleet is units of one robot model"):
        estimate_fleet([load_calibration(files[0]), load_calibration(tmp_path / "p" / "calibration.json")],
                       ["a.json", "p.json"])


@pytest.fixture(scope="module")
def fleet_prior(fleet, tmp_path_factory):
    files, _ = fleet
    out = tmp_path_factory.mktemp("prior") / "fleet_prior.json"
    estimate_fleet([load_calibration(f) for f in files], [str(f) for f in files]).save(out)
    return out


def new_unit(robot, tmp_path, n, fault=None, unit=50):
    """A new unit of the fleet: n training poses in a CSV, 600 held-out poses and their noise floor."""
    cols, truth = simulate(robot, unit_spec(robot, unit, n + 600, fault=fault))
    csv = tmp_path / f"unit{unit}.csv"
    write_tracker_csv(csv, tracker_data(cols, csv, np.arange(n)))
    te = np.arange(n, n + 600)
    floor = np.linalg.norm(truth.p_true[te] - cols["p"][te], axis=1).mean()
    return csv, cols, te, floor


def test_calibrate_with_the_fleet_prior_takes_fewer_poses_than_parameters(robot, fleet_prior, tmp_path, capsys):
    csv, cols, te, floor = new_unit(robot, tmp_path, 15)
    # the generic prior: refused, as before
    assert main(["calibrate", str(csv), "--out", str(tmp_path / "generic"), "--no-plots"]) == 2
    assert "need at least 17 poses" in capsys.readouterr().err
    assert main(["calibrate", str(csv), "--prior", str(fleet_prior), "--out", str(tmp_path / "fleet"),
                 "--no-plots"]) == 0
    report = json.loads((tmp_path / "fleet" / "report.json").read_text())
    sec = report["fleet"]
    # 45 equations, 9 of them for registration and tool, against ~45 fleet parameters: the data cannot
    # hold every direction
    assert 0 < sec["directions"]["n_left"] < sec["directions"]["n_directions"]
    assert not sec["outlying"], sec   # a unit of the fleet: no block beyond its 99th percentile here
    md = (tmp_path / "fleet" / "report.md").read_text()
    assert "left to the prior" in md and "Where this unit lies in its fleet" in md
    cal = load_calibration(tmp_path / "fleet" / "calibration.json")
    err = np.linalg.norm(cal.predict(cols["q"][te], station=cols["station"][te]) - cols["p"][te], axis=1).mean()
    # measured 1.9-2.0x the noise floor on 600 new poses (a fleet of 6 units of 60 poses); the nominal
    # URDF misses by ~60x: 2.5x leaves room for the fleet's own estimation error, not for a wrong prior
    assert err < 2.5 * floor, err / floor


def test_a_fault_the_fleet_lacks_is_named_and_flagged(robot, fleet_prior, tmp_path):
    from manipcal.fleet.prior import load_fleet_prior
    from manipcal.fleet.simulate import transmission_fault
    from manipcal.io.tracker import read_tracker_csv

    csv, cols, te, floor = new_unit(robot, tmp_path, 30, fault=transmission_fault(robot, 6), unit=51)
    data = read_tracker_csv(csv, robot.n_joints, robot.lower, robot.upper)
    res = run_calibrate(robot, data, tmp_path / "out", plots=False, prior=load_fleet_prior(fleet_prior))
    named = [d["effect"] for d in res.report["decisions"] if d["status"] == "named"]
    assert "transmission@6" in named, res.report["decisions"]
    sec = res.report["fleet"]
    assert sec["outlying"] and "transmission@6" in sec["own_effects"]
    assert "This unit is unusual in its fleet" in (tmp_path / "out" / "report.md").read_text()


def test_fleet_calibrate_runs_every_unit_and_writes_the_fleet(robot, tmp_path, capsys):
    from manipcal.fleet.simulate import transmission_fault, write_fleet

    # 3 units of 50 poses, one with a transmission error at joint 6 its fleet lacks; one file that is
    # not a tracker CSV (reported, left out)
    write_fleet(robot, tmp_path / "units", 3, 50, faults={2: transmission_fault(robot, 6)})
    (tmp_path / "units" / "broken.csv").write_text("a,b\n1,2\n")
    out = tmp_path / "fleet"
    assert main(["fleet", "calibrate", str(tmp_path / "units"), "--jobs", "2", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "3 of 4 unit(s) calibrated" in said
    for k in range(3):
        assert (out / "units" / f"unit{k:02d}" / "calibration.json").is_file()
    rep = json.loads((out / "fleet_report.json").read_text())
    assert [u["name"] for u in rep["outlying"]] == ["unit02"]
    assert "transmission@6" in rep["outlying"][0]["own_effects"]
    assert load_fleet_prior(out / "fleet_prior.json").n_units == 3
    md = (out / "fleet_report.md").read_text()
    assert "broken.csv" in md and "unit02" in md and "fleet_spread.png" in md
    assert (out / "fleet_spread.png").stat().st_size > 10_000


def test_plan_with_the_fleet_prior_plans_for_what_the_fleet_leaves_uncertain(robot, fleet_prior, tmp_path):
    from manipcal.arm.plan import make_plan
    from manipcal.fleet.prior import load_fleet_prior

    fp = load_fleet_prior(fleet_prior)
    assert main(["plan", "--poses", "15", "--prior", str(fleet_prior), "--candidates", "1500",
                 "--out", str(tmp_path / "poses.csv")]) == 0
    summ = json.loads((tmp_path / "poses.json").read_text())
    assert summ["prior"]["n_units"] == K and summ["n_parameters"] == 9 + len(fp.names)
    generic = make_plan(robot, 15, candidates=1500).summary["predicted"]
    fleet = summ["predicted"]
    # the fleet's prior is 5-20x tighter than the generic one on the geometric parameters (0.05-0.2
    # mm/mrad against 1): the same 15 poses leave far less to predict; 0.85 is a margin far inside that
    assert fleet["plan_heldout_rms_mm"] < 0.85 * generic["plan_heldout_rms_mm"]
    # and the plan still beats random poses under the same prior
    assert fleet["plan_heldout_rms_mm"] < fleet["random_heldout_rms_mm"]
    # the prior the plan was made under is the fleet's: its stds are the fleet prior's
    std = {r["name"]: r["prior"] for r in summ["std"]}
    k = fp.names.index("offset4")
    assert std["offset4"] == pytest.approx(np.sqrt(fp.covariance[k, k]), rel=1e-9)


def test_the_learning_curve_refits_under_the_fleet_prior(robot, fleet_prior, monkeypatch):
    from manipcal.arm import fitting
    from manipcal.fleet.calibrate import diagnose_fleet
    from manipcal.pipeline.evaluation import LC_SHARES, learning_curve_data
    from manipcal.pipeline.run import poses_from_data

    fp = load_fleet_prior(fleet_prior)
    n, n_test = 60, 300
    cols, truth = simulate(robot, unit_spec(robot, 52, n + n_test))
    poses, stations = poses_from_data(tracker_data(cols, "unit52"))
    train, test = np.arange(n), np.arange(n, n + n_test)
    diag = diagnose_fleet(fp, robot, poses.subset(train), cols["p"][train], stations)
    sel = diag.selected.model
    assert {e.label for e in fp.effects} <= {e.label for e in sel.effects}
    seen = []
    real = fitting.fit_model

    def spy(model, *args, prior=None, **kw):
        seen.append((model, prior))
        return real(model, *args, prior=prior, **kw)

    monkeypatch.setattr(fitting, "fit_model", spy)
    rows = learning_curve_data(diag, poses, cols["p"], train, test, seed=0)
    # every refit of the fleet's model is under the fleet's prior: its mean and whitening rows
    mine = [p for m, p in seen if m is sel]
    assert mine
    want = fp.prior(sel)
    for p in mine:
        assert p is not None and p.informative
        np.testing.assert_array_equal(p.mean, want.mean)
        np.testing.assert_array_equal(p.root, want.root)
    # under it 15 of the 60 poses (the 25 % share) are enough: the data determine the set-up only
    # (the generic prior's rule, P / 3 + 5 = 23 poses, skipped that share)
    at = {r["share"]: r["heldout_mean_mm"] for r in rows if r["selected"] and r["repeat"] == 0}
    assert set(at) == set(LC_SHARES)
    floor = np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean() * 1e3
    # measured 1.83x the floor at 15 poses, 1.17x at 60 (unit 52): 3x leaves room for the fleet of 6
    # units' estimation error, not for a refit that ignores the prior
    assert at[0.25] < 3.0 * floor, (at, floor)
    assert at[1.0] < at[0.25]


def test_a_deviant_unit_among_the_fleet_is_flagged_against_the_fleet_without_it(robot, fleet, tmp_path):
    import dataclasses

    files, _ = fleet
    # a seventh unit whose joint 4 offset is 3 mrad off the fleet's -1.3 (the unit spread is 0.33 mrad)
    spec = unit_spec(robot, K, N)
    spec = dataclasses.replace(spec, joint_offset={**spec.joint_offset, 4: SHARED_OFFSETS[4] + 3e-3})
    cols, _ = simulate(robot, spec)
    run_calibrate(robot, tracker_data(cols, tmp_path / "odd.csv"), tmp_path / "odd", effects=EFFECTS, plots=False)
    cals = [load_calibration(f) for f in files] + [load_calibration(tmp_path / "odd" / "calibration.json")]
    fp = estimate_fleet(cals, [f"unit{k}" for k in range(K)] + ["odd"])
    odd = fp.units[-1]
    # with the unit in its own population estimate, its 1-dof distance stays below K - 1 = 6 however
    # far it lies (measured 5.8, p 0.016: not flagged); against the fleet of the 6 others, 9 spreads
    # off: measured d2 176, p 4e-5 of F(1, 5), under the unusual cut 0.01 / ~15 blocks
    assert "joint_offset@4" in odd["unusual_blocks"], odd["blocks"]["joint_offset@4"]
    assert odd["outlying"]
    assert odd["blocks"]["joint_offset@4"]["d2"] > 50
    assert not any(u["outlying"] for u in fp.units[:-1]), [u["unusual_blocks"] for u in fp.units]


def test_u95_under_the_fleet_prior_covers_new_poses(robot, fleet_prior, tmp_path):
    from manipcal.arm.uncertainty import heldout_u95
    from manipcal.io.tracker import read_tracker_csv
    from manipcal.pipeline.run import poses_from_data

    fp = load_fleet_prior(fleet_prior)
    covered, ratio = [], []
    for unit in (53, 54):
        csv, cols, te, _ = new_unit(robot, tmp_path, 20, unit=unit)
        data = read_tracker_csv(csv, robot.n_joints, robot.lower, robot.upper)
        cal = run_calibrate(robot, data, tmp_path / f"u{unit}", plots=False, prior=fp, test_fraction=0).calibration
        poses, _ = poses_from_data(tracker_data(cols, "test", te))
        h = heldout_u95(cal, poses, cols["p"][te])
        covered.append(h["covered_share"])
        ratio.append(h["u95_mm"]["median"] / h["error_mm"]["median"])
    # u95 is the radius holding a new point with 95 %: on 2 x 600 new poses of units the prior was not
    # estimated from, at least 90 % (one unit's 600 errors share its parameter error: the share of a
    # unit scatters by more than a binomial's 1 %); measured 97.7 and 100 % (the noise it adds is the CV's,
    # above the tracker's at 20 poses: conservative), and never a radius that covers by being absurd:
    # the median u95 was 1.9 and 2.6x the median error (the 95 % point of a 3-D Gaussian is 1.8x its median)
    assert np.mean(covered) >= 0.90, covered
    assert max(ratio) < 5.0, ratio


def test_prior_on_a_measurement_file_or_a_session_is_refused_saying_why(fleet_prior, tmp_path, capsys):
    # the header decides the kind: several points (x1, ...) is a measurement file, t and w1 a session
    marker = tmp_path / "markers.csv"
    marker.write_text("q1,q2,q3,q4,q5,q6,q7,x1,y1,z1,x2,y2,z2\n" + ",".join(["0"] * 13) + "\n")
    assert main(["calibrate", str(marker), "--prior", str(fleet_prior), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "--prior" in err and "not applied to measurement files" in err and "without --prior" in err
    assert not (tmp_path / "m").exists()
    session = tmp_path / "session.csv"
    session.write_text("t,w1,w2\n0,0,0\n")
    assert main(["calibrate", str(session), "--prior", str(fleet_prior), "--out", str(tmp_path / "s")]) == 2
    assert "not to a mobile-manipulator session" in capsys.readouterr().err
