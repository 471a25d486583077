"""The static inspection pages in a real browser: headless Chromium renders them (WebGL through
SwiftShader) and the screenshots show the robot, the colour bar and the base paths.

Skipped when Chromium is not installed (Debian: ``apt-get install -y chromium``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")
Image = pytest.importorskip("PIL.Image")

from manipcal.viz import scene as S  # noqa: E402
from manipcal.viz import arm as viz

from helpers import orange_pixels, synthetic_inspection  # noqa: E402

pytestmark = pytest.mark.skipif(viz.find_chromium() is None, reason="chromium not installed (apt-get install -y chromium)")

SIZE = (1000, 800)


def screenshot(page: Path, out: Path) -> np.ndarray:
    """Render ``page`` in headless Chromium; the screenshot as an (H, W, 3) int array."""
    viz.screenshot_html(page, out, SIZE)
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape == (SIZE[1], SIZE[0], 3)
    return img


def near(img: np.ndarray, rgb, tol: int = 30) -> np.ndarray:
    return np.all(np.abs(img - np.asarray(rgb) * 255) <= tol, axis=-1)


@pytest.fixture(scope="module")
def arm_pages(tmp_path_factory):
    """The same synthetic scene and camera with and without the robot."""
    d = tmp_path_factory.mktemp("pages")
    insp = synthetic_inspection()
    pages = {}
    for show in (True, False):
        vis, window = viz.static_visualizer()
        info = viz.arm_scene(vis, insp, show_robot=show)
        viz.arm_camera(vis, insp)
        pages[show] = d / f"arm_{show}.html"
        pages[show].write_text(window.html(viz.arm_legend(insp, info)), encoding="utf-8")
    return pages


def test_robot_is_drawn(arm_pages, tmp_path):
    with_robot = screenshot(arm_pages[True], tmp_path / "with.png")
    without = screenshot(arm_pages[False], tmp_path / "without.png")
    # not blank: the sky gradient, the points and the overlay give a wide spread of values
    assert with_robot.std() > 20
    # the robot at this distance covers thousands of pixels (measured ~2000 with the default
    # 1000 x 800 window); the robot-less page has none of its orange
    n_with, n_without = orange_pixels(with_robot), orange_pixels(without)
    assert n_with > 500, n_with
    assert n_without < 20, n_without


def test_colour_bar_and_points_are_visible(arm_pages, tmp_path):
    img = screenshot(arm_pages[True], tmp_path / "page.png")
    overlay = img[:300, :380]                            # the legend box, top left (CSS: left/top 10 px)
    # both ends of the viridis bar, rendered by the page's CSS gradient (rows of >= 100 px each)
    assert near(overlay, S.viridis(1.0)[0]).sum() > 100
    assert near(overlay, S.viridis(0.0)[0]).sum() > 100
    scene = img[300:, :]
    # the measured points (dark balls) and the nominal predictions (crimson) are in the 3-D view
    assert near(scene, viz.MEASURED_RGB, 25).sum() > 50
    assert near(scene, viz.NOMINAL_RGB, 40).sum() > 20


def test_base_paths_are_drawn(sim_session, tmp_path):
    from manipcal.viz import base as V

    d, js = sim_session
    V.base_scene(d, js, tmp_path / "base.html")
    img = screenshot(tmp_path / "base.html", tmp_path / "base.png")
    scene = img[220:, :]                                 # below the legend
    # the floor strips (5 mm wide, a 0.75 m square seen from ~1 m): hundreds of pixels each. The
    # ground truth is not counted: here the calibrated odometry (the true geometry) lies on it.
    assert near(scene, V.BEFORE_RGB, 40).sum() > 200
    assert near(scene, V.AFTER_RGB, 40).sum() > 200
    # the base body (light grey disc) stands on the path
    # (tolerance 15: the floor grid, (158, 163, 178), stays out; the disc is ~80 x 70 px)
    assert near(scene, (0.69, 0.69, 0.69), 15).sum() > 1500
