"""Shared fixtures. Tests that read ../shared skip cleanly when it is absent."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def iiwa():
    from manipcal.robot import load_robot
    return load_robot("iiwa7")


@pytest.fixture(scope="session")
def shared_data():
    path = SHARED / "data"
    if not path.is_dir():
        pytest.skip(f"{path} is absent: real-data tests skipped")
    return path


#: Committed OptiOdom slices (tests/data/README.md, made by tests/data/make_optiodom_slices.py).
OPTIODOM_SLICES = REPO / "tests" / "data" / "optiodom"


def expand_optiodom_slices(dst: Path) -> Path:
    """Expand the committed slices (gzip run files) into ``dst`` in the OptiOdom layout.

    Returns ``dst``, which then holds ``diff/square/ID/ID_metadata.csv``, ``ID_run-NN.csv`` ...
    """
    import gzip
    import shutil

    for src in OPTIODOM_SLICES.rglob("*"):
        if src.is_dir():
            continue
        rel = src.relative_to(OPTIODOM_SLICES)
        out = dst / rel.parent
        out.mkdir(parents=True, exist_ok=True)
        if src.suffix == ".gz":
            (out / src.stem).write_bytes(gzip.decompress(src.read_bytes()))
        else:
            shutil.copyfile(src, out / src.name)
    return dst


@pytest.fixture(scope="session")
def optiodom_slices(tmp_path_factory):
    """Root of the OptiOdom slices, expanded (needs no /work/shared)."""
    return expand_optiodom_slices(tmp_path_factory.mktemp("optiodom"))
