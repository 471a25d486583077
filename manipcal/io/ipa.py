"""Import the IPA UR10 laser-tracker data set into manipcal's canonical tracker CSV.

The data set (Landgraf et al., CASE 2021, github.com/christianlandgraf/ipa-robot-accuracy, MIT)
holds four series of a UR10 measured with a Leica laser tracker and a T-Mac 6-DOF probe. Each
``Series_X/measurements_*.csv`` is ``;``-separated with ``,`` as decimal mark and has the columns

``Timestamp``; ``Goal x/y/z`` [m] and ``Goal roll/pitch/yaw`` [rad] (commanded T-Mac pose in the
robot base); the six UR joint angles [rad]; ``measurement_temperature`` [deg C]; the measured
T-Mac pose in the tracker frame, ``measurement_x/y/z`` [mm] and ``measurement_rx/ry/rz`` [deg],
each followed by ``measurement_std_*`` in series B, C and D (absent in series A).

The canonical tracker CSV (read by :mod:`manipcal.io.tracker`) has one row per pose:
``q1..q6`` [rad], ``x,y,z`` [mm, tracker frame], ``rx,ry,rz`` [deg, probe orientation in the
tracker frame, intrinsic XYZ Euler: R = Rx(rx) Ry(ry) Rz(rz)], ``temp_c`` [deg C], ``station``
(text), then the extra columns ``source_row`` (1-based data row of the IPA file),
``goal_x,goal_y,goal_z`` [mm, base frame], ``goal_roll,goal_pitch,goal_yaw`` [deg, ROS
roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)] and, when the IPA file has them,
``std_x,std_y,std_z`` [mm] and ``std_rx,std_ry,std_rz`` [deg], and ``timestamp``
(``YYYYmmddHHMMSS`` local time) when every row has a full one (series A only: series B-D store
the stamp as ``2,02011E+13``, truncated by a spreadsheet to six digits).

The IPA orientation convention was checked against the data (``research/ipa_explore.py``,
``docs/ipa_notes.md``): ``measurement_rx/ry/rz`` are intrinsic XYZ Euler angles, the canonical
convention, so they are copied unchanged. Note for registration: the measured T-Mac point lies
~93 mm along the ``tool0`` z axis of the nominal UR10, not at the commanded TCP's 109 mm.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .csvtable import read_table
from ..errors import CalibrationError
from .files import write_csv_atomic

#: UR joint names in the order of q1..q6 (the order of the example-robot-data ``ur10_robot.urdf``).
IPA_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
_GOAL = ("Goal x", "Goal y", "Goal z", "Goal roll", "Goal pitch", "Goal yaw")
_MEAS_POS = ("measurement_x", "measurement_y", "measurement_z")
_MEAS_ROT = ("measurement_rx", "measurement_ry", "measurement_rz")
_STD_POS = ("measurement_std_x", "measurement_std_y", "measurement_std_z")
_STD_ROT = ("measurement_std_rx", "measurement_std_ry", "measurement_std_rz")
_TEMP = "measurement_temperature"
_TIMESTAMP = "Timestamp"

#: Columns an IPA measurement file must have (the std columns are optional: series A lacks them).
REQUIRED_COLUMNS = (_TIMESTAMP,) + _GOAL + IPA_JOINTS + (_TEMP,) + _MEAS_POS + _MEAS_ROT

#: Euler sequence of ``measurement_rx/ry/rz`` in scipy notation (upper case = intrinsic), as
#: verified on series B and C: R = Rx(rx) Ry(ry) Rz(rz).
IPA_EULER = "XYZ"
#: Euler sequence of the canonical ``rx, ry, rz`` columns.
CANONICAL_EULER = "XYZ"

CANONICAL_COLUMNS = (
    "q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z", "rx", "ry", "rz", "temp_c", "station",
)
_EXTRA_GOAL = ("goal_x", "goal_y", "goal_z", "goal_roll", "goal_pitch", "goal_yaw")
_EXTRA_STD = ("std_x", "std_y", "std_z", "std_rx", "std_ry", "std_rz")

#: Measurement file name -> series letter, for files taken out of their ``Series_X`` folder.
SERIES_OF_FILE = {
    "measurements_grid": "A",
    "measurements_joint_configurations": "B",
    "measurements_random_poses": "C",
    "measurements_iso_cubes": "D",
}
#: Measurement file of each series inside the data set's folder (the inverse of SERIES_OF_FILE).
SERIES_FILES = {series: f"Series_{series}/{stem}.csv" for stem, series in SERIES_OF_FILE.items()}
_FULL_STAMP_RE = re.compile(r"\d{14}")
_SERIES_RE = re.compile(r"series[_\- ]?([A-Za-z])(?![A-Za-z])", re.IGNORECASE)

#: Significant digits written to the canonical CSV: 15 reproduce every IPA value (at most
#: 15 significant digits, bar a few float-noise tails like ``-59,69836700000001``) exactly
#: through the m <-> mm and rad <-> deg conversions, and hide the conversion round-off.
_DIGITS = 15


@dataclass(frozen=True)
class IpaMeasurements:
    """One IPA measurement file, in SI units.

    Attributes
    ----------
    path : Path
        The file read.
    source_rows : ndarray of int, shape (n,)
        1-based data row of each pose in the file (header excluded).
    timestamp : list of str, length n
        ``Timestamp`` cells as written (series B-D store them as ``2,02011E+13``: truncated).
    q : ndarray, shape (n, 6) [rad]
        Joint angles, ``IPA_JOINTS`` order.
    goal_position_in_base : ndarray, shape (n, 3) [m]
        Commanded T-Mac position in the robot base frame.
    goal_rpy_in_base : ndarray, shape (n, 3) [rad]
        Commanded T-Mac orientation, ROS roll-pitch-yaw R = Rz(yaw) Ry(pitch) Rx(roll) (checked
        against the nominal forward kinematics: 0.01 deg rms from one constant rotation).
    temperature_c : ndarray, shape (n,) [deg C]
    probe_position_in_tracker : ndarray, shape (n, 3) [m]
        Measured T-Mac position in the tracker frame.
    probe_euler_in_tracker : ndarray, shape (n, 3) [rad]
        Measured T-Mac orientation, ``IPA_EULER`` sequence.
    position_std : ndarray, shape (n, 3) [m], or None
    euler_std : ndarray, shape (n, 3) [rad], or None
        Per-axis standard deviations reported by the tracker, None when the file has none.
    """

    path: Path
    source_rows: np.ndarray
    timestamp: list
    q: np.ndarray
    goal_position_in_base: np.ndarray
    goal_rpy_in_base: np.ndarray
    temperature_c: np.ndarray
    probe_position_in_tracker: np.ndarray
    probe_euler_in_tracker: np.ndarray
    position_std: np.ndarray | None
    euler_std: np.ndarray | None

    def __len__(self) -> int:
        return len(self.source_rows)


def read_ipa_measurements(path: str | os.PathLike) -> IpaMeasurements:
    """Read one IPA ``measurements_*.csv`` file.

    Parameters
    ----------
    path : path-like
        ``;``-separated file with ``,`` decimals and at least ``REQUIRED_COLUMNS``.

    Returns
    -------
    IpaMeasurements
        The poses in SI units (m, rad), in file order.

    Raises
    ------
    CalibrationError
        Missing file or column, a row with the wrong number of cells, a cell that is not a
        finite ``,``-decimal number; the message names the file, the 1-based data row and
        the column.
    """
    path = Path(path)
    table = read_table(path, delimiter=";", decimal_comma=True, strict_decimal=True,
                       expected="an IPA header line (';' between cells, ',' as decimal mark)")
    header = table.header
    if len(header) == 1 and "," in header[0]:
        raise CalibrationError(
            f"{path}: header has no ';' separator; expected an IPA measurement file "
            f"(';' between cells, ',' as decimal mark)"
        )
    table.require(REQUIRED_COLUMNS, f"an IPA measurement file's {', '.join(REQUIRED_COLUMNS)}")
    has_std = all(c in header for c in _STD_POS + _STD_ROT)
    numeric = [c for c in REQUIRED_COLUMNS if c != _TIMESTAMP]
    if has_std:
        numeric += list(_STD_POS + _STD_ROT)
    col = {c: table.numbers(c, "a finite number with ',' as decimal mark") for c in numeric}
    stamps = list(table.text(_TIMESTAMP, "a timestamp"))
    rows = table.rows

    def stack(names, scale=1.0):
        return np.column_stack([col[c] for c in names]) * scale

    return IpaMeasurements(
        path=path,
        source_rows=np.asarray(rows, dtype=int),
        timestamp=stamps,
        q=stack(IPA_JOINTS),
        goal_position_in_base=stack(_GOAL[:3]),
        goal_rpy_in_base=stack(_GOAL[3:]),
        temperature_c=col[_TEMP].copy(),
        probe_position_in_tracker=stack(_MEAS_POS, 1e-3),
        probe_euler_in_tracker=np.deg2rad(stack(_MEAS_ROT)),
        position_std=stack(_STD_POS, 1e-3) if has_std else None,
        euler_std=np.deg2rad(stack(_STD_ROT)) if has_std else None,
    )


def series_from_path(path: str | os.PathLike) -> str:
    """Series letter of an IPA file: from a ``Series_X`` folder, else from the file name.

    Parameters
    ----------
    path : path-like
        ``.../Series_C/measurements_random_poses.csv``, ``series_b_part.csv``,
        ``measurements_iso_cubes.csv``...

    Returns
    -------
    str
        Upper-case letter, ``"C"``.

    Raises
    ------
    CalibrationError
        When neither the folder nor the file name tells the series.
    """
    path = Path(path)
    for name in (path.parent.name, path.stem):
        m = _SERIES_RE.search(name)
        if m:
            return m.group(1).upper()
    if path.stem in SERIES_OF_FILE:
        return SERIES_OF_FILE[path.stem]
    raise CalibrationError(
        f"{path}: cannot tell the series from the folder or file name (expected 'Series_X' or "
        f"one of {', '.join(SERIES_OF_FILE)}); give the station explicitly"
    )


def canonical_euler_from_ipa(euler: np.ndarray) -> np.ndarray:
    """Probe orientation angles in the canonical sequence from the IPA ones.

    Parameters
    ----------
    euler : ndarray, shape (n, 3) [rad]
        ``measurement_rx/ry/rz`` in the ``IPA_EULER`` sequence.

    Returns
    -------
    ndarray, shape (n, 3) [rad]
        The same rotations as intrinsic XYZ angles (R = Rx Ry Rz). The input is returned
        unchanged (a copy) when the two sequences agree, so no round-off is added.
    """
    euler = np.asarray(euler, dtype=float)
    if IPA_EULER == CANONICAL_EULER:
        return euler.copy()
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler(IPA_EULER, euler).as_euler(CANONICAL_EULER)


def _fmt(value: float) -> str:
    text = format(float(value), f".{_DIGITS}g")
    return "0" if text == "-0" else text


def canonical_table(meas: IpaMeasurements, station: str,
                    rows: Sequence[int] | None = None) -> tuple[list[str], list[list[str]]]:
    """The canonical tracker CSV as header and text cells.

    Parameters
    ----------
    meas : IpaMeasurements
        Output of :func:`read_ipa_measurements`.
    station : str
        Tracker station name written to every row.
    rows : sequence of int, optional
        1-based IPA data rows to keep (``source_row`` values), in the order given; all by
        default.

    Returns
    -------
    header : list of str
    cells : list of list of str
        One list per pose, mm and deg as the canonical format wants.

    Raises
    ------
    CalibrationError
        Empty station name or a requested row that is not in the file.
    """
    station = str(station).strip()
    if not station or any(ch in station for ch in ",\"\n\r"):
        raise CalibrationError(
            f"{meas.path}: station name {station!r}: expected a non-empty name without "
            f"commas, quotes or line breaks"
        )
    if rows is None:
        pick = np.arange(len(meas))
    else:
        where = {int(r): k for k, r in enumerate(meas.source_rows)}
        bad = [r for r in rows if int(r) not in where]
        if bad:
            raise CalibrationError(
                f"{meas.path}: data row(s) {bad[:5]} requested but the file has rows "
                f"1..{int(meas.source_rows[-1])}"
            )
        pick = np.asarray([where[int(r)] for r in rows], dtype=int)

    euler_deg = np.rad2deg(canonical_euler_from_ipa(meas.probe_euler_in_tracker[pick]))
    blocks = [
        meas.q[pick],
        meas.probe_position_in_tracker[pick] * 1e3,
        euler_deg,
        meas.temperature_c[pick, None],
    ]
    extra = [meas.goal_position_in_base[pick] * 1e3, np.rad2deg(meas.goal_rpy_in_base[pick])]
    header = list(CANONICAL_COLUMNS) + ["source_row"] + list(_EXTRA_GOAL)
    if meas.position_std is not None:
        extra += [meas.position_std[pick] * 1e3, np.rad2deg(meas.euler_std[pick])]
        header += list(_EXTRA_STD)
    stamps = [meas.timestamp[k] for k in pick]
    with_stamp = all(_FULL_STAMP_RE.fullmatch(s) for s in stamps)
    if with_stamp:
        header.append("timestamp")
    head = np.hstack(blocks)
    tail = np.hstack(extra)
    cells = [
        [_fmt(v) for v in h] + [station, str(int(meas.source_rows[k]))] + [_fmt(v) for v in t]
        + ([stamp] if with_stamp else [])
        for k, h, t, stamp in zip(pick, head, tail, stamps)
    ]
    return header, cells


def import_ipa(src: str | os.PathLike, out: str | os.PathLike, station: str | None = None,
               rows: Sequence[int] | None = None) -> int:
    """Convert an IPA measurement file to a canonical tracker CSV.

    Parameters
    ----------
    src : path-like
        IPA ``measurements_*.csv`` (never modified).
    out : path-like
        Canonical CSV to write (atomically); must not be ``src``.
    station : str, optional
        Tracker station name; by default the series letter (:func:`series_from_path`).
        Series B and C share one tracker set-up, so ``station="C"`` on both lets one
        base-to-tracker registration serve them.
    rows : sequence of int, optional
        1-based IPA data rows to keep, all by default (used to cut the test slices).

    Returns
    -------
    int
        Number of poses written.

    Raises
    ------
    CalibrationError
        Bad input file (see :func:`read_ipa_measurements`), ``out`` equal to ``src``,
        missing output folder, unknown series.
    """
    src, out = Path(src), Path(out)
    if out.exists() and out.resolve() == src.resolve():
        raise CalibrationError(f"{out}: output is the input file; refusing to overwrite it")
    if not out.parent.resolve().is_dir():
        raise CalibrationError(f"{out}: output folder {out.parent} does not exist")
    meas = read_ipa_measurements(src)
    if station is None:
        station = series_from_path(src)
    header, cells = canonical_table(meas, station, rows)
    write_csv_atomic(out, header, cells)
    return len(cells)
