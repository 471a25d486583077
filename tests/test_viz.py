"""Inspection scenes and plots: content of the scenes, frames, the base adapter, the CLI (no browser).

The browser rendering itself is checked in tests/test_browser.py.
"""
from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import manipcal
from manipcal.viz import scene
from manipcal.viz import arm as viz
from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.mobile import trace as T

from helpers import synthetic_inspection

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared"

pytest.importorskip("meshcat")


# --------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def iiwa_out(tmp_path_factory):
    """A real ``calibrate`` output (geometry only: 3 s) of the bundled simulated iiwa data."""
    robot = manipcal.load_robot("iiwa7")
    data = manipcal.read_tracker_csv(ROOT / "examples" / "iiwa7_tracker.csv", robot.n_joints, robot.lower, robot.upper)
    out = tmp_path_factory.mktemp("iiwa_out")
    manipcal.run_calibrate(robot, data, out, effects="geometry", plots=False)
    return out


def decoded_commands(window):
    """The drawing commands of a StaticWindow's page, decoded back from the page text."""
    import umsgpack

    page = window.html()
    return [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'run\("([A-Za-z0-9+/=]+)"\);', page)]


# --------------------------------------------------------------------------- import and hints

def test_import_needs_no_viewer():
    code = ("import sys; import manipcal, manipcal.viz.arm, manipcal.viz.base; "
            "bad = [m for m in ('meshcat', 'matplotlib', 'pinocchio.visualize') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_missing_meshcat_gives_one_line_hint(tmp_path):
    (tmp_path / "calibration.json").write_text("{}")
    code = ("import sys; sys.modules['meshcat'] = None\n"   # makes 'import meshcat' raise ImportError
            "from manipcal.__main__ import main\n"
            f"sys.exit(main(['inspect', {str(tmp_path)!r}, '--html', {str(tmp_path / 'x.html')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install meshcat" in lines[0]
    assert not (tmp_path / "x.html").exists()


# --------------------------------------------------------------------------- static window

def test_static_window_keeps_the_tree_like_the_meshcat_server():
    import meshcat.geometry as mg

    vis, window = viz.static_visualizer()
    vis["a/b"].set_object(mg.Box([1, 1, 1]))
    vis["a/b"].set_property("visible", False)
    vis["a/b"].set_object(mg.Sphere(1.0))         # replaces the object and clears its properties
    vis["a/c"].set_object(mg.Box([1, 2, 3]))
    vis["a/c"].delete()
    vis["a"].set_transform(np.eye(4))
    cmds = decoded_commands(window)
    assert [(c["type"], c["path"]) for c in cmds] == [("set_transform", "/meshcat/a"), ("set_object", "/meshcat/a/b")]
    assert cmds[1]["object"]["geometries"][0]["type"] == "SphereGeometry"
    vis.delete()
    assert decoded_commands(window) == []


def test_static_page_is_self_contained():
    import meshcat

    vis, window = viz.static_visualizer()
    page = window.html("<div id='x'>legend</div>")
    js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
    assert page.count(js) == 1                     # the viewer script inline, once
    rest = page.replace(js, "")
    has_viewer = "var viewer = new MeshCat.Viewer" in rest
    has_overlay = "<div id='x'>legend</div>" in rest
    external = [w for w in ("src=", "href=", "http:", "https:", "fetch(") if w in rest]
    assert has_viewer and has_overlay and external == []   # booleans: no 1 MB diff on failure


# --------------------------------------------------------------------------- geometry helpers

#: Viridis's published ends and middle (van der Walt and Smith's table, as matplotlib ships it).
VIRIDIS_0, VIRIDIS_HALF, VIRIDIS_1 = (0.267004, 0.004874, 0.329415), (0.127568, 0.566949, 0.550556), \
    (0.993248, 0.906157, 0.143936)


def test_colours_span_viridis_and_clip():
    c = viz.colours_from_values([0.0, 0.5, 1.0, 7.0, -1.0], vmax=1.0)
    # 6 decimals in the table; 0.5 falls between two of matplotlib's 256 entries (5e-3 apart)
    np.testing.assert_allclose(c[0], VIRIDIS_0, atol=1e-6)
    np.testing.assert_allclose(c[2], VIRIDIS_1, atol=1e-6)
    np.testing.assert_allclose(c[3], VIRIDIS_1, atol=1e-6)   # clipped above
    np.testing.assert_allclose(c[4], VIRIDIS_0, atol=1e-6)   # clipped below
    np.testing.assert_allclose(c[1], VIRIDIS_HALF, atol=5e-3)
    assert scene._css_gradient().startswith("linear-gradient(to right, rgb(68,1,84) 0.0%")


@pytest.mark.parametrize("p95, target", [(1.9e-3, 0.15), (0.021, 0.3), (3e-6, 0.1)])
def test_nice_magnification(p95, target):
    k = viz.nice_magnification(np.full(10, p95), target)
    mantissa = k / 10 ** np.floor(np.log10(k))
    assert np.isclose(mantissa, 1) or np.isclose(mantissa, 2) or np.isclose(mantissa, 5)
    assert target / 2.5 <= k * p95 <= target    # the 1-2-5 steps are at most 2.5 apart
    assert viz.nice_magnification(np.zeros(3), 0.1) == 1.0


def test_tubes_run_from_start_to_end():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    b[0] = a[0] + [0, 0, 1e-3]                       # along z: the other helper axis
    v, f, c = viz.tubes_mesh(a, b, 0.01, (0.2, 0.3, 0.4))
    v = v.reshape(5, 2, 3, 3)
    np.testing.assert_allclose(v[:, 0].mean(axis=1), a, atol=1e-12)   # ring centres
    np.testing.assert_allclose(v[:, 1].mean(axis=1), b, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v[:, 0] - a[:, None], axis=2), 0.01)
    assert f.max() == 29 and f.shape == (40, 3) and c.shape == (30, 3)


# --------------------------------------------------------------------------- arm

def test_base_from_tracker_inverts_the_registration():
    import pinocchio as pin

    rng = np.random.default_rng(2)
    p_base = rng.normal(size=(6, 3))
    reg = np.array([[1.2, -0.4, 0.3, 0.1, -0.2, 2.5], [0.0, 2.0, 0.0, 0.0, 0.0, -1.0]])[np.arange(6) % 2]
    p_tracker = np.array([pin.exp3(r[3:]) @ p + r[:3] for p, r in zip(p_base, reg)])
    np.testing.assert_allclose(viz.base_from_tracker(p_tracker, reg), p_base, atol=1e-12)


def test_a_bad_predictions_cell_names_file_row_and_column(iiwa_out, tmp_path):
    import shutil

    bad = tmp_path / "bad_out"
    shutil.copytree(iiwa_out, bad)
    lines = (bad / "predictions.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[3].split(",")
    cells[header.index("x_nom")] = "n/a"
    lines[3] = ",".join(cells)
    (bad / "predictions.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(CalibrationError, match=r"predictions.csv: row 3, column 'x_nom': 'n/a' is not a number"):
        viz.load_arm_inspection(bad)


def test_loaded_points_are_in_the_calibrations_base_frame(iiwa_out):
    import csv

    insp = viz.load_arm_inspection(iiwa_out)
    cal = manipcal.load_calibration(iiwa_out / "calibration.json")
    with open(iiwa_out / "predictions.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # a rigid change of frame keeps the lengths: the error columns of the file, to float rounding
    np.testing.assert_allclose(insp.err_nominal, [1e-3 * float(r["err_nom_mm"]) for r in rows], rtol=1e-9)
    np.testing.assert_allclose(insp.err_calibrated, [1e-3 * float(r["err_cal_mm"]) for r in rows], rtol=1e-9)
    # the measured points land on the calibration's base-frame predictions within its residuals
    # (geometry only leaves the example's hidden joint-2 compliance: ~0.3 mm mean, < 1 mm). A
    # wrong transform (R for R^T, a missed translation) is off by metres: the tracker is ~3 m away.
    expected = cal.predict(insp.q, station=insp.station, frame="base")
    dist = np.linalg.norm(insp.measured - expected, axis=1)
    assert dist.max() < 1e-3
    # the simulated example: nominal misses by ~0.9 mm, geometry alone by ~0.3 mm
    assert insp.err_nominal.mean() > 5e-4 and insp.err_calibrated.mean() < 0.5 * insp.err_nominal.mean()
    assert set(insp.split) == {"train", "test"}


def test_planted_error_is_the_longest_and_top_coloured_vector():
    insp = synthetic_inspection()
    vis, window = viz.static_visualizer()
    info = viz.arm_scene(vis, insp, show_robot=False)
    assert info["max_nominal_mm"] == pytest.approx(3.0, abs=1e-9)
    # the colour scale ends at the 99th percentile of the nominal errors: near the planted 3 mm
    assert 0.5 < info["vmax_mm"] <= 3.0
    cmds = {c["path"]: c for c in decoded_commands(window) if c["type"] == "set_object"}
    geo = cmds["/meshcat/errors/nominal"]["object"]["geometries"][0]["data"]["attributes"]
    verts = np.frombuffer(geo["position"]["array"].data, dtype=np.float32).reshape(-1, 3)
    cols = np.frombuffer(geo["color"]["array"].data, dtype=np.float32).reshape(-1, 3)
    length = np.linalg.norm(verts[3::6] - verts[0::6], axis=1)       # ring vertex 0 at both ends
    assert int(np.argmax(length)) == 7
    # float32 positions: a 0.15 m vector to ~1e-7 m
    assert length[7] == pytest.approx(info["magnify"] * 3e-3, rel=1e-5)
    np.testing.assert_allclose(cols[6 * 7], VIRIDIS_1, atol=1e-6)


def cli(*args) -> int:
    from manipcal.__main__ import main

    return main(list(args))


def test_arm_page_from_cli(iiwa_out, tmp_path, capsys):
    page = tmp_path / "iiwa.html"
    assert cli("inspect", str(iiwa_out), "--html", str(page)) == 0
    assert "400 poses, errors magnified x" in capsys.readouterr().out
    text = page.read_text(encoding="utf-8")
    assert "manipcal-overlay" in text and "|error| [mm]" in text
    assert [p.name for p in tmp_path.iterdir()] == ["iiwa.html"]        # no temp file left behind
    # the robot and an animation with one keyframe pair per pose
    assert "/meshcat/robot/visuals/" in _all_paths(text)
    anim = [c for c in _decode_page(text) if c["type"] == "set_animation"]
    assert len(anim) == 1
    keys = anim[0]["animations"][0]["clip"]["tracks"][0]["keys"]
    assert len(keys) == 2 * 400     # 400 poses, each held then stepped


def test_arm_page_coloured_by_u95_says_its_scale(iiwa_out, tmp_path, capsys):
    """--colour-by u95: the line gives the u95 scale (it printed the error scale, which the page
    does not use then)."""
    import csv

    with open(iiwa_out / "predictions.csv", newline="") as fh:
        u95 = [float(r["u95_mm"]) for r in csv.DictReader(fh)]
    assert cli("inspect", str(iiwa_out), "--html", str(tmp_path / "u.html"), "--colour-by", "u95") == 0
    line = capsys.readouterr().out
    assert f"colour scale u95 0..{max(u95):.3g} mm" in line, line


def _decode_page(text):
    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'run\("([A-Za-z0-9+/=]+)"\);', text)]


def _all_paths(text):
    return " ".join(c["path"] for c in _decode_page(text))


def test_inspect_rejects_a_folder_without_a_calibration(tmp_path, capsys):
    assert cli("inspect", str(tmp_path), "--html", str(tmp_path / "x.html")) == 2
    assert "neither a calibrate output" in capsys.readouterr().err


# --------------------------------------------------------------------------- bases

def test_json_adapter_puts_left_and_right_in_spec_order(sim_session):
    from manipcal.viz import base as V

    _, js = sim_session
    doc, session, nominal, calibrated = V.load_base_calibration(sim_session[0], js)
    assert [w.name for w in calibrated.wheels] == ["right", "left"]
    np.testing.assert_allclose(calibrated.diameters, [0.0836, 0.0841], rtol=0, atol=1e-15)
    assert calibrated.wheelbase == pytest.approx(0.2024, abs=1e-15)
    bad = dict(doc, wheel_diameters_m=[0.084])
    with pytest.raises(CalibrationError, match="1 values, the base has 2 wheels"):
        V.calibrated_spec_from_json(bad, nominal)
    with pytest.raises(CalibrationError, match="unknown base parameter 'warp'"):
        V.calibrated_spec_from_json(dict(doc, parameters={"warp": {"value": 1.0}}), nominal)


@pytest.mark.parametrize("change, expected", [
    ({"wheel_diameters_m": None}, "'wheel_diameters_m': expected a list of 2 numbers"),
    ({"wheel_diameters_m": ["a", "b"]}, "'wheel_diameters_m': expected a list of 2 numbers"),
    ({"wheelbase_m": None}, "'wheelbase_m': expected a number"),        # _jsonable writes NaN as null
    ({"wheelbase_m": "wide"}, "'wheelbase_m': expected a number"),
    ({"parameters": {"wheel1_yaw": 0.01}}, "'wheel1_yaw': expected"),
    ({"parameters": {"wheel1_yaw": {"std": 0.01}}}, "'wheel1_yaw': expected"),
    ({"parameters": {"wheel1_yaw": {"value": None}}}, "'wheel1_yaw': expected"),
    ({"parameters": ["wheel1_yaw"]}, "'parameters': expected"),
])
def test_json_adapter_bad_values_are_calibration_errors(sim_session, change, expected):
    """A hand-edited or foreign JSON: one CalibrationError naming the key and what was expected
    (a bare KeyError / TypeError escaped before)."""
    from manipcal.viz import base as V

    doc, _, nominal, _ = V.load_base_calibration(*sim_session)
    with pytest.raises(CalibrationError, match=re.escape(expected)):
        V.calibrated_spec_from_json(dict(doc, **change), nominal, "base.json")


@pytest.mark.parametrize("key", ["wheel_diameters_m", "wheelbase_m"])
def test_json_adapter_missing_key_is_a_calibration_error(sim_session, key):
    from manipcal.viz import base as V

    doc, _, nominal, _ = V.load_base_calibration(*sim_session)
    with pytest.raises(CalibrationError, match=f"base.json: key '{key}' missing"):
        V.calibrated_spec_from_json({k: v for k, v in doc.items() if k != key}, nominal, "base.json")


def test_json_adapter_reads_named_wheel_order(sim_session):
    """Files with wheel_names (what manipcal base writes: the spec's order) are read by name, in
    either order; names that are not the base's wheels are refused."""
    from manipcal.viz import base as V

    doc, _, nominal, _ = V.load_base_calibration(*sim_session)
    spec_order = dict(doc, wheel_names=["right", "left"], wheel_diameters_m=[0.0836, 0.0841])
    swapped = dict(doc, wheel_names=["left", "right"], wheel_diameters_m=[0.0841, 0.0836])
    for d in (spec_order, swapped):
        np.testing.assert_allclose(V.calibrated_spec_from_json(d, nominal).diameters, [0.0836, 0.0841],
                                   rtol=0, atol=1e-15)
    with pytest.raises(CalibrationError, match="are not the wheels of the base"):
        V.calibrated_spec_from_json(dict(doc, wheel_names=["front", "back"]), nominal)


def test_true_geometry_removes_the_drift_in_the_scene(sim_session, tmp_path):
    from manipcal.viz import base as V

    d, js = sim_session
    info = V.base_scene(d, js, tmp_path / "base.html")
    # the nominal 84/84/200 mm against a true 83.6/84.1/202.4 mm drifts by centimetres over a
    # 3 m square; with the true geometry only the tick rounding (1/445 rad) and the start
    # alignment remain: well below a millimetre
    assert info["end_before_mm"] > 20
    assert info["end_after_mm"] < 0.5
    assert "manipcal-overlay" in (tmp_path / "base.html").read_text(encoding="utf-8")


def test_inspect_cli_finds_the_base_json(sim_session, tmp_path, capsys):
    _, js = sim_session
    page = tmp_path / "b.html"
    assert cli("inspect", str(js.parent), "--html", str(page)) == 0
    assert "session 990101000000, 4 runs" in capsys.readouterr().out and page.stat().st_size > 100_000


def test_session_dir_must_be_found(tmp_path):
    from manipcal.viz.base import session_dir_for

    js = tmp_path / "cal.json"
    js.write_text(json.dumps({"session": "123", "wheel_diameters_m": [0.08, 0.08], "wheelbase_m": 0.2}))
    with pytest.raises(CalibrationError, match="session '123' not found"):
        session_dir_for(js)


def test_base_plots(sim_session, tmp_path):
    pytest.importorskip("matplotlib")
    from manipcal.viz import base as V
    from manipcal.mobile.papers.procedures import umbmark

    d, js = sim_session
    _, session, nominal, calibrated = V.load_base_calibration(d, js)
    V.plot_base_paths(session, nominal, calibrated, tmp_path / "paths.png")
    res = V.plot_end_points(session, nominal, calibrated, tmp_path / "ends.png")
    for name in ("paths.png", "ends.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the centroids are UMBmark's eq. (4)-(5)
    u = umbmark(session.runs, nominal, session.side_m)
    np.testing.assert_allclose(res["before"]["cw"], u.cw_mean_error_m, atol=1e-15)
    np.testing.assert_allclose(res["before"]["ccw"], u.ccw_mean_error_m, atol=1e-15)
    assert res["after"]["e_max_syst"] < 0.1 * res["before"]["e_max_syst"]


def test_real_session_scene_reproduces_calibrate_base(tmp_path, optiodom_slices):
    """On real OptiOdom data (the committed slice of 230620202317): the rebuilt calibrated spec
    gives calibrate_base's own figures."""
    SQUARE = optiodom_slices / "diff" / "square" / "230620202317"
    from manipcal.mobile import session as SS
    from manipcal.viz import base as V
    from manipcal.io.optiodom import read_session

    session = read_session(SQUARE)
    res = SS.calibrate_session(session, "trace", diagnose_effects=False, tune=False)
    cal = res.pop("spec")
    ref = SS.validate(cal, session)            # what manipcal base prints and writes
    doc = {k: res[k] for k in ("method", "session", "wheel_names", "wheel_diameters_m", "wheelbase_m",
                               "parameters")}
    doc["session_path"] = str(SQUARE)
    (tmp_path / "base.json").write_text(json.dumps(doc))
    info = V.base_scene(SQUARE, tmp_path / "base.json", tmp_path / "base.html")
    # same odometry code and start poses: identical to rounding
    assert info["end_before_mm"] == pytest.approx(ref["end_before_mm"], rel=1e-9)
    assert info["end_after_mm"] == pytest.approx(ref["end_after_mm"], rel=1e-9)
    assert info["end_after_mm"] < 0.5 * info["end_before_mm"]


def test_served_mode_stops_its_server(iiwa_out):
    """Without --html a meshcat server serves the scene; SIGTERM ends both processes."""
    import os
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "manipcal", "inspect", str(iiwa_out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    children = []
    try:
        deadline = time.monotonic() + 60
        line = ""
        while "scene at" not in line and time.monotonic() < deadline and proc.poll() is None:
            line = proc.stdout.readline()
        assert "scene at http://127.0.0.1:" in line
        children = [int(p) for p in subprocess.run(["ps", "-o", "pid=", "--ppid", str(proc.pid)],
                                                   capture_output=True, text=True).stdout.split()]
        assert children, "no meshcat server process"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0.5)
    for pid in children:   # reaped by the inspect process (kill + wait): no such process left
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_json_adapter_reads_a_crab_angle_as_every_wheels_yaw(sim_session):
    """A differential drive's trace fit has one free yaw, wheel 1's, that moves both wheels' (the
    common crab angle, manipcal.mobile.trace.TraceProblem); its JSON names only wheel1_yaw. The
    adapter rebuilds the fit's calibrated spec: both wheels turned (it turned wheel 1 alone)."""
    from manipcal.viz import base as V

    doc, _, nominal, _ = V.load_base_calibration(*sim_session)
    prob = T.TraceProblem(nominal, [], T.physical_mask(nominal, crab=True))
    assert prob.space().names == ["wheel_diameter1", "wheel_diameter2", "wheelbase", "wheel1_yaw"]
    z = np.array([3e-4, -2e-4, 1e-3, 4.5e-3])
    cal = B.apply(nominal, prob.x_full(z))        # what TraceFit.calibrated is
    written = dict(doc, wheel_names=[w.name for w in cal.wheels], wheel_diameters_m=cal.diameters.tolist(),
                   wheelbase_m=cal.wheelbase,
                   parameters={nm: {"value": float(v)} for nm, v in zip(prob.space().names, z)})
    got = V.calibrated_spec_from_json(written, nominal)
    # the same arithmetic on a few numbers of ~0.1 m: round-off only
    np.testing.assert_allclose(got.yaws, cal.yaws, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got.positions, cal.positions, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got.diameters, cal.diameters, rtol=0, atol=1e-15)


def test_json_adapter_does_not_scale_the_diameters_twice(sim_session):
    """wheel_diameters_m are the calibrated spec's, the fitted scale folded in (base.apply); a
    ``scale`` among the parameters must not be applied to them again."""
    from manipcal.viz import base as V

    doc, _, nominal, _ = V.load_base_calibration(*sim_session)
    full = B.param_space(nominal)
    x = np.zeros(len(full))
    x[full.index("wheel_diameter1")], x[full.index("scale")] = 2e-4, 8e-3
    cal = B.apply(nominal, x)
    written = dict(doc, wheel_names=[w.name for w in cal.wheels], wheel_diameters_m=cal.diameters.tolist(),
                   wheelbase_m=cal.wheelbase,
                   parameters={nm: {"value": float(x[full.index(nm)])} for nm in ("wheel_diameter1", "scale")})
    got = V.calibrated_spec_from_json(written, nominal)
    # round-off only (the scale applied twice is 8e-3 x 84 mm = 0.7 mm off)
    np.testing.assert_allclose(got.diameters, cal.diameters, rtol=0, atol=1e-15)
