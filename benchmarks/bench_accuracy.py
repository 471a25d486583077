"""Held-out accuracy of the diagnosis ladder (nominal / geometry / selected) against the noise floor.

Simulated iiwa scenarios (:data:`bench_common.SCENARIOS`) and, when /work/shared is present,
the real UR10 of the IPA data set (series C, 300 random training poses, the rest held out).
Every model is fitted on the training poses only; the figures are mean and max 3-D distance
errors on the held-out poses [mm].
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import time

from manipcal.diagnosis.search import diagnose


def ladder(ds: bc.Dataset, seed: int = 0) -> dict:
    """Diagnose on the training part of ``ds``; score nominal, geometry and the selected model."""
    t0 = time.perf_counter()
    diag = diagnose(ds.robot, ds.poses_train, ds.p_train, ds.stations, seed=seed)
    wall = time.perf_counter() - t0
    row = {"data": ds.name, "n_train": ds.poses_train.n, "n_test": ds.poses_test.n,
           "selected": diag.selected.name, "diagnosis_s": wall,
           "noise_floor_mm": ds.noise_floor_mm(),
           "findings": [f"{f['effect']}@{f['joint']}" for f in diag.findings
                        if f["effect"] not in ("geometry", "joint_offset")]}
    by_name = {"nominal": diag.steps[0],
               "geometry": next((s for s in diag.steps if s.name == "geometry"), None),
               "selected": diag.selected}
    for key, step in by_name.items():
        if step is None:
            continue
        mean, mx = bc.held_out_mm(step.model, step.x, ds.poses_test, ds.p_test)
        row[f"{key}_mean_mm"], row[f"{key}_max_mm"] = mean, mx
        row[f"{key}_n_params"] = int(step.free.sum())
    return row


def bench_accuracy(n_train: int = 800, n_test: int = 400, seed: int = 0, real: bool = True) -> dict:
    """The ladder on every simulated scenario and on the real UR10 (skipped without the data)."""
    robot = bc.iiwa()
    rows = [ladder(bc.simulated(name, n_train, n_test, seed, robot), seed) for name in bc.SCENARIOS]
    out = {"rows": rows, "load": bc.load()}
    if real:
        ds = bc.ur10_series_c(300, seed)
        if ds is None:
            out["ur10_skipped"] = f"real UR10 data not found ({bc.IPA_SERIES_C.resolve()}): skipped"
        else:
            rows.append(ladder(ds, seed))
    return out
