#!/usr/bin/env python3
"""Issue 26 "Scale": the default ``manipcal calibrate`` on up to 200,000 poses, and IPA series A.

    python -m benchmarks.scale [--only sim,series_a] [--sizes 20000 50000 100000 200000]
                               [--workdir DIR] [--json benchmarks/results/scale.json]

(``python benchmarks/scale.py ...`` works the same: every measured command runs in a child
process started in the checkout's root, ``python -m ...``, so it imports this checkout's
``manipcal`` whatever the current folder.)

Sections (merged into ``--json`` by name, each with its commit, date and load):

* ``sim``: for each N of ``--sizes``, ``manipcal simulate --poses N --effect compliance@2=2e-5
  --effect compliance@4=2e-5 --seed 0`` (an iiwa with two hidden compliances and orientations;
  not timed), then the default ``manipcal calibrate SIM.csv --urdf iiwa7 --out OUT`` (the
  diagnosis, the final fit, the learning curve, every plot, report.html) in a fresh process.
* ``series_a``: IPA series A (11,911 poses, the UR10 grid, converted by ``manipcal.io.ipa.import_ipa``
  into the work folder): ``calibrate A.csv --urdf ur10 --tip tool0 --no-plots`` (the figure of
  issues 13 and 25), the same with plots, then ``predict`` (with and without ``--uncertainty``)
  and ``compensate`` of the same file with the calibration written.

Each command runs as ``python -m benchmarks.scale --child RESULT -- ARGS...``: the child calls
``manipcal.__main__.main(ARGS)`` and writes its own figures: ``cpu_s`` (user + system time of
the child and of the plot workers it waited for, ``getrusage``), ``peak_rss_mb`` (its
``VmHWM``: ``ru_maxrss`` is not used for the process itself, it survives ``execve``),
``workers_peak_rss_mb`` (the largest worker's ``ru_maxrss``: forked, their pages are shared with
the parent) and the progress lines with their times. The parent adds ``wall_s`` (spawn to exit:
interpreter start-up and imports included, what a person waits for) and the load average
(1 / 5 / 15 min) before and after. The machine is shared with other jobs: CPU time is the
figure least sensitive to the load; the wall time is the target's.

Targets (issue 26, 2-core machine): 200,000 poses within 8 min (480 s) and under 3 GB peak RSS;
memory at most linear in the poses. Issue 25: series A (``--no-plots``) <= 30 s and <= 600 MB.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "scale.json"
SERIES_A = REPO / ".." / "shared" / "data" / "ipa-robot-accuracy" / "Series_A" / "measurements_grid.csv"
SIZES = (20000, 50000, 100000, 200000)
SIMULATE = ["--effect", "compliance@2=2e-5", "--effect", "compliance@4=2e-5", "--seed", "0"]
SECTIONS = ("sim", "series_a")
TARGET_200K_S, TARGET_200K_MB = 480.0, 3000.0
TARGET_A_S, TARGET_A_MB = 30.0, 600.0


def _vm_kib(key: str) -> int:
    """``key`` (``VmHWM``, ``VmRSS``) of this process [KiB], from /proc/self/status."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def child(result: str, argv: list[str]) -> int:
    """Run ``manipcal ARGS`` in this process, then write its figures to ``result`` (JSON)."""
    import logging

    logging.basicConfig(level=logging.INFO, format="%(message)s")   # the progress line's log messages
    t0 = time.perf_counter()
    from manipcal.__main__ import main

    try:
        rc = main(argv)
    except SystemExit as exc:   # the CLI's user errors exit 2
        rc = exc.code if isinstance(exc.code, int) else 1
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    out = {"rc": rc or 0, "run_s": time.perf_counter() - t0,
           "cpu_s": me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime,
           "cpu_self_s": me.ru_utime + me.ru_stime, "peak_rss_mb": _vm_kib("VmHWM") / 1024,
           "workers_peak_rss_mb": kids.ru_maxrss / 1024}
    Path(result).write_text(json.dumps(out))
    return 0


def run(args: list[str], workdir: Path, name: str) -> dict:
    """``manipcal ARGS`` measured in a fresh child process (:func:`child`); its stderr lines kept."""
    res, err = workdir / f"{name}.result.json", workdir / f"{name}.stderr"
    res.unlink(missing_ok=True)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    with open(err, "w") as fh:
        proc = subprocess.run([sys.executable, "-m", "benchmarks.scale", "--child", str(res), "--", *args],
                              cwd=REPO, stdout=subprocess.DEVNULL, stderr=fh)
    wall = time.perf_counter() - t0
    row = {"command": "manipcal " + " ".join(args), "wall_s": wall, "load_before": list(load0),
           "load_after": list(os.getloadavg())}
    if res.exists():
        row.update(json.loads(res.read_text()))
    else:
        row["rc"] = proc.returncode
    lines = err.read_text(errors="replace").replace("\r", "\n").splitlines()
    row["stages"] = [ln[:160] for ln in lines if ln.startswith("[")]
    if row.get("rc"):
        row["error"] = (lines or [f"exit {proc.returncode}"])[-1][:300]
    print(f"  {name}: wall {wall:.1f} s, CPU {row.get('cpu_s', float('nan')):.1f} s, peak "
          f"{row.get('peak_rss_mb', float('nan')):.0f} MB, load {load0[0]:.1f} -> {row['load_after'][0]:.1f}"
          + (f"  ERROR {row['error']}" if row.get("error") else ""), flush=True)
    return row


def _git() -> dict:
    def git(*a):
        return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True).stdout.strip()
    return {"commit": git("rev-parse", "--short", "HEAD"),
            "modified": [ln[3:] for ln in git("status", "--porcelain").splitlines() if ln[3:].startswith("manipcal/")]}


def bench_sim(sizes, workdir: Path) -> dict:
    """The default calibrate on simulated iiwa files of each size."""
    rows = []
    for n in sizes:
        csv = workdir / f"sim{n}.csv"
        if not csv.exists():
            subprocess.run([sys.executable, "-m", "manipcal", "simulate", "--poses", str(n), *SIMULATE,
                            "--out", str(csv)], cwd=REPO, check=True, stdout=subprocess.DEVNULL)
        row = run(["calibrate", str(csv), "--urdf", "iiwa7", "--out", str(workdir / f"out{n}"), "--force"],
                  workdir, f"sim{n}")
        rows.append({"n_poses": n, **row})
    return {"rows": rows}


def bench_series_a(workdir: Path) -> dict:
    """Series A: calibrate without and with plots, predict, predict --uncertainty, compensate."""
    if not SERIES_A.exists():
        return {"skipped": f"{SERIES_A} not found"}
    csv = workdir / "A.csv"
    if not csv.exists():
        subprocess.run([sys.executable, "-c", "import sys; from manipcal.io.ipa import import_ipa; "
                        "import_ipa(sys.argv[1], sys.argv[2])", str(SERIES_A), str(csv)], cwd=REPO, check=True)
    out, out_p = workdir / "outA", workdir / "outA_plots"
    base = [str(csv), "--urdf", "ur10", "--tip", "tool0"]
    rows = {"calibrate --no-plots": run(["calibrate", *base, "--no-plots", "--out", str(out), "--force"], workdir, "A"),
            "calibrate": run(["calibrate", *base, "--out", str(out_p), "--force"], workdir, "A_plots")}
    cal = str(out / "calibration.json")
    rows["predict"] = run(["predict", cal, str(csv), "--out", str(workdir / "predA.csv"), "--force"], workdir,
                          "A_predict")
    rows["predict --uncertainty"] = run(["predict", cal, str(csv), "--uncertainty", "--out",
                                         str(workdir / "predA_u.csv"), "--force"], workdir, "A_predict_u")
    rows["compensate"] = run(["compensate", cal, str(csv), "--out", str(workdir / "compA.csv"), "--force"], workdir,
                             "A_compensate")
    return {"n_poses": 11911, "rows": rows}


def targets(doc: dict) -> list[dict]:
    """The issue's targets against what was measured (those measured)."""
    out = []
    sim = {r["n_poses"]: r for r in doc.get("sim", {}).get("rows", [])}
    if 200000 in sim:
        r = sim[200000]
        out.append({"target": "200,000 poses: wall <= 480 s", "measured": r["wall_s"], "met": r["wall_s"] <= TARGET_200K_S
                    and not r.get("rc")})
        out.append({"target": "200,000 poses: peak RSS < 3000 MB", "measured": r.get("peak_rss_mb"),
                    "met": (r.get("peak_rss_mb") or 1e9) < TARGET_200K_MB})
    ns = sorted(n for n in sim if sim[n].get("peak_rss_mb"))
    if len(ns) >= 2:   # memory at most linear: the peak per pose must not grow with N
        per = [(sim[n]["peak_rss_mb"] - sim[ns[0]]["peak_rss_mb"]) / (n - ns[0]) * 1000 for n in ns[1:]]
        out.append({"target": "memory at most linear (MB per 1000 poses beyond the smallest N, by N)",
                    "measured": [round(p, 2) for p in per], "met": all(b <= a * 1.1 + 0.5 for a, b in zip(per, per[1:]))})
    a = doc.get("series_a", {}).get("rows", {}).get("calibrate --no-plots")
    if a:
        out.append({"target": "series A --no-plots: wall <= 30 s", "measured": a["wall_s"], "met": a["wall_s"] <= TARGET_A_S})
        out.append({"target": "series A --no-plots: peak RSS <= 600 MB", "measured": a.get("peak_rss_mb"),
                    "met": (a.get("peak_rss_mb") or 1e9) <= TARGET_A_MB})
    return out


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return child(argv[1], argv[3:] if argv[2:3] == ["--"] else argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections: " + ", ".join(SECTIONS))
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="poses of the simulated files")
    ap.add_argument("--workdir", type=Path, help="keep the simulated files and outputs here (default: a temporary folder)")
    ap.add_argument("--json", type=Path, default=RESULTS, help="results, merged by section")
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = sorted(set(only) - set(SECTIONS))
    if bad:
        ap.error(f"--only: unknown section(s) {bad}; expected {', '.join(SECTIONS)}")
    doc = json.loads(args.json.read_text()) if args.json.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.workdir or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for sec in only:
            print(f"{sec}:", flush=True)
            t = time.strftime("%Y-%m-%d %H:%M:%S %Z")
            res = bench_sim(args.sizes, workdir) if sec == "sim" else bench_series_a(workdir)
            doc[sec] = {"date": t, "git": _git(), "nproc": os.cpu_count(), **res}
            doc["targets"] = targets(doc)
            args.json.parent.mkdir(parents=True, exist_ok=True)
            _write_atomic(args.json, json.dumps(doc, indent=1) + "\n")
    for t in doc["targets"]:
        print(f"- {t['target']}: {t['measured']} ({'met' if t['met'] else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
