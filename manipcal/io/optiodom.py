"""Reader for the OptiOdom session layout (Sousa et al. 2022, github.com/sousarbarb/optiodom).

A session folder ``ID/`` holds ``ID_metadata.csv`` and ``ID_run-NN.csv``. The metadata file is
``key, value, value, ...`` rows (trailing empty cells are padding)::

    type  , diff | tricyc | omni3 | omni4
    ngear , gear ratio
    encRes, encoder counts per motor turn
    Li    , wheelbase (diff) or centre-to-wheel distance (omni3) [m]; two values for omni4
    Di    , wheel diameters [m], one per wheel, in tick-column order
    N     , number of runs
    L     , square side [m] (square sessions only)

A run file has no header; each row is ``t [s], x [m], y [m], theta [rad], ticks...`` with the
ground truth in the motion-capture frame (theta unwrapped) and the encoder ticks counted during
the cycle that ends at ``t``, one column per wheel (differential: right, then left).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .csvtable import read_table, sniff_delimiter
from ..errors import CalibrationError

__all__ = ["Run", "Session", "read_session", "read_run", "ticks_per_rad"]

#: Number of tick columns per drive type (``None``: taken from the number of diameters).
_KNOWN_TYPES = {"diff": 2, "tricyc": 2, "omni3": 3, "omni4": 4}
_RUN_RE = re.compile(r"_run-(\d+)\.csv$")

#: Largest plausible lengths in the metadata [m], by key: a wheel diameter (the largest AGV
#: wheels are well under 1 m), a wheelbase (a few metres at most) and a square side (UMBmark's
#: squares are 4 m). Each is far below the same length written in millimetres (84 mm wheels ->
#: 84, a 0.2 m wheelbase -> 200), so a value above it is taken as a unit slip, not as a robot.
MAX_METRES = {"Di": 5.0, "Li": 10.0, "L": 50.0}


@dataclass(frozen=True)
class Run:
    """One run of a session.

    Attributes
    ----------
    name : str
        ``"run-01"``.
    t : ndarray, shape (T,) [s]
        Sample times, strictly increasing.
    pose : ndarray, shape (T, 3) [m, m, rad]
        Ground-truth x, y, theta of the base in the motion-capture frame (theta unwrapped).
    ticks : ndarray, shape (T, n_wheels) [ticks/cycle]
        Encoder ticks counted during the cycle ending at ``t[k]``, in file order
        (differential: right, left). Row 0 is normally zero.
    """

    name: str
    t: np.ndarray
    pose: np.ndarray
    ticks: np.ndarray

    @property
    def n_wheels(self) -> int:
        return self.ticks.shape[1]


@dataclass(frozen=True)
class Session:
    """A session: the robot's nominal description from the metadata and its runs.

    Attributes
    ----------
    path : Path
        The session folder.
    id : str
        Session id (folder name, e.g. ``"230620202317"``).
    kind : str
        Drive type from the metadata (``"diff"``, ``"omni3"``, ...).
    metadata : dict of str to tuple of str
        Raw metadata: key -> the non-empty cells after the key, as written.
    gear_ratio : float
        ``ngear``, motor turns per wheel turn.
    enc_res : float
        ``encRes``, encoder counts per motor turn.
    wheel_diameters_m : ndarray, shape (n_wheels,) [m]
        Nominal wheel diameters in tick-column order.
    wheelbase_m : float [m]
        Nominal wheelbase (diff) or centre-to-wheel distance (omni3); first ``Li`` value.
    side_m : float or None [m]
        Square side ``L`` when given.
    runs : list of Run
        In run-number order.
    """

    path: Path
    id: str
    kind: str
    metadata: dict
    gear_ratio: float
    enc_res: float
    wheel_diameters_m: np.ndarray
    wheelbase_m: float
    side_m: float | None
    runs: list = field(default_factory=list)

    @property
    def n_wheels(self) -> int:
        return len(self.wheel_diameters_m)

    @property
    def ticks_per_rad(self) -> float:
        """Encoder ticks per radian of wheel rotation, ``ngear * encRes / (2 pi)``."""
        return ticks_per_rad(self.gear_ratio, self.enc_res)


def ticks_per_rad(gear_ratio: float, enc_res: float) -> float:
    """Ticks per wheel radian for a gear ratio and an encoder resolution (counts/motor turn)."""
    return float(gear_ratio) * float(enc_res) / (2.0 * np.pi)


def _check_commas(table, row_no: int, cells) -> None:
    """A row whose cells hold ``;`` or tabs: the file has another separator than the layout's
    ``,`` (a spreadsheet's export, perhaps with decimal commas); say so, not that its keys or
    columns are missing."""
    line = ",".join(cells)
    if (sep := sniff_delimiter(line.replace(",", ""))) != ",":
        raise table.error(row_no, None, f"{line.strip()!r} is separated by {sep!r}; the OptiOdom files are "
                                        "','-separated (no header, '.' as decimal mark): write them with ','")


def _read_metadata(path: Path) -> dict:
    if not path.is_file():
        raise CalibrationError(f"{path}: metadata file missing (expected ID_metadata.csv)")
    table = read_table(path, header=False, delimiter=",", decimal_comma=False, ragged=True,
                       expected="key,value rows (type, ngear, encRes, Li, Di, N)")
    meta: dict[str, tuple[str, ...]] = {}
    for row_no, row in zip(table.rows, table.cells):
        _check_commas(table, row_no, row)
        cells = [c.strip() for c in row]
        if not cells or not cells[0]:
            continue
        key = cells[0]
        if key in meta:
            raise table.error(row_no, 1, f"key {key!r} repeated")
        meta[key] = tuple(c for c in cells[1:] if c)
    return meta


def _meta_floats(path: Path, meta: dict, key: str, *, required: bool, n: int | None = None):
    vals = meta.get(key, ())
    if not vals:
        if required:
            raise CalibrationError(f"{path}: metadata key {key!r} missing or empty")
        return None
    out = []
    for j, v in enumerate(vals, start=2):
        try:
            f = float(v)
        except ValueError:
            raise CalibrationError(
                f"{path}: key {key!r}, column {j}: expected a number, got {v!r}") from None
        if not np.isfinite(f) or f <= 0:
            raise CalibrationError(
                f"{path}: key {key!r}, column {j}: expected a positive number, got {v!r}")
        out.append(f)
    if n is not None and len(out) != n:
        raise CalibrationError(f"{path}: key {key!r}: expected {n} values, got {len(out)}")
    return out


def read_run(path: str | Path, n_wheels: int) -> Run:
    """Read one ``ID_run-NN.csv`` file.

    Parameters
    ----------
    path : path-like
    n_wheels : int
        Expected number of tick columns.

    Returns
    -------
    Run

    Raises
    ------
    CalibrationError
        Wrong column count, a non-numeric or non-finite cell, or non-increasing time; the
        message names the file, the 1-based row and column.
    """
    path = Path(path)
    ncol = 4 + n_wheels
    table = read_table(path, header=False, delimiter=",", decimal_comma=False, ragged=True, min_rows=0,
                       expected=f"rows of t, x, y, theta and {n_wheels} tick columns")
    for row_no, cells in zip(table.rows, table.cells):
        _check_commas(table, row_no, cells)
        if len(cells) != ncol:   # trailing empty cells are already dropped
            raise table.error(row_no, None, f"expected {ncol} columns (t, x, y, theta and "
                                            f"{n_wheels} tick columns), got {len(cells)}")
    names = ["a time [s]", "x [m]", "y [m]", "theta [rad]"] + [f"wheel {i} ticks" for i in range(1, n_wheels + 1)]
    a = np.column_stack([table.numbers(j, what) for j, what in enumerate(names, start=1)]) if len(table) else \
        np.zeros((0, ncol))
    back = np.flatnonzero(np.diff(a[:, 0]) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise table.error(table.rows[k], 1, f"time {a[k, 0]} s does not increase "
                                            f"(previous row {a[k - 1, 0]} s)")
    if len(a) < 2:
        raise CalibrationError(f"{path}: expected at least 2 data rows, got {len(a)}")
    m = _RUN_RE.search(path.name)
    name = f"run-{m.group(1)}" if m else path.stem
    return Run(name=name, t=a[:, 0].copy(), pose=a[:, 1:4].copy(), ticks=a[:, 4:].copy())


def read_session(path: str | Path) -> Session:
    """Read an OptiOdom session folder.

    Parameters
    ----------
    path : path-like
        The folder ``ID/`` containing ``ID_metadata.csv`` and ``ID_run-NN.csv``.

    Returns
    -------
    Session

    Raises
    ------
    CalibrationError
        Missing folder or files, bad metadata values, a run count different from ``N``, or a
        malformed run file.
    """
    path = Path(path)
    if not path.is_dir():
        raise CalibrationError(f"{path}: not a session folder")
    sid = path.name
    meta_path = path / f"{sid}_metadata.csv"
    meta = _read_metadata(meta_path)
    kind = (meta.get("type") or ("",))[0]
    if not kind:
        raise CalibrationError(f"{meta_path}: metadata key 'type' missing or empty")
    if kind not in _KNOWN_TYPES:
        raise CalibrationError(
            f"{meta_path}: key 'type': expected one of {sorted(_KNOWN_TYPES)}, got {kind!r}")
    gear = _meta_floats(meta_path, meta, "ngear", required=True, n=1)[0]
    enc = _meta_floats(meta_path, meta, "encRes", required=True, n=1)[0]
    li = _meta_floats(meta_path, meta, "Li", required=True)
    diam = _meta_floats(meta_path, meta, "Di", required=True)
    n_wheels = _KNOWN_TYPES[kind]
    if kind != "tricyc" and len(diam) != n_wheels:
        raise CalibrationError(
            f"{meta_path}: key 'Di': expected {n_wheels} diameters for type {kind!r}, "
            f"got {len(diam)}")
    side = _meta_floats(meta_path, meta, "L", required=False, n=1)
    for key, values in (("Di", diam), ("Li", li), ("L", side or ())):
        big = [v for v in values if v > MAX_METRES[key]]
        if big:
            raise CalibrationError(f"{meta_path}: key {key!r}: {big[0]:g} is more than {MAX_METRES[key]:g} m, "
                                   "larger than any such length of a wheeled base: looks like millimetres; "
                                   "the format wants metres")
    n_runs = meta.get("N", ())
    files = sorted(path.glob(f"{sid}_run-*.csv"),
                   key=lambda p: int(_RUN_RE.search(p.name).group(1)) if _RUN_RE.search(p.name) else 0)
    if not files:
        raise CalibrationError(f"{path}: no run files {sid}_run-NN.csv")
    if n_runs:
        try:
            n_float = float(n_runs[0])
        except ValueError:
            n_float = math.nan
        if not (math.isfinite(n_float) and n_float == int(n_float) and n_float >= 1):   # inf, 2.5, 0: no run count
            raise CalibrationError(
                f"{meta_path}: key 'N', column 2: expected a whole number of runs (1 or more), got {n_runs[0]!r}")
        n_expected = int(n_float)
        if n_expected != len(files):
            raise CalibrationError(
                f"{path}: metadata says N={n_expected} runs, found {len(files)} run files")
    runs = [read_run(f, n_wheels) for f in files]
    return Session(path=path, id=sid, kind=kind, metadata=meta, gear_ratio=gear, enc_res=enc,
                   wheel_diameters_m=np.asarray(diam, dtype=float), wheelbase_m=float(li[0]),
                   side_m=None if side is None else float(side[0]), runs=runs)
