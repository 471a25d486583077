"""A motion-capture export and a joint-state log into manipcal's several-points CSV.

Inputs (comma-separated, header required):

* **markers**: ``time`` [s] and three columns per marker, ``<name>_x, <name>_y, <name>_z``
  (``m1_x, m1_y, m1_z, m2_x, ...``), in the capture system's frame. The unit is named in the
  header (``m1_x_mm``, ``m1_x [mm]``, ``m1_x (m)``) or given by ``unit``; a blank (or ``nan``)
  marker was not seen in that frame. A marker blank on some but not all of its axes is an error.
* **joints**: ``time`` [s] and one column per joint [rad; m for a prismatic joint], in chain
  order (``q1..qN`` or the joint names; ``joints`` picks and orders columns by name).

Each marker frame gets the joint values linearly interpolated at its time between the two
joint samples around it, when they are at most ``max_gap_s`` apart (default: three times the
joint log's median sampling interval, so one lost sample is bridged and a pause in the log is
not); frames outside the joint log or across a longer gap are left out and counted.

Output: ``q1..qN, x1, y1, z1, ..., xK, yK, zK`` [rad or m; mm], blank where a marker was not
seen, written atomically (:func:`manipcal.io.files.write_csv_atomic`); frames with no marker seen are
left out and counted.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .csvtable import read_table
from ..errors import CalibrationError
from .files import write_csv_atomic
from .tracker import METRES_SUSPECT_MM, looks_like_metres

#: Coordinates declared in m with a value beyond this are millimetres (no capture volume is 50 m).
MILLIMETRES_SUSPECT_M = 50.0
#: Default bridging gap: this many median joint-sample intervals.
GAP_INTERVALS = 3.0

_UNIT_RE = re.compile(r"^(?P<base>.+?)\s*(?:_(?P<u1>mm|m)|\[(?P<u2>mm|m)\]|\((?P<u3>mm|m)\))$")
_AXIS_RE = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])$")


def _read(path):
    """The table (blank lines counted in its row numbers, as a spreadsheet shows them), its
    stripped data records and their row numbers, through manipcal's CSV core."""
    table = read_table(path, delimiter=",", decimal_comma=False, expected="a header row")
    return table, [[c.strip() for c in r] for r in table.cells], table.rows


def _number(table, k: int, col: str, cell: str, what: str, blank_ok: bool = False) -> float:
    """:meth:`manipcal.io.csvtable.Table.number`, with a blank (or ``nan``) cell read as NaN where
    ``blank_ok`` (a marker not seen)."""
    if blank_ok and (cell == "" or cell.lower() == "nan"):
        return np.nan
    return table.number(k, col, cell, what)


def _time_column(path, header: list[str]) -> int:
    names = [h.lower() for h in header]
    for t in ("time", "t", "timestamp", "time_s", "time [s]"):
        if t in names:
            return names.index(t)
    raise CalibrationError(f"{path}: no time column; expected a column 'time' [s], got {header}")


def read_markers(path, unit: str | None = None) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The marker table.

    Returns
    -------
    time : ndarray, shape (F,) [s]
    names : list of str
        Marker names, in column order.
    p : ndarray, shape (F, K, 3) [m]
        NaN where a marker was not seen.
    """
    table, rows, row_no = _read(path)
    header = table.header
    it = _time_column(path, header)
    markers: dict[str, dict[str, int]] = {}
    units: set[str] = set()
    for j, h in enumerate(header):
        if j == it:
            continue
        m = _UNIT_RE.match(h)
        base = h
        if m:
            base = m.group("base")
            units.add(m.group("u1") or m.group("u2") or m.group("u3"))
        a = _AXIS_RE.match(base)
        if not a:
            raise CalibrationError(f"{path}, column {h}: expected <marker>_x, _y or _z (e.g. m1_x, m1_x_mm)")
        markers.setdefault(a.group("name"), {})[a.group("axis")] = j
    if not markers:
        raise CalibrationError(f"{path}: no marker columns; expected m1_x, m1_y, m1_z, ...")
    for name, axes in markers.items():
        missing = [c for c in "xyz" if c not in axes]
        if missing:
            raise CalibrationError(f"{path}: marker {name!r} has no column {', '.join(name + '_' + c for c in missing)}; "
                                   "every marker needs x, y and z")
    if len(units) > 1:
        raise CalibrationError(f"{path}: the header names both mm and m; one unit for all markers")
    declared = units.pop() if units else None
    if unit is not None and declared is not None and unit != declared:
        raise CalibrationError(f"{path}: the header says {declared}, the option says {unit}")
    unit = unit or declared
    if unit not in ("mm", "m"):
        raise CalibrationError(f"{path}: the marker unit is not named; name it in the header (m1_x_mm) "
                               "or give --unit mm or --unit m")
    names = list(markers)
    t = np.array([_number(table, k, header[it], r[it], "a time in s") for k, r in zip(row_no, rows)])
    p = np.empty((len(rows), len(names), 3))
    for f, (k, r) in enumerate(zip(row_no, rows)):
        for i, name in enumerate(names):
            v = [_number(table, k, header[markers[name][c]], r[markers[name][c]], "a coordinate", blank_ok=True)
                 for c in "xyz"]
            if np.any(np.isnan(v)) and not np.all(np.isnan(v)):
                blank = [header[markers[name][c]] for c, x in zip("xyz", v) if np.isnan(x)]
                raise CalibrationError(f"{path}, row {k}: marker {name!r} is partly blank ({', '.join(blank)}); "
                                       "a marker not seen is blank on x, y and z")
            p[f, i] = v
    seen = p[~np.isnan(p)]
    if unit == "mm" and looks_like_metres(p):
        raise CalibrationError(f"{path}: the markers are said to be in mm but every coordinate is below "
                               f"{METRES_SUSPECT_MM:g} and spreads over less than {METRES_SUSPECT_MM:g}: "
                               "looks like metres (--unit m)")
    if seen.size and unit == "m" and np.abs(seen).max() > MILLIMETRES_SUSPECT_M:
        raise CalibrationError(f"{path}: the markers are said to be in m but a coordinate is "
                               f"{np.abs(seen).max():.6g}: looks like millimetres (--unit mm)")
    _check_increasing(path, t, row_no)
    return t, names, p * (1e-3 if unit == "mm" else 1.0)


def read_joint_states(path, joints: list[str] | None = None) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The joint log: time (M,) [s], joint names, q (M, n)."""
    table, rows, row_no = _read(path)
    header = table.header
    it = _time_column(path, header)
    cols = [j for j in range(len(header)) if j != it]
    if joints:
        missing = [n for n in joints if n not in header]
        if missing:
            raise CalibrationError(f"{path}: no joint column {missing}; columns: {header}")
        cols = [header.index(n) for n in joints]
    if not cols:
        raise CalibrationError(f"{path}: no joint columns beside the time")
    t = np.array([_number(table, k, header[it], r[it], "a time in s") for k, r in zip(row_no, rows)])
    q = np.array([[_number(table, k, header[j], r[j], "a joint value [rad or m]") for j in cols]
                  for k, r in zip(row_no, rows)])
    _check_increasing(path, t, row_no)
    return t, [header[j] for j in cols], q


def _check_increasing(path, t: np.ndarray, row_no) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        f = int(bad[0]) + 1
        raise CalibrationError(f"{path}, row {row_no[f]}: time {t[f]!r} is not after the row before ({t[f - 1]!r}); "
                               "expected increasing times")


def match_by_time(t_frames: np.ndarray, t_joints: np.ndarray, q: np.ndarray,
                  max_gap_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joint values at the frame times by linear interpolation (see the module docstring).

    Returns
    -------
    q_frames : ndarray, shape (F, n)
        NaN rows where no joint samples bracket the frame within ``max_gap_s``.
    ok : ndarray of bool, shape (F,)
    """
    if len(t_joints) < 2:
        raise CalibrationError("the joint log needs at least two samples to match times")
    gap = GAP_INTERVALS * float(np.median(np.diff(t_joints))) if max_gap_s is None else float(max_gap_s)
    i = np.searchsorted(t_joints, t_frames, side="right")   # t_joints[i-1] <= t < t_joints[i]
    exact = np.isin(t_frames, t_joints)
    lo, hi = np.clip(i - 1, 0, len(t_joints) - 1), np.clip(i, 0, len(t_joints) - 1)
    inside = (i >= 1) & (i < len(t_joints))
    ok = exact | (inside & (t_joints[hi] - t_joints[lo] <= gap))
    w = np.where(hi > lo, (t_frames - t_joints[lo]) / np.where(hi > lo, t_joints[hi] - t_joints[lo], 1.0), 0.0)
    out = q[lo] + w[:, None] * (q[hi] - q[lo])
    out[~ok] = np.nan
    return out, ok


def import_mocap(markers_csv, joints_csv, out_csv, *, unit: str | None = None, max_gap_s: float | None = None,
                 joints: list[str] | None = None) -> dict:
    """Read both tables, match them by time and write the several-points CSV.

    Parameters
    ----------
    markers_csv, joints_csv, out_csv : path-like
        ``out_csv`` may be neither input.
    unit : {"mm", "m"}, optional
        The markers' unit, when the header does not name it.
    max_gap_s : float, optional
        Longest joint-sample interval bridged [s].
    joints : list of str, optional
        Joint columns, in chain order (all but the time by default).

    Returns
    -------
    dict
        ``rows`` written, ``markers`` K, ``joints`` n, ``unmatched`` frames outside the joint log
        or a gap, ``unseen`` frames with no marker seen.
    """
    out = Path(out_csv)
    for src in (markers_csv, joints_csv):
        if Path(src).exists() and out.exists() and out.resolve() == Path(src).resolve():
            raise CalibrationError(f"{out}: the output would overwrite an input file")
    t, names, p = read_markers(markers_csv, unit)
    tj, _, q = read_joint_states(joints_csv, joints)
    qf, ok = match_by_time(t, tj, q, max_gap_s)
    seen = ~np.all(np.isnan(p[:, :, 0]), axis=1)
    keep = ok & seen
    if not keep.any():
        raise CalibrationError(f"{markers_csv}: no frame matches the joint log {joints_csv} in time "
                               f"(frames {t[0]:.6g}-{t[-1]:.6g} s, joints {tj[0]:.6g}-{tj[-1]:.6g} s)")
    n, K = q.shape[1], len(names)
    header = [f"q{j + 1}" for j in range(n)] + [f"{c}{k + 1}" for k in range(K) for c in "xyz"]
    rows = []
    for f in np.flatnonzero(keep):
        cells = [repr(float(v)) for v in qf[f]]
        for k in range(K):
            cells += [""] * 3 if np.isnan(p[f, k, 0]) else [f"{v * 1e3:.6f}" for v in p[f, k]]
        rows.append(cells)
    write_csv_atomic(out, header, rows)
    return {"rows": len(rows), "markers": K, "marker_names": names, "joints": n,
            "unmatched": int(np.sum(~ok)), "unseen": int(np.sum(ok & ~seen))}
