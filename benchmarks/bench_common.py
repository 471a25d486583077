"""Shared pieces of the benchmarks: thread limits, the machine record, timing, data sets.

The benchmarks are the package ``benchmarks``, run from the checkout root as ``python -m
benchmarks.NAME`` (the checkout's ``manipcal`` is then the one imported: ``-m`` puts the current
folder first on the import path). Import this module first (``from benchmarks import
bench_common as bc``; ``benchmarks/run.py`` does): it pins the BLAS/OpenMP thread pools to one
thread through the environment *before* numpy is imported, so every timing of the run (and of
the FIGAROH subprocess, which inherits the environment) uses one BLAS thread. On this 2-core
machine shared with other jobs, BLAS threads only add contention to problems of a few hundred
columns; manipcal's diagnosis limits itself to one BLAS thread anyway (``threadpoolctl``).
"""
from __future__ import annotations

import os

#: Every BLAS/OpenMP pool at one thread (set before numpy loads; kept if the caller set them).
THREAD_ENV = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
for _k, _v in THREAD_ENV.items():
    os.environ.setdefault(_k, _v)

import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

import manipcal  # noqa: E402
from manipcal.effects.effect import PoseSet  # noqa: E402
from manipcal.io.files import write_text_atomic  # noqa: E402
from manipcal.arm.simulate import SimSpec, simulate  # noqa: E402

SHARED = REPO / ".." / "shared"
IPA_SERIES_C = SHARED / "data" / "ipa-robot-accuracy" / "Series_C" / "measurements_random_poses.csv"
IPA_SERIES_A = SHARED / "data" / "ipa-robot-accuracy" / "Series_A" / "measurements_grid.csv"
FIGAROH_PYTHON = Path(os.environ.get("FIGAROH_PYTHON", "/tmp/figaroh-venv/bin/python"))

#: Simulated iiwa scenarios: hidden effects on top of the random geometry (SimSpec defaults:
#: 0.2 mm / 0.2 mrad per placement component, 0.01 mm tracker noise, 2 urad joint jitter).
#: q3 is held at 0 as in the seed's experiment. Compliance 2e-5 rad/(N m) on joint 2 sags the
#: flange by ~1 mm; the transmission error of 1e-4 rad per harmonic on joint 4 moves it ~0.05 mm.
SCENARIOS = {
    "geometry": {},
    "geometry+compliance": {"compliance": {2: 2e-5}},
    "geometry+compliance+transmission": {"compliance": {2: 2e-5}, "transmission": {4: 1e-4}},
}
Q_FIXED = {3: 0.0}


def module_command(module: str, *args) -> list[str]:
    """The command running ``python -m benchmarks.<module> ARGS`` in this interpreter; run it
    with ``cwd=REPO`` (the package and the checkout's ``manipcal`` are found from there)."""
    return [sys.executable, "-m", f"benchmarks.{module}", *map(str, args)]


def machine() -> dict:
    """Where and how the benchmark ran: CPU, versions, thread settings, load."""
    import pinocchio as pin
    import scipy

    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout.splitlines()[:12]
    except (OSError, subprocess.SubprocessError):
        lscpu = []
    return {
        "nproc": os.cpu_count(),
        "lscpu_head": lscpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pin.__version__,
        "manipcal": manipcal.__version__,
        "threads": {k: os.environ.get(k) for k in THREAD_ENV},
        "loadavg_start": list(os.getloadavg()),
        "command": " ".join([Path(sys.executable).name] + sys.argv),
        "git": _git_state(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def _git_state() -> dict:
    """Commit of the checkout and the library files modified in the working tree (other helpers
    edit the same checkout: the figures belong to the code as it was when they ran)."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.rstrip()
        except (OSError, subprocess.SubprocessError):
            return ""
    dirty = [ln[3:] for ln in git("status", "--porcelain", "--", "manipcal", "urdf").splitlines()]
    return {"commit": git("rev-parse", "HEAD").strip(), "modified_library_files": dirty}


def load() -> list[float]:
    """1, 5, 15-minute load averages (other jobs share the machine)."""
    return [round(v, 2) for v in os.getloadavg()]


def best_time(fn, repeat: int = 3):
    """Minimum wall time of ``repeat`` calls [s] (the least disturbed by other jobs), and the
    last result."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def paired_best_times(fn_a, fn_b, repeat: int = 7) -> tuple[float, float]:
    """Minimum wall times [s] of two functions timed in alternation, ``repeat`` rounds.

    On a shared virtual machine the speed drifts between seconds (the same FK loop measured
    270k-610k poses/s in consecutive runs); alternating A and B puts both through the same
    conditions, so their ratio is steadier than that of two separate bests.
    """
    ta = tb = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn_a()
        t1 = time.perf_counter()
        fn_b()
        t2 = time.perf_counter()
        ta, tb = min(ta, t1 - t0), min(tb, t2 - t1)
    return ta, tb


@dataclass(frozen=True)
class Dataset:
    """Measured poses split into training and held-out parts.

    Attributes
    ----------
    name : str
    robot : manipcal.Robot
    stations : tuple of str
    poses_train, poses_test : PoseSet
    p_train, p_test : ndarray, shape (N, 3) [m]
        Measured points, tracker frame.
    p_true_test : ndarray, shape (M, 3) [m] or None
        Noise-free held-out points (simulations only: the noise floor).
    """

    name: str
    robot: object
    stations: tuple
    poses_train: PoseSet
    poses_test: PoseSet
    p_train: np.ndarray
    p_test: np.ndarray
    p_true_test: np.ndarray | None = None

    def noise_floor_mm(self) -> float | None:
        """Mean held-out distance between measured and true points [mm]: what a perfect model scores."""
        if self.p_true_test is None:
            return None
        return float(np.mean(np.linalg.norm(self.p_test - self.p_true_test, axis=1)) * 1e3)


def iiwa() -> object:
    return manipcal.load_robot("iiwa7")


def simulated(scenario: str, n_train: int, n_test: int, seed: int = 0, robot=None) -> Dataset:
    """A simulated iiwa data set of one scenario of :data:`SCENARIOS`, split at random.

    One simulation of ``n_train + n_test`` poses (one true robot), poses dealt to the two parts
    by a seeded permutation.
    """
    robot = robot or iiwa()
    n = n_train + n_test
    cols, truth = simulate(robot, SimSpec(n_poses=n, seed=seed, q_fixed=Q_FIXED, **SCENARIOS[scenario]))
    poses = PoseSet(cols["q"], np.zeros(n, dtype=int), cols["temp_c"], cols["direction"])
    perm = np.random.default_rng(seed + 1).permutation(n)
    tr, te = np.sort(perm[:n_train]), np.sort(perm[n_train:])
    return Dataset(f"iiwa sim, {scenario}", robot, ("0",), poses.subset(tr), poses.subset(te),
                   cols["p"][tr], cols["p"][te], truth.p_true[te])


def simulated_all(scenario: str, n: int, seed: int = 0, robot=None):
    """All poses of a simulated scenario as (robot, PoseSet, p_meas (n, 3) [m])."""
    robot = robot or iiwa()
    cols, _ = simulate(robot, SimSpec(n_poses=n, seed=seed, q_fixed=Q_FIXED, **SCENARIOS[scenario]))
    return robot, PoseSet(cols["q"], np.zeros(n, dtype=int), cols["temp_c"], cols["direction"]), cols["p"]


def ur10_series_c(n_train: int = 300, seed: int = 0, workdir: Path | None = None) -> Dataset | None:
    """Real UR10 series C of the IPA data: ``n_train`` random training poses, the rest held out.

    Returns None when /work/shared is absent. The IPA file is converted to the canonical tracker
    CSV in ``workdir`` (a temporary folder by default) with ``manipcal.io.ipa.import_ipa``.
    """
    import tempfile

    from manipcal.io.ipa import import_ipa
    from manipcal.pipeline.run import poses_from_data

    if not IPA_SERIES_C.is_file():
        return None
    robot = manipcal.load_robot("ur10")
    with tempfile.TemporaryDirectory(prefix="bench_ipa_", dir=workdir) as tmp:
        csv = Path(tmp) / "series_C.csv"
        import_ipa(IPA_SERIES_C, csv, station="C")
        data = manipcal.read_tracker_csv(csv, robot.n_joints, robot.lower, robot.upper)
    poses, stations = poses_from_data(data)
    perm = np.random.default_rng(seed).permutation(data.n)
    tr, te = np.sort(perm[:n_train]), np.sort(perm[n_train:])
    return Dataset(f"UR10 IPA series C ({n_train} train / {data.n - n_train} test)", robot, stations,
                   poses.subset(tr), poses.subset(te), data.p[tr], data.p[te])


def held_out_mm(model, x, poses: PoseSet, p_meas: np.ndarray) -> tuple[float, float]:
    """Mean and max distance error of a fitted model on poses [mm]."""
    p, _ = model.evaluate(x, poses, jacobian=False)
    e = np.linalg.norm(p - p_meas, axis=1) * 1e3
    return float(e.mean()), float(e.max())


def table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Plain-text table: ``columns`` are (key, header, format) triples; missing cells print '-'."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        line = []
        for key, _, fmt in columns:
            v = r.get(key)
            line.append("-" if v is None else (format(v, fmt) if fmt else str(v)))
        cells.append(line)
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    out = ["  ".join(c.ljust(w) for c, w in zip(cells[0], widths))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(line, widths)))
            for line in cells[1:]]
    return "\n".join(out)


def write_json(path: Path, obj) -> None:
    """Write ``obj`` as indented JSON, atomically (numpy scalars and arrays converted)."""
    def default(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(type(o))

    write_text_atomic(path, json.dumps(obj, indent=1, default=default) + "\n")


def section_parser(doc: str, sections, seeds_help: str, results: Path):
    """The argument parser of a benchmark script run by sections: ``--only``, ``--seeds``, ``--json``."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--only", default=",".join(sections), help="comma-separated sections: " + ",".join(sections))
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help=seeds_help)
    ap.add_argument("--json", type=Path, default=results)
    return ap


def run_sections(ap, only: str, sections, runners: dict, json_path: Path, targets, render=None) -> dict:
    """Run the chosen sections of a benchmark script, merging each into its JSON as it ends.

    Parameters
    ----------
    ap : argparse.ArgumentParser
        For the error on an unknown ``--only`` section.
    only : str
        Comma-separated section names.
    sections : sequence of str
        The script's sections.
    runners : dict
        Section name -> function returning the section's dict.
    json_path : Path
        The results JSON; sections already in it are kept unless run again.
    targets : callable
        ``targets(doc["sections"])`` -> the list of targets, recomputed after every section.
    render : callable, optional
        ``render(name, section)`` -> text printed after each section.

    Returns
    -------
    dict
        The document written: ``sections`` (each with wall time, load at start and end, git
        state, date, command), ``machine``, ``targets``.
    """
    names = [s.strip() for s in only.split(",") if s.strip()]
    unknown = sorted(set(names) - set(sections))
    if unknown:
        ap.error(f"--only: unknown section(s) {unknown}; expected {','.join(sections)}")
    doc = json.loads(json_path.read_text()) if json_path.is_file() else {}
    doc.setdefault("sections", {})
    info = machine()
    for name in names:
        print(f"[{time.strftime('%H:%M:%S')}] {name} (load {load()})", file=sys.stderr, flush=True)
        start, t0 = load(), time.perf_counter()
        sec = runners[name]()
        sec.update(wall_s=time.perf_counter() - t0, load_start=start, load_end=load(), git=info["git"],
                   date=time.strftime("%Y-%m-%d %H:%M:%S %Z"), command=info["command"])
        doc["sections"][name] = sec
        doc["machine"] = info
        doc["targets"] = targets(doc["sections"])
        write_json(json_path, doc)  # after every section: a long run keeps what it has
        if render is not None:
            print(render(name, sec) + "\n", flush=True)
    return doc
