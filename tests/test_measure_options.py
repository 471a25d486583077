"""``calibrate`` options on measurement files, per kind (issue 27): ``--effects``, ``--error-model``,
``--no-plots``, the plots, the evidence and ``report.html`` work on point, marker, plane, socket
and mixed files as on a tracker file.

One simulated iiwa per kind (0.2 mm / 0.2 mrad random geometry, joint 2 compliant by 2e-6 rad per
N m: +-0.1 mrad over its +-50 N m, 0.01 mm noise), small files (80 rows; 160 plane contacts, one
equation each; a mix of 120 rows in blocks of 10), a quarter held out. The run with
``--effects geometry,compliance@2`` draws the tracker run's plots, its evidence plots show the
compliance, and report.html holds them; ``--no-plots`` writes none and changes no figure.

The measurement layer's observed points (:mod:`manipcal.measurements.observed`, what the plots
draw) are checked on their own: the analytic Jacobian against central differences, and each
pose's residual against its observations'.
"""
import csv
import json

import numpy as np
import pytest

from manipcal.__main__ import main
from manipcal.arm.model import ArmModel
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec
from manipcal.effects import Compliance, ErrorFrames, JointOffset, PoseSet, error_frame_names
from manipcal.measurements import MarkerModel, PlaneModel, PointModel, Problem, SocketModel
from manipcal.measurements.observed import ObservedArm, observation_residuals
from manipcal.measurements.simulate import simulate_markers, simulate_planes, simulate_sockets

MARKERS = np.array([[0.0, 0.0, 0.08], [0.05, 0.0, 0.10], [0.0, 0.05, 0.10], [-0.04, -0.03, 0.12]])
PLANES = [((0, 0, 1), 0.3), ((1, 0, 0), 0.5), ((0, 1, 1), 0.4)]
SOCKETS = np.array([[0.5, 0.0, 0.3], [0.4, 0.3, 0.4], [0.5, -0.3, 0.5], [0.3, 0.2, 0.7]])
SIZES = {"point": 80, "markers": 80, "plane": 160, "socket": 80, "mixed": 120}
KINDS = list(SIZES)
EFFECTS = "geometry,compliance@2"
#: The plots a tracker run with these effects writes (manipcal.report.markdown.write_plots),
#: each with its CSV: the error plots, the learning curve, the evidence of the compliance and of
#: the geometry as a whole.
TRACKER_PLOTS = {"error_histogram.png", "residual_components.png", "residual_vs_joint.png", "learning_curve.png",
                 "evidence_compliance_2.png", "evidence_geometry.png"}
#: Central differences of step h on points of ~1 m, as tests/test_effect_contract.py.
H = 1e-6


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def _q(q):
    return [repr(float(v)) for v in q]


def _points(p_mm):
    return ["" if np.isnan(v) else f"{v:.6f}" for v in np.ravel(p_mm)]


def _simulate(robot, kind, n, tmp):
    """(path, extra options) of a simulated file of ``kind``."""
    spec = SimSpec(n_poses=n, seed=3, compliance={2: 2e-6})
    head = [f"q{j + 1}" for j in range(robot.n_joints)]
    path = tmp / f"{kind}.csv"
    if kind in ("point", "markers"):
        offsets = MARKERS[:1] if kind == "point" else MARKERS
        cols, truth = simulate_markers(robot, spec, offsets, hidden=0.0 if kind == "point" else 0.2)
        if kind == "point":   # x, y, z with an empty plane column: a measurement file of points
            _write(path, head + ["x", "y", "z", "plane"],
                   [_q(q) + _points(p * 1e3) + [""] for q, p in zip(cols["q"], cols["markers"][:, 0])])
        else:
            _write(path, head + [f"{c}{k + 1}" for k in range(4) for c in "xyz"],
                   [_q(q) + _points(p * 1e3) for q, p in zip(cols["q"], cols["markers"])])
        return path, []
    if kind == "plane":
        cols, truth = simulate_planes(robot, spec, PLANES)
        _write(path, head + ["plane"], [_q(q) + ["ABC"[k]] for q, k in zip(cols["q"], cols["plane"])])
    elif kind == "socket":
        cols, truth = simulate_sockets(robot, spec, SOCKETS)
        _write(path, head + ["socket"], [_q(q) + ["abcd"[k]] for q, k in zip(cols["q"], cols["socket"])])
    else:
        mk, truth = simulate_markers(robot, spec, MARKERS, hidden=0.2)
        pl, _ = simulate_planes(robot, spec, PLANES)
        so, _ = simulate_sockets(robot, spec, SOCKETS)
        rows = []
        for i in range(n):
            which = (i // 10) % 3
            if which == 0:
                rows.append(_q(mk["q"][i]) + _points(mk["markers"][i] * 1e3) + ["", ""])
            elif which == 1:
                rows.append(_q(pl["q"][i]) + [""] * 12 + ["ABC"[pl["plane"][i]], ""])
            else:
                rows.append(_q(so["q"][i]) + [""] * 12 + ["", "abcd"[so["socket"][i]]])
        _write(path, head + [f"{c}{k + 1}" for k in range(4) for c in "xyz"] + ["plane", "socket"], rows)
    # the probe's drawing, 1 mm off per axis (the fit recovers the rest)
    # (one argument: a value starting with "-" would read as an option)
    return path, ["--tool0=" + ",".join(f"{v:.3f}" for v in (truth.tool_in_tip + 1e-3) * 1e3)]


@pytest.fixture(scope="module", params=KINDS)
def runs(request, tmp_path_factory):
    """Per kind: the file, its options, and the outputs of ``--effects geometry,compliance@2``
    with the plots and with ``--no-plots``."""
    kind = request.param
    tmp = tmp_path_factory.mktemp(kind)
    path, extra = _simulate(load_robot("iiwa7"), kind, SIZES[kind], tmp)
    base = ["calibrate", str(path), "--test-fraction", "0.25"] + extra
    out = {}
    for name, opts in (("plots", []), ("no_plots", ["--no-plots"])):
        out[name] = tmp / name
        assert main(base + ["--effects", EFFECTS, "--out", str(out[name])] + opts) == 0
    return kind, path, extra, out


def _report(folder):
    return json.loads((folder / "report.json").read_text())


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_effects_fit_the_asked_for_model_without_a_search(runs):
    kind, _, _, out = runs
    r = _report(out["plots"])
    assert [m["name"] for m in r["models"]] == ["nominal", "geometry + compliance@2"]
    assert r["selected"] == "geometry + compliance@2" and r["effects_asked"] == EFFECTS
    assert not r["decisions"]   # nothing decided: fitted as asked, each block's worth its drop-one finding
    physical = [f for f in r["findings"] if f["effect"] == "compliance"]
    assert [(f["effect"], f["joint"]) for f in physical] == [("compliance", 2)], r["findings"]
    assert r["named"] == ["compliance@2"]
    # the compliance is 2e-6 rad per N m; the noise moves its estimate by a few % here: 20 % off at most
    assert physical[0]["value"] == pytest.approx(2e-6, rel=0.2), physical[0]
    nominal, sel = r["models"]
    assert sel["cv_mean_mm"] < 0.1 * nominal["cv_mean_mm"] and sel["test_mean_mm"] < 0.1 * nominal["test_mean_mm"]


def test_the_plots_are_the_tracker_runs(runs):
    """The tracker run's plots, each with its CSV, the learning curve checked against the models
    table, and the error histogram's figures the report's held-out errors per observation."""
    kind, _, _, out = runs
    folder = out["plots"]
    r = _report(folder)
    assert TRACKER_PLOTS <= set(r["plots"]), r["plots"]
    for png, data in r["plot_data"].items():
        assert (folder / png).stat().st_size > 0 and (folder / data).stat().st_size > 0, png
    assert r["self_check"]["learning_curve"] == 2   # each model's 100 % point is its held-out figure
    hist = _csv(folder / "error_histogram.csv")
    assert {h["split"] for h in hist} == {"held out"}
    sel = np.array([float(h["error_mm"]) for h in hist if h["model"] == r["selected"]])
    # one entry per held-out observation (a marker, a contact), as the models table averages them
    assert sel.mean() == pytest.approx(r["models"][-1]["test_mean_mm"], rel=1e-9)
    if kind != "mixed":
        assert len(sel) == r["held_out"][kind]["n"]


def test_the_evidence_shows_the_compliance(runs):
    """What the model without the compliance leaves, projected on joint 2's change (a contact
    with a plane along its normal only), follows the fitted compliance: the points' regression
    on the fitted values, each weighted by its lever arm squared (1 / noise_per_m^2, the least
    squares of a joint change from the points), has a slope near 1."""
    kind, _, _, out = runs
    folder = out["plots"]
    r = _report(folder)
    f = next(f for f in r["findings"] if f["effect"] == "compliance")
    assert f["evidence_plot"] == "evidence_compliance_2.png" and "gravity torque" in f["evidence_driver"]
    rows = [e for e in _csv(folder / f["evidence_csv"]) if e["split"] != "outlier"]
    p, fit = (np.array([float(e[c]) for e in rows]) for c in ("point", "fitted"))
    w = 1.0 / np.array([float(e["noise_per_m"]) for e in rows]) ** 2
    slope = np.sum(w * p * fit) / np.sum(w * fit ** 2)
    # +-0.1 mrad of sag, 0.01 mm noise on lever arms of ~0.5 m (0.02 mrad a point) over 80-160
    # rows: the slope's sd is ~2-3 %; 15 % is five of them
    assert abs(slope - 1.0) < 0.15, slope
    assert len(rows) == r["rows"] - len(r["outliers"])   # every row drawn, by its observed point


def test_report_html_holds_the_plots(runs):
    _, _, _, out = runs
    folder = out["plots"]
    r = _report(folder)
    assert r["report_html"] == "report.html"
    page = (folder / "report.html").read_text()
    for png in ("evidence_compliance_2.png", "error_histogram.png", "learning_curve.png"):
        assert f"alt='{png}' src='data:image/png;base64," in page, png
    assert "## Measurement kinds" in page   # report.md, folded in


def test_no_plots_writes_none_and_changes_no_figure(runs):
    _, _, _, out = runs
    folder = out["no_plots"]
    assert not list(folder.glob("*.png")) and not (folder / "report.html").exists()
    with_plots, without = _report(out["plots"]), _report(folder)
    assert without["report_html"] is None and "plots" not in without
    assert with_plots["models"] == without["models"] and with_plots["held_out"] == without["held_out"]
    assert [f["gain_mm"] for f in with_plots["findings"]] == [f["gain_mm"] for f in without["findings"]]
    assert (json.loads((out["plots"] / "calibration.json").read_text())["parameters"]
            == json.loads((folder / "calibration.json").read_text())["parameters"])


def test_error_model_rotxyz_keeps_the_error_frames_rotations(runs, tmp_path):
    """``--error-model rotxyz`` with ``--effects geometry``: the error frames hold rotations only."""
    kind, path, extra, out = runs
    o = tmp_path / "rot"
    assert main(["calibrate", str(path), "--test-fraction", "0.25", "--effects", "geometry", "--error-model", "rotxyz",
                 "--no-plots", "--out", str(o)] + extra) == 0
    cal = json.loads((o / "calibration.json").read_text())
    assert cal["info"]["error_model"] == "rotxyz"
    comps = [c for e in cal["effects"] if e["effect"] == ErrorFrames.name for c in e["components"]]
    # components 0-2 translate the frame, 3-5 turn it (manipcal.effects.error_frame_names)
    assert comps and all(c[1] >= 3 for c in comps), comps
    full = json.loads((out["no_plots"] / "calibration.json").read_text())
    assert any(c[1] < 3 for e in full["effects"] if e["effect"] == ErrorFrames.name for c in e["components"])


# -- the observed points, on their own -----------------------------------------------------------

@pytest.fixture(scope="module")
def mixed_problem():
    """A problem of every kind on 12 poses each, effects of every form (joint, frame, compliance),
    at a parameter vector away from zero (as tests/test_effect_contract.py)."""
    robot = load_robot("iiwa7")
    rng = np.random.default_rng(1)
    q = rng.uniform(robot.lower * 0.8, robot.upper * 0.8, (48, robot.n_joints))
    poses = PoseSet(q=q, station=np.zeros(48, dtype=int))
    effects = (JointOffset(2), ErrorFrames(tuple(error_frame_names(robot.n_joints))),
               Compliance(3, "all").prepare(robot, poses))
    arm = ArmModel(robot, ("0",), effects, orientation=True)
    models = tuple(cls.example(poses.subset(np.arange(12 * k, 12 * k + 12)), rng)
                   for k, cls in enumerate((PointModel, MarkerModel, PlaneModel, SocketModel)))
    prob = Problem(arm, models)
    z = rng.normal(0.0, 1e-3, len(prob.space()))
    z[:6] = rng.normal(0.0, 0.5, 6)
    for sl in prob.slices():
        z[sl] = rng.normal(0.0, 0.1, sl.stop - sl.start)
    return prob, z


def test_observed_points_jacobian_against_central_differences(mixed_problem):
    prob, z = mixed_problem
    obs = ObservedArm(prob, z)
    P = len(prob.arm.space())
    x, poses = z[:P], prob.poses()
    p, J = obs.evaluate(x, poses)
    assert np.allclose(obs.evaluate(x, poses, jacobian=False)[0], p, rtol=0, atol=1e-12)
    Jfd = np.empty_like(J)
    for i in range(P):
        dx = np.zeros(P)
        dx[i] = H
        Jfd[:, :, i] = (obs.evaluate(x + dx, poses, False)[0] - obs.evaluate(x - dx, poses, False)[0]) / (2 * H)
    # truncation and round-off as there, relative to the largest entry
    assert np.abs(J - Jfd).max() < 1e-6 * max(1.0, np.abs(Jfd).max())
    # with_effects (the evidence plots' probe of a joint offset) appends a column at zero
    more = obs.with_effects(list(prob.arm.effects) + [JointOffset(5)])
    p5, J5 = more.evaluate(np.append(x, 0.0), poses)
    assert np.allclose(p5, p, rtol=0, atol=1e-12) and J5.shape[2] == P + 1


def test_observed_residual_is_the_mean_of_its_observations(mixed_problem):
    """measured - observed point of each pose is the mean of its observations' signed errors (a
    marker body's centroid; a plane contact's along its normal), and their norms are the kinds'
    own errors (Problem.errors)."""
    prob, z = mixed_problem
    obs = ObservedArm(prob, z)
    p, _ = obs.evaluate(z[: len(prob.arm.space())], prob.poses(), jacobian=False)
    parts = observation_residuals(prob, z)
    for (pose, d), err in zip(parts, prob.errors(z)):
        assert np.allclose(np.linalg.norm(d, axis=1), err, rtol=1e-12, atol=1e-15)
    start = 0
    for m, (pose, d) in zip(prob.measurements, parts):
        mean = np.array([d[pose == i].mean(axis=0) for i in range(m.poses.n)])
        got = (obs.measured - p)[start: start + m.poses.n]
        assert np.allclose(got, mean, rtol=1e-9, atol=1e-12), m.kind
        start += m.poses.n


def test_the_diagnosis_sees_the_approach_directions_of_measurement_files():
    """A marker file's approach directions reach the diagnosis's poses, so backlash is a candidate
    there as on a tracker file (the problem's poses once dropped them: backlash was never tried)."""
    from manipcal.effects import Backlash
    from manipcal.measurements.diagnosis import MeasureData

    robot = load_robot("iiwa7")
    cols, _ = simulate_markers(robot, SimSpec(n_poses=40, seed=3), np.array([[0.0, 0.0, 0.08], [0.05, 0.0, 0.1]]))
    rng = np.random.default_rng(0)
    direction = rng.choice([-1.0, 1.0], size=(40, robot.n_joints))
    model = MarkerModel(PoseSet(q=cols["q"], station=np.zeros(40, dtype=int), direction=direction), cols["markers"])
    prob = Problem(ArmModel(robot, ("0",), orientation=True), (model,))
    poses = MeasureData(prob).poses
    assert poses.direction is not None and np.array_equal(poses.direction, direction)
    assert Backlash(2).applicable(poses, robot) is None
