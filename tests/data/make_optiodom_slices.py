"""Write the committed OptiOdom slices (tests/data/optiodom) from the full data set.

    python tests/data/make_optiodom_slices.py [SOURCE]     # default ../shared/data/optiodom

A slice keeps a few whole runs of a session (:data:`SLICES`: session -> source run numbers),
renumbered from 1 in that order, with the ground truth rounded to 1e-5 m / 1e-5 rad (the
motion capture scatters by ~5e-4 m and ~5e-4 rad, so the rounding adds ~3e-6 of noise), the
times to 1 ms (the cycles are 40 / 50 ms), the ticks as they are. The metadata file is the
source's with ``N`` and the per-run rows (``gt_ti`` ...) cut to the kept runs. Run files are
gzip-compressed (deterministic: no time stamp); ``tests/conftest.py`` (fixture
``optiodom_slices``) expands them into a temporary folder in the OptiOdom layout.
``tests/test_base_optiodom.py`` checks that a re-run reproduces the files byte for byte.
"""
from __future__ import annotations

import gzip
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "optiodom"

#: session path (under the OptiOdom root) -> source run numbers kept, in their new order.
SLICES = {
    "diff/square/230620202317": (1, 2, 6, 7),      # June calibration session: 2 CW, 2 CCW
    "diff/square/230620202042": (1, 4),            # June validation: 1 CW, 1 CCW
    "diff/square/231220200029": (1, 4),            # December calibration (1.7 m squares)
    "diff/square/231220200048": (1, 2),            # December validation (the whole session)
    "diff/circular/250620202251": (1, 6),          # June circles: one each way
    "omni3/square/221220201934": (1, 4, 7, 10),    # omni3: k12 CW, CCW; k123 CW, CCW
    "omni3/square/221220201953": (1, 10),          # CW k12 legs, CCW k123 legs
}

#: metadata rows with one value per run
PER_RUN = ("gt_ti", "gt_tf", "odo_ti", "odo_tf")


def _fmt_run(rows: np.ndarray) -> bytes:
    lines = []
    for r in rows:
        vals = [f"{r[0]:.3f}"] + [f"{v:.5f}" for v in r[1:4]] + [f"{int(round(v))}" for v in r[4:]]
        lines.append(",".join("0.00000" if v == "-0.00000" else v for v in vals))
    return ("\n".join(lines) + "\n").encode()


def slice_session(src_root: Path, rel: str, runs, out_root: Path) -> list[Path]:
    """Write one session's slice; returns the files written."""
    src = src_root / rel
    sid = src.name
    dst = out_root / rel
    dst.mkdir(parents=True, exist_ok=True)
    meta_out = []
    for line in (src / f"{sid}_metadata.csv").read_text().splitlines():
        cells = line.split(",")
        key = cells[0].strip()
        if key == "N":
            cells = [cells[0], str(len(runs))]
        elif key in PER_RUN:
            vals = [c for c in cells[1:] if c.strip()]
            cells = [cells[0]] + [vals[i - 1] for i in runs]
        else:
            cells = [c for c in cells if c.strip()] or cells[:1]
        meta_out.append(",".join(cells))
    written = [dst / f"{sid}_metadata.csv"]
    written[0].write_text("\n".join(meta_out) + "\n")
    for new, old in enumerate(runs, start=1):
        rows = np.loadtxt(src / f"{sid}_run-{old:02d}.csv", delimiter=",", ndmin=2)
        path = dst / f"{sid}_run-{new:02d}.csv.gz"
        path.write_bytes(gzip.compress(_fmt_run(rows), compresslevel=9, mtime=0))
        written.append(path)
    return written


def main(src_root: Path, out_root: Path = OUT) -> list[Path]:
    return [p for rel, runs in SLICES.items() for p in slice_session(src_root, rel, runs, out_root)]


if __name__ == "__main__":
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parents[2] / "shared" / "data" / "optiodom"
    files = main(root)
    print(f"{len(files)} files, {sum(f.stat().st_size for f in files) / 1024:.0f} KB under {OUT}")
