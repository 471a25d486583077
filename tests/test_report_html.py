"""``report.html`` in a real browser: headless Chromium opens the page ``manipcal calibrate``
writes and the test checks that the 3-D scene's canvas is drawn and every plot is decoded.

A compliance is hidden at joint 2 of a simulated iiwa (0.3 mm at its typical lever arm,
manipcal.arm.simulate.hidden_effect_scenario); ``geometry,compliance@2`` is fitted so that the page
has a finding with an evidence plot. Two renderings: the DOM after load with a check script
added to a copy of the page (the decoded size of every image, the canvas inside the scene's
iframe), and a screenshot (the robot's orange in the scene).

Skipped when Chromium is not installed (Debian: ``apt-get install -y chromium``).
"""
from __future__ import annotations

import json
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")
Image = pytest.importorskip("PIL.Image")

from manipcal.viz import arm as viz  # noqa: E402
from manipcal.pipeline.run import run_calibrate  # noqa: E402
from manipcal.arm.simulate import hidden_effect_scenario, simulate  # noqa: E402
from manipcal.io.tracker import TrackerData  # noqa: E402

from helpers import checkout_env, orange_pixels  # noqa: E402

pytestmark = pytest.mark.skipif(viz.find_chromium() is None, reason="chromium not installed (apt-get install -y chromium)")

#: Appended to a copy of the page: after load, the decoded size of every image and the scene's
#: canvas (in the iframe, same origin through srcdoc) go into a <pre> the DOM dump carries.
CHECK_JS = """
<script>
window.addEventListener("load", function () {
  setTimeout(function () {
    var out = {images: [], canvases: []};
    document.querySelectorAll("img").forEach(function (im) {
      out.images.push({alt: im.alt, complete: im.complete, w: im.naturalWidth, h: im.naturalHeight});
    });
    document.querySelectorAll("iframe").forEach(function (f) {
      var c = f.contentDocument && f.contentDocument.querySelector("canvas");
      out.canvases.push(c ? {w: c.width, h: c.height,
                             webgl: !!(c.getContext("webgl2") || c.getContext("webgl"))} : null);
    });
    var pre = document.createElement("pre");
    pre.id = "manipcal-check";
    pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  }, 1500);
});
</script>
"""


def dump_dom(page: Path, timeout_s: float = 90.0) -> str:
    """The DOM of ``page`` after its scripts ran (headless Chromium ``--dump-dom``)."""
    flags = [f for f in viz.CHROMIUM_FLAGS if not f.startswith("--virtual-time-budget")]
    with tempfile.TemporaryDirectory() as profile:
        # virtual time runs the load handlers and the check's timeout without waiting for them
        args = [viz.find_chromium(), *flags, "--virtual-time-budget=15000", f"--user-data-dir={profile}",
                "--dump-dom", page.resolve().as_uri()]
        return subprocess.run(args, capture_output=True, text=True, timeout=timeout_s).stdout


@pytest.fixture(scope="module")
def report_dir(iiwa, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    spec = hidden_effect_scenario(iiwa, "compliance", 21, joints=(2,), n_poses=200)[1]
    cols, _ = simulate(iiwa, spec)
    n = spec.n_poses
    data = TrackerData(q=cols["q"], p=cols["p"], station=np.array(["0"] * n), temp_c=cols["temp_c"], rot=None,
                       direction=cols["direction"], source="sim.csv", rows=np.arange(1, n + 1))
    run_calibrate(iiwa, data, out, effects="geometry,compliance@2", seed=0)
    return out


def test_report_html_is_one_self_contained_file(report_dir):
    page = (report_dir / "report.html").read_text(encoding="utf-8")
    report = json.loads((report_dir / "report.json").read_text())
    assert report["report_html"] == "report.html"
    # nothing is fetched: no src / href pointing at a file or the network, every image inline
    assert not re.search(r"""(src|href)=['"](?!data:)""", page)
    for name in report["plots"] + ["evidence_compliance_2.png", "evidence_geometry.png"]:
        assert f"alt='{name}'" in page, name
    assert "compliance at joint 2" in page and "srcdoc=" in page


def test_report_html_renders_scene_and_plots(report_dir, tmp_path):
    report = json.loads((report_dir / "report.json").read_text())
    checked = tmp_path / "checked.html"
    checked.write_text((report_dir / "report.html").read_text(encoding="utf-8").replace("</body>", CHECK_JS + "</body>"),
                       encoding="utf-8")
    dom = dump_dom(checked)
    m = re.search(r'<pre id="manipcal-check">(.*?)</pre>', dom, re.S)
    assert m, dom[-2000:]
    res = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    shown = {im["alt"]: im for im in res["images"]}
    for name in report["plots"] + ["evidence_compliance_2.png", "evidence_geometry.png"]:
        im = shown[name]
        # decoded at the PNG's own pixel size (matplotlib at 110 dpi: hundreds of pixels a side)
        with Image.open(report_dir / name) as png:
            assert im["complete"] and (im["w"], im["h"]) == png.size, (name, im, png.size)
    # the scene's WebGL canvas fills its 620 px high iframe
    (canvas,) = res["canvases"]
    assert canvas is not None and canvas["webgl"] and canvas["w"] > 300 and canvas["h"] > 300, canvas


def test_report_html_shows_the_robot(report_dir, tmp_path):
    png = viz.screenshot_html(report_dir / "report.html", tmp_path / "report.png", (1200, 1000))
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    # the scene's iframe starts below the headline (~250 px down at this width); the robot's
    # orange joints cover hundreds of pixels there (measured 837; the page without its scene: 22,
    # from anti-aliased plot edges)
    assert orange_pixels(img[250:]) > 300, orange_pixels(img[250:])
    # the page is not blank: the headline cards and the scene's sky gradient
    assert img.std() > 20


def test_base_report_html_renders_paths_and_end_points(sim_session, tmp_path):
    import subprocess
    import sys

    session_dir, _ = sim_session
    plots = tmp_path / "plots"
    script = Path(__file__).resolve().parents[1] / "scripts" / "calibrate_base.py"
    run = subprocess.run([sys.executable, str(script), str(session_dir), "--method", "trace", "--no-diagnosis",
                          "--plots", str(plots)], capture_output=True, text=True, timeout=300, env=checkout_env())
    assert run.returncode == 0, run.stderr
    page = (plots / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)=['"](?!data:)""", page)    # self-contained
    checked = tmp_path / "checked.html"
    checked.write_text(page.replace("</body>", CHECK_JS + "</body>"), encoding="utf-8")
    m = re.search(r'<pre id="manipcal-check">(.*?)</pre>', dump_dom(checked), re.S)
    assert m
    res = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    shown = {im["alt"]: im for im in res["images"]}
    assert set(shown) == {"base_paths.png", "base_end_points.png"}   # no finding searched: no evidence plot
    for name, im in shown.items():
        with Image.open(plots / name) as png:
            assert im["complete"] and (im["w"], im["h"]) == png.size, (name, im, png.size)
    (canvas,) = res["canvases"]
    assert canvas is not None and canvas["webgl"] and canvas["w"] > 300 and canvas["h"] > 300, canvas
