"""The documentation site and the short README (issue 29, point 2).

The README is the door: at most 80 lines, its two set-up commands first and unchanged, the test
command the one .ci/run runs. The site (mkdocs.yml, docs/) builds with ``mkdocs build --strict``;
its command-line reference is generated from the argument parser by the mkdocs hook
(docs/hooks/generate.py), so it must name every subcommand and every option.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from manipcal.__main__ import build_parser

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
#: The two commands of the README, as they have always been (the issue: "its two commands are
#: unchanged").
SETUP = "pip install -e '.[test]' && python scripts/calibrate_iiwa.py examples/iiwa7_tracker.csv --out out"
TEST_COMMAND = "python -m pytest -q"


def _hook():
    """docs/hooks/generate.py, loaded from its file as mkdocs loads a hook."""
    spec = importlib.util.spec_from_file_location("manipcal_docs_hook", REPO / "docs" / "hooks" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _nav_pages(nav) -> list[str]:
    pages = []
    for item in nav:
        value = next(iter(item.values())) if isinstance(item, dict) else item
        pages += _nav_pages(value) if isinstance(value, list) else [value]
    return pages


# --- the README -----------------------------------------------------------------------------------

def test_readme_is_short():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 80, f"README.md has {len(lines)} lines; the issue allows 80"


def test_readme_starts_with_the_two_commands_unchanged():
    lines = README.read_text(encoding="utf-8").splitlines()
    first = [ln for ln in lines if ln.strip()][:5]
    assert first == ["# manipcal", "```bash", SETUP, TEST_COMMAND, "```"], first


def test_ci_runs_the_readme_test_command():
    run = (REPO / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert TEST_COMMAND in [ln.strip() for ln in run]


def test_ci_builds_the_site_strictly():
    run = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(r"^[^#\n]*mkdocs build --strict", run, re.M), "no `mkdocs build --strict` in .ci/run"
    assert "'.[docs]'" in run


def test_readme_links_exist():
    text = README.read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)[^)]*\)", text)
    assert targets, "the README links into the site"
    missing = [t for t in targets if not (REPO / t).exists()]
    assert not missing, missing


# --- the site -------------------------------------------------------------------------------------

def _config() -> dict:
    return yaml.safe_load((REPO / "mkdocs.yml").read_text(encoding="utf-8"))


def test_every_nav_page_exists():
    config = _config()
    docs = REPO / config.get("docs_dir", "docs")
    generated = set(_hook().GENERATED)
    pages = _nav_pages(config["nav"])
    assert len(pages) >= 20, pages
    missing = [p for p in pages if not (docs / p).is_file() and p not in generated]
    assert not missing, missing


def test_the_issue_pages_are_in_the_nav():
    pages = set(_nav_pages(_config()["nav"]))
    for page in ("index.md", "tutorials/arm.md", "tutorials/measurements.md", "tutorials/planning.md",
                 "tutorials/compensation.md", "tutorials/bases.md", "mobile_manipulator.md", "fleet.md",
                 "reference/tracker-csv.md", "reference/measurement-csv.md", "reference/optiodom.md",
                 "reference/calibration-json.md", "reference/report-json.md", "reference/base-spec.md",
                 "reference/cli.md", "reference/api.md", "diagnosis.md", "benchmarks.md"):
        assert page in pages, page


def test_mkdocstrings_references_are_on_the_api_page_only():
    """The modules move into packages (issue 27): one page to update, not every page."""
    docs = REPO / "docs"
    holders = sorted(str(p.relative_to(docs)) for p in docs.rglob("*.md")
                     if re.search(r"^:::\s", p.read_text(encoding="utf-8"), re.M))
    assert holders == ["reference/api.md"], holders


#: The hand-written pages (the studies under docs/ are older write-ups of their own scripts).
WRITTEN = ["index.md", "diagnosis.md", "benchmarks.md", "tools.md", "papers.md", "tutorials", "reference"]
#: Paths the pages name that are not in the checkout: the package data folder exists in the wheel
#: (pyproject.toml maps urdf/ and mobile/robots/ there).
NOT_IN_CHECKOUT = {"manipcal/data/"}


def _written_pages():
    docs = REPO / "docs"
    for name in WRITTEN:
        path = docs / name
        yield from ([path] if path.is_file() else sorted(path.rglob("*.md")))


def test_the_code_the_pages_name_exists():
    """A file or module the pages name (`manipcal/diagnosis/search.py`, `manipcal.measurements.diagnosis`) is there:
    when modules move (issue 27), the pages that name them fail here rather than mislead."""
    missing = []
    for page in _written_pages():
        text = page.read_text(encoding="utf-8")
        for path in re.findall(r"`((?:manipcal|scripts|benchmarks|mobile|examples|urdf)/[^`*<>\s]*)`", text):
            if path not in NOT_IN_CHECKOUT and not (REPO / path).exists():
                missing.append(f"{page.name}: {path}")
        for dotted in re.findall(r"`(manipcal(?:\.[A-Za-z_]+)+)`", text):
            parts = dotted.split(".")
            for k in range(len(parts), 0, -1):   # the longest module prefix, then attributes
                module = ".".join(parts[:k])
                try:
                    found = importlib.util.find_spec(module) is not None
                except ModuleNotFoundError:   # a name below a module that is no package
                    found = False
                if found:
                    obj = importlib.import_module(module)
                    try:
                        for attr in parts[k:]:
                            obj = getattr(obj, attr)
                    except AttributeError:
                        missing.append(f"{page.name}: {dotted}")
                    break
            else:
                missing.append(f"{page.name}: {dotted}")
    assert not missing, missing


def _options(parser: argparse.ArgumentParser) -> list[str]:
    names = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        names += action.option_strings or [action.metavar or action.dest]
    return names


def test_cli_reference_covers_every_subcommand_and_option():
    parser = build_parser()
    page = _hook().render_cli_reference(parser)
    sections = re.split(r"^## manipcal ", page, flags=re.M)
    by_name = {s.split("\n", 1)[0].strip(): s for s in sections[1:]}
    (subs,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(by_name) == set(subs.choices), (sorted(by_name), sorted(subs.choices))
    for name, sub in subs.choices.items():
        for option in _options(sub):
            assert f"<code>{option}" in by_name[name] or f", {option}" in by_name[name], (name, option)
        for action in sub._actions:   # every help text, as --help prints it
            if action.help and not isinstance(action, argparse._HelpAction):
                first = sub._get_formatter()._expand_help(action)[:40]
                assert first.replace("'", "&#x27;") in by_name[name], (name, action.dest)
    for option in _options(parser):   # manipcal's own (--version, -q / --quiet, -v / --verbose)
        assert f"<code>{option}" in sections[0] or f", {option}" in sections[0], option


def test_cli_reference_follows_the_parser():
    """Generated, not copied: an option added to the parser appears on the page."""
    parser = build_parser()
    (subs,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    subs.choices["predict"].add_argument("--made-up-option", help="only in this test")
    page = _hook().render_cli_reference(parser)
    predict = page.split("## manipcal predict", 1)[1].split("\n## ", 1)[0]
    assert "--made-up-option" in predict and "only in this test" in predict


def test_unknown_markers_stop_the_build():
    hook = _hook()
    for bad in ("{{ value NO_SUCH_CONSTANT }}", "{{ include no/such/file.md }}", "{{ benchmark nothing }}",
                "{{ nonsense }}"):
        with pytest.raises(ValueError, match="page.md"):
            hook.expand(bad, "page.md")
    assert hook.expand("ties: {{ value TIE_RULE }}", "page.md").startswith("ties: A difference between")


def test_benchmark_targets_are_the_results_files():
    """Every target of every results file is on the benchmarks page, with the file's figure."""
    hook = _hook()
    table = hook.render_benchmark_targets()
    for path in sorted((REPO / "benchmarks" / "results").glob("*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not data.get("targets"):
            continue
        assert f"results/{path.name}" in table
        for t in data["targets"]:
            figure = t.get("value", t.get("worst", t.get("measured")))
            assert hook._cell(figure) in table, (path.name, t["target"])


def test_report_schema_is_a_valid_schema():
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((REPO / "docs" / "reference" / "report.schema.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)


@pytest.mark.slow
def test_the_example_report_follows_its_schema(tmp_path):
    """The schema the site documents is the one calibrate writes (the bundled example, ~6 s)."""
    jsonschema = pytest.importorskip("jsonschema")
    from manipcal.__main__ import main

    out = tmp_path / "out"
    assert main(["calibrate", str(REPO / "examples" / "iiwa7_tracker.csv"), "--urdf", "iiwa7", "--tip", "flange",
                 "--no-plots", "--out", str(out)]) == 0
    schema = json.loads((REPO / "docs" / "reference" / "report.schema.json").read_text(encoding="utf-8"))
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    jsonschema.validate(report, schema, cls=jsonschema.Draft202012Validator)
    documented = set(schema["properties"])
    assert set(report) <= documented, f"report.json keys missing from the schema: {sorted(set(report) - documented)}"


@pytest.mark.slow
def test_mkdocs_build_strict(tmp_path):
    """``mkdocs build --strict`` (a broken link or anchor, a missing page, an API name that moved);
    skips where the docs extra is not installed (.ci/run installs it and builds the site anyway)."""
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        if importlib.util.find_spec(module.split(".")[0]) is None or importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed (pip install -e '.[docs]')")
    site = tmp_path / "site"   # not the checkout's site/
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(site)],
                       cwd=REPO, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert (site / "reference" / "cli" / "index.html").is_file()
    leftover = [str(p.relative_to(site)) for p in site.rglob("*.html") if "{{ " in p.read_text(encoding="utf-8")]
    assert not leftover, f"unexpanded markers in {leftover}"

