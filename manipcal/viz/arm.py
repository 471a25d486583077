"""Visual inspection of a calibration: meshcat scenes (served or a static page) and base plots.

``python -m manipcal inspect DIR [--html FILE]`` calls :func:`inspect_main`:

* ``DIR`` written by ``manipcal calibrate`` (``calibration.json`` + ``predictions.csv``): the
  robot (its URDF visuals, Pinocchio's ``MeshcatVisualizer``) in its base frame, the measured
  points brought from the tracker frame into the base frame with the fitted registration, the
  nominal and calibrated predictions and the error vectors (magnified, coloured by size), and an
  animation whose time slider steps the robot through the poses (:func:`arm_scene`);
* ``DIR`` holding a base calibration JSON of ``manipcal base``: ground truth and
  odometry paths before and after the calibration (:func:`base_scene`, in
  :mod:`manipcal.viz.base`).

``--html FILE`` writes one self-contained page (meshcat's viewer script and the scene inline, a
legend and colour bar laid over it) and needs no server: :class:`StaticWindow` stands in for
meshcat's zmq server and keeps the scene tree the way that server does. Without ``--html`` a
meshcat server is started, the scene is sent to it, and the server is stopped on Ctrl-C.

meshcat, Pinocchio's visualiser and matplotlib are imported inside the functions that need them:
``import manipcal.viz.arm`` works without them, and a missing one gives a one-line hint
(:class:`ViewerMissing`).
"""
from __future__ import annotations

import json
import sys
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.csvtable import read_table
from ..errors import CalibrationError
from ..io.files import atomic_path, write_text_atomic
from .scene import (CALIBRATED_RGB, MEASURED_RGB, NOMINAL_RGB, VIEWER_HINT, StaticWindow,  # noqa: F401
                    ViewerMissing, balls_mesh, colours_from_values, floor_grid, import_meshcat,
                    import_pyplot, legend_html, nice_magnification, set_camera, set_mesh,
                    static_visualizer, swatch, tubes_mesh)

#: The scene helpers' former private names (:mod:`manipcal.viz.scene` has them now).
_import_meshcat = import_meshcat
_import_pyplot = import_pyplot

__all__ = ["ViewerMissing", "StaticWindow", "static_visualizer", "ArmInspection", "arm_title",
           "load_arm_inspection", "arm_scene", "arm_html", "base_scene", "plot_base_paths", "plot_end_points",
           "inspect_main", "colours_from_values", "nice_magnification", "screenshot_html", "find_chromium"]

#: Direction from the target to the camera of the arm scene (x, y, z), a three-quarter view.
ARM_VIEW = np.array([0.75, -0.55, 0.45])
#: Largest number of poses put in the animation (the page carries every keyframe).
MAX_ANIMATED_POSES = 400


# --------------------------------------------------------------------------- arm

@dataclass(frozen=True)
class ArmInspection:
    """What the arm scene shows, read from a ``manipcal calibrate`` output folder.

    Attributes
    ----------
    robot : manipcal.Robot
    q : ndarray, shape (N, n) [rad]
    station : ndarray of str, shape (N,)
    measured, nominal, calibrated : ndarray, shape (N, 3) [m]
        Measured point and predictions in the robot base frame.
    split : ndarray of str, shape (N,)
        ``"train"`` or ``"test"``.
    title : str
    u95 : ndarray, shape (N,) [m], or None
        The calibrated prediction's 95 % radius (``u95_mm`` of ``predictions.csv``, when written).
    """

    robot: object
    q: np.ndarray
    station: np.ndarray
    measured: np.ndarray
    nominal: np.ndarray
    calibrated: np.ndarray
    split: np.ndarray
    title: str = ""
    u95: np.ndarray | None = None

    @property
    def err_nominal(self) -> np.ndarray:
        """|nominal - measured|, shape (N,) [m]."""
        return np.linalg.norm(self.nominal - self.measured, axis=1)

    @property
    def err_calibrated(self) -> np.ndarray:
        """|calibrated - measured|, shape (N,) [m]."""
        return np.linalg.norm(self.calibrated - self.measured, axis=1)


_PRED_XYZ = {"measured": ("x", "y", "z"), "nominal": ("x_nom", "y_nom", "z_nom"),
             "calibrated": ("x_cal", "y_cal", "z_cal")}


def _read_predictions(path: Path, n_joints: int) -> dict:
    """``predictions.csv`` of ``manipcal calibrate``: columns in mm, returned in metres."""
    qcols = [f"q{j}" for j in range(1, n_joints + 1)]
    xyz = [c for cols in _PRED_XYZ.values() for c in cols]
    table = read_table(path, delimiter=",", decimal_comma=False,
                       expected="the predictions.csv header of manipcal calibrate")
    table.require(qcols + ["station"] + xyz, "the predictions.csv columns of manipcal calibrate")
    num = {c: table.numbers(c, "a number") for c in qcols + xyz}
    out = {"q": np.column_stack([num[c] for c in qcols]),
           "station": np.array([c.strip() for c in (row[table.col["station"]] for row in table.cells)], dtype=str)}
    for key, cols in _PRED_XYZ.items():
        out[key] = 1e-3 * np.column_stack([num[c] for c in cols])
    split = table.col.get("split")
    out["split"] = np.array([(row[split].strip() if split is not None else "") or "train" for row in table.cells],
                            dtype=str)
    if "u95_mm" in table.col:   # older files have no uncertainty column; inf is a valid radius
        u95 = []
        for r, cell in zip(table.rows, table.text("u95_mm", "an uncertainty [mm]")):
            try:
                u95.append(1e-3 * float(cell))
            except ValueError:
                raise table.error(r, "u95_mm", f"{cell!r} is not a number, expected an uncertainty [mm]") from None
        out["u95"] = np.array(u95)
    return out


def base_from_tracker(points, registration) -> np.ndarray:
    """Tracker-frame points into the robot base frame with the inverse registration.

    Parameters
    ----------
    points : ndarray, shape (N, 3) [m], tracker frame
    registration : ndarray, shape (6,) or (N, 6)
        Base in tracker: translation [m] then rotation vector [rad] (``pin.exp3``), per point
        or shared.

    Returns
    -------
    ndarray, shape (N, 3) [m], base frame: ``R^T (p - t)``.
    """
    import pinocchio as pin

    p = np.asarray(points, dtype=float).reshape(-1, 3)
    reg = np.broadcast_to(np.asarray(registration, dtype=float), (len(p), 6))
    out = np.empty_like(p)
    for key in np.unique(reg, axis=0):   # one rotation per station
        rows = np.all(reg == key, axis=1)
        base_in_tracker_R = pin.exp3(key[3:])
        out[rows] = (p[rows] - key[:3]) @ base_in_tracker_R
    return out


def arm_title(report: dict) -> str:
    """The arm scene's title: the robot, the data file and the selected model of a ``report.json``."""
    return f"{report['robot']}: {Path(report['data']).name}, model {report['selected']}"


def load_arm_inspection(out_dir) -> ArmInspection:
    """Read ``calibration.json`` and ``predictions.csv`` of a ``manipcal calibrate`` folder.

    The registration ``reg_{station}_x, y, z`` [m], ``reg_{station}_rx, ry, rz`` [rad, rotation
    vector] of each station in ``calibration.json`` takes the tracker-frame columns into the base
    frame. The error vectors are those of ``predictions.csv`` (the report's training-pose fit:
    held-out rows show true prediction errors), rotated; the placement of the points follows the
    all-pose fit of ``calibration.json`` (the two differ by a fraction of a millimetre).

    Parameters
    ----------
    out_dir : str or Path

    Returns
    -------
    ArmInspection

    Raises
    ------
    CalibrationError
        A missing file or column, a station without registration.
    """
    from ..arm.calibration import load_calibration

    out_dir = Path(out_dir)
    cal = load_calibration(out_dir / "calibration.json")
    robot = cal.model.robot
    pred = _read_predictions(out_dir / "predictions.csv", robot.n_joints)
    values = cal.values()
    reg = np.empty((len(pred["q"]), 6))
    for s in np.unique(pred["station"]):
        keys = [f"reg_{s}_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]
        if any(k not in values for k in keys):
            raise CalibrationError(f"{out_dir / 'predictions.csv'}: station {s!r} has no registration "
                                   f"in calibration.json (stations: {list(cal.model.stations)})")
        reg[pred["station"] == s] = [values[k] for k in keys]
    pts = {k: base_from_tracker(pred[k], reg) for k in _PRED_XYZ}
    title = f"{Path(robot.urdf_path).stem}: {out_dir.resolve().name}"
    try:   # the report names the data and the selected model
        report = json.loads((out_dir / "report.json").read_text(encoding="utf-8"))
        title = arm_title(report)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return ArmInspection(robot=robot, q=pred["q"], station=pred["station"], split=pred["split"],
                         title=title, u95=pred.get("u95"), **pts)


def _robot_visualizer(vis, robot, show: bool = True):
    """Pinocchio's MeshcatVisualizer of ``robot`` (URDF visuals) drawing into ``vis``."""
    import pinocchio as pin

    try:
        from pinocchio.visualize import MeshcatVisualizer
    except ImportError as exc:  # pragma: no cover - pinocchio always ships it
        raise ViewerMissing(f"{VIEWER_HINT} ({exc})") from None
    from ..arm.robot import example_robot_data_dir

    urdf = str(robot.urdf_path)
    dirs = [str(Path(urdf).parent)]
    try:
        dirs.append(str(example_robot_data_dir().parent))   # package://example-robot-data/...
        dirs.append(str(example_robot_data_dir()))          # package://ur_description/...
    except CalibrationError:  # pragma: no cover - example-robot-data is a dependency
        pass
    try:
        visual = pin.buildGeomFromUrdf(robot.model, urdf, pin.GeometryType.VISUAL, package_dirs=dirs)
    except ValueError as exc:   # a mesh the URDF names is not on this machine
        raise CalibrationError(f"{urdf}: cannot draw the robot: {exc}") from None
    viz = MeshcatVisualizer(robot.model, visual.copy(), visual)
    viz.initViewer(viewer=vis)
    if show:
        viz.loadViewerModel(rootNodeName="robot")
    return viz


def arm_scene(vis, insp: ArmInspection, *, show_robot: bool = True, magnify: float | None = None,
              animate: bool = True, colour_by: str = "error") -> dict:
    """Draw an arm calibration into a meshcat visualiser.

    Nodes (each can be hidden in meshcat's scene tree): ``robot`` (URDF visuals), ``points/measured``,
    ``points/nominal`` and ``points/calibrated`` (the predictions drawn at ``measured + magnify *
    (prediction - measured)``), ``errors/nominal`` and ``errors/calibrated`` (the magnified error
    vectors coloured by their true length on one 0..``vmax_mm`` viridis scale), ``current`` (a ring
    around the pose shown). The animation has one keyframe per pose (at most
    :data:`MAX_ANIMATED_POSES`, evenly picked): its time slider steps the robot through the poses.

    Parameters
    ----------
    vis : meshcat.Visualizer
    insp : ArmInspection
    show_robot : bool
    magnify : float, optional
        Error magnification (default :func:`nice_magnification` to 0.12 m).
    animate : bool
    colour_by : {"error", "u95"}
        ``"u95"``: the calibrated error vectors and a ``points/u95`` ball at each measured point
        are coloured by the pose's u95 on a 0..``vmax_u95_mm`` scale (needs ``insp.u95``); the
        nominal errors keep their own scale.

    Returns
    -------
    dict
        ``magnify``, ``vmax_mm``, ``vmax_u95_mm`` (with u95), ``mean_nominal_mm``, ``max_nominal_mm``, ``mean_calibrated_mm``,
        ``max_calibrated_mm``, ``n_poses``, ``n_test`` (of all poses), ``n_drawn`` (the poses drawn: at most
        :data:`manipcal.core.large_n.PLOT_MAX_POSES`, a seeded random subset above), ``animated_poses`` (indices
        into the poses drawn).
    """
    import_meshcat()
    e_nom, e_cal = insp.err_nominal, insp.err_calibrated
    k = nice_magnification(e_nom, 0.15) if magnify is None else float(magnify)
    vmax = float(np.percentile(e_nom, 99)) if len(e_nom) else 1e-3
    vmax = max(vmax, float(e_cal.max(initial=0.0)), 1e-9)
    stats = {"mean_nominal_mm": 1e3 * float(e_nom.mean()), "max_nominal_mm": 1e3 * float(e_nom.max()),
             "mean_calibrated_mm": 1e3 * float(e_cal.mean()), "max_calibrated_mm": 1e3 * float(e_cal.max()),
             "n_poses": int(len(e_nom)), "n_test": int(np.sum(insp.split == "test"))}
    insp = _drawn_inspection(insp)
    vmax_u = _draw_errors(vis, insp, k, vmax, colour_by)
    m = insp.measured
    _draw_current_and_floor(vis, insp)
    picked = np.unique(np.linspace(0, len(m) - 1, min(len(m), MAX_ANIMATED_POSES)).round().astype(int))
    if show_robot:
        _draw_robot(vis, insp, picked if animate else None)
    return {"magnify": k, "vmax_mm": 1e3 * vmax, **stats, "n_drawn": int(len(m)),
            "animated_poses": picked.tolist(), "colour_by": colour_by,
            **({"vmax_u95_mm": 1e3 * vmax_u} if colour_by == "u95" else {})}


def _drawn_inspection(insp: ArmInspection) -> ArmInspection:
    """``insp`` on the poses the page draws: at most :data:`manipcal.core.large_n.PLOT_MAX_POSES`,
    a seeded random subset (the page carries a few kB per pose drawn; the figures of
    :func:`arm_scene` are of all poses, the legend says how many are drawn)."""
    from ..core.large_n import plot_subset

    n = len(insp.err_nominal)
    drawn = plot_subset(np.arange(n))
    if len(drawn) < n:
        insp = dataclasses.replace(insp, q=insp.q[drawn], station=insp.station[drawn], measured=insp.measured[drawn],
                                   nominal=insp.nominal[drawn], calibrated=insp.calibrated[drawn],
                                   split=insp.split[drawn], u95=None if insp.u95 is None else insp.u95[drawn])
    return insp


def _draw_errors(vis, insp: ArmInspection, k: float, vmax: float, colour_by: str) -> float | None:
    """The measured and predicted points (``points/*``) and the magnified error vectors (``errors/*``).

    Parameters
    ----------
    vis : meshcat.Visualizer
    insp : ArmInspection
        The poses drawn.
    k : float
        Error magnification.
    vmax : float [m]
        Top of the errors' colour scale.
    colour_by : {"error", "u95"}

    Returns
    -------
    float or None
        Top of the u95 colour scale [m] (``colour_by == "u95"``).
    """
    e_nom, e_cal = insp.err_nominal, insp.err_calibrated
    m = insp.measured
    tip_nom = m + k * (insp.nominal - m)
    tip_cal = m + k * (insp.calibrated - m)
    set_mesh(vis["points/measured"], balls_mesh(m, 0.008, MEASURED_RGB))
    set_mesh(vis["points/nominal"], balls_mesh(tip_nom, 0.006, NOMINAL_RGB))
    set_mesh(vis["points/calibrated"], balls_mesh(tip_cal, 0.006, CALIBRATED_RGB))
    set_mesh(vis["errors/nominal"], tubes_mesh(m, tip_nom, 0.0035, colours_from_values(e_nom, vmax)))
    vmax_u = None
    if colour_by == "u95":
        if insp.u95 is None:
            raise CalibrationError("--colour-by u95: predictions.csv has no u95_mm column (calibrate again)")
        vmax_u = max(float(insp.u95.max(initial=0.0)), 1e-9)
        set_mesh(vis["errors/calibrated"], tubes_mesh(m, tip_cal, 0.0035, colours_from_values(insp.u95, vmax_u)))
        set_mesh(vis["points/u95"], balls_mesh(m, 0.011, colours_from_values(insp.u95, vmax_u)), opacity=0.6)
    else:
        set_mesh(vis["errors/calibrated"], tubes_mesh(m, tip_cal, 0.0035, colours_from_values(e_cal, vmax)))
    test = insp.split == "test"
    if test.any():  # held-out poses: a translucent grey halo
        set_mesh(vis["points/held_out"], balls_mesh(m[test], 0.014, (0.75, 0.75, 0.75)), opacity=0.5)
    return vmax_u


def _draw_current_and_floor(vis, insp: ArmInspection) -> None:
    """The ring around the pose shown (``current``, at the first) and the floor grid (0.25 m)
    under the measured points."""
    import meshcat.geometry as mg
    import meshcat.transformations as tf

    m = insp.measured
    vis["current"].set_object(mg.Sphere(0.03), mg.MeshBasicMaterial(color=0x1565C0, opacity=0.45,
                                                                        transparent=True))
    vis["current"].set_transform(tf.translation_matrix(m[0]))
    reach = float(np.max(np.abs(m[:, :2]))) + 0.2
    floor_grid(vis, [-reach, -reach], [reach, reach], 0.25)
    vis["/Axes"].set_property("visible", False)   # its x axis shades through the robot's orange


def _draw_robot(vis, insp: ArmInspection, picked: np.ndarray | None) -> None:
    """The robot (``robot``) at the first pose and, with ``picked``, an animation stepping through
    those poses (one keyframe each, held 0.96 of a frame).

    Parameters
    ----------
    vis : meshcat.Visualizer
    insp : ArmInspection
        The poses drawn.
    picked : ndarray of int, or None
        Indices of the animated poses (None: no animation).
    """
    import meshcat.animation as ma
    import meshcat.transformations as tf

    m = insp.measured
    viz = _robot_visualizer(vis, insp.robot)
    viz.display(insp.q[0])
    if picked is None:
        return
    anim = ma.Animation(default_framerate=2)
    for frame, i in enumerate(picked):
        with anim.at_frame(vis, frame) as f:
            viz.viewer = f
            viz.display(insp.q[i])
            f["current"].set_transform(tf.translation_matrix(m[i]))
        # hold each pose, then step to the next: the same keys again 0.96 later (what
        # displaying the pose again records, without its kinematics and quaternions)
        for clip in anim.clips.values():
            for track in clip.tracks.values():
                if track.frames and track.frames[-1] == frame:
                    track.set_property(frame + 0.96, track.values[-1])
    viz.viewer = vis
    vis.set_animation(anim, play=False)


def arm_legend(insp: ArmInspection, info: dict) -> str:
    """The legend and colour bar of :func:`arm_scene` as HTML."""
    k = info["magnify"]
    drawn = "" if info.get("n_drawn", info["n_poses"]) >= info["n_poses"] else f"; a random {info['n_drawn']} drawn"
    rows = [swatch(MEASURED_RGB, f"measured ({info['n_poses']} poses, {info['n_test']} held out, grey halo{drawn}), "
                                  "base frame"),
            swatch(NOMINAL_RGB, f"nominal prediction: mean {info['mean_nominal_mm']:.3f}, "
                                 f"max {info['max_nominal_mm']:.3f} mm"),
            swatch(CALIBRATED_RGB, f"calibrated: mean {info['mean_calibrated_mm']:.3f}, "
                                    f"max {info['max_calibrated_mm']:.3f} mm")]
    notes = [f"Error vectors from the measured point, magnified x{k:g}; predictions drawn at their tips.",
             "Open Controls (right) &rsaquo; Animations: the time slider steps the robot through the poses; "
             "the scene tree hides robot, points or errors."]
    if info.get("colour_by") == "u95":
        notes.insert(0, "Calibrated error vectors and the balls at the measured points coloured by u95, the radius "
                        "holding the measured point with 95 % probability (the nominal's by |error|).")
        return legend_html(insp.title, rows, (info["vmax_u95_mm"], "u95 [mm]"), notes)
    return legend_html(insp.title, rows, (info["vmax_mm"], "|error| [mm]"), notes)


def arm_camera(vis, insp: ArmInspection) -> None:
    """A three-quarter view of the robot and its measured points."""
    centre = 0.5 * (insp.measured.min(axis=0) + insp.measured.max(axis=0))
    target = 0.5 * (centre + np.array([0.0, 0.0, 0.5]))       # between the points and the arm's waist
    span = float(np.max(insp.measured.max(axis=0) - insp.measured.min(axis=0)))
    dist = 1.05 * max(span, 1.0)
    set_camera(vis, target + dist * ARM_VIEW / np.linalg.norm(ARM_VIEW), target)


def arm_html(out_dir, html_path, *, show_robot: bool = True, colour_by: str = "error") -> dict:
    """Write the static page of a ``manipcal calibrate`` folder (atomically).

    Parameters
    ----------
    out_dir : str or Path
    html_path : str or Path
    show_robot : bool

    Returns
    -------
    dict
        What :func:`arm_scene` returns.
    """
    insp = load_arm_inspection(out_dir)
    vis, window = static_visualizer()
    info = arm_scene(vis, insp, show_robot=show_robot, colour_by=colour_by)
    arm_camera(vis, insp)
    write_text_atomic(html_path, window.html(arm_legend(insp, info), title=insp.title))
    return info


# --------------------------------------------------------------------------- bases (thin wrappers)

def base_scene(session_dir, calibration_json, html_path=None, *, vis=None) -> dict:
    """Ground truth and odometry before/after a base calibration; see
    :func:`manipcal.viz.base.base_scene`."""
    from .base import base_scene as _base_scene

    return _base_scene(session_dir, calibration_json, html_path, vis=vis)


def plot_base_paths(session, nominal, calibrated, path, *, title: str | None = None) -> None:
    """Base paths plot (PNG); see :func:`manipcal.viz.base.plot_base_paths`."""
    from .base import plot_base_paths as _plot

    _plot(session, nominal, calibrated, path, title=title)


def plot_end_points(session, nominal, calibrated, path, *, title: str | None = None) -> dict:
    """UMBmark end-point scatter (PNG); see :func:`manipcal.viz.base.plot_end_points`."""
    from .base import plot_end_points as _plot

    return _plot(session, nominal, calibrated, path, title=title)


# --------------------------------------------------------------------------- screenshots

#: Headless Chromium flags that render meshcat's WebGL without a GPU (SwiftShader).
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--virtual-time-budget=8000")


def find_chromium() -> str | None:
    """Path of a Chromium executable (``chromium``, ``chromium-browser``), or None."""
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot_html(page, png, size=(1000, 800), timeout_s: float = 45.0) -> Path:
    """Render a static page in headless Chromium and save a PNG (written atomically).

    Parameters
    ----------
    page : path-like
        An HTML file (e.g. from :func:`arm_html` or :func:`base_scene`).
    png : path-like
    size : (int, int)
        Window width and height [px].
    timeout_s : float
        The browser and its helper processes are killed after this.

    Returns
    -------
    Path
        ``png``.

    Raises
    ------
    ViewerMissing
        No Chromium on the PATH.
    RuntimeError
        Chromium did not finish or wrote no image.
    """
    import os
    import signal
    import subprocess
    import tempfile

    exe = find_chromium()
    if exe is None:
        raise ViewerMissing("screenshots need Chromium (Debian: apt-get install -y chromium)")
    png = Path(png)
    # Chromium picks the format from the extension: the temporary file ends in .png
    with atomic_path(png, suffix=".png") as tmp:
        with tempfile.TemporaryDirectory() as profile:
            args = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={tmp}",
                    f"--window-size={int(size[0])},{int(size[1])}", Path(page).resolve().as_uri()]
            proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)   # the browser and its helpers: its own process group
                proc.wait()
                raise RuntimeError(f"chromium did not finish rendering {page} in {timeout_s:g} s") from None
        if not os.path.getsize(tmp):
            raise RuntimeError(f"chromium wrote no screenshot of {page}")
    return png


# --------------------------------------------------------------------------- CLI

def _find_base_json(d: Path) -> Path | None:
    for p in sorted(d.glob("*.json")):
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue
        if isinstance(doc, dict) and "wheel_diameters_m" in doc and "session" in doc:
            return p
    return None


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _serve(build) -> int:
    """Start a meshcat server, draw with ``build(vis)``, wait for Ctrl-C (or SIGTERM), stop the server."""
    import signal
    import time

    meshcat = import_meshcat()
    # Ctrl-C even when started in the background (SIGINT inherited as ignored), and a plain
    # ``kill``: both end in the ``finally`` below, which stops the server process
    old = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    vis = meshcat.Visualizer()
    try:
        build(vis)
        print(f"scene at {vis.url()}  (Ctrl-C to stop the server)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    finally:
        proc = vis.window.server_proc
        if proc is not None:
            proc.kill()
            proc.wait()
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def _colour_bar_plane(vis, vmax_mm: float, where, facing=(0.0, -1.0)) -> None:
    """The colour bar as a textured plane in the scene (the served page has no overlay).

    Parameters
    ----------
    vmax_mm : float
        Top of the scale [mm].
    where : sequence of 3 floats [m]
        Centre of the bar.
    facing : sequence of 2 floats
        Horizontal direction (x, y) towards the viewer.
    """
    import io

    import meshcat.geometry as mg
    import meshcat.transformations as tf

    plt = import_pyplot()
    fig, ax = plt.subplots(figsize=(4, 0.9), dpi=100)
    ax.imshow(np.linspace(0, 1, 256)[None, :], aspect="auto", extent=(0, vmax_mm, 0, 1),
              cmap="viridis")
    ax.set_yticks([])
    ax.set_xlabel("|error| [mm]")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    tex = mg.ImageTexture(image=mg.PngImage(buf.getvalue()))
    # meshcat 0.3.2 has no plane: a thin box, its -y face (towards a viewer at -y) carries the image
    vis["colour_bar"].set_object(mg.Box([0.6, 0.001, 0.135]), mg.MeshBasicMaterial(map=tex))
    yaw = float(np.arctan2(facing[0], -facing[1]))     # turns the box's -y face towards ``facing``
    vis["colour_bar"].set_transform(tf.translation_matrix(where) @ tf.rotation_matrix(yaw, [0, 0, 1]))


def inspect_main(args) -> int:
    """``python -m manipcal inspect DIR [--html FILE]`` (``args.dir``, ``args.html``)."""
    d = Path(args.dir)
    if not d.is_dir():     # before the viewer's import: a missing viewer would hide a missing folder
        what = ("no such folder" if not d.exists() else
                f"a file, expected a folder; its folder is {d.parent}" if d.name == "calibration.json" else
                "a file, expected a folder")
        print(f"manipcal inspect: error: {d}: {what} (the output folder of manipcal calibrate, or one holding "
              "a manipcal base --json file)", file=sys.stderr)
        return 2
    try:
        import_meshcat()
        if (d / "calibration.json").is_file():
            if args.html:
                info = arm_html(d, args.html, colour_by=getattr(args, "colour_by", "error"))
                scale = (f"colour scale u95 0..{info['vmax_u95_mm']:.3g} mm" if "vmax_u95_mm" in info
                         else f"colour scale |error| 0..{info['vmax_mm']:.3g} mm")
                print(f"wrote {args.html}: {info['n_poses']} poses, errors magnified x{info['magnify']:g}, {scale}")
                return 0
            insp = load_arm_inspection(d)

            def build(vis):
                info = arm_scene(vis, insp, colour_by=getattr(args, "colour_by", "error"))
                arm_camera(vis, insp)
                lo, hi = insp.measured.min(axis=0), insp.measured.max(axis=0)
                _colour_bar_plane(vis, info.get("vmax_u95_mm", info["vmax_mm"]), [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2] + 0.15],
                                  facing=ARM_VIEW[:2])
                print(f"{info['n_poses']} poses; errors magnified x{info['magnify']:g}; "
                      f"nominal mean {info['mean_nominal_mm']:.3f} mm, calibrated {info['mean_calibrated_mm']:.3f} mm")
            return _serve(build)
        base_json = _find_base_json(d)
        if base_json is not None:
            from .base import base_scene as _base_scene, session_dir_for

            session_dir = session_dir_for(base_json)
            if args.html:
                info = _base_scene(session_dir, base_json, args.html)
                print(f"wrote {args.html}: session {info['session']}, {info['n_runs']} runs")
                return 0
            return _serve(lambda vis: _base_scene(session_dir, base_json, None, vis=vis))
    except ViewerMissing as exc:
        print(f"manipcal inspect: error: {exc}", file=sys.stderr)
        return 2
    print(f"manipcal inspect: error: {d}: neither a calibrate output (calibration.json) nor a folder with a base "
          f"calibration JSON (manipcal base --json)", file=sys.stderr)
    return 2
