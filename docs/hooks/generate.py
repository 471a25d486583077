"""mkdocs hook: the pages and figures of the site that are generated, never copied by hand.

* ``reference/cli.md``, the command-line reference, rendered from manipcal's argument parser
  (:func:`render_cli_reference`): every subcommand, every option, its default and its help.
* Markers in the hand-written pages, replaced at build time (:func:`on_page_markdown`):

  ``{{ value NAME }}``
      a constant of the library (:func:`values`: the diagnosis's rule, priors, CV, ties...);
  ``{{ include PATH }}``
      the text of a file of the repository (``benchmarks/README.md``, ``mobile/robots/README.md``);
  ``{{ schema PATH }}``
      a table of the keys of a JSON schema of the repository (:func:`render_schema`);
  ``{{ benchmark NAME }}``
      a table or a sentence of figures read from ``benchmarks/results/*.json``
      (:data:`BENCHMARK_TEXTS`), so the site shows the figures the benchmarks wrote, never copies.

An unknown marker, a missing file or a missing constant stops the build (a page would otherwise
show a marker, or a stale figure).
"""
from __future__ import annotations

import argparse
import html
import json
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results"
#: The generated pages: site path -> renderer.
GENERATED = {"reference/cli.md": lambda: render_cli_reference()}
_MARKER = re.compile(r"\{\{\s*([a-z_]+)(?:\s+([^}\s]+))?\s*\}\}")


# --- the command-line reference -----------------------------------------------------------------

def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommands of ``parser``, name -> parser, in the order they were added."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _subcommand_help(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def _help_text(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The help as ``--help`` prints it (``%(default)s`` expanded, ``%%`` -> ``%``)."""
    if not action.help:
        return ""
    return parser._get_formatter()._expand_help(action)


def _default_text(action: argparse.Action) -> str:
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._HelpAction,
                           argparse._VersionAction)):
        return ""
    if action.required or action.default in (None, argparse.SUPPRESS) or action.default == []:
        return "required" if action.required else ""
    d = action.default
    return ",".join(map(str, d)) if isinstance(d, (tuple, list)) else str(d)


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return action.metavar or action.dest
    takes_value = action.nargs != 0
    metavar = ""
    if takes_value:
        if action.metavar is not None:
            metavar = action.metavar if isinstance(action.metavar, str) else " ".join(action.metavar)
        elif action.choices is not None:
            metavar = "{" + ",".join(map(str, action.choices)) + "}"
        else:
            metavar = action.dest.upper()
        if action.nargs in ("+", "*"):
            metavar = f"{metavar} [{metavar} ...]" if action.nargs == "+" else f"[{metavar} ...]"
        elif action.nargs == "?":
            metavar = f"[{metavar}]"
    return ", ".join(f"{o} {metavar}".strip() for o in action.option_strings)


def _usage(parser: argparse.ArgumentParser) -> str:
    """The usage line, wrapped at 100 columns whatever the terminal (the page is the same on every build)."""
    fmt = parser.formatter_class(prog=parser.prog, width=100)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return fmt.format_help().strip()


def _options_table(parser: argparse.ArgumentParser) -> list[str]:
    """An HTML table (no markdown is read inside it: help texts keep their brackets and bars)."""
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        cells = [f"<code>{html.escape(_flags(action))}</code>", html.escape(_default_text(action)),
                 html.escape(_help_text(parser, action))]
        if action.choices is not None and action.option_strings:
            cells[2] += f" <em>(one of: {html.escape(', '.join(map(str, action.choices)))})</em>"
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    if not rows:
        return []
    return ["<table>", "<thead><tr><th>argument</th><th>default</th><th>meaning</th></tr></thead>",
            "<tbody>", *rows, "</tbody>", "</table>", ""]


def render_cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The markdown page of every subcommand's usage, description and options.

    Parameters
    ----------
    parser : argparse.ArgumentParser, optional
        Default: :func:`manipcal.__main__.build_parser`, the parser of ``manipcal``.

    Returns
    -------
    str
        Markdown: one section per subcommand (``## manipcal NAME``), each with its usage line,
        description and a table of every argument (flags, default, help).
    """
    if parser is None:
        from manipcal.__main__ import build_parser

        parser = build_parser()
    lines = ["# Command-line reference", "",
             "Generated from manipcal's argument parser when the site is built, so it is what "
             "`manipcal COMMAND --help` prints. `manipcal` (installed) and `python -m manipcal` are the "
             "same program. A bad argument or input prints one line naming the argument or file and what "
             "was expected, and exits 2; a report that would contradict itself is a bug in manipcal "
             "(exit 3, nothing written).", "",
             f"```text\n{_usage(parser)}\n```", "", *_options_table(parser)]
    helps = _subcommand_help(parser)
    for name, sub in _subparsers(parser).items():
        lines += [f"## manipcal {name}", ""]
        if helps.get(name):
            lines += [helps[name][0].upper() + helps[name][1:] + ".", ""]
        lines += [f"```text\n{_usage(sub)}\n```", ""]
        if sub.description:
            lines += [f"```text\n{sub.description.strip()}\n```", ""]
        lines += _options_table(sub)
    return "\n".join(lines) + "\n"


# --- constants of the library -------------------------------------------------------------------

def values() -> dict[str, str]:
    """The library's constants the pages quote, by marker name, as text."""
    from manipcal.arm.calibration import FORMAT_VERSION, READABLE_VERSIONS
    from manipcal.diagnosis.search import (ALPHA, CV_BLOCK, HARM_SE, HUBER_K, LOO_BELOW, MIN_REL_GAIN, N_REGIONS,
                                   MIN_SAG_RAD, OUTLIER_K, PLAUSIBLE_SIGMAS, PRIOR_GRID, TIE_RULE)
    from manipcal.diagnosis.plausibility import NOMINAL_MAX_MM, PRIOR_MAX_SIGMAS
    from manipcal.core.selection import BASE_RULE
    from manipcal.diagnosis.selfcheck import RTOL

    return {
        "TIE_RULE": TIE_RULE, "MIN_REL_GAIN_PERCENT": f"{100 * MIN_REL_GAIN:g} %", "ALPHA": f"{ALPHA:g}",
        "CV_BLOCK": str(CV_BLOCK), "LOO_BELOW": str(LOO_BELOW), "N_REGIONS": str(N_REGIONS),
        "PRIOR_GRID": ", ".join(f"{v:g}" for v in PRIOR_GRID), "HUBER_K": f"{HUBER_K:g}",
        "OUTLIER_K": f"{OUTLIER_K:g}", "HARM_SE": f"{HARM_SE:g}", "PLAUSIBLE_SIGMAS": f"{PLAUSIBLE_SIGMAS:g}",
        "MIN_SAG_MRAD": f"{MIN_SAG_RAD * 1e3:g}",
        "NOMINAL_MAX_MM": f"{NOMINAL_MAX_MM:g}", "PRIOR_MAX_SIGMAS": f"{PRIOR_MAX_SIGMAS:g}",
        "SELFCHECK_PERCENT": f"{100 * RTOL:g} %",
        "BASE_RULE": (f"a CV gain of at least {100 * BASE_RULE.min_rel_gain:g} % and {1e3 * BASE_RULE.min_gain:g} mm, "
                      f"the F-test at p < {BASE_RULE.alpha:g} and {BASE_RULE.min_z:g} jackknife standard deviations "
                      f"from zero ({BASE_RULE.why})"),
        "CALIBRATION_FORMAT": str(FORMAT_VERSION),
        "CALIBRATION_READABLE": ", ".join(map(str, READABLE_VERSIONS)),
    }


# --- the benchmarks' figures --------------------------------------------------------------------

def _commands(obj) -> list[str]:
    """Every ``command`` string in a results file, in order of first appearance."""
    found: list[str] = []

    def walk(o):
        if isinstance(o, dict):
            for k, v in o.items():
                if k == "command" and isinstance(v, str):
                    if v not in found:
                        found.append(v)
                else:
                    walk(v)
        elif isinstance(o, list):
            for v in o:
                walk(v)
    walk(obj)
    return found


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def render_benchmark_targets(results: Path = RESULTS) -> str:
    """An HTML table per results file that states targets: each target, met or not, the figure."""
    out = []
    for path in sorted(results.glob("*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not data.get("targets"):
            continue
        cmds = _commands(data)
        out.append(f"**`results/{path.name}`**" + (f" (written by `{cmds[0]}`"
                                                  + (f" and {len(cmds) - 1} more runs" if len(cmds) > 1 else "")
                                                  + ")" if cmds else ""))
        out += ["", "<table>", "<thead><tr><th>target</th><th>met</th><th>figure</th></tr></thead>", "<tbody>"]
        for t in data["targets"]:
            figure = t.get("value", t.get("worst", t.get("measured", "")))
            extra = [f"{k} {t[k]}" for k in ("rows_met", "seeds") if k in t]
            where = f"{t['section']}: " if "section" in t else ""
            met = {True: "yes", False: "no", None: "not compared"}.get(t.get("met"), str(t.get("met")))
            out.append(f"<tr><td>{html.escape(where + t['target'])}</td><td>{met}</td>"
                       f"<td>{_cell(figure)}{(' (' + html.escape(', '.join(extra)) + ')') if extra else ''}</td></tr>")
        out += ["</tbody>", "</table>", ""]
    return "\n".join(out)


def render_benchmark_accuracy(results: Path = RESULTS) -> str:
    """The held-out accuracy rows of ``results/run.json`` (``python benchmarks/run.py``) [mm]."""
    data = json.loads((results / "run.json").read_text(encoding="utf-8"))
    rows = data["results"]["accuracy"]["rows"]
    head = ["data", "train / held out", "nominal mean", "geometry mean", "selected mean", "selected max",
            "noise floor", "selected model"]
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead>", "<tbody>"]
    for r in rows:
        floor = "-" if r.get("noise_floor_mm") is None else _cell(r["noise_floor_mm"])
        cells = [_cell(r["data"]), f"{r['n_train']} / {r['n_test']}", _cell(r["nominal_mean_mm"]),
                 _cell(r["geometry_mean_mm"]), _cell(r["selected_mean_mm"]), _cell(r["selected_max_mm"]), floor,
                 _cell(r["selected"])]
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    machine = data.get("machine", {})
    out += ["</tbody>", "</table>", "",
            f"(`{machine.get('command', 'python benchmarks/run.py')}`, {machine.get('date', 'date not recorded')}, "
            f"commit {str(machine.get('git', {}).get('commit', '?'))[:7]}, Python {machine.get('python', '?')}, "
            f"{machine.get('nproc', '?')} cores.)", ""]
    return "\n".join(out)


def _load(name: str, results: Path = RESULTS):
    return json.loads((results / name).read_text(encoding="utf-8"))


def _span(values, fmt: str = ".2f", unit: str = "") -> str:
    """``lo-hi`` of ``values`` (one value when they are equal at that precision)."""
    lo, hi = format(min(values), fmt), format(max(values), fmt)
    return (lo if lo == hi else f"{lo}-{hi}") + unit


def _run_of(section: dict) -> str:
    m = section.get("machine", section)
    return f"`{m.get('command', '?')}`, {m.get('date', 'date not recorded')}"


def _ranges(values: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    out, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            out.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ", ".join(out)


def render_planning(results: Path = RESULTS) -> str:
    """The planned-poses figures of ``results/plan_u95.json`` (iiwa, 20 poses; plan timing)."""
    d = _load("plan_u95.json", results)
    rows = [r for r in d["iiwa"]["rows"] if r.get("n_plan") == 20 and "planned" in r and "random" in r]
    planned = [r["planned"]["ratio"] for r in rows]
    random_ = [r["random"]["ratio"] for r in rows]
    within = sum(v <= 1.3 for v in planned)
    hidden = sorted({int(j) for r in rows for j in r.get("hidden", {})})
    seeds = _ranges(sorted(r["seed"] for r in rows))
    timing = ", ".join(f"{t['best_s']:.1f} s for {t['n']} poses" for t in d["timing"]["rows"])
    return (f"On a simulated iiwa with hidden compliance on joints {' and '.join(map(str, hidden))} (q3 held), 20 "
            f"planned poses calibrated by the default `calibrate` reach {_span(planned)}x the noise floor on random "
            f"held-out poses ({within} of {len(rows)} seeds at or below 1.3x; seeds {seeds}) against {_span(random_)}x for 20 random ones; `plan` takes "
            f"{timing} ({d['timing'].get('note', 'best of 3')}). Read from `benchmarks/results/plan_u95.json` "
            f"({_run_of(d['iiwa'])}; timing: {_run_of(d['timing'])}).")


def render_compensation(results: Path = RESULTS) -> str:
    """The compensation figures of ``results/compensation.json``."""
    d = _load("compensation.json", results)
    rows = d["sections"]["iiwa"]["rows"]
    sp = d["sections"]["speed"]
    best = min(sp["rows"], key=lambda r: r["manipcal_s"])
    # the protocol (100 simulated poses, joint 3 held at 0, compliance@2 hidden) is the script's,
    # not a figure of the file
    return (f"A simulated iiwa calibrated by default on 100 poses (joint 3 held at 0, hidden compliance; the "
            f"protocol of `benchmarks/compensation.py`) reaches {rows[0]['n_targets']} compensated targets at "
            f"{_span([r['compensated']['mean_mm'] for r in rows], '.3f')} mm mean, "
            f"{_span([r['compensated']['max_mm'] for r in rows], '.3f')} mm max (the true robot, {len(rows)} "
            f"seeds), where the nominal program misses by {_span([r['nominal']['mean_mm'] for r in rows])} mm "
            f"mean; {sp['n_targets']:,} position targets take {best['manipcal_s']:.1f} s batched "
            f"(~{best['manipcal_targets_per_s']:.0f} targets/s; plain Pinocchio IK of the nominal model: "
            f"~{best['pinocchio_targets_per_s']:.0f} targets/s) on a shared 2-core machine. Read from "
            f"`benchmarks/results/compensation.json` (`python benchmarks/compensation.py`, "
            f"{d['sections']['iiwa'].get('date', 'date not recorded')}).")


def render_u95(results: Path = RESULTS) -> str:
    """The u95 coverage figures of ``results/plan_u95.json`` (simulated iiwas, the IPA UR10)."""
    d = _load("plan_u95.json", results)
    sim = d["u95sim"]["rows"]
    kinds = list(dict.fromkeys(r["kind"] for r in sim))
    parts = []
    for k in kinds:
        rk = [r for r in sim if r["kind"] == k]
        parts.append(f"{_span([100 * r['covered'] for r in rk], '.1f', ' %')} ({k}, {len(rk)} seeds)")
    ur = d["ur10"]["rows"]
    return (f"Measured: {' and '.join(parts)} of held-out points within u95 on simulated iiwas "
            f"({sim[0]['n_train']} training poses, {sim[0]['n']} held out); on the IPA UR10 calibrated on 300 "
            f"poses of series C, {_span([100 * r['rest_C']['covered'] for r in ur], '.1f', ' %')} on the rest of "
            f"series C and {_span([100 * r['B']['covered'] for r in ur], '.1f', ' %')} on series B "
            f"({len(ur)} draws). Read from `benchmarks/results/plan_u95.json` ({_run_of(d['u95sim'])}).")


def render_prediction(results: Path = RESULTS) -> str:
    """The one-pose predictor's speed of ``results/prediction.json`` against plain forward kinematics."""
    d = _load("prediction.json", results)
    rows = d["results"]["prediction"]["rows"]
    pp = [r["ratio"] for r in rows if r["case"].startswith("point_predictor")]
    batched = [r["ratio"] for r in rows if r["case"].startswith("batched")]
    return (f"`cal.point_predictor(station)(q)` runs at {_span(pp)}x the speed of plain Pinocchio forward "
            f"kinematics one pose per call, batched `cal.predict` at {_span(batched)}x (read from "
            f"`benchmarks/results/prediction.json`, {_run_of(d)}).")


#: The texts of ``{{ benchmark NAME }}`` markers.
BENCHMARK_TEXTS = {"targets": lambda: render_benchmark_targets(), "accuracy": lambda: render_benchmark_accuracy(),
                   "planning": lambda: render_planning(), "compensation": lambda: render_compensation(),
                   "u95": lambda: render_u95(), "prediction": lambda: render_prediction()}


# --- a JSON schema as a table ---------------------------------------------------------------------

def _type_text(spec: dict) -> str:
    if "enum" in spec:
        return "one of " + ", ".join(json.dumps(v) for v in spec["enum"])
    t = spec.get("type", "any")
    t = " or ".join(t) if isinstance(t, list) else t
    if t == "array" and isinstance(spec.get("items"), dict) and spec["items"].get("type") not in (None, "object"):
        t += f" of {spec['items']['type']}"
    return t


def render_schema(path: Path) -> str:
    """An HTML table of a JSON schema's properties (and of the properties of its arrays' rows and
    nested objects, indented), with each one's type, whether it is required and its description."""
    schema = json.loads(path.read_text(encoding="utf-8"))
    rows: list[str] = []

    def walk(spec: dict, prefix: str) -> None:
        required = set(spec.get("required", ()))
        for name, sub in spec.get("properties", {}).items():
            key = f"{prefix}{name}"
            rows.append(f"<tr><td><code>{html.escape(key)}</code></td><td>{html.escape(_type_text(sub))}</td>"
                        f"<td>{'yes' if name in required else ''}</td>"
                        f"<td>{html.escape(sub.get('description', ''))}</td></tr>")
            if sub.get("type") == "object" or "properties" in sub:
                walk(sub, key + ".")
            items = sub.get("items")
            if isinstance(items, dict) and "properties" in items:
                walk(items, key + "[].")
    walk(schema, "")
    return "\n".join(["<table>", "<thead><tr><th>key</th><th>type</th><th>required</th><th>meaning</th></tr></thead>",
                      "<tbody>", *rows, "</tbody>", "</table>", ""])


# --- the markers --------------------------------------------------------------------------------

def expand(markdown: str, where: str) -> str:
    """``markdown`` with every marker replaced (module docstring).

    Raises
    ------
    ValueError
        An unknown marker or constant, or an included file that does not exist, naming ``where``.
    """
    consts: dict[str, str] | None = None

    def one(m: re.Match) -> str:
        nonlocal consts
        kind, arg = m.group(1), m.group(2)
        if kind == "value":
            consts = values() if consts is None else consts
            if arg not in consts:
                raise ValueError(f"{where}: unknown value {arg!r}; known: {', '.join(sorted(consts))}")
            return consts[arg]
        if kind == "include":
            path = REPO / (arg or "")
            if not arg or not path.is_file():
                raise ValueError(f"{where}: include {arg!r}: no such file in the repository")
            return path.read_text(encoding="utf-8")
        if kind == "schema":
            path = REPO / (arg or "")
            if not arg or not path.is_file():
                raise ValueError(f"{where}: schema {arg!r}: no such file in the repository")
            return render_schema(path)
        if kind == "benchmark":
            if arg not in BENCHMARK_TEXTS:
                raise ValueError(f"{where}: unknown benchmark text {arg!r}; known: {', '.join(BENCHMARK_TEXTS)}")
            return BENCHMARK_TEXTS[arg]()
        raise ValueError(f"{where}: unknown marker {m.group(0)!r}")

    return _MARKER.sub(one, markdown)


# --- mkdocs events ------------------------------------------------------------------------------

def on_files(files, config):
    from mkdocs.structure.files import File

    for src_uri, render in GENERATED.items():
        files.append(File.generated(config, src_uri, content=render()))
    return files


def on_page_markdown(markdown, page, config, files):
    return expand(markdown, page.file.src_uri)
