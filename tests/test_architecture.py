"""docs/architecture.md matches the code: every package it names exists, and it names every
package and module of manipcal/."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "architecture.md"


def _package_rows() -> dict[str, set[str]]:
    """Package -> the module names its table row lists in ``(`name`)`` form."""
    rows = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\| `(manipcal(?:\.\w+)+)` \| (.*) \|$", line)
        if m:
            # the modules are the backticked names inside parentheses: "(`params`)", "(`a`, `b`)"
            mods = set()
            for group in re.findall(r"\(([^()]*)\)", m.group(2)):
                mods |= set(re.findall(r"`(\w+)`", group))
            rows[m.group(1)] = mods
    return rows


def _code_packages() -> dict[str, set[str]]:
    """Package -> its modules (no ``__init__``), for every package of manipcal/ (data aside)."""
    out = {}
    for init in (REPO / "manipcal").rglob("__init__.py"):
        pkg_dir = init.parent
        rel = pkg_dir.relative_to(REPO)
        if "data" in rel.parts or "__pycache__" in rel.parts:
            continue
        name = ".".join(rel.parts)
        if name == "manipcal":
            continue  # the top level: __init__, __main__, errors (described in the text)
        out[name] = {p.stem for p in pkg_dir.glob("*.py") if p.stem != "__init__"}
    return out


def test_every_package_the_doc_names_exists_with_its_modules():
    rows, code = _package_rows(), _code_packages()
    assert rows, "the package table of docs/architecture.md was not found"
    for pkg, mods in rows.items():
        assert pkg in code, f"docs/architecture.md names {pkg}, which manipcal/ does not have"
        missing = mods - code[pkg]
        assert not missing, f"docs/architecture.md lists {sorted(missing)} in {pkg}, which has no such module"


def test_the_doc_names_every_package_and_module():
    rows, code = _package_rows(), _code_packages()
    for pkg, mods in code.items():
        assert pkg in rows, f"{pkg} is missing from docs/architecture.md's package table"
        unlisted = mods - rows[pkg]
        assert not unlisted, f"docs/architecture.md's row of {pkg} does not list {sorted(unlisted)}"


@pytest.mark.parametrize("path", sorted(p for p in (REPO / "manipcal").rglob("*.py") if "__pycache__" not in p.parts))
def test_the_code_cites_no_document_outside_the_repository(path):
    # DESIGN.md lives outside the repository (the project's shared notes): code cites
    # docs/architecture.md, which ships with it
    text = path.read_text(encoding="utf-8")
    assert "DESIGN.md" not in text, f"{path.relative_to(REPO)} cites DESIGN.md; cite docs/architecture.md"
