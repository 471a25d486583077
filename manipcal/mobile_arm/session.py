"""The time-series session of a mobile manipulator: reader, writer, stations, odometry.

One row per log sample (a CSV with a header)::

    t, w1..wW, q1..qN, x, y, z          (or x1, y1, z1 .. xK, yK, zK)

* ``t`` [s], strictly increasing;
* ``w1..wW`` [rad], the wheel angles cumulative since the start, in the URDF's wheel order, with
  the sign of its joint axes (for the TIAGo: ``wheel_left_joint``, ``wheel_right_joint``);
* ``q1..qN``, the arm joints in the order and units of ``--urdf`` for a fixed arm [rad; m for a
  prismatic joint] (for the TIAGo: torso [m], then arm 1-7 [rad]);
* ``x, y, z`` [mm, tracker frame], blank on rows with no measurement.

A file is a session when it has ``t`` and ``w1`` columns (:func:`is_session`).

**Refused** (a :class:`~manipcal.errors.CalibrationError` naming file, row, column and what was
expected): a missing column, a cell of ``t``, ``w`` or ``q`` that is blank, not a number or not
finite (a blank wheel cell is a gap in the wheel log), ``t`` not increasing, a step of ``t``
longer than :data:`GAP_STEPS` median steps (a gap in the wheel log: the wheels turned unlogged),
a measurement row with some of its coordinates blank.

**Stations** are found from the data (:func:`find_stations`): the base is at rest where no wheel
turns by more than :data:`REST_TOL` between samples; a station is a stretch of rest that holds
measurements. Measurements taken while the base moves are flagged and left out (their rows are
reported; nothing is dropped from the file).
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.csvtable import read_table
from ..errors import CalibrationError

__all__ = ["SessionLog", "is_session", "read_session_csv", "read_wheel_log", "write_session_csv", "find_stations", "Stations",
           "REST_TOL", "GAP_STEPS"]

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

#: Largest wheel turn between two samples of a base at rest [rad]: 1e-4 rad is 0.01 mm of travel
#: on a 0.1 m wheel, far below any drive speed at 50 Hz (1 mm/s is 2e-4 rad a sample) and above
#: the one-count jitter of a 2^16-count wheel encoder (1e-4 rad).
REST_TOL = 1e-4
#: A step of ``t`` longer than this many median steps is a gap in the log: at 50 Hz, 0.2 s unlogged,
#: in which a base at 0.5 m/s drives 100 mm.
GAP_STEPS = 10.0

_POINT_RE = re.compile(r"^([xyz])(\d*)$")


@dataclass(frozen=True)
class SessionLog:
    """A session file, read and checked.

    Attributes
    ----------
    source : str
    t : ndarray, shape (T,) [s]
    w : ndarray, shape (T, W) [rad]
    q : ndarray, shape (T, N) [rad or m]
    p : ndarray, shape (T, K, 3) [m]
        Measured points, NaN on rows without a measurement.
    rows : ndarray of int, shape (T,)
        The file row of each sample (as the error messages count them).
    """

    source: str
    t: np.ndarray
    w: np.ndarray
    q: np.ndarray
    p: np.ndarray
    rows: np.ndarray

    @property
    def measured(self) -> np.ndarray:
        """Samples with a measurement, shape (T,) bool."""
        return np.all(np.isfinite(self.p.reshape(len(self.t), -1)), axis=1)

    @property
    def dphi(self) -> np.ndarray:
        """Wheel rotation during each sample, shape (T, W) [rad] (row 0: zero)."""
        return np.vstack([np.zeros((1, self.w.shape[1])), np.diff(self.w, axis=0)])

    @property
    def n_points(self) -> int:
        return self.p.shape[1]


def _header(path) -> list[str]:
    try:
        with open(path, encoding="utf-8-sig") as f:
            for line in f:
                if line.strip():
                    from ..io.csvtable import sniff_delimiter
                    return [c.strip() for c in line.strip().split(sniff_delimiter(line))]
    except (OSError, UnicodeDecodeError):
        return []
    return []


def is_session(path) -> bool:
    """Whether a CSV file is a mobile-manipulator session: its header has ``t`` and ``w1``."""
    h = _header(path)
    return "t" in h and "w1" in h


def _point_columns(header) -> list[tuple[str, str, str]]:
    """``[(x, y, z), ...]`` column names of the measured points, in order."""
    found = {}
    for name in header:
        m = _POINT_RE.match(name)
        if m:
            found.setdefault(m.group(2), {})[m.group(1)] = name
    if not found:
        return []
    keys = sorted(found, key=lambda k: int(k) if k else 0)
    out = []
    for k in keys:
        cols = found[k]
        if set(cols) != {"x", "y", "z"}:
            missing = sorted({"x", "y", "z"} - set(cols))
            raise CalibrationError(f"point {k or '1'}: columns {', '.join(c + k for c in missing)} missing "
                                   "(expected x, y, z or x1, y1, z1 .. xK, yK, zK [mm])")
        out.append((cols["x"], cols["y"], cols["z"]))
    return out


def _column(table, idx, name: str, what: str, blank_why: str) -> np.ndarray:
    """A column of numbers, every cell given (the table's error names row and column)."""
    k = idx[name]
    out = np.empty(len(table.cells))
    for i, (r, cells) in enumerate(zip(table.rows, table.cells)):
        cell = cells[k].strip() if k < len(cells) else ""
        if not cell:
            raise table.error(r, name, f"blank; {blank_why}")
        out[i] = table.number(r, name, cell, what)
    return out


def _time_and_wheels(table, wcols) -> tuple[np.ndarray, np.ndarray]:
    """``t`` and the wheel columns, checked (module docstring: increasing t, no gap)."""
    idx = {c: table.header.index(c) for c in table.header}
    rows = np.asarray(table.rows, dtype=int)
    t = _column(table, idx, "t", "a time [s]", "expected a time [s] on every row")
    w = np.stack([_column(table, idx, c, "a wheel angle [rad]", "a gap in the wheel log: expected a wheel angle "
                          "[rad] on every row") for c in wcols], axis=1)
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise table.error(int(rows[i]), "t", f"{t[i]:g} s after {t[i - 1]:g} s on row {rows[i - 1]}: expected t "
                          "increasing")
    med = float(np.median(dt)) if dt.size else 0.0
    gap = np.flatnonzero(dt > GAP_STEPS * med)
    if gap.size:
        i = int(gap[0]) + 1
        raise table.error(int(rows[i]), "t", f"{t[i]:g} s after {t[i - 1]:g} s on row {rows[i - 1]}: a gap in the "
                          f"wheel log ({dt[i - 1]:.3g} s, more than {GAP_STEPS:g} x the median step of {med:.3g} s); "
                          "expected the wheels logged throughout")
    return t, w


def read_wheel_log(path, n_wheels: int) -> tuple[np.ndarray, np.ndarray]:
    """The wheel log since the session's start (``t, w1..wW``; other columns ignored), checked as
    a session's (module docstring): ``t`` [s] (T,), ``w`` [rad] (T, W). What ``compensate`` reads
    for the base's current odometry: the base is where the log's last row puts it."""
    wcols = [f"w{i}" for i in range(1, n_wheels + 1)]
    expected = f"t [s], {wcols[0]}..{wcols[-1]} [rad] since the session's start"
    table = read_table(path, expected=f"a header row ({expected})", min_rows=1)
    table.require(["t", *wcols], expected)
    return _time_and_wheels(table, wcols)


def read_session_csv(path, n_wheels: int, n_joints: int) -> SessionLog:
    """Read and check a session file (module docstring).

    Parameters
    ----------
    path : path-like
    n_wheels, n_joints : int
        Of the robot (``w1..wW``, ``q1..qN``).

    Returns
    -------
    SessionLog

    Raises
    ------
    CalibrationError
        Naming the file, the row, the column and what was expected.
    """
    wcols = [f"w{i}" for i in range(1, n_wheels + 1)]
    qcols = [f"q{j}" for j in range(1, n_joints + 1)]
    expected = f"t [s], {wcols[0]}..{wcols[-1]} [rad], {qcols[0]}..{qcols[-1]} [rad; m prismatic], x, y, z [mm]"
    table = read_table(path, expected=f"a header row ({expected})", min_rows=2)
    table.require(["t", *wcols, *qcols], expected)
    try:
        pts = _point_columns(table.header)
    except CalibrationError as exc:
        raise CalibrationError(f"{table.source}: {exc}") from None
    if not pts:
        raise CalibrationError(f"{table.source}: no measurement columns; expected {expected}")
    idx = {c: table.header.index(c) for c in table.header}
    T = len(table.cells)
    rows = np.asarray(table.rows, dtype=int)
    t, w = _time_and_wheels(table, wcols)
    q = np.stack([_column(table, idx, c, "a joint value [rad; m prismatic]", "expected the arm joints on every row")
                  for c in qcols], axis=1)
    p = np.full((T, len(pts), 3), np.nan)
    for k, cols in enumerate(pts):
        for i, (r, cells) in enumerate(zip(table.rows, table.cells)):
            vals = [cells[idx[c]].strip() if idx[c] < len(cells) else "" for c in cols]
            given = [bool(v) for v in vals]
            if not any(given):
                continue
            if not all(given):
                c = cols[given.index(False)]
                raise table.error(r, c, f"blank while {', '.join(cc for cc, g in zip(cols, given) if g)} "
                                  "hold a measurement; expected all three coordinates [mm] or none")
            p[i, k] = [table.number(r, c, v, "a coordinate [mm]") for c, v in zip(cols, vals)]
    p *= 1e-3
    return SessionLog(table.source, t, w, q, p, rows)


def write_session_csv(path, t, w, q, p_m) -> None:
    """Write a session file atomically (:func:`manipcal.io.files.write_csv_atomic`).

    Parameters
    ----------
    t : ndarray, shape (T,) [s]
    w : ndarray, shape (T, W) [rad]
    q : ndarray, shape (T, N)
    p_m : ndarray, shape (T, 3) or (T, K, 3) [m], NaN where nothing was measured
    """
    from ..io.files import write_csv_atomic

    p_m = np.asarray(p_m, dtype=float)
    if p_m.ndim == 2:
        p_m = p_m[:, None, :]
    K = p_m.shape[1]
    names = ["x", "y", "z"] if K == 1 else [f"{c}{k}" for k in range(1, K + 1) for c in "xyz"]
    header = ["t", *[f"w{i}" for i in range(1, w.shape[1] + 1)], *[f"q{j}" for j in range(1, q.shape[1] + 1)], *names]
    rows = []
    for k in range(len(t)):
        pt = p_m[k].ravel() * 1e3
        cells = [f"{t[k]:.4f}", *[f"{v:.9f}" for v in w[k]], *[f"{v:.9f}" for v in q[k]]]
        cells += [""] * (3 * K) if not np.all(np.isfinite(pt)) else [f"{v:.5f}" for v in pt]
        rows.append(cells)
    write_csv_atomic(path, header, rows)


@dataclass(frozen=True)
class Stations:
    """Where the base stood while the tracker measured.

    Attributes
    ----------
    sample : ndarray of int, shape (N,)
        The measured samples at a station.
    station : ndarray of int, shape (N,)
        Their station, 0 .. K-1, in the order the base reached them.
    moving : ndarray of int, shape (M,)
        Measured samples taken while the base moved (flagged, left out).
    spans : list of (int, int)
        First and last sample of each station's rest.
    """

    sample: np.ndarray
    station: np.ndarray
    moving: np.ndarray
    spans: list

    @property
    def n(self) -> int:
        return len(self.spans)


def find_stations(session: SessionLog, rest_tol: float = REST_TOL) -> Stations:
    """Stations from the data: stretches of rest (no wheel turns by more than ``rest_tol`` [rad]
    between samples) that hold measurements (module docstring)."""
    step = np.max(np.abs(session.dphi), axis=1)
    rest = step <= rest_tol
    rest[0] = True
    # runs of rest: a new run starts where rest begins
    run = np.cumsum(np.concatenate([[1], (rest[1:] & ~rest[:-1]).astype(int)])) - 1
    meas = np.flatnonzero(session.measured)
    at_rest = meas[rest[meas]]
    moving = meas[~rest[meas]]
    if moving.size:
        log.warning("%s: %d measurement(s) taken while the base moved (rows %s%s): left out", session.source,
                    moving.size, ", ".join(str(r) for r in session.rows[moving][:5]), " ..." if moving.size > 5 else "")
    runs = np.unique(run[at_rest])
    station = np.searchsorted(runs, run[at_rest])
    spans = []
    for r in runs:
        k = np.flatnonzero((run == r) & rest)
        spans.append((int(k[0]), int(k[-1])))
    return Stations(at_rest, station, moving, spans)


def observations_from_log(mm, session: SessionLog, stations: Stations | None = None):
    """The model's input (:class:`manipcal.mobile_arm.problem.Observations`) from a session read
    by :func:`read_session_csv`: the measured rows at a station, their gravity moment computed
    on the robot's model. Only the first measured point of each row (``x, y, z``)."""
    from .problem import Observations
    stations = find_stations(session) if stations is None else stations
    s = stations.sample
    return Observations(session.q[s], s, session.dphi, mm.gravity_moment(session.q[s]), stations.station,
                        session.p[s, 0])
