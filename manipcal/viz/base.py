"""Visual inspection of a base calibration: meshcat scene of the paths and two matplotlib plots.

* :func:`base_scene`: ground truth and odometry before / after the calibration of every run of an
  OptiOdom session, on the floor of a meshcat scene, with a base model that an animation drives
  along the first run (ground truth) next to its two odometry estimates; a static page with
  ``html_path``.
* :func:`plot_base_paths`: the same paths in a PNG (CW and CCW runs side by side).
* :func:`plot_end_points`: the UMBmark end-point scatter ("Calibration of wheeled mobile robots with
  differential drive mechanisms: an experimental approach", eq. 4-5, Borenstein's figure): per run
  the end error ``truth - odometry`` in the run's start frame, before and after, with the CW and CCW
  centroids and ``E_max,syst = max(|c_cw|, |c_ccw|)``.

The calibration is read from the JSON of ``manipcal base --json`` with
:func:`calibrated_spec_from_json` (an adapter: that format carries the calibrated diameters and
wheelbase and, for a trace fit, the fitted deviations, but not the calibrated spec itself).
meshcat and matplotlib are imported inside the functions.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..effects.effect import effect_trait
from ..errors import CalibrationError
from ..mobile import model as B
from ..mobile import trace as T

__all__ = ["calibrated_spec_from_json", "load_base_calibration", "session_dir_for", "session_paths", "base_scene",
           "plot_base_paths", "plot_end_points", "end_point_clusters"]

GROUND_TRUTH_RGB = (0.05, 0.05, 0.05)
BEFORE_RGB = (0.86, 0.08, 0.35)   # the arm scene's "nominal" colour
AFTER_RGB = (0.10, 0.55, 0.95)    # the arm scene's "calibrated" colour


def _read_json(path) -> dict:
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the base calibration ({exc})") from None
    for key in ("session", "wheel_diameters_m", "wheelbase_m"):
        if key not in doc:
            raise CalibrationError(f"{path}: not a base calibration of manipcal base "
                                   f"(key {key!r} missing)")
    return doc


def _numbers(value, message: str, scalar: bool = False) -> np.ndarray:
    """``value`` as finite float64 (an array, or a 0-d one when ``scalar``); CalibrationError(message)
    otherwise (null, text, NaN)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(message) from None
    if (a.ndim != 0 if scalar else a.ndim != 1) or not np.all(np.isfinite(a)):
        raise CalibrationError(message)
    return a


def calibrated_spec_from_json(doc: dict, nominal: B.BaseSpec, where: str = "calibration JSON") -> B.BaseSpec:
    """The calibrated spec of a ``manipcal base --json`` file, rebuilt on the nominal spec.

    Uses ``wheel_diameters_m`` (in the order of ``wheel_names``, the spec's wheel order, as
    :func:`manipcal.mobile.session.calibrate_session` writes them; a file without
    ``wheel_names``, written before they existed, holds a differential drive's ``[left,
    right]``), ``wheelbase_m`` (separation or mean
    centre distance, :attr:`BaseSpec.wheelbase`) and, when present, the fitted deviations in
    ``parameters`` other than diameters and wheelbase (mounting yaws, wheel positions). On a
    base of fixed wheels a yaw there is the common crab angle: every wheel's yaw turns by it.

    Parameters
    ----------
    doc : dict
        The parsed JSON.
    nominal : BaseSpec
    where : str
        Named in error messages.

    Returns
    -------
    BaseSpec

    Raises
    ------
    CalibrationError
        Wrong number of diameters, a non-positive value, an unknown parameter name.
    """
    n = nominal.n_wheels
    for key in ("wheel_diameters_m", "wheelbase_m"):
        if key not in doc:
            raise CalibrationError(f"{where}: key {key!r} missing: not a base calibration of manipcal base")
    D = _numbers(doc["wheel_diameters_m"], f"{where}: 'wheel_diameters_m': expected a list of {n} numbers [m]")
    if D.shape != (n,):
        raise CalibrationError(f"{where}: wheel_diameters_m has {D.size} values, the base has {n} wheels")
    spec_names = [w.name for w in nominal.wheels]
    if "wheel_names" in doc:
        written = [str(w) for w in doc["wheel_names"]]
        if sorted(written) != sorted(spec_names):
            raise CalibrationError(f"{where}: wheel_names {written} are not the wheels of the base "
                                   f"{spec_names}")
        D = D[[written.index(w) for w in spec_names]]
    elif nominal.drive == "diff" and spec_names == ["right", "left"]:
        D = D[::-1]                                   # legacy files: [left, right]
    L = float(_numbers(doc["wheelbase_m"], f"{where}: 'wheelbase_m': expected a number [m]", scalar=True))
    if not (np.all(D > 0) and L > 0):
        raise CalibrationError(f"{where}: diameters and wheelbase must be positive, got {D.tolist()}, {L}")
    space = B.param_space(nominal)
    x = np.zeros(len(space))
    x[:n] = D - nominal.diameters
    x[space.names.index("wheelbase")] = L - nominal.wheelbase
    params = doc.get("parameters") or {}
    if not isinstance(params, dict):
        raise CalibrationError(f"{where}: 'parameters': expected an object {{name: {{\"value\": number}}}}, "
                               f"got {type(params).__name__}")
    for name, p in params.items():
        if name not in space.names:
            raise CalibrationError(f"{where}: parameters: unknown base parameter {name!r}")
        if effect_trait(space.params[space.names.index(name)].effect, "folded", False):
            continue    # in wheel_diameters_m and wheelbase_m already (base.apply folds the scale in)
        what = f"{where}: parameters: {name!r}: expected {{\"value\": a finite number}}"
        if not isinstance(p, dict) or "value" not in p:
            raise CalibrationError(f"{what}, got {p!r}")
        x[space.names.index(name)] = float(_numbers(p["value"], f"{what}, got {p['value']!r}", scalar=True))
    if all(w.kind == "fixed" for w in nominal.wheels):
        # fixed wheels: a fitted yaw is the common crab angle, which moves every wheel's yaw
        # (the tie of manipcal.mobile.trace.TraceProblem; its JSON names wheel 1's alone)
        yaw = space.mask("wheel_mount_angle")
        x[yaw] = x[yaw].sum()
    return B.apply(nominal, x)


def session_dir_for(json_path) -> Path:
    """The session folder of a base calibration JSON.

    ``session_path`` in the JSON when present, else a folder named after ``session`` beside the
    JSON (a copy or a symbolic link).

    Raises
    ------
    CalibrationError
        Neither exists.
    """
    json_path = Path(json_path)
    doc = _read_json(json_path)
    candidates = []
    if doc.get("session_path"):
        candidates.append(Path(doc["session_path"]))
    candidates.append(json_path.parent / str(doc["session"]))
    for c in candidates:
        if (c / f"{c.name}_metadata.csv").is_file():
            return c
    raise CalibrationError(f"{json_path}: session {doc['session']!r} not found (looked in "
                           + ", ".join(str(c) for c in candidates)
                           + "); add \"session_path\" to the JSON or link the session folder beside it")


def session_paths(session, nominal: B.BaseSpec, calibrated: B.BaseSpec) -> list[dict]:
    """Ground truth and the two odometries of every run, started at the true start pose.

    Returns
    -------
    list of dict
        ``name``, ``direction`` (+1 CCW, -1 CW: sign of the true heading change),
        ``truth``, ``before``, ``after``: ndarray, shape (T, 3) [m, m, rad].
    """
    zero = np.zeros(len(B.param_space(nominal)))
    out = []
    for r_nom, r_cal in zip(T.runs_from_session(session, nominal), T.runs_from_session(session, calibrated)):
        start = T.start_pose(r_nom)
        turn = np.sum(np.angle(np.exp(1j * np.diff(r_nom.pose[:, 2]))))
        out.append({"name": r_nom.name, "direction": 1 if turn >= 0 else -1, "truth": r_nom.pose,
                    "before": B.odometry(nominal, zero, r_nom.dphi, start),
                    "after": B.odometry(calibrated, zero, r_cal.dphi, start)})
    return out


def _end_mean_mm(paths, key) -> float:
    return 1e3 * float(np.mean([np.hypot(*(p[key][-1, :2] - p["truth"][-1, :2])) for p in paths]))


def load_base_calibration(session_dir, calibration_json):
    """Session, nominal and calibrated specs of a ``manipcal base --json`` file.

    Returns
    -------
    doc : dict
    session : Session
    nominal, calibrated : BaseSpec

    Raises
    ------
    CalibrationError
        Unreadable files, or a JSON fitted on another session.
    """
    from ..io.optiodom import read_session

    doc = _read_json(calibration_json)
    session = read_session(session_dir)
    if str(doc["session"]) != session.id:
        raise CalibrationError(f"{calibration_json}: calibrated on session {doc['session']!r}, "
                               f"shown on {session.id!r}: give the calibration's own session folder")
    nominal = B.spec_from_session(session)
    calibrated = calibrated_spec_from_json(doc, nominal, str(calibration_json))
    return doc, session, nominal, calibrated


def _base_body(vis, spec: B.BaseSpec) -> None:
    """A simple base: a translucent disc, the wheels (axle along their y) and a nose at +x."""
    import meshcat.geometry as mg
    import meshcat.transformations as tf

    p = spec.positions
    radius = float(np.max(np.linalg.norm(p, axis=1))) + 0.03
    body = vis["body"]
    body.set_object(mg.Cylinder(0.06, radius), mg.MeshLambertMaterial(color=0xB0B0B0, opacity=0.8))
    body.set_transform(tf.translation_matrix([0, 0, 0.06]) @ tf.rotation_matrix(np.pi / 2, [1, 0, 0]))
    vis["nose"].set_object(mg.Box([0.05, 0.03, 0.02]), mg.MeshLambertMaterial(color=0x303030))
    vis["nose"].set_transform(tf.translation_matrix([radius - 0.02, 0, 0.1]))
    for i, w in enumerate(spec.wheels, start=1):
        node = vis[f"wheel{i}"]
        node.set_object(mg.Cylinder(0.02, w.diameter / 2), mg.MeshLambertMaterial(color=0x222222))
        node.set_transform(tf.translation_matrix([w.x, w.y, w.diameter / 2]) @ tf.rotation_matrix(w.yaw, [0, 0, 1]))


def _pose_matrix(pose):
    import meshcat.transformations as tf

    return tf.translation_matrix([pose[0], pose[1], 0.0]) @ tf.rotation_matrix(pose[2], [0, 0, 1])


def base_scene(session_dir, calibration_json, html_path=None, *, vis=None, step: int = 5) -> dict:
    """Draw a base calibration into meshcat; write a static page with ``html_path``.

    Nodes: ``paths/truth``, ``paths/before``, ``paths/after`` (strips on the floor, one per run),
    ``ends/*`` (end of each run), ``base`` (the base, animated along run 1's ground truth),
    ``markers/before`` and ``markers/after`` (the odometry estimates at the same instant),
    ``end_errors/before`` and ``end_errors/after`` (true end -> odometry end, magnified).

    Parameters
    ----------
    session_dir : path-like
        The OptiOdom session the calibration was fitted on.
    calibration_json : path-like
        Written by ``manipcal base --json``.
    html_path : path-like, optional
        Write the self-contained page there (atomically).
    vis : meshcat.Visualizer, optional
        Draw into this visualiser (e.g. a served one); default a static one.
    step : int
        Keyframe every ``step`` samples (20 Hz data: 5 is 4 keyframes per second).

    Returns
    -------
    dict
        ``session``, ``method``, ``n_runs``, ``end_before_mm``, ``end_after_mm`` (mean end-point
        error, odometry from the true start), ``end_magnify``, ``diameters_m`` and ``wheelbase_m``
        before/after.
    """
    from ..io.files import write_text_atomic
    from .scene import floor_grid, import_meshcat, set_camera, static_visualizer

    import_meshcat()
    doc, session, nominal, calibrated = load_base_calibration(session_dir, calibration_json)
    paths = session_paths(session, nominal, calibrated)
    window = None
    if vis is None:
        vis, window = static_visualizer()
    k_mag = _draw_paths(vis, paths)
    xy = np.concatenate([p["truth"][:, :2] for p in paths])
    floor_grid(vis, xy.min(axis=0) - 0.25, xy.max(axis=0) + 0.25, 0.25)
    vis["/Axes"].set_property("visible", False)   # the mocap origin is the start corner, under the paths
    _draw_moving_base(vis, calibrated, paths[0], step)
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    span = float(np.max(xy.max(axis=0) - xy.min(axis=0)))
    target = np.array([centre[0], centre[1], 0.0])
    set_camera(vis, target + max(span, 0.5) * np.array([0.1, -0.45, 0.95]), target)
    info = {"session": session.id, "method": str(doc.get("method", "?")), "n_runs": len(paths),
            "end_before_mm": _end_mean_mm(paths, "before"), "end_after_mm": _end_mean_mm(paths, "after"),
            "end_magnify": k_mag,
            "diameters_m": {"before": nominal.diameters.tolist(), "after": calibrated.diameters.tolist()},
            "wheelbase_m": {"before": nominal.wheelbase, "after": calibrated.wheelbase}}
    if window is not None and html_path is not None:
        title = f"Base {session.kind} session {session.id}"
        write_text_atomic(html_path, window.html(_base_legend(info, nominal, calibrated, title), title=title))
    return info


#: Height [m], width [m] and colour of the ground-truth path and the odometry before / after.
_PATH_Z = {"truth": 0.001, "before": 0.002, "after": 0.003}
_PATH_WIDTH = {"truth": 0.007, "before": 0.005, "after": 0.005}
_PATH_RGB = {"truth": GROUND_TRUTH_RGB, "before": BEFORE_RGB, "after": AFTER_RGB}


def _draw_paths(vis, paths: list[dict]) -> float:
    """The paths (``paths/*``, strips on the floor), their ends (``ends/*``) and the end errors
    (``end_errors/*``, true end -> odometry end, magnified).

    Parameters
    ----------
    vis : meshcat.Visualizer
    paths : list of dict
        Per run, ``truth``, ``before`` and ``after`` poses (x [m], y [m], heading [rad]) (:func:`session_paths`).

    Returns
    -------
    float
        The end errors' magnification.
    """
    from .scene import balls_mesh, merge_meshes, nice_magnification, ribbon_mesh, set_mesh, tubes_mesh

    for key in ("truth", "before", "after"):
        set_mesh(vis[f"paths/{key}"], merge_meshes(ribbon_mesh(p[key][::2, :2], _PATH_WIDTH[key], _PATH_Z[key],
                                                               _PATH_RGB[key]) for p in paths))
        ends = np.array([[*p[key][-1, :2], _PATH_Z[key] + 0.01] for p in paths])
        set_mesh(vis[f"ends/{key}"], balls_mesh(ends, 0.012, _PATH_RGB[key]))
    err_len = np.array([np.hypot(*(p[k][-1, :2] - p["truth"][-1, :2])) for p in paths for k in ("before", "after")])
    k_mag = nice_magnification(err_len, 0.3)
    for key in ("before", "after"):
        a = np.array([[*p["truth"][-1, :2], 0.02] for p in paths])
        b = a + k_mag * np.array([[*(p[key][-1, :2] - p["truth"][-1, :2]), 0.0] for p in paths])
        set_mesh(vis[f"end_errors/{key}"], tubes_mesh(a, b, 0.004, _PATH_RGB[key]))
    return k_mag


def _draw_moving_base(vis, calibrated: B.BaseSpec, run: dict, step: int) -> None:
    """The base (``base``) and the odometry's estimates (``markers/before``, ``markers/after``),
    shown a third along ``run`` and animated along its ground truth.

    Parameters
    ----------
    vis : meshcat.Visualizer
    calibrated : BaseSpec
        The base drawn.
    run : dict
        ``truth``, ``before``, ``after`` poses of one run (:func:`session_paths`).
    step : int
        Keyframe every ``step`` samples (20 Hz data).
    """
    import meshcat.animation as ma
    import meshcat.geometry as mg

    _base_body(vis["base"], calibrated)
    for key in ("before", "after"):
        vis[f"markers/{key}"].set_object(mg.Sphere(0.02), mg.MeshBasicMaterial(color=int(
            "".join(f"{int(255 * c):02x}" for c in _PATH_RGB[key]), 16)))
    shown = len(run["truth"]) // 3        # off the start corner, where every run ends
    vis["base"].set_transform(_pose_matrix(run["truth"][shown]))
    for key in ("before", "after"):
        vis[f"markers/{key}"].set_transform(_pose_matrix(run[key][shown]) @ _lift(0.03))
    anim = ma.Animation(default_framerate=max(1, round(20 / step)))
    for frame, k in enumerate(range(0, len(run["truth"]), step)):
        with anim.at_frame(vis, frame) as f:
            f["base"].set_transform(_pose_matrix(run["truth"][k]))
            for key in ("before", "after"):
                f[f"markers/{key}"].set_transform(_pose_matrix(run[key][k]) @ _lift(0.03))
    vis.set_animation(anim, play=False)


def _base_legend(info: dict, nominal: B.BaseSpec, calibrated: B.BaseSpec, title: str) -> str:
    """The static page's legend: the paths' colours with the diameters D [mm], the centre
    distance L [mm] and the mean end errors [mm], and how to read the scene.

    Parameters
    ----------
    info : dict
        :func:`base_scene`'s result.
    nominal, calibrated : BaseSpec
    title : str
    """
    from .scene import legend_html, swatch

    names = ", ".join(w.name for w in nominal.wheels)
    dn = ", ".join(f"{1e3 * d:.3f}" for d in nominal.diameters)
    dc = ", ".join(f"{1e3 * d:.3f}" for d in calibrated.diameters)
    rows = [swatch(GROUND_TRUTH_RGB, f"ground truth (motion capture), {info['n_runs']} runs"),
            swatch(BEFORE_RGB, f"odometry, nominal: D = {dn} mm, L = {1e3 * nominal.wheelbase:.2f} mm; "
                   f"end error mean {info['end_before_mm']:.1f} mm"),
            swatch(AFTER_RGB, f"odometry, calibrated ({info['method']}): D = {dc} mm, "
                   f"L = {1e3 * calibrated.wheelbase:.2f} mm; end error mean {info['end_after_mm']:.1f} mm")]
    notes = [f"Wheels in order {names}. Odometry starts at each run's true start pose; dots mark the ends, "
             f"arrows go from each true end to the odometry's end, magnified x{info['end_magnify']:g}. Grid 0.25 m.",
             "Open Controls (right) &rsaquo; Animations: the base follows run 1, the red and blue balls its "
             "nominal and calibrated odometry."]
    return legend_html(title, rows, None, notes)


def _lift(h: float):
    import meshcat.transformations as tf

    return tf.translation_matrix([0.0, 0.0, h])


# --------------------------------------------------------------------------- plots

def plot_base_paths(session, nominal: B.BaseSpec, calibrated: B.BaseSpec, path, *, title: str | None = None) -> None:
    """PNG of every run: ground truth, nominal and calibrated odometry (CW | CCW panels).

    Parameters
    ----------
    session : manipcal.io.optiodom.Session
    nominal, calibrated : BaseSpec
    path : path-like
        The PNG, written atomically.
    title : str, optional
    """
    from ..io.files import save_png
    from .scene import import_pyplot

    plt = import_pyplot()
    paths = session_paths(session, nominal, calibrated)
    groups = [(d, [p for p in paths if p["direction"] == d]) for d in (-1, 1)]
    groups = [(d, g) for d, g in groups if g]
    fig, axes = plt.subplots(1, len(groups), figsize=(6.2 * len(groups), 6), squeeze=False)
    for ax, (d, group) in zip(axes[0], groups):
        for i, p in enumerate(group):
            lab = (lambda s: s) if i == 0 else (lambda s: None)
            ax.plot(*p["truth"][:, :2].T, color=GROUND_TRUTH_RGB, lw=1.4, label=lab("ground truth"))
            ax.plot(*p["before"][:, :2].T, color=BEFORE_RGB, lw=1.0, ls="--", label=lab("odometry, nominal"))
            ax.plot(*p["after"][:, :2].T, color=AFTER_RGB, lw=1.0, label=lab("odometry, calibrated"))
            ax.plot(*p["truth"][0, :2], "o", color="0.3", ms=5, label=lab("start"))
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m] (motion-capture frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{'CW' if d < 0 else 'CCW'}: {len(group)} runs; mean end error "
                     f"{_end_mean_mm(group, 'before'):.1f} -> {_end_mean_mm(group, 'after'):.1f} mm")
        ax.legend(loc="best", fontsize=9)
    fig.suptitle(title or f"Session {session.id} ({session.kind}): paths before and after calibration")
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def end_point_clusters(session, spec: B.BaseSpec) -> dict:
    """UMBmark end errors (truth - odometry, start frame) and their CW / CCW centroids [m].

    Implements the differential-drive paper, eq. (4)-(5) (centroids per direction) and Borenstein's
    ``E_max,syst = max(|c_cw|, |c_ccw|)``. The odometry starts at the first sample, as in
    :func:`manipcal.mobile.papers.procedures.end_points`.

    Returns
    -------
    dict
        ``errors`` (n_runs, 2), ``directions`` (n_runs,) +1 CCW / -1 CW, ``cw`` and ``ccw``
        centroids (2,) or None, ``e_max_syst`` [m].
    """
    from ..mobile.papers.procedures import end_points

    true_end, odo_end = end_points(session.runs, spec)
    err = (true_end - odo_end)[:, :2]
    dirs = np.where(true_end[:, 2] >= 0, 1, -1)
    cw = err[dirs < 0].mean(axis=0) if (dirs < 0).any() else None
    ccw = err[dirs > 0].mean(axis=0) if (dirs > 0).any() else None
    e_max = max(float(np.linalg.norm(c)) for c in (cw, ccw) if c is not None)
    return {"errors": err, "directions": dirs, "cw": cw, "ccw": ccw, "e_max_syst": e_max}


def plot_end_points(session, nominal: B.BaseSpec, calibrated: B.BaseSpec, path, *, title: str | None = None) -> dict:
    """PNG of the UMBmark end-point scatter before and after calibration.

    Parameters
    ----------
    session : manipcal.io.optiodom.Session
    nominal, calibrated : BaseSpec
    path : path-like
        The PNG, written atomically.
    title : str, optional

    Returns
    -------
    dict
        ``before`` and ``after``: what :func:`end_point_clusters` returns.
    """
    from ..io.files import save_png
    from .scene import import_pyplot

    plt = import_pyplot()
    res = {"before": end_point_clusters(session, nominal), "after": end_point_clusters(session, calibrated)}
    fig, ax = plt.subplots(figsize=(6.6, 6.2))
    for key, rgb, fill in (("before", BEFORE_RGB, "none"), ("after", AFTER_RGB, None)):
        r = res[key]
        e = 1e3 * r["errors"]
        for d, marker, name in ((-1, "o", "CW"), (1, "^", "CCW")):
            sel = r["directions"] == d
            if not sel.any():
                continue
            ax.scatter(*e[sel].T, marker=marker, s=42, edgecolors=rgb, facecolors=fill or rgb,
                       label=f"{key}: {name} runs")
            c = 1e3 * r["cw" if d < 0 else "ccw"]
            ax.plot(*c, ls="none", marker="X" if d < 0 else "P", ms=13, color=rgb, mec="k", mew=0.8,
                    label=f"c.g. {name} {key}: ({c[0]:.1f}, {c[1]:.1f}) mm")
    ax.axhline(0, color="0.6", lw=0.7)
    ax.axvline(0, color="0.6", lw=0.7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_xlabel("end error x [mm] (truth - odometry, start frame)")
    ax.set_ylabel("end error y [mm]")
    ax.set_title(title or f"Session {session.id}: UMBmark end points; E_max,syst "
                 f"{1e3 * res['before']['e_max_syst']:.1f} -> {1e3 * res['after']['e_max_syst']:.1f} mm", fontsize=10)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=110)
    return res
