#!/usr/bin/env python3
"""Issue 25 "speed": the default ``manipcal calibrate`` run on 800 poses, plots included.

    python -m benchmarks.speed [--only calibrate800,series_a] [--repeat 3]
                               [--json benchmarks/results/speed.json]

Sections (merged into ``--json``, each with its commit, date and load, by
``bench_common.run_sections``):

* ``calibrate800``: ``manipcal simulate --poses 800 --effect compliance@2=2e-5 --effect
  compliance@4=2e-5 --seed 0`` writes the tracker CSV into a temporary folder, then
  ``manipcal calibrate SIM.csv --urdf iiwa7 --out OUT`` (the default: diagnosis, final fit,
  learning curve, every plot, report.html) runs ``--repeat`` times, each time three times in a
  fresh process:

  - **plain**: ``python -m manipcal calibrate ...`` itself. ``wall_s`` is its wall time from
    the parent's spawn to its exit (interpreter start-up and imports included: what a person
    waits for); ``cpu_s`` its user + system CPU time, from ``getrusage(RUSAGE_CHILDREN)`` around
    it (so the plot workers it waits for count too). CPU time is the robust figure while other
    jobs share the 2 cores; the wall time is the target (<= 10 s on an idle machine).
  - **phases** (``MANIPCAL_PLOT_WORKERS=0``: no workers, every phase in one process) and
    **phases_parallel** (the default, workers): the same command line through
    ``manipcal.__main__.main`` in this script's child (``--child``), the library's phases
    wrapped by timers: ``diagnosis`` (``pipeline.diagnose``), ``final fit``, ``uncertainty``,
    ``learning curve (fits)`` (``pipeline.evaluation.learning_curve_data``), each plot group (error plots,
    learning-curve plot, evidence plots of the joint effects, of the error frames, of the
    geometry), ``html`` (``write_arm_report_html``, of which ``html: 3-D scene``), ``calibrated
    urdf``, ``imports`` and the rest. Each phase's wall and CPU time [s] is its own, the phases
    it calls taken out (the shares add up to the run); with workers, what they draw is not
    timed by phase (it shows as the wait of ``plots: other`` and ``html``, its CPU time once
    they are joined). ``peak_rss_mb`` is the child's ``VmHWM``, ``workers_peak_rss_mb`` the
    largest of its workers' (forks: their pages are shared with it).
  - **projected_idle_wall_s** (:func:`projected_idle_wall`): the wall time on two free cores,
    from the CPU times of the run without workers.

  The load average is recorded beside every run. Target (issue 25): wall <= 10 s idle.
* ``series_a``: the scale figure of ``benchmarks.real_data_diagnosis`` (its ``bench_scale``,
  called, not copied: IPA series A, all 11,911 poses, the default ``run_calibrate`` without
  plots in a fresh process), plus the CPU time of that process. Targets: <= 30 s, <= 600 MB.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The environment as the caller gave it, before ``bench_common`` pins the BLAS pools: the runs
#: timed get it (a person's ``manipcal calibrate`` has no such pins; run_calibrate takes one BLAS
#: thread itself).
USER_ENV = dict(os.environ)

RESULTS = Path(__file__).resolve().parent / "results" / "speed.json"
SECTIONS = ("calibrate800", "series_a")
SIMULATE = ["simulate", "--poses", "800", "--effect", "compliance@2=2e-5", "--effect", "compliance@4=2e-5",
            "--seed", "0"]
TARGET_WALL_S = 10.0
#: The library's switch for its plot workers (manipcal.report.forked.WORKERS_ENV; 0: none).
WORKERS_ENV = "MANIPCAL_PLOT_WORKERS"

#: (phase name, module, attribute or the alternatives, the first present): the functions timed
#: in the ``--child`` run, each replaced by a timer around it in its module (the callers look
#: them up there when they run).
PHASES = (
    ("run_calibrate", "manipcal.pipeline.run", "run_calibrate"),
    ("diagnosis", "manipcal.pipeline.run", "diagnose"),
    # the final fit and its uncertainty (manipcal.pipeline.final); the training fit's uncertainty (run)
    ("final fit", "manipcal.pipeline.final", "calibrate_model"),
    ("uncertainty", "manipcal.pipeline.final", "fit_uncertainty"),
    ("uncertainty", "manipcal.pipeline.run", "fit_uncertainty"),
    ("calibrated urdf", "manipcal.io.urdf_export", "write_calibrated_urdf"),
    ("plots: other (residuals, layout)", "manipcal.report.markdown", "write_plots"),
    ("learning curve (fits)", "manipcal.pipeline.evaluation", "learning_curve_data"),
    ("plots: error plots", "manipcal.report.markdown", "write_error_plots"),
    ("plots: learning curve", "manipcal.report.markdown", "write_learning_curve"),
    # (the per-plot functions; the per-group ones of a checkout from before them)
    ("plots: evidence, joint effects", "manipcal.report.evidence", ("write_evidence_plot", "write_evidence_plots")),
    ("plots: evidence, error frames", "manipcal.report.evidence", ("write_frame_evidence_plot", "write_frame_evidence")),
    ("plots: evidence, geometry", "manipcal.report.evidence", "write_geometry_evidence"),
    ("plots: evidence, learned", "manipcal.report.evidence", "write_learned_evidence"),
    ("html", "manipcal.report.html", "write_arm_report_html"),
    ("html: 3-D scene", "manipcal.report.html", "_arm_scene_page"),
)


def _cpu_s() -> float:
    """User + system CPU time of this process and of the children it has waited for [s]."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


class PhaseTimer:
    """Own wall and CPU time of nested phases: a phase's time less that of the phases it calls."""

    def __init__(self):
        self.own = {}           # name -> [wall, cpu, calls]
        self.stack = []         # [name, t0, c0, wall of callees, cpu of callees]

    def wrap(self, name, fn):
        def timed(*args, **kwargs):
            frame = [name, time.perf_counter(), _cpu_s(), 0.0, 0.0]
            self.stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                self.stack.pop()
                wall, cpu = time.perf_counter() - frame[1], _cpu_s() - frame[2]
                row = self.own.setdefault(name, [0.0, 0.0, 0])
                row[0] += wall - frame[3]
                row[1] += cpu - frame[4]
                row[2] += 1
                if self.stack:
                    self.stack[-1][3] += wall
                    self.stack[-1][4] += cpu
        timed.__wrapped__ = fn
        return timed

    def install(self):
        import importlib

        for name, module, attrs in PHASES:
            mod = importlib.import_module(module)
            attr = next(a for a in ((attrs,) if isinstance(attrs, str) else attrs) if hasattr(mod, a))
            setattr(mod, attr, self.wrap(name, getattr(mod, attr)))


def _child(argv: list[str]) -> None:
    """``--child``: the CLI's ``main(argv)`` in this fresh process, phases timed; one JSON line.

    Nothing but the standard library is loaded before the imports are timed.
    """
    t_import, c_import = time.perf_counter(), _cpu_s()
    import manipcal.__main__ as cli
    import manipcal.report.evidence  # noqa: F401  (imported by the run; here so that its phases can be wrapped)
    import manipcal.report.markdown  # noqa: F401
    import manipcal.report.html  # noqa: F401
    import manipcal.io.urdf_export  # noqa: F401

    timer = PhaseTimer()
    timer.install()
    imports = (time.perf_counter() - t_import, _cpu_s() - c_import)
    t0, c0 = time.perf_counter(), _cpu_s()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = cli.main(argv)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    phases = {k: {"wall_s": v[0], "cpu_s": v[1], "calls": v[2]} for k, v in timer.own.items()}
    phases["the rest of run_calibrate"] = phases.pop("run_calibrate", {"wall_s": 0.0, "cpu_s": 0.0, "calls": 0})
    # the command line around run_calibrate: reading the CSV and the URDF, the summary printed
    phases["the CLI around run_calibrate"] = {"wall_s": wall - sum(p["wall_s"] for p in phases.values()),
                                              "cpu_s": cpu - sum(p["cpu_s"] for p in phases.values()), "calls": 1}
    phases["imports"] = {"wall_s": imports[0], "cpu_s": imports[1], "calls": 1}
    print(json.dumps({"rc": rc, "main_wall_s": wall, "main_cpu_s": cpu, "peak_rss_mb": _vm_hwm_kib() / 1024,
                      # the largest peak of the plot workers (forks of this process, its pages shared)
                      "workers_peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
                      "phases": phases}), flush=True)


def _vm_hwm_kib() -> int:
    """This process's peak RSS [KiB]: ``VmHWM`` of ``/proc/self/status`` (as bench_core.vm_kib, read
    here without importing the benchmarks' modules into the timed process), ``ru_maxrss`` off Linux."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _timed_process(cmd: list[str], **env_extra) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run ``cmd`` (a ``python -m`` command) in the caller's environment (plus ``env_extra``) from
    the checkout root, so that this checkout's ``manipcal`` is the one imported; its wall time and
    CPU time (user + system, its waited-for children included) [s]."""
    from benchmarks import bench_common as bc

    env = dict(USER_ENV, **env_extra)
    c0, t0 = _children_cpu_s(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, env=env, cwd=bc.REPO)
    return proc, time.perf_counter() - t0, _children_cpu_s() - c0


def _png_sizes(out: Path) -> dict:
    return {p.name: p.stat().st_size for p in sorted(out.glob("*.png"))}


def bench_calibrate800(repeat: int = 1) -> dict:
    """The default calibrate run on 800 simulated iiwa poses, plain and with phases, ``repeat`` times.

    Returns
    -------
    dict
        ``runs``: per repeat ``plain`` (``wall_s``, ``cpu_s``, ``load``) and ``phases`` (the
        child's JSON plus its process wall and CPU time); ``best``: the least of each over the
        repeats; ``command``; ``target_wall_s``; ``met`` (the best plain wall within target).
    """
    from benchmarks import bench_common as bc

    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
        csv = Path(tmp) / "sim800.csv"
        proc = subprocess.run([sys.executable, "-m", "manipcal", *SIMULATE, "--out", str(csv)],
                              capture_output=True, text=True, timeout=600, cwd=bc.REPO)
        if proc.returncode != 0:
            return {"runs": [], "error": (proc.stderr.strip().splitlines() or ["simulate failed"])[-1]}
        argv = ["calibrate", str(csv), "--urdf", "iiwa7", "--out", str(Path(tmp) / "out")]
        for k in range(repeat):
            run = {"load_before": bc.load()}
            p, wall, cpu = _timed_process([sys.executable, "-m", "manipcal", *argv])
            run["plain"] = {"rc": p.returncode, "wall_s": wall, "cpu_s": cpu, "load": bc.load()}
            if p.returncode != 0:
                run["plain"]["error"] = (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1]
            run["png_bytes"] = _png_sizes(Path(tmp) / "out")
            for key, env in (("phases", {WORKERS_ENV: "0"}), ("phases_parallel", {})):
                p, wall, cpu = _timed_process(bc.module_command("speed", "--child", *argv), **env)
                if p.returncode != 0:
                    run[key] = {"error": (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1]}
                else:
                    run[key] = dict(json.loads(p.stdout.strip().splitlines()[-1]), process_wall_s=wall,
                                    process_cpu_s=cpu, load=bc.load(), env=env)
            runs.append(run)
            print(f"  [{time.strftime('%H:%M:%S')}] run {k + 1}/{repeat}: plain {run['plain']['wall_s']:.1f} s wall, "
                  f"{run['plain']['cpu_s']:.1f} s CPU (load {run['plain']['load']})", file=sys.stderr, flush=True)
    ok = [r for r in runs if r["plain"]["rc"] == 0]
    best = {}
    if ok:
        best = {"wall_s": min(r["plain"]["wall_s"] for r in ok), "cpu_s": min(r["plain"]["cpu_s"] for r in ok)}
        for key in ("phases", "phases_parallel"):
            ph = [r[key] for r in ok if "phases" in r.get(key, {})]
            if ph:
                names = [n for n in ph[0]["phases"] if all(n in p["phases"] for p in ph)]
                best[key] = {name: {k: min(p["phases"][name][k] for p in ph) for k in ("wall_s", "cpu_s")}
                             for name in names}
                best[f"{key}_peak_rss_mb"] = min(p["peak_rss_mb"] for p in ph)
                best[f"{key}_workers_peak_rss_mb"] = min(p["workers_peak_rss_mb"] for p in ph)
        if "phases" in best:
            best["projected_idle_wall_s"] = projected_idle_wall(best["phases"],
                                                                min(r["phases"]["process_cpu_s"] for r in ok
                                                                    if "process_cpu_s" in r["phases"]))
    return {"job": "python -m manipcal " + " ".join(SIMULATE) + " --out SIM.csv; python -m manipcal "
                       "calibrate SIM.csv --urdf iiwa7 --out OUT",
            "runs": runs, "best": best, "target_wall_s": TARGET_WALL_S,
            "met": bool(best) and best["wall_s"] <= TARGET_WALL_S}


#: The phases the plot and scene workers run, and those of the calling process meanwhile.
WORKER_PHASES = ("plots: error plots", "plots: evidence, joint effects", "plots: evidence, error frames",
                 "plots: evidence, geometry", "html: 3-D scene")
PARENT_PHASES = ("learning curve (fits)", "plots: learning curve")


def projected_idle_wall(phases: dict, process_cpu_s: float, cores: int = 2) -> dict:
    """The wall time of the run with workers on ``cores`` free cores, from the CPU times of the
    run without (a model: on this shared machine the measured wall time depends on the others).

    ``serial`` is what runs before and after the plots (the process's CPU time, start-up and
    imports included, less the plots, the scene and the learning curve); during the plots the
    caller refits the learning curve (``parent``) while the workers draw (``workers``), and helps
    them once done: the window lasts ``max(parent, (parent + workers) / cores)``. Forking and the
    results' transfer are not counted (a few tens of ms).

    Returns
    -------
    dict
        ``serial_s``, ``parent_s``, ``workers_s``, ``window_s``, ``wall_s``, ``cores``.
    """
    workers = sum(phases.get(k, {}).get("cpu_s", 0.0) for k in WORKER_PHASES)
    parent = sum(phases.get(k, {}).get("cpu_s", 0.0) for k in PARENT_PHASES)
    serial = process_cpu_s - workers - parent
    window = max(parent, (parent + workers) / cores)
    return {"serial_s": serial, "parent_s": parent, "workers_s": workers, "window_s": window,
            "wall_s": serial + window, "cores": cores}


def bench_series_a() -> dict:
    """IPA series A through ``real_data_diagnosis.bench_scale`` (all poses), with the CPU time of its child."""
    from benchmarks import bench_common as bc
    from benchmarks import real_data_diagnosis as rdd

    if not bc.IPA_SERIES_A.is_file():
        return {"rows": [], "skipped": f"IPA series A not found at {bc.IPA_SERIES_A}: skipped"}
    c0 = _children_cpu_s()
    sec = rdd.bench_scale(sizes=(None,))
    sec["child_cpu_s"] = _children_cpu_s() - c0
    sec["source"] = "benchmarks.real_data_diagnosis bench_scale (the scale section), all 11,911 poses"
    return sec


def targets(sections: dict) -> list[dict]:
    """The issue's speed targets on the sections present."""
    out = []
    c = sections.get("calibrate800")
    if c and c.get("best"):
        out.append({"section": "calibrate800", "target": f"800 poses, plots: wall <= {TARGET_WALL_S:g} s (idle)",
                    "worst": c["best"]["wall_s"], "met": c["best"]["wall_s"] <= TARGET_WALL_S})
    a = sections.get("series_a")
    row = next((r for r in (a or {}).get("rows", []) if r.get("n_rows_asked") == "all" and "wall_s" in r), None)
    if row:
        out.append({"section": "series_a", "target": "series A: run <= 30 s", "worst": row["wall_s"],
                    "met": row["wall_s"] <= 30.0})
        out.append({"section": "series_a", "target": "series A: peak RSS <= 600 MB", "worst": row["peak_rss_mb"],
                    "met": row["peak_rss_mb"] <= 600.0})
    return out


def render(name: str, sec: dict) -> str:
    """Tables of one section (markdown)."""
    head = f"### {name} (load {sec['load_start']} -> {sec['load_end']}, commit {sec['git']['commit'][:7]})\n\n"
    if name == "series_a":
        rows = sec.get("rows", [])
        return head + "\n".join(f"- {r.get('n_poses')} poses: run {r.get('wall_s', float('nan')):.1f} s, peak RSS "
                                f"{r.get('peak_rss_mb', float('nan')):.0f} MB, child CPU {sec.get('child_cpu_s', 0):.1f} s"
                                + (f", error {r['error']}" if r.get("error") else "") for r in rows)
    if not sec.get("best"):
        return head + f"error: {sec.get('error') or [r['plain'].get('error') for r in sec['runs']]}"
    best = sec["best"]
    lines = [head + f"`{sec['job']}`", "",
             f"plain run, best of {len(sec['runs'])}: **{best['wall_s']:.2f} s wall, {best['cpu_s']:.2f} s CPU** "
             f"(the process and its plot workers)", "",
             f"peak RSS {best.get('phases_parallel_peak_rss_mb', float('nan')):.0f} MB (the plot workers: "
             f"{best.get('phases_parallel_workers_peak_rss_mb', float('nan')):.0f} MB each at most, pages shared); "
             f"{best.get('phases_peak_rss_mb', float('nan')):.0f} MB without workers", ""]
    if best.get("projected_idle_wall_s"):
        pr = best["projected_idle_wall_s"]
        lines += [f"projected on {pr['cores']} free cores from the CPU times without workers: **{pr['wall_s']:.2f} s** "
                  f"(serial {pr['serial_s']:.2f} s + the plots' window {pr['window_s']:.2f} s: the caller "
                  f"{pr['parent_s']:.2f} s, the workers {pr['workers_s']:.2f} s)", ""]
    lines += ["| phase | wall s | CPU s | with workers: wall s | CPU s |", "|---|---:|---:|---:|---:|"]
    ser, par = best.get("phases", {}), best.get("phases_parallel", {})
    for k in dict.fromkeys(list(ser) + list(par)):
        a, b = ser.get(k, {}), par.get(k, {})
        cells = [f"{d[x]:.2f}" if x in d else "-" for d in (a, b) for x in ("wall_s", "cpu_s")]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run the chosen sections, merge them into the JSON, print the tables and the targets."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        _child(argv[1:])
        return 0
    from benchmarks import bench_common as bc   # the thread limits (the environment)

    ap = bc.section_parser(__doc__, SECTIONS, "unused", RESULTS)
    ap.add_argument("--repeat", type=int, default=1, help="runs of calibrate800 (the least of each figure kept)")
    args = ap.parse_args(argv)
    runners = {"calibrate800": lambda: bench_calibrate800(args.repeat), "series_a": bench_series_a}
    doc = bc.run_sections(ap, args.only, SECTIONS, runners, args.json, targets, render)
    for t in doc["targets"]:
        print(f"- {t['section']}: {t['target']}: {t['worst']:.2f} ({'met' if t['met'] else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
