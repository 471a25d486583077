"""Reports for a person: ``report.md`` and PNG plots (matplotlib, Agg, written atomically)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .effects import Compliance, Effect
from .errors import CalibrationError
from .io import save_png, write_csv_atomic

_UNIT_TEXT = {"rad/(N m)": "rad per N m", "m/N": "m per N", "1/K": "per K"}
_STIFFNESS_UNIT = {"rad/(N m)": "N m per rad", "m/N": "N per m"}


def _fmt_mm(v) -> str:
    return "-" if v is None else f"{v:.4f}"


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


def _label_gloss(label: str) -> str:
    """A few words after an effect label whose meaning is not its name (the mass part of a compliance)."""
    name, _, rest = label.partition("@")
    joint, _, part = rest.partition("+")
    if name == "compliance" and part == "mass":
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
        ``name``, ``text``, ``gain_mm``, ``F``, ``p_value``), ``plot``, ``csv``, ``driver`` (the
        evidence plot shared by the group, None without plots).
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
            if effect == "compliance" and mass:
                name = "carried masses"
                heads.append(f"a correction of the carried masses (m, m c) that the gravity torque uses "
                             f"({f['value']:.3g} {unit} RMS)")
            elif effect == "compliance":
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
                    "driver": plot and plot.get("evidence_driver")})
    return out


def identifiability_markdown(ident: dict, max_listed: int = 60) -> list[str]:
    """The identifiability section: the count, and what each unidentifiable parameter folds into
    (no list when every parameter is identifiable)."""
    eliminated = list(ident["eliminated"].items())
    lines = ["", "## Identifiability", ""]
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


def report_markdown(report: dict, cal) -> str:
    """The human summary of a calibration run (markdown)."""
    models = report["models"]
    nominal, final = models[0], models[-1]
    lines = [f"# Calibration report: {report['robot']} (tip `{report['tip']}`)", "",
             f"Data: `{report['data']}`, {report['n_poses']} poses, station(s) "
             + ", ".join(f"`{s}`" for s in report["stations"]) + ".", ""]
    held = nominal.get("test_mean_mm") is not None
    lines += ["## What the nominal model gets wrong", ""]
    if held:
        lines.append(f"With only the tracker registration and the reflector offset fitted, the URDF misses the "
                     f"held-out poses by **{nominal['test_mean_mm']:.3f} mm on average, {nominal['test_max_mm']:.3f} mm at worst** "
                     f"(cross-validated on the training poses: {nominal['cv_mean_mm']:.3f} mm).")
    else:
        lines.append(f"Cross-validated error of the URDF with registration and reflector offset: "
                     f"{nominal['cv_mean_mm']:.3f} mm.")
    if report.get("holdout_note"):
        lines += ["", f"*{report['holdout_note'][0].upper()}{report['holdout_note'][1:]}.*"]
    lines += ["", "## Causes found", "",
              "Causes these data prove (each passes the acceptance rule below):", ""]
    geometric = [f for f in report["findings"] if f["effect"] in ("geometry", "joint_offset")]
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
                         f"{g['driver']}; data: [{g['csv']}]({g['csv']}))")
    if geometric:
        lines += ["", "Geometric errors the data need (largest first; *moves* is the RMS displacement of the block's "
                  "largest parameter at the measured points, *gain* the CV error lost without the block):", "",
                  "| cause | where | moves [mm] | gain [mm] | values |", "|---|---|---:|---:|---|"]
        if report.get("geometry_evidence"):
            ge = report["geometry_evidence"]
            lines[-2:-2] = [f"![evidence: geometry]({ge['plot']}) (at each pose, what the model without its "
                            "geometry leaves, along the displacement the fitted geometry makes there; data: "
                            f"[{ge['csv']}]({ge['csv']}))", ""]
        for f in geometric:
            where = (f"frame after joint {f['joint']}" if f["effect"] == "geometry" else f"joint {f['joint']}")
            lines.append(f"| {f['effect']} | {where} | {f['evidence'].get('largest_mm', float('nan')):.4f} | "
                         f"{f['gain_mm']:.4f} | {f['evidence'].get('text', '')} |")
    if report.get("suggestions"):
        lines += ["", "### Suggested, not applied", "",
                  "Ripple tables that pass the acceptance rule on top of the selected model, each on top of the "
                  "ones before it, but worsen the extrapolation score (CV with whole regions of the joint and "
                  "torque space held out): left out of the model. Fit them with "
                  f"`--effects {report['suggested_effects']}` and compare on held-out data:", ""]
        for sug in report["suggestions"]:
            lines.append(f"- `{sug['candidate']}`: {sug['text']} (CV {sug['cv_before_mm']:.4f} -> "
                         f"{sug['cv_mm']:.4f} mm, {sug['n_params']} parameters, p = {sug['p_value']:.2g})")
    if report.get("decisions"):
        lines += ["", "## What the model holds, and why", "",
                  "Naming a cause and modelling it are two decisions: *named* effects are proven by these data; "
                  "*kept unproven* ones are low-dimensional physical effects of plausible size that cost nothing in "
                  "either CV error and are needed where the data do not reach; *left out* ones are not in the model.",
                  "", "| effect | status | why |", "|---|---|---|"]
        for d in report["decisions"]:
            lines.append(f"| `{d['effect']}`{_label_gloss(d['effect'])} | {d['status']} | {d['why']} |")
    if report.get("outliers"):
        lines += ["", "## Gross outliers", "",
                  f"{len(report['outliers'])} row(s) of the input miss the robust fit by more than "
                  "five times the noise it shows (a tracker glitch, a reflector swap, a wrong joint reading?). "
                  "They are left out of every fit and score; check them:", "",
                  "| row | residual [mm] | part |", "|---:|---:|---|"]
        for o in report["outliers"]:
            lines.append(f"| {o['row']} | {o['residual_mm']:.3f} | {o.get('split', '')} |")
    lines += ["", "## Models", "",
              "*Extrapolation* is the CV error with whole regions of the joint, torque and temperature space "
              "held out: how the model does where it has seen no pose.", "",
              "| model | parameters | CV mean [mm] | extrapolation [mm] | held-out mean [mm] | held-out max [mm] |",
              "|---|---:|---:|---:|---:|---:|"]
    for m in models:
        lines.append(f"| {m['name']} | {m['n_params']} | {_fmt_mm(m['cv_mean_mm'])} | "
                     f"{_fmt_mm(m.get('extrapolation_cv_mm'))} | {_fmt_mm(m['test_mean_mm'])} | "
                     f"{_fmt_mm(m['test_max_mm'])} |")
    lines += ["", f"Selected: **{report['selected']}**."]
    mass_joints = sorted({lab.split("@")[1].split("+")[0] for m in models for lab in m["effects"] if lab.endswith("+mass")},
                         key=int)
    if mass_joints:
        lines.append(f"({MASS_PART_NOTE})")
    lines += worse_than_nominal_markdown(report)
    if held:
        lines.append(f"On the held-out poses it brings the mean error from {nominal['test_mean_mm']:.4f} mm to "
                     f"{final['test_mean_mm']:.4f} mm (max {nominal['test_max_mm']:.4f} -> {final['test_max_mm']:.4f} mm). "
                     "`calibration.json` is then fitted on all poses.")
    lines += u95_markdown(report.get("u95"))
    lines += coverage_markdown(report.get("coverage"), report["n_poses"])
    rule = report["rule"]
    prior = report.get("prior") or {}
    lines += ["", "## How candidates were judged", "",
              f"Cross-validation: {rule.get('cv', 'grouped ' + str(rule['folds']) + '-fold')}; "
              f"a cause is named when it lowers the CV error by at least {rule['min_rel_cv_gain'] * 100:.0f} % and "
              f"the nested F-test gives p < {rule['f_test_alpha']:g}. Fits are robust (Huber weights on each pose's "
              "distance error, scaled by the noise the residuals show)"
              + (f" and MAP: every error parameter has a physical prior ({Effect.PRIOR_BY_UNIT['m'] * 1e3:g} mm, "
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
    lines += identifiability_markdown(report["identifiability"])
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
    if report.get("plots"):
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in report["plots"]]
        if report.get("learning_curve_csv"):
            lines += ["", f"The learning curve's data (every ladder model, every random subset): "
                          f"[{report['learning_curve_csv']}]({report['learning_curve_csv']})."]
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


LC_SHARES = (0.25, 0.4375, 0.625, 0.8125, 1.0)   # five training sizes, 25 % to 100 % of the training poses
LC_REPEATS = 3            # random subsets per share below 100 % (the whole set is one subset)
LC_MAX_FIT_POSES = 4000   # repeats x shares x ladder models x training poses above this: one repeat
_LC_COLUMNS = ["model", "selected", "share", "train_poses", "repeat", "heldout_mean_mm"]


def learning_curve_data(diag, poses, p_meas: np.ndarray, train, test, seed: int) -> list[dict]:
    """Held-out mean error of every ladder model refitted on random shares of the training poses.

    Each model of ``diag.steps`` is refitted with :func:`manipcal.fitting.calibrate_model` on
    :data:`LC_REPEATS` seeded random subsets of each share of :data:`LC_SHARES` (one at 100 %:
    every subset is the whole set), and scored on the held-out poses ``test``. The cost is
    bounded: one repeat when ``len(train)`` times the number of models exceeds
    :data:`LC_MAX_FIT_POSES`. A share leaving a model fewer than ``P / 3 + 5`` poses (``P`` its
    parameters), or whose fit fails, is skipped for that model.

    Returns
    -------
    list of dict
        One row per fit: ``model``, ``selected`` (bool), ``share``, ``train_poses``, ``repeat``,
        ``heldout_mean_mm``.
    """
    from .fitting import calibrate_model

    train, test = np.asarray(train), np.asarray(test)
    repeats = LC_REPEATS if len(train) * len(diag.steps) <= LC_MAX_FIT_POSES else 1
    rng = np.random.default_rng(seed)
    picks = {}   # the same subsets for every model: the curves differ by the model, not the draw
    for share in LC_SHARES:
        k = int(round(share * len(train)))
        for r in range(1 if k >= len(train) else repeats):
            picks[share, r] = np.sort(rng.choice(train, min(k, len(train)), replace=False))
    sub_test = poses.subset(test)
    rows = []
    for st in diag.steps:
        min_poses = int(np.ceil(len(st.x) / 3)) + 5
        for (share, r), pick in picks.items():
            if len(pick) < min_poses:
                continue
            try:
                x, _, _ = calibrate_model(st.model, poses.subset(pick), p_meas[pick])
            except (CalibrationError, np.linalg.LinAlgError):  # too few poses for this share: skip it
                continue
            p, _ = st.model.evaluate(x, sub_test, jacobian=False)
            err = float(np.linalg.norm(p - p_meas[test], axis=1).mean() * 1e3)
            if np.isfinite(err):
                rows.append(dict(model=st.name, selected=st is diag.selected, share=share,
                                 train_poses=len(pick), repeat=r, heldout_mean_mm=err))
    return rows


def write_learning_curve(out: Path, plt, rows: list[dict], selected: str, label: str) -> None:
    """``learning_curve.png`` (mean +- sd over the repeats, one curve per ladder model, log error
    axis) and ``learning_curve.csv`` (the rows of :func:`learning_curve_data`)."""
    write_csv_atomic(out / "learning_curve.csv", _LC_COLUMNS,
                     [[r["model"], int(r["selected"]), repr(r["share"]), r["train_poses"], r["repeat"],
                       repr(r["heldout_mean_mm"])] for r in rows])
    fig, ax = plt.subplots(figsize=(6.5, 4))
    models = list(dict.fromkeys(r["model"] for r in rows))
    for m in models:
        mine = [r for r in rows if r["model"] == m]
        ks = sorted({r["train_poses"] for r in mine})
        e = [np.array([r["heldout_mean_mm"] for r in mine if r["train_poses"] == k]) for k in ks]
        mean = np.array([v.mean() for v in e])
        sd = np.array([v.std(ddof=1) if len(v) > 1 else 0.0 for v in e])
        ax.errorbar(ks, mean, yerr=sd, fmt="o-", capsize=3, ms=4,
                    lw=2.2 if m == selected else 1.0, label=m + ("  (selected)" if m == selected else ""))
    ax.set_xlabel("training poses (random subsets; error bar: +- 1 sd over the subsets)")
    ax.set_yscale("log")   # the calibrated models' curves are not flattened onto zero
    ax.set_ylabel(f"{label} mean error [mm] (log)")
    ax.legend(fontsize=7)
    save_png(fig, out / "learning_curve.png", bbox_inches="tight")


def write_plots(out: Path, report, diag, cal, robot, poses, data, train, test, seed, say) -> list[str]:
    """Error histogram, residual against each joint, error against training size (log axes), and an
    evidence plot per physical finding (:mod:`manipcal.evidence`).

    The evidence plots are linked under their findings, not listed in the returned names: each
    physical finding of ``report["findings"]`` (copied, so ``diag.findings`` stays as it was)
    gets ``evidence_plot``, ``evidence_csv``, ``evidence_driver``, ``evidence_quantity`` and
    ``evidence_correlation``.

    Returns
    -------
    list of str
        File names written in ``out`` (the evidence plots left out).
    """
    from .evidence import write_evidence_plots, write_geometry_evidence
    from .viz import _import_pyplot

    plt = _import_pyplot()

    idx = test if len(test) else train
    label = "held-out" if len(test) else "training"
    nominal, sel = diag.steps[0], diag.selected
    sub = poses.subset(idx)
    p_nom, _ = nominal.model.evaluate(nominal.x, sub, jacobian=False)
    p_sel, _ = sel.model.evaluate(sel.x, sub, jacobian=False)
    e_nom = np.linalg.norm(p_nom - data.p[idx], axis=1) * 1e3
    e_sel = np.linalg.norm(p_sel - data.p[idx], axis=1) * 1e3
    names = []

    fig, ax = plt.subplots(figsize=(6, 4))
    # log-spaced bins on a log axis: a calibrated model 50x better than the nominal one is a
    # distribution too, not a single bar at zero
    both = np.concatenate([e_nom, e_sel])
    lo = max(float(both[both > 0].min()) if np.any(both > 0) else 1e-6, 1e-6)
    bins = np.geomspace(lo * 0.95, max(float(both.max()), lo) * 1.05, 50)
    ax.hist(np.maximum(e_nom, lo), bins=bins, alpha=0.6, label=f"nominal (mean {e_nom.mean():.3f} mm)")
    ax.hist(np.maximum(e_sel, lo), bins=bins, alpha=0.6, label=f"{sel.name} (mean {e_sel.mean():.3f} mm)")
    ax.set_xscale("log")
    ax.set_xlabel(f"{label} distance error [mm] (log scale)")
    ax.set_ylabel("poses")
    ax.legend(fontsize=8)
    save_png(fig, out / "error_histogram.png", bbox_inches="tight")
    names.append("error_histogram.png")

    n = robot.n_joints
    types = robot.joint_types()
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n, 2.6), sharey=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        prismatic = types[j] == "prismatic"  # a length: in mm
        qj = sub.q[:, j] * 1e3 if prismatic else np.degrees(sub.q[:, j])
        ax.plot(qj, e_nom, ".", ms=3, alpha=0.5, label="nominal")
        ax.plot(qj, e_sel, ".", ms=3, alpha=0.7, label="calibrated")
        ax.set_xlabel(f"q{j + 1} [{'mm' if prismatic else 'deg'}]")
    np.atleast_1d(axes)[0].set_yscale("log")   # shared: the calibrated errors are not squashed onto zero
    np.atleast_1d(axes)[0].set_ylabel(f"{label} error [mm] (log)")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    save_png(fig, out / "residual_vs_joint.png", bbox_inches="tight")
    names.append("residual_vs_joint.png")

    if len(test) and len(train) >= 40:
        say("learning curve: refitting every model of the ladder on random shares of the training poses")
        lc = learning_curve_data(diag, poses, data.p, train, test, seed)
        if lc:
            write_learning_curve(out, plt, lc, sel.name, label)
            names.append("learning_curve.png")
            report["learning_curve_csv"] = "learning_curve.csv"

    report["findings"] = [dict(f) for f in report["findings"]]
    physical = [f for f in report["findings"] if f["effect"] not in ("geometry", "joint_offset")]
    outlier_rows = [o["row"] for o in report.get("outliers") or []]
    write_evidence_plots(out, physical, sel.model, sel.x, getattr(cal, "std", None), robot, poses, data.p, test,
                         outlier_rows, data.rows, say)
    if any(f["effect"] in ("geometry", "joint_offset") for f in report["findings"]):
        report["geometry_evidence"] = write_geometry_evidence(out, sel.model, sel.x, poses, data.p, test,
                                                              outlier_rows, data.rows)
    return names
