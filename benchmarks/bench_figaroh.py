"""manipcal's geometric calibration and FIGAROH's side by side, on the same training poses.

For each data set (real UR10 series C: 300 random training poses, the rest held out; simulated
iiwa, geometry only) and each FIGAROH model (``full_params``: 6 parameters per joint;
``joint_offset``: one per joint), with base frame and marker estimated by both tools:

* manipcal: ``calibrate_model`` of the nominal model (registration + tool), then of the model
  with the chosen effects, as ``python -m manipcal calibrate --effects geometry`` does
  (``full_params`` <-> ``geometry``: joint offsets + the identifiable error-frame components;
  ``joint_offset`` <-> ``joint_offset``: every identifiable joint offset). Timed from the
  measured arrays to the fitted vector: parameter selection + fits.
* FIGAROH: ``benchmarks/figaroh_compare.py`` in FIGAROH's own interpreter (a subprocess), fed
  an ``.npz`` with the same arrays; its ``fit_wall_s`` covers ``initialize()`` (CSV read,
  parameter selection) + ``solve()`` (LM and its report), i.e. the same span.

Both are scored on the same held-out poses: mean and max 3-D distance error [mm].
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from manipcal.arm.model import ArmModel
from manipcal.diagnosis.search import geometry_effects
from manipcal.effects import JointOffset
from manipcal.arm.fitting import calibrate_model

DRIVER = Path(__file__).resolve().parent / "figaroh_compare.py"
MODES = ("full_params", "joint_offset")
#: Both tools minimise the same sum of squared position errors; held-out means that differ by
#: less than this [mm] (10 nm) are the solvers' stopping tolerances, 3 orders below the
#: 0.01 mm tracker noise, and count as equal.
SAME_MM = 1e-5
#: manipcal's effects for each FIGAROH calibration level.
MANIPCAL_EFFECTS = {"full_params": "geometry", "joint_offset": "joint_offset"}


def manipcal_fit(ds: bc.Dataset, mode: str) -> dict:
    """manipcal's calibration of ``ds``'s training poses with the model matching ``mode``."""
    robot, poses, p = ds.robot, ds.poses_train, ds.p_train
    t0 = time.perf_counter()
    nominal = ArmModel(robot, ds.stations, ())
    x0, _, _ = calibrate_model(nominal, poses, p)
    if mode == "full_params":
        effects = geometry_effects(nominal, poses, x0)
    else:
        effects = [JointOffset(j) for j in range(1, robot.n_joints + 1)]
    model = nominal.with_effects(effects)
    x_start = np.concatenate([x0, np.zeros(len(model.space()) - len(x0))])
    x, fit, ident = calibrate_model(model, poses, p, x_start)
    wall = time.perf_counter() - t0
    mean, mx = bc.held_out_mm(model, x, ds.poses_test, ds.p_test)
    return {"tool": "manipcal", "mode": mode, "effects": MANIPCAL_EFFECTS[mode], "status": "ok",
            "n_params": int(ident.n_identifiable), "train_rms_mm": float(np.sqrt(fit.rss / poses.n) * 1e3),
            "test_mean_mm": mean, "test_max_mm": mx, "fit_wall_s": wall, "lm_iterations": int(fit.n_iter)}


def _inputs_npz(ds: bc.Dataset, mode: str, path: Path) -> None:
    """The driver's input file: the nominal URDF, the tip, the same train / test arrays."""
    np.savez(path, urdf_path=str(Path(ds.robot.urdf_path).resolve()), tip_frame=ds.robot.tip,
             q_train=ds.poses_train.q, p_train=ds.p_train, q_test=ds.poses_test.q, p_test=ds.p_test,
             mode=mode)


def figaroh_fit(ds: bc.Dataset, mode: str, estimation: str = "excitation", timeout_s: float = 1800) -> dict:
    """FIGAROH on the same arrays, through its driver in FIGAROH's interpreter.

    Returns the driver's JSON record (``status``, ``error``, ``note``...) plus
    ``subprocess_wall_s``; ``status`` is ``"not run"`` with the reason when FIGAROH's
    interpreter is missing or the driver produced no record.
    """
    base = {"tool": "figaroh", "mode": mode, "estimation": estimation}
    if not bc.FIGAROH_PYTHON.is_file():
        return {**base, "status": "not run",
                "error": f"no FIGAROH interpreter at {bc.FIGAROH_PYTHON}: create it as benchmarks/FIGAROH.md "
                         "says (python -m venv /tmp/figaroh-venv; /tmp/figaroh-venv/bin/pip install figaroh) "
                         "or set FIGAROH_PYTHON"}
    with tempfile.TemporaryDirectory(prefix="bench_figaroh_") as tmp:
        npz, out = Path(tmp) / "in.npz", Path(tmp) / "out.json"
        _inputs_npz(ds, mode, npz)
        cmd = [str(bc.FIGAROH_PYTHON), str(DRIVER), "--npz", str(npz), "--json", str(out),
               "--estimation", estimation]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {**base, "status": "not run", "error": f"driver timed out after {timeout_s:.0f} s"}
        wall = time.perf_counter() - t0
        if not out.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            return {**base, "status": "not run", "error": f"driver exited {proc.returncode} without a record: {tail}"}
        rec = json.loads(out.read_text())
    rec.update(base)
    rec["subprocess_wall_s"] = wall
    return rec


def datasets(seed: int = 0) -> tuple[list[bc.Dataset], list[str]]:
    """The data sets of the comparison, and why any is missing."""
    out, skipped = [], []
    ur10 = bc.ur10_series_c(300, seed)
    if ur10 is None:
        skipped.append(f"real UR10 data not found ({bc.IPA_SERIES_C.resolve()}): UR10 comparison skipped")
    else:
        out.append(ur10)
    out.append(bc.simulated("geometry", 300, 300, seed))
    return out, skipped


def bench_figaroh(quick: bool = False, seed: int = 0) -> dict:
    """Both tools, every data set and mode; FIGAROH's own default selection too (full mode).

    ``quick``: FIGAROH's ``excitation`` selection on ``full_params`` takes minutes on the real
    UR10 (its backward elimination refits on finite differences), so the quick run keeps
    ``joint_offset`` on both data sets and ``full_params`` on the simulation only.
    """
    sets, skipped = datasets(seed)
    rows = []
    for ds in sets:
        for mode in MODES:
            real = ds.p_true_test is None
            m = manipcal_fit(ds, mode)
            m["data"] = ds.name
            m["noise_floor_mm"] = ds.noise_floor_mm()
            rows.append(m)
            runs = [] if (quick and real and mode == "full_params") else ["excitation"]
            if mode == "full_params" and not quick:
                runs.append("structural")  # FIGAROH's out-of-the-box selection
            for est in runs:
                f = figaroh_fit(ds, mode, est)
                f["data"] = ds.name
                f["noise_floor_mm"] = ds.noise_floor_mm()
                rows.append(f)
            if not runs:
                rows.append({"tool": "figaroh", "mode": mode, "data": ds.name, "estimation": "excitation",
                             "status": "skipped (--quick)",
                             "error": "FIGAROH full_params/excitation on 300 real poses takes minutes"})
    return {"rows": rows, "skipped": skipped, "load": bc.load(), "targets": targets(rows)}


def targets(rows: list[dict]) -> list[dict]:
    """Per data set and mode: is manipcal at least as accurate as FIGAROH (default driver
    selection, ``excitation``) and faster?"""
    out = []
    for m in [r for r in rows if r["tool"] == "manipcal"]:
        f = next((r for r in rows if r["tool"] == "figaroh" and r["data"] == m["data"]
                  and r["mode"] == m["mode"] and r.get("estimation") == "excitation"), None)
        if f is None or f.get("status") != "ok":
            out.append({"data": m["data"], "mode": m["mode"], "compared": False,
                        "why": "no FIGAROH run" if f is None else f"{f.get('status')}: {f.get('error')}"})
            continue
        out.append({"data": m["data"], "mode": m["mode"], "compared": True,
                    "manipcal_test_mean_mm": m["test_mean_mm"], "figaroh_test_mean_mm": f["test_mean_mm"],
                    "accuracy_diff_um": (m["test_mean_mm"] - f["test_mean_mm"]) * 1e3,
                    "as_accurate": bool(m["test_mean_mm"] <= f["test_mean_mm"] + SAME_MM),
                    "manipcal_fit_s": m["fit_wall_s"], "figaroh_fit_s": f["fit_wall_s"],
                    "speedup": f["fit_wall_s"] / m["fit_wall_s"],
                    "faster": bool(m["fit_wall_s"] < f["fit_wall_s"])})
    return out


def bench_ur10_splits(seeds=(0, 1, 2, 3, 4), mode: str = "full_params", estimation: str = "excitation") -> dict:
    """manipcal vs FIGAROH on several random 300-pose training draws of the real UR10 series C.

    One draw cannot tell a systematic accuracy difference of a micrometre from the luck of the
    draw; this repeats the comparison of :func:`bench_figaroh` per seed of the draw.
    """
    rows = []
    for seed in seeds:
        ds = bc.ur10_series_c(300, seed)
        if ds is None:
            return {"rows": [], "skipped": f"real UR10 data not found ({bc.IPA_SERIES_C.resolve()})"}
        m = manipcal_fit(ds, mode)
        f = figaroh_fit(ds, mode, estimation)
        row = {"seed": seed, "manipcal_test_mean_mm": m["test_mean_mm"], "manipcal_n_params": m["n_params"],
               "manipcal_fit_s": m["fit_wall_s"], "figaroh_status": f.get("status"),
               "figaroh_test_mean_mm": f.get("test_mean_mm"), "figaroh_n_params": f.get("n_params"),
               "figaroh_fit_s": f.get("fit_wall_s"), "load": bc.load()}
        if f.get("status") == "ok":
            row["diff_um"] = (m["test_mean_mm"] - f["test_mean_mm"]) * 1e3
        rows.append(row)
    diffs = [r["diff_um"] for r in rows if "diff_um" in r]
    return {"mode": mode, "estimation": estimation, "rows": rows,
            "mean_diff_um": float(np.mean(diffs)) if diffs else None,
            "manipcal_as_accurate": sum(d <= SAME_MM * 1e3 for d in diffs), "compared": len(diffs)}
