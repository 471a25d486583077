"""``report.html``: one self-contained page a person opens to see what the nominal model got wrong.

The arm report (:func:`arm_report_html`, written by ``manipcal calibrate`` beside ``report.md``)
holds, in this order: the headline (the nominal model's held-out error and the selected model's),
the 3-D scene of ``manipcal inspect --html`` (:func:`manipcal.viz.arm.arm_scene`: the robot, the
measured points, the magnified nominal and calibrated error vectors) in an ``<iframe srcdoc>``,
the causes found (each physical effect once, its parts explained, its evidence plot; the
geometric table and its plot), the models table, every PNG that ``report.json`` lists under
``plots`` with a caption, the decisions, outliers and coverage tables, and ``report.md`` itself
(folded). Every image is a ``data:image/png;base64`` URI and the scene carries meshcat's viewer
script inline: the file needs nothing beside it and no network.

The base report (:func:`base_report_html`, written by ``manipcal base`` / ``scripts/calibrate_base.py
--plots``) holds the calibrated parameters, the end-point errors per session before and after,
the findings, the path plots before and after calibration, the UMBmark end-point scatter, the
evidence plots and the meshcat scene of the paths (:func:`manipcal.viz.base.base_scene`).

The pages are built from what the runs write (``report.json``, ``calibration.json``,
``predictions.csv``, the PNGs), so a report folder can be rendered again at any time
(:func:`write_arm_report_html`).
"""
from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

import numpy as np

from ..effects.effect import effect_trait
from ..errors import CalibrationError
from ..io.files import write_text_atomic

__all__ = ["arm_report_html", "arm_scene_job", "write_arm_report_html", "base_report_html",
           "write_base_report_html", "PLOT_CAPTIONS"]

#: Captions of the plots ``report.json`` lists by name; a plot not named here gets its file name.
PLOT_CAPTIONS = {
    "error_histogram.png": "Distance (and, where measured, orientation) errors of every model of the ladder "
                           "(held-out poses when some are held out), log scale.",
    "residual_components.png": "Signed residuals (measured - model) in the tracker frame, x y z, one panel per "
                               "model on its own scale; rotations beside them where measured.",
    "evidence_learned.png": "The learned residual model: what the physical model leaves against what the "
                            "learned model predicts, per axis of the base frame; on the diagonal where it learned "
                            "the residual.",
    "residual_vs_joint.png": "Error of each pose against each joint angle, nominal and calibrated: a joint "
                             "whose value the nominal errors follow is a joint the URDF gets wrong.",
    "learning_curve.png": "Held-out mean error of every model of the ladder refitted on random shares of the "
                          "training poses: a curve still falling at the right wants more poses.",
    "base_paths.png": "Every run: ground truth (motion capture), the odometry of the nominal model and of the "
                      "calibrated one, each started at the run's true start pose.",
    "base_end_points.png": "UMBmark end-point scatter: the end error of each run (truth - odometry, in the run's "
                           "start frame) before and after calibration, with the CW and CCW centroids.",
}

_CSS = """
body { font: 15px/1.45 system-ui, sans-serif; color: #1a1a1a; margin: 0 auto; max-width: 1180px;
  padding: 12px 22px 60px; }
h1 { font-size: 24px; margin: 10px 0 4px; } h2 { font-size: 19px; margin: 26px 0 8px;
  border-bottom: 1px solid #ddd; padding-bottom: 3px; } h3 { font-size: 16px; margin: 16px 0 6px; }
.sub { color: #555; margin: 0 0 10px; }
.headline { display: flex; gap: 14px; flex-wrap: wrap; margin: 10px 0; }
.card { flex: 1 1 220px; border: 1px solid #ddd; border-radius: 8px; padding: 8px 12px; background: #fafafa; }
.card .big { font-size: 26px; font-weight: 600; } .card.nominal .big { color: #c2185b; }
.card.calibrated .big { color: #1565c0; }
iframe.scene { width: 100%; height: 620px; border: 1px solid #ccc; border-radius: 6px; display: block; }
table { border-collapse: collapse; margin: 6px 0 10px; font-size: 13.5px; }
th, td { border: 1px solid #ddd; padding: 3px 7px; text-align: left; vertical-align: top; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.selected td { background: #eef5ff; font-weight: 600; } tr.worse td { background: #fff1f1; }
figure { margin: 10px 0 18px; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { color: #444; font-size: 13.5px; margin-top: 3px; }
.finding { margin: 8px 0 14px; } .finding ul { margin: 4px 0; }
.note { color: #555; font-size: 13.5px; } .warn { color: #b71c1c; font-weight: 600; }
pre { white-space: pre-wrap; font-size: 12.5px; background: #f6f6f6; padding: 8px; }
code { font-size: 13px; }
"""


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _code_spans(markdown: str) -> str:
    """Escaped text with markdown's `code` spans as <code>."""
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", _e(markdown))


def _mm(v, digits: int = 4) -> str:
    from .markdown import format_mm  # "-" for an absent or NaN score, as report.md

    return format_mm(v, digits)


def png_data_uri(path) -> str:
    """``data:image/png;base64,...`` of a PNG file.

    Raises
    ------
    CalibrationError
        The file is missing or not a PNG.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the plot ({exc})") from None
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise CalibrationError(f"{path}: not a PNG file")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _caption_from_name(name: str) -> str:
    stem = Path(name).stem
    if stem.startswith("base_evidence_"):
        return (f"evidence for the {stem[len('base_evidence_'):].replace('_', ' ')} finding: what the odometry without it "
                f"leaves (truth - odometry, one colour a run) against its driver, the fitted effect drawn through; "
                f"data: {stem}.csv")
    if stem.startswith("evidence_"):
        return (f"evidence for {stem[len('evidence_'):].replace('_', ' ')}: what the model without it leaves, against "
                f"its driver, the fitted effect drawn through; data: {stem}.csv")
    return stem.replace("_", " ")


def _figure(folder: Path, name: str, caption: str | None = None) -> str:
    """A ``<figure>`` with the PNG ``folder / name`` inline; a note in its place when it is missing."""
    try:
        uri = png_data_uri(folder / name)
    except CalibrationError as exc:
        return f"<p class='note'>{_e(exc)}</p>"
    caption = caption or PLOT_CAPTIONS.get(name) or _caption_from_name(name)
    return (f"<figure><img alt='{_e(name)}' src='{uri}'>"
            f"<figcaption><b>{_e(name)}</b>: {_e(caption)}</figcaption></figure>")


def _table(header: list[str], rows: list[list], numeric: set[int] = frozenset(), row_class=None) -> str:
    head = "".join(f"<th class='num'>{_e(h)}</th>" if i in numeric else f"<th>{_e(h)}</th>"
                   for i, h in enumerate(header))
    body = []
    for k, row in enumerate(rows):
        cls = row_class(k) if row_class else ""
        cells = "".join(f"<td class='num'>{c}</td>" if i in numeric else f"<td>{c}</td>" for i, c in enumerate(row))
        body.append(f"<tr class='{cls}'>{cells}</tr>" if cls else f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _iframe(page: str, title: str) -> str:
    """A self-contained page inside an iframe (``srcdoc``: the page's text, attribute-escaped)."""
    return f"<iframe class='scene' title='{_e(title)}' srcdoc=\"{_e(page)}\"></iframe>"


def _page(title: str, body: list[str]) -> str:
    return (f"<!DOCTYPE html>\n<html lang='en'>\n<head><meta charset='utf-8'><title>{_e(title)}</title>\n"
            f"<style>{_CSS}</style></head>\n<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


# --------------------------------------------------------------------------- arm

def _arm_scene_page(folder: Path, title: str | None = None) -> tuple[str | None, str]:
    """The page of ``manipcal inspect --html`` for ``folder`` and a caption (None and the reason
    when the scene cannot be drawn, e.g. meshcat missing); ``title`` instead of the one
    ``report.json`` gives (:func:`manipcal.viz.arm.arm_title`)."""
    import dataclasses

    from ..viz.arm import ViewerMissing, arm_camera, arm_legend, arm_scene, load_arm_inspection, static_visualizer

    try:
        insp = load_arm_inspection(folder)
        if title is not None:
            insp = dataclasses.replace(insp, title=title)
        vis, window = static_visualizer()
        info = arm_scene(vis, insp)
        arm_camera(vis, insp)
    # the scene is a view: a robot description the viewer cannot draw costs the page its scene,
    # never the calibration its outputs
    except (ViewerMissing, CalibrationError, OSError, ValueError, RuntimeError) as exc:
        return None, f"No 3-D scene: {exc}"
    page = window.html(arm_legend(insp, info), title=insp.title)
    caption = (f"The robot in its base frame with the {info['n_poses']} measured points (dark), the nominal "
               f"model's predictions (crimson) and the calibrated ones (blue) at the tips of the error vectors, "
               f"magnified x{info['magnify']:g} and coloured by their true length (0 to {info['vmax_mm']:.3g} mm). "
               "Drag to turn, scroll to zoom; Controls (right) > Animations steps the robot through the poses. "
               "The same page alone: manipcal inspect DIR --html FILE.")
    return page, caption


def _models_table(report: dict) -> str:
    models = report["models"]
    rows = [[f"<code>{_e(m['name'])}</code>" + (f"<br><span class='warn'>{_e(m['note'])}</span>" if m.get("note") else ""),
             m["n_params"], _mm(m.get("cv_mean_mm")), _mm(m.get("extrapolation_cv_mm")), _mm(m.get("test_mean_mm")),
             _mm(m.get("test_max_mm"))] for m in models]

    def cls(k):
        m = models[k]
        return "worse" if m.get("worse_than_nominal") else ("selected" if m["name"] == report["selected"] else "")

    return _table(["model", "parameters", "CV mean [mm]", "extrapolation [mm]", "held-out mean [mm]",
                   "held-out max [mm]"], rows, {1, 2, 3, 4, 5}, cls)


def _causes(report: dict, folder: Path) -> list[str]:
    from .markdown import physical_groups

    findings = report.get("findings") or []
    geometric = [f for f in findings if effect_trait(f["effect"], "geometric", False)]
    physical = [f for f in findings if f not in geometric]
    out = ["<h2>Causes found</h2>"]
    if not findings:
        return out + ["<p>No cause passed the acceptance rule: the nominal model (with the registration and the "
                      "reflector offset fitted) is as good as these data can tell.</p>"]
    for g in physical_groups(physical):
        parts = "".join(f"<li><b>{_e(p['name'])}</b>: {_e(p['text'])} ({p['gain_mm']:.4f} mm; F = {p['F']:.1f}, "
                        f"p = {p['p_value']:.2g})</li>" for p in g["parts"])
        out.append(f"<div class='finding'><h3>{_e(g['title'])}</h3><p>{_e(g['headline'])}; "
                   f"<b>{g['gain_mm']:.4f} mm</b> of the cross-validated error"
                   + (" (its parts' gains added)" if len(g["parts"]) > 1 else "") + f".</p><ul>{parts}</ul>")
        if g.get("plot"):
            out.append(_figure(folder, g["plot"], f"what the model without it leaves at each pose (points) and what "
                                                  f"the fitted effect explains (curve), against {g['driver']}; "
                                                  f"data: {g['csv']}"))
        out.append("</div>")
    if geometric:
        out.append("<h3>Geometric errors</h3>")
        ge = report.get("geometry_evidence")
        if ge:
            out.append(_figure(folder, ge["plot"], "at each pose, what the model without its geometry leaves, along "
                                                   f"the displacement the fitted geometry makes there; data: {ge['csv']}"))
        rows = [[_e(f["effect"]), _e(f"frame after joint {f['joint']}" if effect_trait(f["effect"], "kind") == "frame" else f"joint {f['joint']}"),
                 _mm(f["evidence"].get("largest_mm")), _mm(f["gain_mm"]), _e(f["evidence"].get("text", ""))]
                for f in geometric]
        out.append("<p class='note'><i>moves</i>: the RMS displacement of the block's largest parameter at the "
                   "measured points; <i>gain</i>: the CV error lost without the block.</p>")
        out.append(_table(["cause", "where", "moves [mm]", "gain [mm]", "values"], rows, {2, 3}))
    return out


def arm_scene_job(folder, report: dict):
    """Start drawing the 3-D scene of ``folder``'s ``report.html`` in a forked worker process
    (:class:`manipcal.report.forked.ForkedJobs`; in this process, when its page is asked for, where
    there are no workers): pass it to :func:`write_arm_report_html` as ``scene``.

    ``calibration.json`` and ``predictions.csv`` must be in ``folder`` already; the title comes
    from ``report`` (``report.json`` may be written later).

    Returns
    -------
    ForkedJobs
        Started; its one result is the scene page and its caption.
    """
    from .forked import ForkedJobs, worker_count
    from ..viz.arm import arm_title

    folder, title = Path(folder), arm_title(report)
    return ForkedJobs([lambda: _arm_scene_page(folder, title)], min(1, worker_count())).start()


def arm_report_html(folder, report: dict | None = None, markdown: str | None = None, *, scene=True) -> str:
    """The self-contained ``report.html`` of a ``manipcal calibrate`` output folder.

    Parameters
    ----------
    folder : path-like
        Holds ``report.json`` (unless ``report`` is given), ``calibration.json`` and
        ``predictions.csv`` (for the scene) and the PNGs the report names.
    report : dict, optional
        The report (as written to ``report.json``).
    markdown : str, optional
        ``report.md``'s text, folded in at the end (default: read from the folder when present).
    scene : bool or ForkedJobs
        Embed the 3-D scene (a few MB: meshcat's viewer script and the robot's meshes), or the
        one :func:`arm_scene_job` is drawing.

    Returns
    -------
    str
        The page.

    Raises
    ------
    CalibrationError
        ``report.json`` unreadable.
    """
    folder = Path(folder)
    report, markdown = _report_and_markdown(folder, report, markdown)
    title = f"Calibration report: {report['robot']} (tip {report['tip']})"
    body = [f"<h1>{_e(title)}</h1>"] + _headline_html(report)
    if scene:
        body += _scene_html(folder, scene)
    body += _causes(report, folder)
    body += _models_html(report)
    body += _plots_html(report, folder)
    body += _decisions_and_outliers_html(report)
    body += _u95_html(report.get("u95"))
    body += _coverage_html(report.get("coverage"))
    if markdown:
        body.append(f"<h2>The full report</h2><details><summary>report.md</summary><pre>{_e(markdown)}</pre></details>")
    return _page(title, body)


def _report_and_markdown(folder: Path, report: dict | None, markdown: str | None) -> tuple[dict, str | None]:
    """``report`` (else ``folder``'s ``report.json``) and ``markdown`` (else ``report.md``'s text, when there).

    Raises
    ------
    CalibrationError
        ``report.json`` unreadable.
    """
    if report is None:
        try:
            report = json.loads((folder / "report.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise CalibrationError(f"{folder / 'report.json'}: cannot read the report ({exc})") from None
    if markdown is None and (folder / "report.md").is_file():
        markdown = (folder / "report.md").read_text(encoding="utf-8")
    return report, markdown


def _headline_html(report: dict) -> list[str]:
    """The data line and the nominal and selected models' mean errors [mm] (held out, else
    cross-validated), with the report's notes and a warning per model worse than the nominal one."""
    from .markdown import worse_than_nominal

    models = report["models"]
    nominal = models[0]
    selected = next((m for m in models if m["name"] == report["selected"]), models[-1])
    body = [f"<p class='sub'>Data <code>{_e(report['data'])}</code>: {report['n_poses']} poses, station(s) "
            + ", ".join(f"<code>{_e(s)}</code>" for s in report["stations"])
            + f". Selected model: <b><code>{_e(report['selected'])}</code></b>.</p>",
            "<h2>What the nominal model gets wrong</h2>"]
    held = nominal.get("test_mean_mm") is not None
    key, what = ("test_mean_mm", "held-out") if held else ("cv_mean_mm", "cross-validated")
    body.append("<div class='headline'>"
                f"<div class='card nominal'><div>nominal model (URDF, registration and reflector fitted)</div>"
                f"<div class='big'>{_mm(nominal[key], 3)} mm</div><div>{what} mean error"
                + (f", {_mm(nominal['test_max_mm'], 3)} mm at worst" if held else "") + "</div></div>"
                f"<div class='card calibrated'><div>selected: {_e(selected['name'])}</div>"
                f"<div class='big'>{_mm(selected.get(key), 3)} mm</div><div>{what} mean error"
                + (f", {_mm(selected.get('test_max_mm'), 3)} mm at worst" if held else "") + "</div></div></div>")
    if report.get("holdout_note"):
        body.append(f"<p class='note'>{_e(report['holdout_note'])}.</p>")
    if report.get("search_note"):
        body.append(f"<p class='note'>{_e(report['search_note'])}.</p>")
    for m in worse_than_nominal(report):
        body.append(f"<p class='warn'>{_e(m['name'])} is {_e(m['note'])}: prefer the nominal model or fewer effects.</p>")
    return body


def _scene_html(folder: Path, scene) -> list[str]:
    """The 3-D scene as an inline frame with its caption (or the caption saying why there is none).

    Parameters
    ----------
    folder : Path
    scene : True or ForkedJobs
        True: drawn here; else the job of :func:`arm_scene_job`, closed once read.
    """
    if scene is True:
        page, caption = _arm_scene_page(folder)
    else:
        page, caption = scene.results()[0]
        scene.close()
    if page is not None:
        return [_iframe(page, "3-D scene"), f"<p class='note'>{_e(caption)}</p>"]
    return [f"<p class='note'>{_e(caption)}</p>"]


def _models_html(report: dict) -> list[str]:
    """The models table (CV, extrapolation and held-out errors [mm]), with the mass-part note when
    a model has one."""
    from .markdown import MASS_PART_NOTE

    body = ["<h2>Models</h2>",
            "<p class='note'><i>Extrapolation</i>: the CV error with whole regions of the joint, torque and "
            "temperature space held out. The selected row is blue; a row worse than the nominal red.</p>",
            _models_table(report)]
    if any(lab.endswith("+mass") for m in report["models"] for lab in m["effects"]):
        body.append(f"<p class='note'>{_code_spans(MASS_PART_NOTE)}</p>")
    return body


def _plots_html(report: dict, folder: Path) -> list[str]:
    """Every plot ``report.json`` lists, except those embedded under their findings (:func:`_causes`)."""
    shown = {f.get("evidence_plot") for f in report.get("findings") or []
             if not effect_trait(f["effect"], "geometric", False)} | {(report.get("geometry_evidence") or {}).get("plot")}
    plots = [p for p in report.get("plots") or [] if p not in shown]
    if not plots:
        return []
    return ["<h2>Plots</h2>"] + [_figure(folder, p) for p in plots]


def _decisions_and_outliers_html(report: dict) -> list[str]:
    """The table of the effects' decisions and that of the gross outliers (residual [mm]), when any."""
    from .markdown import label_gloss

    body = []
    if report.get("decisions"):
        body += ["<h2>What the model holds, and why</h2>",
                 _table(["effect", "status", "why"], [[f"<code>{_e(d['effect'])}</code>{_e(label_gloss(d['effect']))}",
                                                       _e(d["status"]), _e(d["why"])] for d in report["decisions"]])]
    if report.get("outliers"):
        body += ["<h2>Gross outliers</h2>",
                 "<p>Rows of the input that miss the robust fit by more than five times the noise: left out of every "
                 "fit and score. Check them.</p>",
                 _table(["row", "residual [mm]", "part"], [[o["row"], f"{o['residual_mm']:.3f}", _e(o.get("split", ""))]
                                                          for o in report["outliers"]], {0, 1})]
    return body


def _u95_html(u95: dict | None) -> list[str]:
    """The u95 check: the share of held-out points within their u95 radius [mm], by thirds of u95."""
    if not u95:
        return []
    return ["<h2>How far a prediction can be off (u95)</h2>",
            f"<p><code>predict --uncertainty</code> gives each prediction <code>u95_mm</code>, the radius that "
            f"should hold the measured point with {u95['level']:.0%} probability. On the {u95['n']} held-out "
            f"poses (model fitted on the training poses) <b>{u95['covered_share']:.1%}</b> of the measured points "
            "lie within their u95.</p>",
            _table(["poses, by u95", "n", "median u95 [mm]", "median error [mm]", "within u95"],
                   [[name, t["n"], _mm(t["u95_median_mm"]), _mm(t["error_median_mm"]), f"{t['covered_share']:.1%}"]
                    for name, t in zip(("smallest third", "middle third", "largest third"), u95["by_u95"])],
                   {1, 2, 3, 4})]


def _coverage_html(cov: dict | None) -> list[str]:
    """The ranges of the effect drivers the fit's poses cover (each in its unit)."""
    if not cov:
        return []
    return ["<h2>Coverage</h2>",
            "<p class='note'>The ranges the poses of <code>calibration.json</code>'s fit cover; "
            "<code>predict</code> warns per pose outside them.</p>",
            _table(["driver", "min", "max", "unit"], [[f"<code>{_e(d['name'])}</code>", f"{d['min']:.4g}",
                                                       f"{d['max']:.4g}", _e(d["unit"])] for d in cov["drivers"]],
                   {1, 2})]


def write_arm_report_html(folder, path=None, *, report: dict | None = None, markdown: str | None = None,
                          scene=True) -> Path:
    """Write :func:`arm_report_html` of ``folder`` to ``path`` (default ``folder / "report.html"``),
    atomically.

    Returns
    -------
    Path
    """
    path = Path(folder) / "report.html" if path is None else Path(path)
    write_text_atomic(path, arm_report_html(folder, report, markdown, scene=scene))
    return path


# --------------------------------------------------------------------------- base

def base_report_html(folder, result: dict, plots: list[str], *, scene_page: str | None = None) -> str:
    """The self-contained ``report.html`` of a base calibration.

    Parameters
    ----------
    folder : path-like
        Holds the PNGs named in ``plots``.
    result : dict
        What ``manipcal base --json`` writes: ``method``, ``session``,
        ``wheel_diameters_m``, ``wheelbase_m``, ``parameters``, ``findings``, ``calibration``
        and ``validation`` (per session: ``n_runs``, ``end_before_mm``, ``end_after_mm``,
        ``improvement_pct``, ``improvement_ci95_pct``, ``path_rms_before_mm``,
        ``path_rms_after_mm``).
    plots : list of str
        PNG file names in ``folder``, in the order shown (paths first, then the end points, then
        the evidence plots).
    scene_page : str, optional
        The static meshcat page of :func:`manipcal.viz.base.base_scene`, embedded.

    Returns
    -------
    str
    """
    folder = Path(folder)
    cal = result.get("calibration") or {}
    title = f"Base calibration report: session {result.get('session', '?')} ({result.get('method', '?')})"
    body = [f"<h1>{_e(title)}</h1>"]
    if cal:
        body += ["<h2>What the nominal model gets wrong</h2>", "<div class='headline'>"
                 f"<div class='card nominal'><div>nominal odometry (session metadata)</div>"
                 f"<div class='big'>{cal['end_before_mm']:.1f} mm</div><div>mean end-point error over "
                 f"{cal['n_runs']} runs; path RMS {cal['path_rms_before_mm']:.1f} mm</div></div>"
                 f"<div class='card calibrated'><div>calibrated ({_e(result.get('method', '?'))})</div>"
                 f"<div class='big'>{cal['end_after_mm']:.1f} mm</div><div>mean end-point error "
                 f"({cal['improvement_pct']:.1f} % better); path RMS {cal['path_rms_after_mm']:.1f} mm</div></div></div>"]
    if scene_page is not None:
        body += [_iframe(scene_page, "3-D scene of the paths"),
                 "<p class='note'>Ground truth (dark), nominal (crimson) and calibrated (blue) odometry on the floor, "
                 "end errors as magnified arrows; Controls (right) > Animations drives the base along run 1.</p>"]
    # the spec's wheel order, named by wheel_names (files from before wheel_names: a diff drive's [left, right])
    names = result.get("wheel_names")
    order = f" [{', '.join(names)}]" if names else (" [left, right]" if result.get("ros_diff_drive_controller") else "")
    rows = [[f"wheel diameters [m]{_e(order)}", _e(", ".join(f"{d:.6f}" for d in result.get("wheel_diameters_m", [])))],
            ["wheelbase [m]", f"{result['wheelbase_m']:.6f}" if "wheelbase_m" in result else "-"]]
    rows += [[_e(name), f"{p['value']:+.6g} &plusmn; {p['std']:.2g} {_e(p['unit'])}"]
             for name, p in (result.get("parameters") or {}).items()]
    body += ["<h2>Calibrated parameters</h2>", _table(["parameter", "value"], rows)]
    if result.get("findings"):
        body.append("<h2>Causes found</h2>")
        body.append(_table(["effect", "wheel", "value", "gain [mm]"],
                           [[_e(f["effect"]), _e("-" if f.get("wheel") is None else f["wheel"]),
                             _e(", ".join(f"{v:+.4g}" for v in np.atleast_1d(f["value"])) + f" {f.get('unit', '')}"),
                             f"{f['gain_mm']:.2f}"] for f in result["findings"]], {3}))
    sessions = [v for v in [cal] + list(result.get("validation") or []) if v]
    if sessions:
        def ci(v):
            c = v.get("improvement_ci95_pct")
            return f"[{c[0]:.1f}, {c[1]:.1f}]" if c else "-"
        body += ["<h2>End-point errors per session</h2>",
                 _table(["session", "runs", "end before [mm]", "end after [mm]", "gain [%]", "95 % over runs",
                         "path RMS before / after [mm]"],
                        [[_e(v["session"]) + (" (calibration)" if v is cal else ""), v["n_runs"],
                          f"{v['end_before_mm']:.1f}", f"{v['end_after_mm']:.1f}", f"{v['improvement_pct']:.1f}",
                          ci(v), f"{v['path_rms_before_mm']:.1f} / {v['path_rms_after_mm']:.1f}"] for v in sessions],
                        {1, 2, 3, 4})]
    if plots:
        body.append("<h2>Plots</h2>")
        body += [_figure(folder, p) for p in plots]
    return _page(title, body)


def write_base_report_html(folder, result: dict, plots: list[str], session_dir=None, path=None) -> Path:
    """Write :func:`base_report_html` to ``path`` (default ``folder / "report.html"``), atomically.

    Parameters
    ----------
    folder : path-like
    result : dict
        As written by ``manipcal base --json`` (JSON types).
    plots : list of str
    session_dir : path-like, optional
        The session ``result`` was fitted on: the meshcat scene of its paths
        (:func:`manipcal.viz.base.base_scene`) is embedded when given and meshcat is
        installed.

    Returns
    -------
    Path
    """
    scene_page = None
    if session_dir is not None:
        import tempfile

        from ..viz.arm import ViewerMissing
        from ..viz.base import base_scene

        with tempfile.TemporaryDirectory() as tmp:
            doc = Path(tmp) / "calibration.json"   # base_scene reads the calibration as manipcal base writes it
            doc.write_text(json.dumps(result), encoding="utf-8")
            try:
                base_scene(session_dir, doc, Path(tmp) / "scene.html")
                scene_page = (Path(tmp) / "scene.html").read_text(encoding="utf-8")
            except ViewerMissing:
                scene_page = None
    path = Path(folder) / "report.html" if path is None else Path(path)
    write_text_atomic(path, base_report_html(folder, result, plots, scene_page=scene_page))
    return path
