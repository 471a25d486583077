"""Every OptiOdom method on real sessions, number by number: a library's base figures, to show
that a change of the code left them as they were (issue 27: "behaviour unchanged").

``python -m benchmarks.base_methods --tree DIR --json OUT.json`` runs ``python -m manipcal base
SESSION --method M --json J --validate OTHER`` with the library of source tree ``DIR`` (default:
this checkout; another commit unpacked with ``git archive C | tar -x -C DIR``) on the first two
sessions of each OptiOdom folder (differential square and circular: trace, umbmark on squares,
straight; omni3 square and circular: trace, omni), each validated on the folder's third session,
and writes every run's JSON into one file. ``--compare A.json B.json`` prints how many numbers the
two hold and the worst relative difference (timings and paths aside). Needs ``../shared/data``
(the OptiOdom sessions); exits 2 without it.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "optiodom"
#: Keys not compared: they depend on the machine, the clock or the folder.
SKIP = ("time", "wall", "_s", "load", "date", "commit", "git", "rss", "cpu", "elapsed", "seconds", "command",
        "machine", "path")
METHODS = (("diff", ("trace", "umbmark", "straight")), ("omni3", ("trace", "omni")))


def cases(data: Path = DATA) -> list[tuple[Path, str, Path | None]]:
    """(session, method, validation session) of every run."""
    out = []
    for kind, methods in METHODS:
        for shape in ("square", "circular"):
            sessions = sorted((data / kind / shape).iterdir())
            for s in sessions[:2]:
                out += [(s, m, sessions[2] if len(sessions) > 2 else None) for m in methods
                        if not (m == "umbmark" and shape != "square")]
    return out


def run(tree: Path, out: Path) -> dict:
    """Every case with the library of ``tree``; the runs' JSON by ``kind/shape/session/method``."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    res = {}
    for s, m, v in cases():
        with tempfile.TemporaryDirectory() as t:
            j = Path(t) / "o.json"
            cmd = [sys.executable, "-m", "manipcal", "base", str(s), "--method", m, "--json", str(j)]
            cmd += ["--validate", str(v)] if v is not None else []
            p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
            key = f"{s.parent.parent.name}/{s.parent.name}/{s.name}/{m}"
            res[key] = json.loads(j.read_text()) if j.exists() else {"rc": p.returncode, "err": p.stderr[-500:]}
            print(key, p.returncode, flush=True)
    out.write_text(json.dumps(res, indent=1, default=str))
    return res


def _leaves(a, path=""):
    if isinstance(a, dict):
        for k, v in a.items():
            yield from _leaves(v, f"{path}/{k}")
    elif isinstance(a, list):
        for i, v in enumerate(a):
            yield from _leaves(v, f"{path}/{i}")
    else:
        yield path, a


def compare(a: dict, b: dict) -> tuple[int, float, list]:
    """(numbers compared, worst relative difference, the differing or non-numeric leaves)."""
    A, B = dict(_leaves(a)), dict(_leaves(b))
    worst, diffs, n = 0.0, [], 0
    for k in sorted(set(A) | set(B)):
        if any(s in k.lower() for s in SKIP):
            continue
        x, y = A.get(k, "<missing>"), B.get(k, "<missing>")
        if isinstance(x, bool) or isinstance(y, bool) or not all(isinstance(v, (int, float)) for v in (x, y)):
            if x != y:
                diffs.append((k, x, y))
            continue
        n += 1
        if x == y or (math.isnan(x) and math.isnan(y)):
            continue
        r = abs(x - y) / max(abs(x), abs(y), 1e-300)
        worst = max(worst, r)
        diffs.append((k, x, y, r))
    return n, worst, diffs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", type=Path, default=REPO, help="source tree whose library runs (default: this one)")
    ap.add_argument("--json", type=Path, help="where the runs' figures go")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"), help="compare two such files")
    args = ap.parse_args(argv)
    if args.compare:
        n, worst, diffs = compare(*(json.loads(p.read_text()) for p in args.compare))
        print(f"{n} numbers, worst relative difference {worst:.3g}; {len(diffs)} leaves differ")
        for d in diffs[:40]:
            print("  ", d)
        return 0
    if not DATA.is_dir():
        print(f"no OptiOdom sessions at {DATA}", file=sys.stderr)
        return 2
    if args.json is None:
        ap.error("--json is required to run")
    run(args.tree.resolve(), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
