"""``calibrate`` on a measurement-layer CSV: read, fit on the training rows, score the held-out
rows per kind, write ``calibration.json`` and a short report.

The calibration file is the usual one (:class:`manipcal.calibration.Calibration`: the arm, its
effects and parameters; ``load_calibration`` and ``predict`` read it); the nuisance parameters
(marker offsets, planes, sockets) and the figures are in its ``info["measure"]``, which
:func:`predict_markers` reads.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..arm import ArmModel
from ..calibration import Calibration
from ..effects.base import PoseSet
from ..io import write_text_atomic
from ..pipeline import split_blocks
from .csvdata import read_measurement_csv
from .problem import Problem
from .search import geometry_arm, search_effects

#: Below this many rows no share is held out (as ``calibrate`` on tracker data).
HOLDOUT_MIN_ROWS = 100


def run_measure_calibrate(robot, data_path, out, *, seed: int = 0, test_fraction: float | None = None,
                          socket_distances=(), tool0=None, limit_tol=None, progress=None) -> dict:
    """Calibrate from a measurement-layer CSV (see :mod:`manipcal.measure.csvdata`).

    Parameters
    ----------
    robot : Robot
    data_path, out : path-like
        The CSV; the output folder (``calibration.json``, ``report.json``, ``report.md``).
    test_fraction : float, optional
        Share of the rows held out, in blocks of 10 consecutive rows (0.25; none below
        :data:`HOLDOUT_MIN_ROWS` rows).
    socket_distances : sequence of str
        ``"A,B,MM"`` known socket distances.
    tool0 : ndarray, shape (3,) [m], optional
        Start of the probe tip in the tip frame, for contacts.

    Returns
    -------
    dict
        The report (also written as ``report.json``).
    """
    say = progress or (lambda s: None)
    data = read_measurement_csv(data_path, robot, socket_distances, limit_tol)
    n_rows = int(sum(len(r) for r in data.rows))
    if test_fraction is None:
        test_fraction = 0.25 if n_rows >= HOLDOUT_MIN_ROWS else 0.0
    train, test = split_blocks(n_rows, test_fraction, seed)
    per_train = [np.flatnonzero(np.isin(i, train)) for i in data.index]
    per_test = [np.flatnonzero(np.isin(i, test)) for i in data.index]
    kinds = [m.kind for m in data.models]
    say(f"{n_rows} rows: " + ", ".join(f"{k} {len(r)}" for k, r in zip(kinds, data.rows))
        + f"; {len(test)} held out")
    arm = ArmModel(robot, data.stations, orientation=any(m.needs_rotation for m in data.models))
    prob = Problem(arm, tuple(m.subset(i) for m, i in zip(data.models, per_train)))
    res = search_effects(prob, tool0=tool0)
    for line in res.log:
        say(line)
    fitted = res.problem
    P = len(fitted.arm.space())
    errs_train = fitted.errors(res.z)
    held = {}
    if len(test):
        errs = fitted.on(tuple(m.subset(i) for m, i in zip(data.models, per_test))).errors(res.z)
        held = {k: {"mean_mm": float(e.mean() * 1e3), "max_mm": float(e.max() * 1e3), "n": int(e.size)}
                for k, e in zip(kinds, errs) if e.size}
    nuisance = {}
    for m, sl in zip(fitted.measurements, fitted.slices()):
        th = res.z[sl]
        if m.kind == "markers":
            nuisance["markers"] = th.reshape(-1, 3).tolist()
        elif m.kind == "plane":
            n, d = m.normals(th)
            nuisance["planes"] = {i: {"normal": n[j].tolist(), "offset_m": float(d[j])} for j, i in enumerate(m.ids)}
        elif m.kind == "socket":
            nuisance["sockets"] = {i: th[3 * j: 3 * j + 3].tolist() for j, i in enumerate(m.ids)}
    ident = res.ident
    with threadpool_limits(limits=1, user_api="blas"):   # small QRs, as in search_effects
        by_kind = identifiable_by_kind(fitted, res.z)
    report = {
        "data": str(data_path), "kinds": kinds, "rows": n_rows, "held_out_rows": int(len(test)),
        "points_per_pose": data.n_points, "named": res.named, "geometry": res.geometry[:5],
        "identifiable": int(ident.n_identifiable), "eliminated": ident.eliminated_names(),
        "unobservable_directions": _unobservable(fitted, res.z),
        "identifiable_by_kind": by_kind,
        "train_mean_mm": {k: float(e.mean() * 1e3) for k, e in zip(kinds, errs_train) if e.size},
        "held_out": held, "log": res.log,
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info = {"data": str(data_path), "measure": {**nuisance, "kinds": kinds, "held_out": held, "named": res.named}}
    Calibration(fitted.arm, res.z[:P], None, info).save(out / "calibration.json")
    write_text_atomic(out / "report.json", json.dumps(report, indent=1) + "\n")
    write_text_atomic(out / "report.md", _markdown(report))
    return report


def identifiable_by_kind(prob: Problem, z: np.ndarray) -> dict:
    """What each kind of data identifies on its own and all together: the number of identifiable
    parameters of the complete geometric error model (:func:`manipcal.measure.search.geometry_arm`,
    on top of the set-up and the nuisance parameters) and the directions held for want of data.

    Returns ``{kind: {"identifiable", "unobservable"}, ..., "together": {...}}``."""
    geo_arm = geometry_arm(prob.arm.with_effects(()))
    x = np.concatenate([z[: prob.arm.head_size], np.zeros(len(geo_arm.space()) - prob.arm.head_size)])
    out = {}
    parts = [(m.kind, (m,), [z[sl]]) for m, sl in zip(prob.measurements, prob.slices())]
    if len(parts) > 1:
        parts.append(("together", prob.measurements, [z[sl] for sl in prob.slices()]))
    for name, models, thetas in parts:
        p = Problem(geo_arm, tuple(models))
        zz = np.concatenate([x] + thetas)
        ident, _ = p.identify(zz)
        out[name] = {"identifiable": int(ident.n_identifiable), "unobservable": _unobservable(p, zz)}
    return out


def _unobservable(prob: Problem, z: np.ndarray) -> list[str]:
    """The directions :meth:`Problem.gauge` holds, by name."""
    out = [] if prob.scale_observable else ["the overall scale (no known length)"]
    if any(m.kind == "socket" for m in prob.measurements) and prob.yaw_direction(z) is not None:
        out.append("the turn about joint 1's axis (sockets)")
    return out


def _markdown(r: dict) -> str:
    lines = [f"# Calibration from {r['data']}", "",
             f"{r['rows']} rows ({', '.join(r['kinds'])}), {r['held_out_rows']} held out; "
             f"{r['identifiable']} identifiable parameters"
             + (f"; not observable from these data: {', '.join(r['unobservable_directions'])} "
                "(held at the URDF's)" if r["unobservable_directions"] else "") + ".", "",
             "| kind | train mean mm | held-out mean mm | held-out max mm |", "|---|---|---|---|"]
    for k in r["kinds"]:
        h = r["held_out"].get(k, {})
        lines.append(f"| {k} | {r['train_mean_mm'].get(k, float('nan')):.4f} | "
                     f"{h.get('mean_mm', float('nan')):.4f} | {h.get('max_mm', float('nan')):.4f} |")
    lines += ["", "What each kind of data identifies (the complete geometric error model on top of the set-up "
              "and the kinds' own parameters):", ""]
    lines += [f"- {k}: {v['identifiable']} parameters" + (f"; not seen: {', '.join(v['unobservable'])}"
                                                          if v["unobservable"] else "")
              for k, v in r["identifiable_by_kind"].items()]
    lines += ["", "Named effects: " + (", ".join(r["named"]) or "none"), "",
              "Geometry, largest single parameter's effect per joint (mm): "
              + ", ".join(f"joint {g['joint']} {g['largest_mm']:.3f}" for g in r["geometry"]), "",
              "The fit: geometry, then compliance candidates named by the nested F-test "
              "(manipcal.measure.search); the full diagnosis is not yet wired to these data.", ""]
    return "\n".join(lines)


def predict_markers(cal: Calibration, q, station=None) -> np.ndarray:
    """Every marker of a marker calibration at the joint values q, shape (N, K, 3) [m, tracker].

    p_k = p + R o_k with the arm's tool point p and tip orientation R and the fitted offsets o_k
    (``cal.info["measure"]["markers"]``)."""
    offsets = np.asarray(cal.info.get("measure", {}).get("markers", []), dtype=float)
    if offsets.size == 0:
        from ..errors import CalibrationError
        raise CalibrationError("this calibration has no marker offsets (it was not fitted on several points)")
    poses: PoseSet = cal.poses(q, station)
    p, _ = cal.model.evaluate(cal.x, poses, jacobian=False)
    R, _ = cal.model.evaluate_orientation(cal.x, poses, jacobian=False)
    return p[:, None, :] + np.einsum("nij,kj->nki", R, offsets)
