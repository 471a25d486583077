"""The product cites papers by title, never by our internal file names (issue 17, point 4).

Users have the papers under their titles (README "Papers"); "seed 004", "seed002" or a file name
like ``004_<hash>.txt`` means nothing to them. The library, the scripts, the README, the docs and
the shipped robot specs and trial tables are searched; tests and benchmarks are not product.
"""
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Our names of the papers: "seed 004", "seed004", "Seed 002's", a seed file name, and the
#: bare "seed eq./Table/Fig./Sec." of a module about one paper.
INTERNAL = re.compile(r"(?i)(?<![a-z])seed ?0\d\d|\b00[0-4]_[0-9a-f]{16}\b|\bseed (eq\.|table|fig\.|sec\.)")
PRODUCT = ["manipcal", "scripts", "research", "docs", "mobile", "examples", "README.md"]
SUFFIXES = {".py", ".md", ".toml", ".csv", ".txt", ".json", ".html", ".urdf"}


def product_files():
    for name in PRODUCT:
        path = REPO / name
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.suffix in SUFFIXES)
        yield from (p for p in files if "__pycache__" not in p.parts)


def test_the_pattern_catches_what_it_should():
    for bad in ("seed 004 eq. 3", "Seed 002's", "normal_seed001", "004_5df69bb45abb0c38.txt", "seed eq. (9)"):
        assert INTERNAL.search(bad), bad
    for good in ("seed=21", "--seed 3", "the seed of the fold draw", "seed 1 of the simulation"):
        assert not INTERNAL.search(good), good


def test_no_file_is_named_after_our_paper_files():
    """The shipped specs are listed to users by file name (``--spec NAME``)."""
    named = [str(p.relative_to(REPO)) for p in product_files() if INTERNAL.search(p.name)]
    assert not named, named


@pytest.mark.parametrize("name", PRODUCT)
def test_no_internal_paper_names_in_the_product(name):
    hits = []
    for path in product_files():
        if not str(path.relative_to(REPO)).startswith(name):
            continue
        for k, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
            if INTERNAL.search(line):
                hits.append(f"{path.relative_to(REPO)}:{k}: {line.strip()[:100]}")
    assert not hits, "\n".join(hits[:30])
