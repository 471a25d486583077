"""Reports for a person: ``report.md`` and PNG plots (matplotlib, Agg, written atomically)."""
from __future__ import annotations

import functools
import logging
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..effects import Compliance, Effect
from ..effects.effect import effect_trait
from .figlayout import EDGE, Margins, grid, legend_depth, set_title, top_margin, wrap
from ..io.files import save_png, write_csv_atomic
from ..pipeline.evaluation import learning_curve_data

log = logging.getLogger(__name__)

_UNIT_TEXT = {"rad/(N m)": "rad per N m", "m/N": "m per N", "1/K": "per K"}
_STIFFNESS_UNIT = {"rad/(N m)": "N m per rad", "m/N": "N per m"}


def format_mm(v, digits: int = 4) -> str:
    """A length [mm] for a report table (report.md and report.html alike).

    Parameters
    ----------
    v : float or None [mm]
    digits : int
        Decimals.

    Returns
    -------
    str
        ``"-"`` when ``v`` is absent or not finite (no held-out poses, a score not computed), else
        ``v`` with ``digits`` decimals.
    """
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def worse_than_nominal(report: dict) -> list[dict]:
    """The selected model's row and the last one (what ``calibration.json`` holds, e.g. with
    ``+ learned``) when they predict worse than the nominal model (``worse_than_nominal``)."""
    models = report["models"]
    rows = [m for m in models if m["name"] == report["selected"]] + [models[-1]]
    out = []
    for m in rows:
        if m.get("worse_than_nominal") and m not in out:
            out.append(m)
    return out


def worse_than_nominal_markdown(report: dict) -> list[str]:
    """Lines of ``report.md`` saying which models predict worse than the nominal one: in bold, with
    what to do, for the selected model (and the one ``calibration.json`` holds)."""
    lines = []
    final = worse_than_nominal(report)
    for m in report["models"]:
        if not m.get("worse_than_nominal"):
            continue
        if m in final:
            lines.append(f"- **`{m['name']}` is {m['note']}**: what it fits on the training poses does not carry "
                         "over; prefer the nominal model or fewer effects.")
        else:
            lines.append(f"- `{m['name']}` is {m['note']}.")
    return [""] + lines + [""] if lines else []


def u95_markdown(check: dict | None) -> list[str]:
    """The report's lines on u95 against the held-out errors (``report["u95"]``; none without held-out poses)."""
    lines = ["", "## How far a prediction can be off (u95)", ""]
    if not check:
        return lines + ["`predict --uncertainty` gives each prediction `u95_mm`, the radius that holds the measured "
                        "point with 95 % probability; with no poses held out it is not checked here."]
    u, e = check["u95_mm"], check["error_mm"]
    lines += [f"`predict --uncertainty` gives each prediction `u95_mm`: the radius that should hold the measured point "
              f"with {check['level']:.0%} probability (the fitted parameters' covariance through the model's Jacobian, "
              "the noise the fit shows, and what shaped effects cannot know beyond their fitted range). On the "
              f"{check['n']} held-out poses, with the model fitted on the training poses: **{check['covered_share']:.1%} "
              f"of the measured points lie within their u95** (median u95 {u['median']:.4f} mm, largest "
              f"{u['max']:.4f} mm; median error {e['median']:.4f} mm, largest {e['max']:.4f} mm).", "",
              "| poses, by u95 | n | median u95 mm | median error mm | within u95 |", "|---|---|---|---|---|"]
    for name, t in zip(("smallest third", "middle third", "largest third"), check["by_u95"]):
        lines.append(f"| {name} | {t['n']} | {t['u95_median_mm']:.4f} | {t['error_median_mm']:.4f} | "
                     f"{t['covered_share']:.1%} |")
    return lines


#: What a ``compliance@j+mass`` label in a model's name means (markdown).
MASS_PART_NOTE = ("`compliance@j+mass` is not a second compliance: it is the correction of the masses and first "
                  "moments (m, m c) of the bodies joint j carries, which the gravity torque of `compliance@j` uses; "
                  "the two are one effect, joint j's sag.")


def label_gloss(label: str) -> str:
    """A few words after an effect label whose meaning is not its name (the mass part of a compliance)."""
    name, _, rest = label.partition("@")
    joint, _, part = rest.partition("+")
    if effect_trait(name, "gravity_sag", False) and part == "mass":   # a compliance's mass part
        return f" (joint {joint}'s carried masses)"
    return ""


def physical_groups(findings: list[dict]) -> list[dict]:
    """The physical findings grouped into one entry per effect and joint, for a person to read.

    A compliance named in two parts (``compliance@j``, the stiffness against the URDF's gravity
    torque, and ``compliance@j+mass``, the correction of the carried masses and first moments
    ``(m, m c)`` that this torque is computed from) is one effect, joint j's sag: one entry whose
    headline names both parts and whose ``parts`` explain each.

    Parameters
    ----------
    findings : list of dict
        The physical entries of ``report["findings"]`` (not ``geometry`` / ``joint_offset``).

    Returns
    -------
    list of dict
        In the order of the first finding of each group: ``title`` (``"compliance at joint 2"``),
        ``headline`` (str), ``gain_mm`` (the parts' CV gains added) [mm], ``parts`` (list of dict:
        ``name``, ``text``, ``gain_mm``, ``F``, ``p_value``), ``plot``, ``csv``, ``driver``, ``stat``
        (the evidence plot shared by the group and its figure in words, None without plots).
    """
    groups: dict[tuple, list[dict]] = {}
    for f in findings:
        groups.setdefault((f["effect"], f["joint"]), []).append(f)
    out = []
    for (effect, joint), fs in groups.items():
        where = f"joint {joint}" if joint is not None else "the robot"
        parts, heads = [], []
        for f in fs:
            ev = f.get("evidence") or {}
            unit = _UNIT_TEXT.get(f["unit"], f["unit"])
            mass = str(f.get("label", "")).endswith("+mass")
            sag = effect_trait(effect, "gravity_sag", False)   # a compliance: its stiffness and mass parts
            if sag and mass:
                name = "carried masses"
                heads.append(f"a correction of the carried masses (m, m c) that the gravity torque uses "
                             f"({f['value']:.3g} {unit} RMS)")
            elif sag:
                name = "stiffness"
                stiff = _STIFFNESS_UNIT.get(f["unit"], f"1/({unit})")
                heads.append(f"compliance {f['value']:.3g} {unit}"
                             + (f" (stiffness {1 / f['value']:.3g} {stiff})" if f["value"] else ""))
            else:
                name = f.get("label") or effect
                heads.append(f"{f['value']:.4g} {unit}")
            parts.append({"name": name, "text": ev.get("text", ""), "gain_mm": float(f["gain_mm"]),
                          "F": float(ev.get("F", float("nan"))), "p_value": float(ev.get("p_value", float("nan")))})
        headline = heads[0] + "".join(f", with {h}" for h in heads[1:])
        plot = next((f for f in fs if f.get("evidence_plot")), None)
        out.append({"title": f"{effect} at {where}", "headline": headline,
                    "gain_mm": float(sum(p["gain_mm"] for p in parts)), "parts": parts,
                    "plot": plot and plot["evidence_plot"], "csv": plot and plot.get("evidence_csv"),
                    "driver": plot and plot.get("evidence_driver"), "stat": plot and plot.get("evidence_stat", "")})
    return out


def identifiability_markdown(ident: dict, max_listed: int = 60) -> list[str]:
    """The identifiability section: the joints the poses do not move (``design_notes``), the count,
    and what each unidentifiable parameter folds into (no list when every parameter is identifiable)."""
    eliminated = list(ident["eliminated"].items())
    lines = ["", "## Identifiability", ""]
    notes = ident.get("design_notes") or []
    if notes:   # the joints the poses do not move (manipcal.diagnosis.design)
        lines += ["**Joints the poses do not move.** What cannot be identified because of them:", ""]
        lines += [f"- {n['text']}." for n in notes] + [""]
    if not eliminated:
        return lines + [f"All {ident['n_identifiable']} parameters of the model are identifiable on these poses."]
    lines += [f"{ident['n_identifiable']} parameters are identifiable on these poses; {len(eliminated)} are not. "
              "Each is held at zero: on these poses, moving it by 1 is the same as moving the "
              "identifiable ones it folds into by the factors given:", ""]
    for name, into in eliminated[:max_listed]:
        fold = ", ".join(f"{v:+.3g} {k}" for k, v in into.items()) or "nothing (no effect on the measured point)"
        lines.append(f"- `{name}` -> {fold}")
    if len(eliminated) > max_listed:
        lines.append(f"- ... and {len(eliminated) - max_listed} more (`report.json`, `identifiability`)")
    return lines


def _nominal_section(report: dict) -> list[str]:
    """The title, the data and what the nominal model gets wrong."""
    lines: list[str] = []
    nominal = report["models"][0]
    lines += [f"# Calibration report: {report['robot']} (tip `{report['tip']}`)", "",
             f"Data: `{report['data']}`, {report['n_poses']} poses, station(s) "
             + ", ".join(f"`{s}`" for s in report["stations"]) + ".", ""]
    held = nominal.get("test_mean_mm") is not None
    lines += ["## What the nominal model gets wrong", ""]
    if held:
        setup = report.get("nominal_setup", "the tracker registration and the reflector offset")
        lines.append(f"With only {setup} fitted, the URDF misses the "
                     f"held-out poses by **{nominal['test_mean_mm']:.3f} mm on average, {nominal['test_max_mm']:.3f} mm at worst** "
                     f"(cross-validated on the training poses: {nominal['cv_mean_mm']:.3f} mm).")
    else:
        lines.append(f"Cross-validated error of the URDF with {report.get('nominal_setup', 'registration and reflector offset')}: "
                     f"{nominal['cv_mean_mm']:.3f} mm.")
    if report.get("holdout_note"):
        lines += ["", f"*{report['holdout_note'][0].upper()}{report['holdout_note'][1:]}.*"]
    if report.get("search_note"):
        lines += ["", f"*{report['search_note'][0].upper()}{report['search_note'][1:]}.*"]
    return lines


def _causes_section(report: dict) -> list[str]:
    """The causes found: the physical effects by effect and joint, then the geometric errors."""
    lines: list[str] = []
    lines += ["", "## Causes found", "",
              "Causes these data prove (each passes the acceptance rule below):", ""]
    geometric = [f for f in report["findings"] if effect_trait(f["effect"], "geometric", False)]
    physical = [f for f in report["findings"] if f not in geometric]
    if not report["findings"]:
        lines.append("No cause passed the acceptance rule.")
    for g in physical_groups(physical):
        lines.append(f"- **{g['title']}**: {g['headline']}; {g['gain_mm']:.4f} mm of the cross-validated error"
                     + (" (its parts' gains added)." if len(g["parts"]) > 1 else "."))
        for part in g["parts"]:
            lines.append(f"  - {part['name']}: {part['text']} ({part['gain_mm']:.4f} mm; F = {part['F']:.1f}, "
                         f"p = {part['p_value']:.2g})")
        if g.get("plot"):
            lines.append(f"  ![evidence: {g['title']}]({g['plot']}) (what the model without it leaves, against "
                         f"{g['driver']}: {g['stat']}; data: [{g['csv']}]({g['csv']}))")
    if geometric:
        lines += ["", "Geometric errors the data need (largest first; *moves* is the RMS displacement of the block's "
                  "largest parameter at the measured points, *gain* the CV error lost without the block):", "",
                  "| cause | where | moves [mm] | gain [mm] | values | evidence |", "|---|---|---:|---:|---|---|"]
        if report.get("geometry_evidence"):
            ge = report["geometry_evidence"]
            lines[-2:-2] = [f"![evidence: geometry]({ge['plot']}) (at each pose, what the model without its "
                            "geometry leaves, along the displacement the fitted geometry makes there; data: "
                            f"[{ge['csv']}]({ge['csv']}))", ""]
        for f in geometric:
            where = (f"frame after joint {f['joint']}" if effect_trait(f["effect"], "kind") == "frame"
                     else f"joint {f['joint']}")
            plot = (f"[{f['evidence_plot']}]({f['evidence_plot']}) ({f.get('evidence_stat', '')})"
                    if f.get("evidence_plot") else "")
            lines.append(f"| {f['effect']} | {where} | {format_mm(f['evidence'].get('largest_mm'))} | "
                         f"{f['gain_mm']:.4f} | {f['evidence'].get('text', '')} | {plot} |")
    return lines


def _suggestions_section(report: dict) -> list[str]:
    """Ripple tables that pass the rule but worsen the extrapolation score: suggested, not applied."""
    lines: list[str] = []
    if report.get("suggestions"):
        lines += ["", "### Suggested, not applied", "",
                  "Ripple tables that pass the acceptance rule on top of the selected model, each on top of the "
                  "ones before it, but worsen the extrapolation score (CV with whole regions of the joint and "
                  "torque space held out): left out of the model. Fit them with "
                  f"`--effects {report['suggested_effects']}` and compare on held-out data:", ""]
        for sug in report["suggestions"]:
            lines.append(f"- `{sug['candidate']}`: {sug['text']} (CV {sug['cv_before_mm']:.4f} -> "
                         f"{sug['cv_mm']:.4f} mm, {sug['n_params']} parameters, p = {sug['p_value']:.2g})")
    return lines


def _fleet_section(report: dict) -> list[str]:
    """``calibrate --prior``: the fleet's prior and where the unit lies in it."""
    if not report.get("fleet"):
        return []
    from ..fleet.calibrate import fleet_markdown

    return [""] + fleet_markdown(report["fleet"])


def _decisions_section(report: dict) -> list[str]:
    """What the model holds, and why: one row per decision."""
    lines: list[str] = []
    if report.get("decisions"):
        lines += ["", "## What the model holds, and why", "",
                  "Naming a cause and modelling it are two decisions: *named* effects are proven by these data; "
                  "*kept unproven* ones are low-dimensional physical effects of plausible size that cost nothing in "
                  "either CV error and are needed where the data do not reach; *left out* ones are not in the model.",
                  "", "Each model is fitted and scored once: the CV errors a decision quotes are the models table's. "
                  + (report["rule"].get("ties") or ""),
                  "", "| effect | status | why |", "|---|---|---|"]
        for d in report["decisions"]:
            lines.append(f"| `{d['effect']}`{label_gloss(d['effect'])} | {d['status']} | {d['why']} |")
    return lines


def _outliers_section(report: dict) -> list[str]:
    """The gross outliers by input row."""
    lines: list[str] = []
    if report.get("outliers"):
        lines += ["", "## Gross outliers", "",
                  f"{len(report['outliers'])} row(s) of the input miss the robust fit by more than "
                  "five times the noise it shows (a tracker glitch, a reflector swap, a wrong joint reading?). "
                  "They are left out of every fit and score; check them:", "",
                  "| row | residual [mm] | part |", "|---:|---:|---|"]
        for o in report["outliers"]:
            lines.append(f"| {o['row']} | {o['residual_mm']:.3f} | {o.get('split', '')} |")
    return lines


def _models_section(report: dict) -> list[str]:
    """The models table, the selected model and what it gains on the held-out poses, u95, coverage."""
    lines: list[str] = []
    models = report["models"]
    nominal, final = models[0], models[-1]
    held = nominal.get("test_mean_mm") is not None
    lines += ["", "## Models", "",
              "*Extrapolation* is the CV error with whole regions of the joint, torque and temperature space "
              "held out: how the model does where it has seen no pose.", "",
              "| model | parameters | CV mean [mm] | extrapolation [mm] | held-out mean [mm] | held-out max [mm] |",
              "|---|---:|---:|---:|---:|---:|"]
    for m in models:
        lines.append(f"| {m['name']} | {m['n_params']} | {format_mm(m['cv_mean_mm'])} | "
                     f"{format_mm(m.get('extrapolation_cv_mm'))} | {format_mm(m['test_mean_mm'])} | "
                     f"{format_mm(m['test_max_mm'])} |")
    lines += ["", f"Selected: **{report['selected']}**."]
    if any(lab.endswith("+mass") for m in models for lab in m["effects"]):
        lines.append(f"({MASS_PART_NOTE})")
    lines += worse_than_nominal_markdown(report)
    if held:
        lines.append(f"On the held-out poses it brings the mean error from {nominal['test_mean_mm']:.4f} mm to "
                     f"{final['test_mean_mm']:.4f} mm (max {nominal['test_max_mm']:.4f} -> {final['test_max_mm']:.4f} mm). "
                     "`calibration.json` is then fitted on all poses.")
    lines += u95_markdown(report.get("u95"))
    lines += coverage_markdown(report.get("coverage"), report["n_poses"])
    return lines


def _rule_section(report: dict) -> list[str]:
    """How candidates were judged: the CV, the rule, the priors; the rejected candidates."""
    lines: list[str] = []
    rule = report["rule"]
    prior = report.get("prior") or {}
    lines += ["", "## How candidates were judged", "",
              f"Cross-validation: {rule.get('cv', 'grouped ' + str(rule['folds']) + '-fold')}; "
              f"a cause is named when it lowers the CV error by at least {rule['min_rel_cv_gain'] * 100:.0f} % and "
              f"the nested F-test gives p < {rule['f_test_alpha']:g}. Fits are robust (Huber weights on each pose's "
              "distance error, scaled by the noise the residuals show)"
              + (f" and MAP under the fleet's prior (the fleet mean and covariance; the effects the fleet lacks under "
                 f"their physical priors), weighed at {prior['scale_sigmas']:g} x the {prior['noise_sigma_mm']:.4f} mm "
                 "noise" if report.get("fleet") and prior.get("scale_sigmas") else
                 f" and MAP: every error parameter has a physical prior ({Effect.PRIOR_BY_UNIT['m'] * 1e3:g} mm, "
                 f"{Effect.PRIOR_BY_UNIT['rad'] * 1e3:g} mrad for the geometry; a "
                 f"{Compliance.PRIOR_SAG_RAD * 1e3:g} mrad sag at the joint's RMS torque for a compliance), "
                 f"weighed at {prior['scale_sigmas']:g} x the "
                 f"{prior['noise_sigma_mm']:.4f} mm noise, the weight chosen by CV" if prior.get("scale_sigmas") else "")
              + ".", ""]
    # the rejected candidates the decision table already lists (as "left out") are not repeated
    tabled = {d["effect"] for d in report.get("decisions") or []}
    rejected = [r for r in report["rejected"] if r["candidate"] not in tabled]
    if rejected:
        lines += ["Rejected in the last round" + (" (besides the *left out* rows above)" if tabled else "") + ":", ""]
        for r in rejected:
            lines.append(f"- `{r['candidate']}`: {r['reason']}")
    elif report["rejected"]:
        lines.append("The candidates rejected in the last round are the *left out* rows of the table above.")
    return lines


def _files_section(report: dict) -> list[str]:
    """What the calibrated URDF and the UR kinematics file hold."""
    lines: list[str] = []
    if report.get("calibrated_urdf"):
        lines += ["", "`calibrated.urdf` holds the geometric part (error frames and joint offsets folded into the joint "
                  "origins, the reflector as link `reflector`); non-geometric effects live only in `calibration.json`."]
        meshes = report.get("calibrated_urdf_meshes") or {}
        if meshes.get("copied") or meshes.get("absolute"):
            lines.append(f"Its mesh references: {meshes.get('kept', 0)} as the source URDF writes them, "
                         f"{meshes.get('copied', 0)} copied into `meshes/` beside it, "
                         f"{meshes.get('absolute', 0)} absolute paths of this machine (`--copy-meshes` copies them).")
    elif report.get("calibrated_urdf_why_not"):
        lines += ["", f"No calibrated URDF: {report['calibrated_urdf_why_not']}"]
    if report.get("calibrated_kinematics"):   # the UR driver's own file, for a nominal read from one
        from ..io.ur_kinematics import kinematics_report_line

        lines += ["", kinematics_report_line(report["calibrated_kinematics"])]
    return lines


def _learned_section(report: dict) -> list[str]:
    """The learned residual model's evidence plot."""
    lines: list[str] = []
    if report.get("learned_evidence"):
        le = report["learned_evidence"]
        lines += ["", "## Learned residual", "",
                  f"![evidence: learned residual]({le['plot']}) (per axis of the base frame, what the physical model "
                  "leaves against what the learned model predicts, the training and held-out poses apart; "
                  f"data: [{le['csv']}]({le['csv']}))"]
    return lines


def _plots_section(report: dict) -> list[str]:
    """Every plot, with the CSV of its data."""
    lines: list[str] = []
    if report.get("plots"):
        data = report.get("plot_data") or {}
        lines += ["", "## Plots", "",
                  "Every plot, one a line: the PNG, then the CSV of the plotted data beside it.", ""]
        # an image, or a link where the image is shown under its finding above
        inline = {f.get("evidence_plot") for f in report["findings"] if not effect_trait(f["effect"], "geometric", False)}
        inline.add((report.get("geometry_evidence") or {}).get("plot"))
        for p in report["plots"]:
            link = f"[{p}]({p})" if p in inline else f"![{p}]({p})"
            lines.append(f"- {link}" + (f" data: [{data[p]}]({data[p]})" if p in data else ""))
        if report.get("noise_floor_mm") is not None:
            lines += ["", f"Noise floor (the noise-free points the file gives: the true robot's held-out error): "
                          f"{report['noise_floor_mm']:.4f} mm, the dashed line of the learning curve."]
    return lines


def report_markdown(report: dict, cal) -> str:
    """The human summary of a calibration run (markdown): the sections in reading order, each
    from ``report`` alone (``cal`` is kept for the callers' signature)."""
    lines = (_nominal_section(report) + _causes_section(report) + _suggestions_section(report)
             + _fleet_section(report) + _decisions_section(report) + _outliers_section(report) + _models_section(report)
             + _rule_section(report) + identifiability_markdown(report["identifiability"])
             + _files_section(report) + _learned_section(report) + _plots_section(report))
    return "\n".join(lines) + "\n"


def coverage_markdown(cov: dict | None, n_poses: int) -> list[str]:
    """The coverage section of ``report.md``: a row per driver (min, max, unit)."""
    if not cov:
        return []
    lines = ["", "## Coverage", "",
             f"The ranges the {n_poses} poses of `calibration.json`'s fit cover, of every quantity an effect "
             "depends on; `predict` warns per pose outside them (transmission harmonics and the learned "
             "model are held at their values at the range ends, ripple tables correct nothing there, "
             f"compliance and thermal growth extrapolate). Gravity torques: {cov.get('gravity_rule')}.", "",
             "| driver | min | max | unit |", "|---|---:|---:|---|"]
    what = {"joint": "joint {j} value", "gravity_torque": "joint {j} gravity torque (URDF)",
            "temperature": "temperature"}
    for d in cov["drivers"]:
        lo, hi = f"{d['min']:.4g}", f"{d['max']:.4g}"
        if d["unit"] == "rad":
            lo, hi = f"{lo} ({np.degrees(d['min']):.1f} deg)", f"{hi} ({np.degrees(d['max']):.1f} deg)"
        lines.append(f"| `{d['name']}`: {what[d['kind']].format(j=d['joint'])} | {lo} | {hi} | {d['unit']} |")
    return lines


_LC_COLUMNS = ["model", "selected", "share", "train_poses", "repeat", "heldout_mean_mm"]


def write_learning_curve(out: Path, plt, rows: list[dict], selected: str, label: str,
                         noise_floor_mm: float | None = None) -> None:
    """``learning_curve.png`` (mean +- sd over the repeats, one curve per ladder model, log error
    axis, the noise floor as a dashed line when known) and ``learning_curve.csv`` (the rows of
    :func:`learning_curve_data`; the floor, when known, as rows of model ``noise floor``).

    Parameters
    ----------
    noise_floor_mm : float, optional
        Mean distance between the measured and the noise-free points of the held-out poses [mm]:
        what the true robot would score (known for simulated data only).
    """
    write_csv_atomic(out / "learning_curve.csv", _LC_COLUMNS,
                     [[r["model"], int(r["selected"]), repr(r["share"]), r["train_poses"], r["repeat"],
                       repr(r["heldout_mean_mm"])] for r in rows]
                     + ([] if noise_floor_mm is None else
                        [["noise floor", 0, repr(sh), k, 0, repr(noise_floor_mm)]
                         for sh, k in sorted({(r["share"], r["train_poses"]) for r in rows})]))
    fig, axes, layout = grid(plt, 1, 1, 5.3, 2.9, Margins(right=0.3, top=0.15))
    ax = axes[0, 0]
    models = list(dict.fromkeys(r["model"] for r in rows))
    for m in models:
        mine = [r for r in rows if r["model"] == m]
        ks = sorted({r["train_poses"] for r in mine})
        e = [np.array([r["heldout_mean_mm"] for r in mine if r["train_poses"] == k]) for k in ks]
        mean = np.array([v.mean() for v in e])
        sd = np.array([v.std(ddof=1) if len(v) > 1 else 0.0 for v in e])
        ax.errorbar(ks, mean, yerr=sd, fmt="o-", capsize=3, ms=4,
                    lw=2.2 if m == selected else 1.0, label=_wrap(m + ("  (selected)" if m == selected else ""), 70))
    if noise_floor_mm is not None:
        ax.axhline(noise_floor_mm, color="k", ls="--", lw=1,
                   label=f"noise floor: the true robot's error ({noise_floor_mm:.4f} mm)")
    ax.set_xlabel("training poses (random subsets; error bar: +- 1 sd over the subsets)")
    ax.set_yscale("log")   # the calibrated models' curves are not flattened onto zero
    from matplotlib.ticker import FuncFormatter, LogLocator

    # minor ticks (labelled) at 2 and 5 of each decade only: at every one the labels overlap
    ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
    for axis in (ax.yaxis.set_major_formatter, ax.yaxis.set_minor_formatter):   # 0.02, not 2 x 10^-2
        axis(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_ylabel(f"{label} mean error [mm] (log)")
    _legends_below(layout, axes, fontsize=7)   # below: the curves stay visible
    save_png(fig, out / "learning_curve.png")


def _model_residuals(diag, poses, data, idx, learned=None) -> list[dict]:
    """Signed residuals of every ladder model (and the learned model on top of the selected one)
    at the poses ``idx``.

    Returns
    -------
    list of dict
        ``name``, ``selected`` (bool), ``dp`` (measured minus predicted point, shape (M, 3) [m],
        tracker frame), ``drot`` (the rotation from the predicted to the measured probe frame as a
        rotation vector in the tracker frame, shape (M, 3) [rad], or None without measured orientations
        or when the model does
        not predict them).
    """
    from ..arm.fitting import rotation_residual
    from ..arm.calibration import predicted_points

    sub = poses.subset(idx)
    rot = None if data.rot is None else data.rot[idx]
    out = []
    for st in diag.steps:
        drot = None
        if rot is not None and getattr(st.model, "orientation", False):
            R, _ = st.model.evaluate_orientation(st.x, sub, jacobian=False)
            # R_meas^T R = exp3(w) in the probe frame: measured = exp3(-R_meas w) R in the tracker's
            drot = -np.einsum("nij,nj->ni", rot, rotation_residual(rot, R))
        out.append(dict(name=st.name, selected=st is diag.selected, drot=drot,
                        dp=data.p[idx] - predicted_points(st.model, st.x, sub)))
    if learned is not None:
        sel = diag.selected
        out.append(dict(name=f"{sel.name} + learned", selected=False, drot=None,   # positions only
                        dp=data.p[idx] - predicted_points(sel.model, sel.x, sub, learned)))
    return out


def _split_of(n: int, test, data, report) -> np.ndarray:
    """``train`` / ``held out`` / ``outlier`` of every pose (:func:`manipcal.report.evidence.pose_splits`)."""
    from .evidence import pose_splits

    return pose_splits(n, test, [o["row"] for o in report.get("outliers") or []], data.rows)


def _wrap(text: str, width: int = 60) -> str:
    """A model name broken into lines for a title or a legend (the ladder's names grow long)."""
    return textwrap.fill(text, width, subsequent_indent="  ")


def _legends_below(layout, axes, fontsize: float) -> None:
    """Each axes' legend below its x axis's tick labels and label (placed,
    :meth:`manipcal.report.figlayout.GridLayout.place_labels`), the margins grown to hold them and
    the y labels (one row of axes)."""
    bottom, left = layout.place_labels(axes)
    need = 0.0
    for k, ax in enumerate(axes[0]):
        leg = ax.legend(fontsize=fontsize, loc="upper left",
                        bbox_to_anchor=(0.0, -(bottom[0, k] + 0.06) / layout.axes_h))
        need = max(need, legend_depth(leg, ax))
    layout.set_margins(left=left[0, 0] + EDGE, bottom=need + EDGE,
                       wspace=max(left[0, 1:], default=0.0) + 0.35)


def write_error_plots(out: Path, plt, res: list[dict], rows, split, q, types, label: str,
                      count: str = "poses") -> list[str]:
    """``error_histogram``, ``residual_components`` and ``residual_vs_joint`` (PNG and CSV each).

    Parameters
    ----------
    out : Path
    plt : module
        ``matplotlib.pyplot``.
    res : list of dict
        :func:`_model_residuals` at the plotted poses.
    rows, split : ndarray, shape (M,)
        Input row and ``train`` / ``held out`` of each plotted pose.
    q : ndarray, shape (M, n) [rad or m]
        Their joint values; ``types`` the joint types.
    label : str
        ``"held-out"`` or ``"training"``.
    count : str
        What one entry is, the histogram's count axis (``"observations"``: a measurement file's
        markers and contacts).

    Returns
    -------
    list of str
        The PNG names written.
    """
    dist = [np.linalg.norm(r["dp"], axis=1) * 1e3 for r in res]
    ang = [None if r["drot"] is None else np.degrees(np.linalg.norm(r["drot"], axis=1)) for r in res]
    return [_write_error_histogram(out, plt, res, (dist, ang), (rows, split), label, count),
            _write_residual_components(out, plt, res, (rows, split), label),
            _write_residual_vs_joint(out, plt, res, dist, (rows, split, q, types), label)]


def _write_error_histogram(out: Path, plt, res: list[dict], errors, where, label: str, count: str) -> str:
    """``error_histogram.png`` and ``.csv``: the distance (and orientation) errors of every model.

    Log-spaced bins on a log axis: a calibrated model 50x better than the nominal one is a
    distribution too, not a single bar at zero.

    Parameters
    ----------
    out : Path
    plt : module
        ``matplotlib.pyplot``.
    res : list of dict
        :func:`_model_residuals` at the plotted poses.
    errors : (list of ndarray, list of ndarray or None)
        Per model, the distance errors [mm] and the orientation errors [deg] (None: not predicted),
        each shape (M,).
    where : (ndarray, ndarray)
        Input row and split of each plotted pose, shape (M,).
    label : str
        ``"held-out"`` or ``"training"``.
    count : str
        The count axis' name.

    Returns
    -------
    str
        ``"error_histogram.png"``.
    """
    from matplotlib.ticker import LogLocator

    dist, ang = errors
    rows, split = where
    has_rot = any(r["drot"] is not None for r in res)
    fig, axes, layout = grid(plt, 1, 2 if has_rot else 1, 4.6 if has_rot else 5.4, 2.9,
                             Margins(right=0.3, top=0.15, bottom=0.6))
    for ax, vals, unit, what in ((axes[0, 0], dist, "mm", "distance"),) + (
            ((axes[0, 1], ang, "deg", "orientation"),) if has_rot else ()):
        allv = np.concatenate([v for v in vals if v is not None])
        lo = max(float(allv[allv > 0].min()) if np.any(allv > 0) else 1e-6, 1e-6)
        bins = np.geomspace(lo * 0.95, max(float(allv.max()), lo) * 1.05, 50)
        for r, v in zip(res, vals):
            if v is not None:
                ax.hist(np.maximum(v, lo), bins=bins, histtype="step", lw=2.2 if r["selected"] else 1.2,
                        label=_wrap(f"{r['name']} (mean {v.mean():.3g} {unit})"
                                    + ("  selected" if r["selected"] else "")))
        ax.set_xscale("log")
        # minor ticks at 2 and 5 of each decade (matplotlib's 2..9 made a tick object of each:
        # a third of the draw; over several decades they are not labelled either way)
        ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        ax.set_xlabel(f"{label} {what} error [{unit}] (log scale)")
        ax.set_ylabel(count)
    _legends_below(layout, axes, fontsize=6)   # below: the histograms stay visible
    save_png(fig, out / "error_histogram.png")
    write_csv_atomic(out / "error_histogram.csv", ["row", "split", "model", "error_mm", "error_deg"],
                     [[int(rows[k]), split[k], r["name"], repr(float(dist[i][k])),
                       "" if ang[i] is None else repr(float(ang[i][k]))]
                      for i, r in enumerate(res) for k in range(len(rows))])
    return "error_histogram.png"


def _write_residual_components(out: Path, plt, res: list[dict], where, label: str) -> str:
    """``residual_components.png`` and ``.csv``: the signed residuals in the tracker frame, one
    panel per model (each on its own scale), position [mm] and rotation [mrad].

    Parameters
    ----------
    out : Path
    plt : module
        ``matplotlib.pyplot``.
    res : list of dict
        :func:`_model_residuals` at the plotted poses.
    where : (ndarray, ndarray)
        Input row and split of each plotted pose, shape (M,).
    label : str
        ``"held-out"`` or ``"training"``.

    Returns
    -------
    str
        ``"residual_components.png"``.
    """
    rows, split = where
    has_rot = any(r["drot"] is not None for r in res)
    ncol = 2 if has_rot else 1
    fig, axes, layout = grid(plt, len(res), ncol, 4.6, 1.3, Margins(right=0.3, bottom=0.6))
    for i, r in enumerate(res):
        for c, (v, unit, scale) in enumerate(((r["dp"], "mm", 1e3), (r["drot"], "mrad", 1e3))[:ncol]):
            ax = axes[i, c]
            if v is None:
                ax.text(0.5, 0.5, "no orientation predicted", ha="center", va="center", transform=ax.transAxes)
                ax.set_axis_off()
                continue
            v = v * scale
            edges = np.histogram_bin_edges(v, bins=40)
            for a, axis in enumerate("xyz"):
                ax.hist(v[:, a], bins=edges, histtype="step", lw=1.3,
                        label=f"{axis}: mean {v[:, a].mean():+.3g}, sd {v[:, a].std():.3g} {unit}")
            ax.axvline(0, color="0.5", lw=0.7)
            set_title(ax, wrap(r["name"] + ("  (selected)" if r["selected"] else ""), layout.axes_w + 0.3, 8,
                               indent="  "), 8, layout.axes_h)
            ax.legend(fontsize=6)
            if i == len(res) - 1:
                ax.set_xlabel(f"{label} {'rotation' if c else 'position'} residual, measured - model, "
                              f"tracker frame [{unit}]")
    _panel_rows_margins(layout, axes)
    save_png(fig, out / "residual_components.png")
    write_csv_atomic(out / "residual_components.csv",
                     ["row", "split", "model", "dx_mm", "dy_mm", "dz_mm"]
                     + (["drx_mrad", "dry_mrad", "drz_mrad"] if has_rot else []),
                     [[int(rows[k]), split[k], r["name"]] + [repr(float(v)) for v in r["dp"][k] * 1e3]
                      + ([] if not has_rot else [""] * 3 if r["drot"] is None
                         else [repr(float(v)) for v in r["drot"][k] * 1e3])
                      for r in res for k in range(len(rows))])
    return "residual_components.png"


def _panel_rows_margins(layout, axes) -> None:
    """Margins [in] of a grid of titled panels: between rows, the x tick labels of one and the
    (wrapped, maybe raised) title of the next; the y labels at the left and between columns."""
    title = [max(top_margin(ax, 8) - EDGE + (ax.title.get_position()[1] - 1) * layout.axes_h for ax in row)
             for row in axes]
    bottom, left = layout.place_labels(axes)
    layout.set_margins(left=left[:, 0].max() + EDGE, wspace=left[:, 1:].max(initial=0.0) + 0.35,
                       top=title[0] + EDGE, bottom=bottom[-1].max() + EDGE,
                       hspace=bottom[:-1].max(initial=0.0) + max(title[1:], default=0.0) + 0.12)


def _write_residual_vs_joint(out: Path, plt, res: list[dict], dist: list, poses, label: str) -> str:
    """``residual_vs_joint.png`` and ``.csv``: the distance error of the nominal and the selected
    model against each joint.

    Parameters
    ----------
    out : Path
    plt : module
        ``matplotlib.pyplot``.
    res : list of dict
        :func:`_model_residuals` at the plotted poses (the first the nominal model).
    dist : list of ndarray, shape (M,) [mm]
        Distance error of each model.
    poses : (ndarray, ndarray, ndarray, sequence of str)
        Input row and split (shape (M,)), joint values (M, n) [rad or m] and joint types.
    label : str
        ``"held-out"`` or ``"training"``.

    Returns
    -------
    str
        ``"residual_vs_joint.png"``.
    """
    from matplotlib.ticker import LogLocator

    rows, split, q, types = poses
    nom, sel = dist[0], dist[next(i for i, r in enumerate(res) if r["selected"])]
    n = q.shape[1]
    qs = np.column_stack([q[:, j] * 1e3 if types[j] == "prismatic" else np.degrees(q[:, j]) for j in range(n)])
    fig, axes, layout = grid(plt, 1, n, 1.75, 1.9, Margins(right=0.3, top=0.15, wspace=0.35), sharey=True)
    axes = axes[0]
    for j, ax in enumerate(axes):
        ax.plot(qs[:, j], nom, ".", ms=3, alpha=0.5, label="nominal")
        ax.plot(qs[:, j], sel, ".", ms=3, alpha=0.7, label="selected")
        ax.set_xlabel(f"q{j + 1} [{'mm' if types[j] == 'prismatic' else 'deg'}]")
    axes[0].set_yscale("log")   # shared: the calibrated errors are not squashed onto zero
    axes[0].yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))   # as in the histogram
    axes[0].set_ylabel(f"{label} error [mm] (log)")
    axes[0].legend(fontsize=7)
    bottom, left = layout.place_labels(axes)
    layout.set_margins(left=left[0, 0] + EDGE, bottom=bottom.max() + EDGE)
    save_png(fig, out / "residual_vs_joint.png")
    write_csv_atomic(out / "residual_vs_joint.csv",
                     ["row", "split"] + [f"q{j + 1}_{'mm' if types[j] == 'prismatic' else 'deg'}" for j in range(n)]
                     + ["nominal_mm", "selected_mm"],
                     [[int(rows[k]), split[k]] + [repr(float(v)) for v in qs[k]]
                      + [repr(float(nom[k])), repr(float(sel[k]))]
                      for k in range(len(rows))])
    return "residual_vs_joint.png"


def write_plots(out: Path, report, diag, cal, robot, poses, data, train, test, seed, learned=None) -> list[str]:
    """Every plot of the report, each PNG with a CSV of the plotted data beside it (same stem).

    The error plots (:func:`write_error_plots`: distances on log axes, signed components per
    model, against each joint) at the held-out poses (the training poses without any), gross
    outliers left out; the learning curve; an evidence plot per finding
    (:mod:`manipcal.report.evidence`), and of the learned residual model when there is one
    (``learned``, fitted on the training poses).

    The error and evidence plots are drawn by forked worker processes
    (:class:`manipcal.report.forked.ForkedJobs`, :func:`manipcal.report.forked.worker_count`) while this
    process refits the learning curve; the files, the report's keys and the progress messages
    are the same as drawn one after the other (the messages come in the order of the plots).

    Each finding of ``report["findings"]`` with a plot (copied, so ``diag.findings`` stays as it
    was) gets ``evidence_plot``, ``evidence_csv``, ``evidence_driver``, ``evidence_quantity`` and
    ``evidence_correlation``; ``report["plot_data"]`` maps each PNG to its CSV.

    Returns
    -------
    list of str
        Every PNG written in ``out`` (the overview plots first, then the evidence plots).
    """
    from .evidence import write_learned_evidence
    from .forked import ForkedJobs, relog, worker_count
    from ..viz.scene import import_pyplot
    from ..core.large_n import plot_note

    plt = import_pyplot()
    label = "held-out" if len(test) else "training"
    # the learning curve on every pose; the scatter plots on at most large_n.PLOT_MAX_POSES of
    # them, a seeded random subset, said on each plot
    lc_idx = _plotted_index(_split_of(poses.n, test, data, report), train, test)
    drawn = _drawn_poses(report, poses, data, train, test, seed)
    if drawn.note:
        report["plot_subset"] = {"n_drawn": int(drawn.poses.n), "n_poses": int(poses.n), "note": drawn.note}
    res = _model_residuals(diag, drawn.poses, drawn.data, drawn.idx, learned)
    report["findings"] = [dict(f) for f in report["findings"]]
    sel = diag.selected
    ev = _evidence_plan(report["findings"], sel, drawn.poses)
    outlier_rows = [o["row"] for o in report.get("outliers") or []]
    jobs = _plot_jobs(out, plt, res, drawn, label, robot, getattr(cal, "std", None), sel, outlier_rows, ev)
    with ForkedJobs(jobs.values(), worker_count()) as run:   # the workers draw while this process refits
        lc = _write_learning_curve_of(out, plt, report, diag, (poses, data, train, lc_idx), drawn.test, seed,
                                      label)
        done = dict(zip(jobs, run.results()))
    names = relog(done["error"]) + (["learning_curve.png"] if lc else [])
    names += _record_evidence(report, done, ev)
    if learned is not None:
        report["learned_evidence"] = plot_note(drawn.note, functools.partial(
            write_learned_evidence, out, learned, sel.model, sel.x, drawn.poses, drawn.data.p, drawn.test,
            outlier_rows, drawn.data.rows))()
        names.append(report["learned_evidence"]["plot"])
    report["plot_data"] = {p: p[:-4] + ".csv" for p in names}
    return names


def _plotted_index(split: np.ndarray, train, test) -> np.ndarray:
    """The poses the error plots draw: the held-out ones (the training ones without any), gross
    outliers left out.

    Parameters
    ----------
    split : ndarray, shape (N,), str
        ``train`` / ``held out`` / ``outlier`` of every pose (:func:`_split_of`).
    train, test : ndarray of int
        Indices of the training and the held-out poses.
    """
    idx = test if len(test) else train
    return np.asarray(idx)[split[idx] != "outlier"]


@dataclass(frozen=True)
class _Drawn:
    """The poses the scatter plots draw (:func:`_drawn_poses`).

    Attributes
    ----------
    poses : PoseSet
    data : object
        The measured data of those poses (``p`` [m], ``rows``, ``q``, ...).
    train, test : ndarray of int
        Indices into ``poses`` of the training and the held-out poses.
    split : ndarray, shape (M,), str
        ``train`` / ``held out`` / ``outlier`` of each pose.
    idx : ndarray of int
        The poses of the error plots (:func:`_plotted_index`).
    note : str or None
        What each plot says when it draws a subset (None: every pose).
    """

    poses: object
    data: object
    train: np.ndarray
    test: np.ndarray
    split: np.ndarray
    idx: np.ndarray
    note: str | None


def _drawn_poses(report: dict, poses, data, train, test, seed: int) -> _Drawn:
    """At most ``large_n.PLOT_MAX_POSES`` of the poses, a seeded random subset
    (:func:`manipcal.core.large_n.plot_subset`), with their splits.

    Parameters
    ----------
    report : dict
        Read for its ``outliers``.
    poses : PoseSet
    data : object
    train, test : array_like of int
    seed : int
    """
    from ..core.large_n import plot_subset

    keep = plot_subset(np.arange(poses.n), seed)
    note = None
    if len(keep) < poses.n:
        note = f"drawn: a random {len(keep)} of the {poses.n} poses"
        test, train = np.flatnonzero(np.isin(keep, test)), np.flatnonzero(np.isin(keep, train))
        poses, data = poses.subset(keep), data.subset(keep)
    split = _split_of(poses.n, test, data, report)
    return _Drawn(poses, data, train, test, split, _plotted_index(split, train, test), note)


def _is_error_frame(finding: dict) -> bool:
    """A finding of the geometry's error frames (not a joint offset)."""
    return effect_trait(finding["effect"], "geometric", False) and effect_trait(finding["effect"], "kind") == "frame"


@dataclass(frozen=True)
class _EvidencePlan:
    """The evidence plots of one report (:func:`_evidence_plan`).

    Attributes
    ----------
    groups : list of list of dict
        Findings drawn together, one plot per group (error frames aside).
    frames : list of dict
        Findings of the error frames, one plot each.
    geometric : bool
        Whether a geometric finding is there (the geometry evidence plot).
    fit : SelectedFit
        The selected model's predictions, shared by the plots.
    """

    groups: list
    frames: list
    geometric: bool
    fit: object


def _evidence_plan(findings: list[dict], sel, poses) -> _EvidencePlan:
    """The evidence plots of ``findings``; the selected fit's predictions computed once, here,
    before the plots are forked.

    Parameters
    ----------
    findings : list of dict
        The report's findings (those drawn get the plot's keys later).
    sel : Step
        The selected model of the diagnosis (``model``, ``x``).
    poses : PoseSet
        The drawn poses.
    """
    from .evidence import SelectedFit, evidence_plot_groups

    groups = evidence_plot_groups([f for f in findings if not _is_error_frame(f)])
    frames = [f for f in findings if _is_error_frame(f)]
    geometric = any(effect_trait(f["effect"], "geometric", False) for f in findings)
    fit = SelectedFit(sel.model, sel.x, poses)
    if groups or frames or geometric:
        fit.computed()
    return _EvidencePlan(groups, frames, geometric, fit)


def _unlogged(fn, *args):
    """``fn(*args)`` as a :func:`manipcal.report.forked.logged_job` result, with nothing logged."""
    return fn(*args), []


def _plot_jobs(out: Path, plt, res, drawn: _Drawn, label: str, robot, std, sel, outlier_rows, ev: _EvidencePlan):
    """The independent plots as jobs for :class:`manipcal.report.forked.ForkedJobs`.

    The longest first (the workers end together): the error plots (23 panels), the error frames
    by their panels (2 to 7), the one-panel plots. Each job returns its value and what it logged
    (:func:`manipcal.report.forked.relog` logs it again here, in job order).

    Parameters
    ----------
    out : Path
    plt : module
    res : list of dict
        :func:`_model_residuals` at ``drawn.idx``.
    drawn : _Drawn
    label : str
        ``"held-out"`` or ``"training"``.
    robot : Robot
    std : ndarray or None
        Standard uncertainties of the calibration's parameters.
    sel : Step
        The selected model.
    outlier_rows : list of int
    ev : _EvidencePlan

    Returns
    -------
    dict
        ``"error"``, ``("frame", i)``, ``("group", i)`` and ``"geometry"`` -> job.
    """
    from .evidence import write_evidence_plot, write_frame_evidence_plot, write_geometry_evidence
    from .forked import logged_job
    from ..core.large_n import plot_note

    poses, data, test, idx = drawn.poses, drawn.data, drawn.test, drawn.idx
    jobs = {"error": functools.partial(_unlogged, write_error_plots, out, plt, res, data.rows[idx],
                                       drawn.split[idx], data.q[idx], robot.joint_types(), label)}
    jobs.update({("frame", i): logged_job(write_frame_evidence_plot, out, f, sel.model, sel.x, robot, poses, data.p,
                                          test, outlier_rows, data.rows, std=std, fit=ev.fit)
                 for i, f in sorted(enumerate(ev.frames), key=lambda t: -int(t[1]["joint"]))})
    jobs.update({("group", i): logged_job(write_evidence_plot, out, g, sel.model, sel.x, std, robot, poses, data.p,
                                          test, outlier_rows, data.rows, fit=ev.fit) for i, g in enumerate(ev.groups)})
    if ev.geometric:
        jobs["geometry"] = functools.partial(_unlogged, write_geometry_evidence, out, sel.model, sel.x, poses,
                                             data.p, test, outlier_rows, data.rows, ev.fit)
    if drawn.note:   # every scatter plot says it draws a subset (the job runs under the note, in a worker or here)
        jobs = {k: plot_note(drawn.note, job) for k, job in jobs.items()}
    return jobs


def _write_learning_curve_of(out: Path, plt, report: dict, diag, scored, test, seed: int, label: str):
    """Refit the ladder on shares of the training poses and write the learning curve (when there
    are held-out poses and at least 40 training ones).

    Sets ``report["self_check"]["learning_curve"]``, ``report["learning_curve_csv"]`` and, for
    simulated data (noise-free points known), ``report["noise_floor_mm"]`` [mm].

    Parameters
    ----------
    out : Path
    plt : module
    report : dict
    diag : Diagnosis
    scored : (PoseSet, object, ndarray, ndarray)
        Every pose, its data, the training poses and the scored held-out poses (outliers out).
    test : ndarray of int
        The held-out poses.
    seed : int
    label : str

    Returns
    -------
    list of dict or None
        The learning curve's rows (:func:`learning_curve_data`); None or empty when not drawn.
    """
    from ..diagnosis.selfcheck import check_learning_curve

    poses, data, train, idx = scored
    lc = None
    if len(test) and len(train) >= 40:
        log.info("learning curve: refitting every model of the ladder on random shares of the training poses")
        rot = data.rot if getattr(diag.selected.model, "orientation", False) else None
        # scored as the models table: no outliers
        lc = learning_curve_data(diag, poses, data.p, train, idx, seed, rot)
    if lc:   # drawn here, while the workers still draw
        report["self_check"]["learning_curve"] = check_learning_curve(report, lc)
        floor = None
        if data.p_true is not None:   # the noise-free points of a simulation: the error of the true robot
            floor = float(np.linalg.norm(data.p[idx] - data.p_true[idx], axis=1).mean() * 1e3)
            report["noise_floor_mm"] = floor
        write_learning_curve(out, plt, lc, diag.selected.name, label, floor)
        report["learning_curve_csv"] = "learning_curve.csv"
    return lc


def _record_evidence(report: dict, done: dict, ev: _EvidencePlan) -> list[str]:
    """Give each drawn finding its plot's keys and the report its geometry evidence; log again
    what each job logged, in job order.

    Parameters
    ----------
    report : dict
        Gets ``geometry_evidence`` when there is a geometric finding.
    done : dict
        The jobs' results (:func:`_plot_jobs`'s keys).
    ev : _EvidencePlan
        Its findings (the report's) are updated with ``evidence_plot``, ``evidence_csv`` ...

    Returns
    -------
    list of str
        The evidence PNGs written, groups first, then the error frames and the geometry.
    """
    from .forked import relog

    names = []
    for i, g in enumerate(ev.groups):
        keys = relog(done[("group", i)])
        if keys is not None:
            for f in g:
                f.update(keys)
            names.append(keys["evidence_plot"])
    for i, f in enumerate(ev.frames):
        keys = relog(done[("frame", i)])
        if keys is not None:
            f.update(keys)
            names.append(keys["evidence_plot"])
    if ev.geometric:
        report["geometry_evidence"] = relog(done["geometry"])
        if report["geometry_evidence"]:
            names.append(report["geometry_evidence"]["plot"])
    return names
