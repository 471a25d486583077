"""Issue 28's figures for the mobile-manipulator calibration, by sections.

    PYTHONPATH=$PWD python benchmarks/mobile_manipulator.py [--only hidden,side_by_side,sweeper,speed]
                                                            [--seeds 5] [--json benchmarks/results/mobile_manipulator.json]

(``PYTHONPATH=$PWD``: run from the repository root, so that this checkout's ``manipcal`` is
imported; ``python -m benchmarks.mobile_manipulator`` needs a ``benchmarks/__init__.py``.)

Sections, merged into ``--json`` as each ends (commit, date, load average at start and end,
wall and CPU time of the section beside them):

* ``hidden``: every case of :mod:`manipcal.mobile_arm.scenarios` on the TIAGo and the
  iiwa-on-omni, ``--seeds`` seeds each (the tests run seed 0): what the diagnosis named, against
  what was hidden (missed, spurious), and the held-out error on the 2 whole new stations over
  the noise floor there.
* ``side_by_side``: :func:`manipcal.mobile_arm.compare.old_and_new` on the sessions of the
  ``hidden`` cases (seeds as there).
* ``few_stations``: the same comparison with only the first 2 or 3 stations for training
  (the odometry cases): where the session's path decides too little of the odometry.
* ``sweeper``: :func:`manipcal.mobile_arm.trials.sweeper_trials` (``--seeds`` trials).
* ``speed``: :func:`manipcal.mobile_arm.trials.speed_session` (10 stations, 300 poses, 20 min
  at 50 Hz), the default ``manipcal calibrate`` on it in a fresh process, 3 times: wall time,
  CPU time (the child's user + system, ``RUSAGE_CHILDREN``) and the load average beside each.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from manipcal.io.files import write_text_atomic

SECTIONS = ("hidden", "side_by_side", "few_stations", "sweeper", "speed")
ROBOTS = ("tiago", "iiwa7_omni")
RESULTS = Path(__file__).resolve().parent / "results" / "mobile_manipulator.json"
REPO = Path(__file__).resolve().parents[1]


def _cpu() -> float:
    """CPU time of this process and its waited-for children [s]."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _load() -> list:
    return [round(v, 2) for v in os.getloadavg()]


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def hidden(seeds) -> dict:
    from manipcal.mobile_arm.scenarios import CASES, expected, run_case
    rows = []
    for name in ROBOTS:
        for case in CASES:
            for seed in seeds:
                t0, c0 = time.perf_counter(), _cpu()
                named, held, floor, _ = run_case(name, case, seed)
                want = expected(name, case)
                rows.append({"robot": name, "case": case, "seed": seed, "named": sorted(named),
                             "missed": sorted(want - named), "spurious": sorted(named - want),
                             "exact": named == want, "held_out_mm": held * 1e3, "floor_mm": floor * 1e3,
                             "ratio": held / floor, "wall_s": time.perf_counter() - t0, "cpu_s": _cpu() - c0})
                r = rows[-1]
                print(f"{name:10s} {case:16s} seed {seed}: named {r['named']}, {r['ratio']:.3f} x floor, "
                      f"{r['cpu_s']:.1f} s CPU", flush=True)
    misses = [r for r in rows if not r["exact"] or r["ratio"] > 1.10]
    return {"rows": rows, "summary": {"cases": len(rows), "exact": sum(r["exact"] for r in rows),
                                      "within_1.10": sum(r["ratio"] <= 1.10 for r in rows),
                                      "worst_ratio": max(r["ratio"] for r in rows),
                                      "misses": [{k: r[k] for k in ("robot", "case", "seed", "named", "ratio")}
                                                 for r in misses]}}


def side_by_side(seeds) -> dict:
    from manipcal.mobile_arm.compare import old_and_new
    from manipcal.mobile_arm.scenarios import CASES
    rows = []
    for name in ROBOTS:
        for case in CASES:
            for seed in seeds:
                r = old_and_new(name, case, seed)
                rows.append(r)
                print(f"{name:10s} {case:16s} seed {seed}: held-out old {r['old']['held_out_mm']:.4f} mm, "
                      f"new {r['new']['held_out_mm']:.4f} mm (floor {r['floor_mm']:.4f})", flush=True)
    return {"rows": rows}


def few_stations(seeds) -> dict:
    """Where the old way wins: the joint calibration on 2 or 3 training stations only (the same
    sessions' first stations; the 2 new stations as before), the odometry cases."""
    from manipcal.mobile_arm.compare import old_and_new
    rows = []
    for name in ROBOTS:
        for case in ("wheel_diameter", "wheelbase"):
            for train in (2, 3):
                for seed in seeds:
                    r = old_and_new(name, case, seed, train=train)
                    r["train"] = train
                    rows.append(r)
                    print(f"{name:10s} {case:16s} {train} stations seed {seed}: old {r['old']['held_out_mm']:.4f} mm, "
                          f"new {r['new']['held_out_mm']:.4f} mm, new named {r['new']['named']}", flush=True)
    return {"rows": rows}


def sweeper(seeds) -> dict:
    from manipcal.mobile_arm.trials import sweeper_trials
    return sweeper_trials(seeds)


def speed(seeds) -> dict:
    """The default ``manipcal calibrate`` on the issue's speed session, in a fresh process, 3 runs."""
    import tempfile
    from manipcal.mobile_arm.session import write_session_csv
    from manipcal.mobile_arm.trials import speed_session
    mm, sim = speed_session()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "session.csv"
        write_session_csv(csv, sim.t, sim.w, sim.q, sim.p_meas)
        info = {"rows": len(sim.t), "duration_min": float(sim.t[-1] / 60), "stations": int(sim.station.max() + 1),
                "poses": int(np.isfinite(sim.p_meas[:, 0]).sum()), "rate_hz": float(1 / (sim.t[1] - sim.t[0])),
                "file_mb": csv.stat().st_size / 1e6, "robot": "tiago", "truth": "tilt+compliance seed 0"}
        env = dict(os.environ, PYTHONPATH=str(REPO))
        for k in range(3):
            out = Path(tmp) / f"out{k}"
            cmd = [sys.executable, "-m", "manipcal", "calibrate", str(csv), "--urdf", "tiago", "--out", str(out)]
            start, c0, t0 = _load(), _cpu(), time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
            runs.append({"wall_s": time.perf_counter() - t0, "cpu_s": _cpu() - c0, "load_start": start,
                         "load_end": _load(), "returncode": proc.returncode,
                         "named": json.loads((out / "calibration.json").read_text())["named"]
                         if proc.returncode == 0 else proc.stderr[-500:]})
            print(f"speed run {k}: {runs[-1]}", flush=True)
    best = min(runs, key=lambda r: r["wall_s"])
    return {"session": info, "command": "python -m manipcal calibrate session.csv --urdf tiago --out OUT",
            "runs": runs, "summary": {"best_wall_s": best["wall_s"], "its_cpu_s": best["cpu_s"],
                                      "min_cpu_s": min(r["cpu_s"] for r in runs), "target_s": 30.0}}


def render(doc: dict) -> str:
    """The README's tables from the results JSON (``--render``)."""
    secs, out = doc.get("sections", {}), []
    if "hidden" in secs:
        out += ["| robot | case | named exactly | held-out / floor: mean, worst | held-out [mm] mean | floor [mm] |",
                "|---|---|---|---|---|---|"]
        rows = secs["hidden"]["rows"]
        for robot in ROBOTS:
            for case in dict.fromkeys(r["case"] for r in rows):
                rs = [r for r in rows if r["robot"] == robot and r["case"] == case]
                if not rs:
                    continue
                bad = "; ".join(f"seed {r['seed']}: {r['named']}" for r in rs if not r["exact"])
                out.append(f"| {robot} | {case} | {sum(r['exact'] for r in rs)}/{len(rs)}{' (' + bad + ')' if bad else ''}"
                           f" | {np.mean([r['ratio'] for r in rs]):.3f}, {max(r['ratio'] for r in rs):.3f} | "
                           f"{np.mean([r['held_out_mm'] for r in rs]):.4f} | {np.mean([r['floor_mm'] for r in rs]):.4f} |")
        out.append("")
    if "side_by_side" in secs:
        out += ["| robot | case | held-out [mm] old | new | floor | old wins | wheel param. error [um] old | new |",
                "|---|---|---|---|---|---|---|---|"]
        rows = secs["side_by_side"]["rows"]
        for robot in ROBOTS:
            for case in dict.fromkeys(r["case"] for r in rows):
                rs = [r for r in rows if r["robot"] == robot and r["case"] == case]
                if not rs:
                    continue
                def worst(way):
                    return np.mean([max(abs(v) for v in r[way]["base_error_mm"].values()) * 1e3 for r in rs])
                out.append(f"| {robot} | {case} | {np.mean([r['old']['held_out_mm'] for r in rs]):.3f} | "
                           f"{np.mean([r['new']['held_out_mm'] for r in rs]):.4f} | "
                           f"{np.mean([r['floor_mm'] for r in rs]):.4f} | "
                           f"{sum(r['old']['held_out_mm'] < r['new']['held_out_mm'] for r in rs)}/{len(rs)} | "
                           f"{worst('old'):.2f} | {worst('new'):.2f} |")
        out.append("")
    if "few_stations" in secs:
        out += ["| robot | case | training stations | held-out [mm] old | new | old wins | new named (seeds) |",
                "|---|---|---|---|---|---|---|"]
        rows = secs["few_stations"]["rows"]
        for robot in ROBOTS:
            for case in dict.fromkeys(r["case"] for r in rows):
                for train in (2, 3):
                    rs = [r for r in rows if r["robot"] == robot and r["case"] == case and r["train"] == train]
                    if not rs:
                        continue
                    named = {}
                    for r in rs:
                        named[", ".join(r["new"]["named"]) or "nothing"] = named.get(", ".join(r["new"]["named"]) or
                                                                                     "nothing", 0) + 1
                    out.append(f"| {robot} | {case} | {train} | {np.median([r['old']['held_out_mm'] for r in rs]):.3f} | "
                               f"{np.median([r['new']['held_out_mm'] for r in rs]):.3f} | "
                               f"{sum(r['old']['held_out_mm'] < r['new']['held_out_mm'] for r in rs)}/{len(rs)} | "
                               + "; ".join(f"{k} ({v})" for k, v in named.items()) + " |")
        out.append("")
    if "sweeper" in secs:
        sw = secs["sweeper"]
        out += ["| trial | named | held-out / floor |", "|---|---|---|"]
        out += [f"| seed {t['seed']} | {', '.join(t['named'])} | {t['held_out_mm'] / t['floor_mm']:.3f} |"
                for t in sw["trials"]]
        out += ["", "| dimension | parameter | determined | acts as |", "|---|---|---|---|"]
        out += [f"| {k} ({v['meaning']}) | {v['parameter']} | {'yes' if v['determined'] else 'no'} | "
                f"{', '.join(v['acts_as']) or '-'} |" for k, v in sw["arm_dimensions"].items()]
        out += ["", "Determined in every trial: " + ", ".join(sw["determined_in_every_trial"]),
                "", "Determined in no trial: " + ", ".join(sw["not_determined_in_any_trial"]), ""]
    if "speed" in secs:
        sp = secs["speed"]
        out += ["| run | wall [s] | CPU [s] | load (1 min) start, end |", "|---|---|---|---|"]
        out += [f"| {k + 1} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['load_start'][0]}, {r['load_end'][0]} |"
                for k, r in enumerate(sp["runs"])]
        out.append("")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(SECTIONS), help="comma-separated: " + ",".join(SECTIONS))
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per case (default 5)")
    ap.add_argument("--json", type=Path, default=RESULTS)
    ap.add_argument("--render", action="store_true", help="print the README's tables of --json and exit")
    args = ap.parse_args()
    if args.render:
        print(render(json.loads(args.json.read_text())))
        return
    names = [s for s in args.only.split(",") if s]
    bad = sorted(set(names) - set(SECTIONS))
    if bad:
        ap.error(f"--only: unknown section(s) {bad}; expected {','.join(SECTIONS)}")
    doc = json.loads(args.json.read_text()) if args.json.is_file() else {}
    doc.pop("summary", None), doc.pop("rows", None)           # the first version's flat layout
    doc.setdefault("sections", {})
    for name in names:
        start, t0, c0 = _load(), time.perf_counter(), _cpu()
        sec = globals()[name](range(args.seeds))
        sec.update(wall_s=time.perf_counter() - t0, cpu_s=_cpu() - c0, load_start=start, load_end=_load(),
                   commit=_commit(), date=time.strftime("%Y-%m-%d %H:%M:%S %Z"), nproc=os.cpu_count(),
                   command=" ".join([Path(sys.executable).name] + sys.argv))
        doc["sections"][name] = sec
        write_text_atomic(args.json, json.dumps(doc, indent=1, default=lambda o: o.item() if isinstance(
            o, np.generic) else o.tolist()) + "\n")
        print(f"{name}: {sec.get('summary', '')} wall {sec['wall_s']:.0f} s, CPU {sec['cpu_s']:.0f} s, "
              f"load {start} -> {sec['load_end']}", flush=True)


if __name__ == "__main__":
    main()
