"""The canonical laser-tracker CSV: one measured pose per row.

Columns (header required, ``,`` or ``;`` separated; with ``;`` a decimal comma is accepted):

``q1..qN``
    Joint angles [rad]; ``q1_deg..qN_deg`` [deg] are accepted instead (per joint), converted. A
    prismatic joint's column is a length [m] (``qj``, never ``qj_deg``).
``x, y, z``
    Measured reflector (or probe) position in the tracker frame [mm].
``station`` (optional)
    Tracker station name (text, default ``"0"``): poses of one station share one registration.
``temp_c`` (optional)
    Temperature [deg C].
``rx, ry, rz`` (optional, all three)
    Measured probe orientation in the tracker frame [deg], intrinsic XYZ Euler angles:
    ``R = Rx(rx) Ry(ry) Rz(rz)``.
``dir1..dirN`` (optional, all of them)
    Direction from which each joint approached its angle: +1, -1 or 0 (unknown / at rest).

``x_true, y_true, z_true`` (optional, all three)
    The noise-free point of a simulation [mm] (``manipcal simulate`` writes it): read only for the
    report's noise floor, never fitted.

Other columns are not read; those no manipcal format has are named in a
:class:`~manipcal.errors.CalibrationWarning`, each with the nearest known name. Inside manipcal positions are metres and angles radians; millimetres
and degrees live only in the file. Every problem in the file raises
:class:`~manipcal.errors.CalibrationError` naming the file, the 1-based data row (the header is
not counted) and the column. Joint readings just past a URDF limit (within ``limit_tol``,
:data:`LIMIT_TOLERANCE` by default) are accepted with a
:class:`~manipcal.errors.CalibrationWarning` naming the joint, the rows and by how much.
"""
from __future__ import annotations

import difflib
import math
import re
import unicodedata
import warnings
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .csvtable import Table, read_table
from ..errors import CalibrationError, CalibrationWarning
from .files import write_csv_atomic

__all__ = [
    "TrackerData",
    "LIMIT_TOLERANCE",
    "parse_limit_tolerance",
    "read_tracker_csv",
    "read_joint_csv",
    "TargetData",
    "read_targets_csv",
    "write_tracker_csv",
    "check_enough_poses",
    "check_distinct_poses",
    "distinct_poses",
    "still_joints",
    "SAME_POSE",
    "MAX_POSITION_MM",
    "check_positions_mm",
    "rotation_from_euler_xyz_deg",
    "euler_xyz_deg_from_rotation",
]

#: Largest |q| [rad] accepted in a radian column: one full turn plus rounding.
_MAX_RAD = 2.0 * math.pi + 1e-6
#: Positions whose |value| and spread are all below this [mm] are taken for metres.
METRES_SUSPECT_MM = 5.0
#: Largest |coordinate| [mm] a reader takes: 1000 km. A laser tracker measures within some 100 m;
#: a cell beyond this is damaged (1e300 mm was read, and its square overflowed in the fit: an
#: "SVD did not converge" traceback).
MAX_POSITION_MM = 1e9
#: Temperatures [deg C] a reader takes: from absolute zero to where an arm's metal glows.
TEMPERATURE_RANGE_C = (-273.15, 1000.0)
#: Default tolerance on the URDF joint limits: (revolute [rad], prismatic [m]) = (0.5 deg, 1 mm).
#: A reading past a limit by up to this much is accepted with a warning (encoders and URDFs
#: disagree by that much at the end stops); beyond it, it is an error.
LIMIT_TOLERANCE = (float(np.deg2rad(0.5)), 1e-3)
#: Readings this little past a limit [rad or m] are at the limit (rounding of printed values):
#: accepted without a warning.
_LIMIT_ROUNDING = 1e-6
#: Joint readings that differ by less than this [rad; m for a prismatic joint] in every joint are
#: one pose: 1e-5 rad moves a point 1 m from the joint by 10 um, the noise of a laser tracker, so
#: such a repeat adds no equation of its own (it only averages the noise).
SAME_POSE = 1e-5

_Q_RE = re.compile(r"^q(\d+)(_deg)?$")
_DIR_RE = re.compile(r"^dir(\d+)$")
_POS = ("x", "y", "z")
_ROT = ("rx", "ry", "rz")


@dataclass(frozen=True)
class TrackerData:
    """Measured poses read from a tracker CSV.

    Attributes
    ----------
    q : ndarray, shape (N, n) [rad]
        Joint angles.
    p : ndarray, shape (N, 3) [m]
        Measured point in the tracker frame.
    station : ndarray, shape (N,), str
        Tracker station of each pose.
    temp_c : ndarray, shape (N,) [deg C] or None
        Temperature, when the file has it.
    rot : ndarray, shape (N, 3, 3) or None
        Measured rotation of the probe frame in the tracker frame, when the file has it.
    direction : ndarray, shape (N, n), values in {-1, 0, 1}, or None
        Approach direction of each joint, when the file has it.
    source : str
        The path as given, for messages.
    rows : ndarray, shape (N,), int
        1-based data-row number of each pose in ``source`` (header not counted).
    p_true : ndarray, shape (N, 3) [m] or None
        The noise-free point, when the file has it (``x_true, y_true, z_true`` [mm], as
        ``manipcal simulate`` writes them): the report's noise floor. Never used in a fit.
    """

    q: np.ndarray
    p: np.ndarray
    station: np.ndarray
    temp_c: np.ndarray | None
    rot: np.ndarray | None
    direction: np.ndarray | None
    source: str
    rows: np.ndarray
    p_true: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of poses N."""
        return int(self.q.shape[0])

    def subset(self, idx) -> "TrackerData":
        """The poses selected by an index array or a boolean mask of shape (N,), in that order."""
        idx = np.asarray(idx)
        if idx.ndim == 0:
            idx = idx[None]
        if idx.dtype == bool and idx.shape != (self.n,):
            raise CalibrationError(
                f"{self.source}: boolean mask of shape {idx.shape}, expected ({self.n},)")
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            values[f.name] = v[idx] if isinstance(v, np.ndarray) else v
        return TrackerData(**values)


# --- rotations --------------------------------------------------------------------------------

def rotation_from_euler_xyz_deg(rx, ry, rz) -> np.ndarray:
    """Rotation matrices from intrinsic XYZ Euler angles, ``R = Rx(rx) Ry(ry) Rz(rz)``.

    scipy's ``Rotation.from_euler("XYZ", ...)`` (capitals: intrinsic).

    Parameters
    ----------
    rx, ry, rz : float or array_like, shape (N,) [deg]
        Angles, broadcast together.

    Returns
    -------
    R : ndarray, shape (N, 3, 3)
    """
    angles = np.stack([a.ravel() for a in np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float))
                                                                 for v in (rx, ry, rz)))], axis=1)
    return Rotation.from_euler("XYZ", angles, degrees=True).as_matrix().reshape(-1, 3, 3)


def euler_xyz_deg_from_rotation(R) -> np.ndarray:
    """Intrinsic XYZ Euler angles of rotation matrices, inverse of
    :func:`rotation_from_euler_xyz_deg` (scipy's ``Rotation.as_euler("XYZ")``).

    Parameters
    ----------
    R : array_like, shape (N, 3, 3) or (3, 3)

    Returns
    -------
    angles : ndarray, shape (N, 3) [deg]
        ``rx, ry, rz`` with ``ry`` in [-90, 90]. At ``ry = +-90`` (gimbal lock) ``rz`` is set
        to 0 and ``rx`` carries the whole rotation about the common axis.
    """
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        R = R[None]
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise CalibrationError(f"expected rotations of shape (N, 3, 3), got {R.shape}")
    with warnings.catch_warnings():   # scipy warns at the lock; the docstring says what it returns
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        return Rotation.from_matrix(R).as_euler("XYZ", degrees=True)


# --- reading ----------------------------------------------------------------------------------

def _expected_columns(n_joints: int) -> str:
    return (f"q1..q{n_joints} [rad; m for a prismatic joint] (or q1_deg..q{n_joints}_deg), x, y, z [mm]; "
            f"optional station, temp_c, rx, ry, rz [deg], dir1..dir{n_joints}")


def parse_limit_tolerance(text: str) -> tuple[float, float]:
    """``"0.5deg,1mm"`` -> (revolute [rad], prismatic [m]) tolerance on the joint limits.

    Parameters
    ----------
    text : str
        One or two comma-separated values, each with its unit: ``deg`` or ``rad`` for the
        revolute joints, ``mm`` or ``m`` for the prismatic ones; the one not given keeps its
        default (:data:`LIMIT_TOLERANCE`). ``"0deg,0mm"`` makes every limit strict.

    Returns
    -------
    tuple of float
        (rad, m).
    """
    tol = list(LIMIT_TOLERANCE)
    seen = set()
    scale = {"deg": (0, math.pi / 180.0), "rad": (0, 1.0), "mm": (1, 1e-3), "m": (1, 1.0)}
    for item in [t.strip() for t in str(text).split(",")]:
        m = re.fullmatch(r"([0-9.]+(?:[eE][-+]?[0-9]+)?)\s*(deg|rad|mm|m)", item)
        if not m:
            raise CalibrationError(f"--limit-tolerance: {item!r} is not a value with its unit; expected "
                                   "e.g. 0.5deg,1mm (deg or rad for revolute joints, mm or m for prismatic ones)")
        k, f = scale[m.group(2)]
        if k in seen:
            raise CalibrationError(f"--limit-tolerance: {text!r} gives the "
                                   f"{('revolute', 'prismatic')[k]} tolerance twice")
        seen.add(k)
        tol[k] = float(m.group(1)) * f
    return tol[0], tol[1]


#: Columns of manipcal's formats that a tracker reader does not read itself: the noise-free points
#: of a simulation, the measurement layer's points and contacts (manipcal.measurements), and what
#: manipcal's own writers add for the record (the IPA import's ``source_row``, goals and stds;
#: ``predictions.csv``'s predictions and errors; ``predict``'s ``u95_mm``; ``compensate``'s
#: changes, residuals and status). Any other column is reported (:func:`_warn_unknown_columns`).
_OTHER_COLUMNS = ("x_true", "y_true", "z_true", "plane", "socket", "kind", "source_row",
                  "goal_x", "goal_y", "goal_z", "goal_roll", "goal_pitch", "goal_yaw",
                  "std_x", "std_y", "std_z", "std_rx", "std_ry", "std_rz",
                  "x_nom", "y_nom", "z_nom", "x_cal", "y_cal", "z_cal", "err_nom_mm", "err_cal_mm", "split",
                  "u95_mm", "residual_mm", "status", "limit_joints")
_OTHER_RE = re.compile(r"^(?:[xyz]\d+|dq\d+)$")
#: Optional columns a reader reads, for the nearest-name hint.
_OPTIONAL = ("station", "temp_c") + _ROT


#: Cyrillic and Greek letters drawn like the Latin ones of the column names (a keyboard layout
#: slip: a Cyrillic ``х`` for ``x``).
_LOOKALIKE = str.maketrans("аеорсхуѕіјԛԁтмпгοαρντ", "aeopcxysijqdtmnroapvt")


def _normal_name(name: str) -> str:
    """A column name as its author meant it: Unicode compatibility forms folded (a full-width
    ``ｘ`` is ``x``), invisible format characters (a zero-width space, a stray BOM) dropped,
    case folded, look-alike Cyrillic and Greek letters read as Latin."""
    name = unicodedata.normalize("NFKC", name)
    name = "".join(c for c in name if unicodedata.category(c) != "Cf").strip().casefold()
    return name.translate(_LOOKALIKE)


def _warn_unknown_columns(table: Table, n_joints: int) -> None:
    """A :class:`CalibrationWarning` naming every column no manipcal format has, each with the
    nearest known name (``Station``: did you mean 'station'?): a misspelt optional column is
    otherwise dropped in silence (a ``Station`` column merged two stations: 845 mm of error)."""
    own = ([f"q{j}" for j in range(1, n_joints + 1)] + [f"q{j}_deg" for j in range(1, n_joints + 1)]
           + list(_POS) + list(_OPTIONAL) + [f"dir{j}" for j in range(1, n_joints + 1)])
    known = set(own) | set(_OTHER_COLUMNS)
    unknown = [h for h in table.header if h and h not in known and not _OTHER_RE.match(h)
               and not (_Q_RE.match(h) or _DIR_RE.match(h))]   # q9 on a 7-joint arm: the joint readers' error
    for k, row, cell in table.unnamed:    # an erased header cell: a whole column dropped in silence otherwise
        warnings.warn(f"{table.source}: column {k} has no name in the header row but holds values (row {row}: "
                      f"{cell!r}); not read: name it ({_expected_columns(n_joints)}), or drop it",
                      CalibrationWarning, stacklevel=4)
    if not unknown:
        return
    folded = {_normal_name(k): k for k in [*own, *_OTHER_COLUMNS]}

    def hint(name: str) -> str:
        near = folded.get(_normal_name(name)) or next(iter(difflib.get_close_matches(
            _normal_name(name), list(folded), n=1, cutoff=0.6)), None)
        return f"{name!r} (did you mean {folded.get(near, near)!r}?)" if near else repr(name)

    warnings.warn(f"{table.source}: column{'s' if len(unknown) > 1 else ''} {', '.join(map(hint, unknown))} not "
                  f"read: not a column of the format ({_expected_columns(n_joints)}); rename "
                  f"{'them' if len(unknown) > 1 else 'it'} to be read, or drop {'them' if len(unknown) > 1 else 'it'}",
                  CalibrationWarning, stacklevel=4)


def _read_table(path, n_joints: int) -> Table:
    table = read_table(path, expected=f"a header row with {_expected_columns(n_joints)}")
    _warn_unknown_columns(table, n_joints)
    return table


def _joint_columns(table: Table, n_joints: int) -> list[tuple[str, bool]]:
    """(column name, is_degrees) for joints 1..n_joints."""
    found: dict[int, list[str]] = {}
    for name in table.header:
        m = _Q_RE.match(name)
        if m:
            found.setdefault(int(m.group(1)), []).append(name)
    for j, names in found.items():
        if len(names) > 1:
            raise table.error(None, names[0],
                              f"joint {j} is given twice ({' and '.join(names)}); keep one")
    have = sorted(found)
    beyond = [j for j in have if j > n_joints or j < 1]
    if beyond:
        raise table.error(None, found[max(beyond)][0],
                          f"the robot has {n_joints} joints, the file has q1..q{max(have)}")
    missing = [j for j in range(1, n_joints + 1) if j not in found]
    if missing:
        raise table.error(None, f"q{missing[0]}",
                          f"missing column(s) {', '.join(f'q{j}' for j in missing)}; the file "
                          f"has {table.header}; expected {_expected_columns(n_joints)}")
    return [(found[j][0], found[j][0].endswith("_deg")) for j in range(1, n_joints + 1)]


def _limit_tolerances(limit_tol) -> tuple[float, float]:
    """(revolute [rad], prismatic [m]) from a pair or one number for both."""
    tol = np.broadcast_to(np.asarray(limit_tol, dtype=float), (2,))
    if not np.all(np.isfinite(tol)) or np.any(tol < 0):
        raise CalibrationError(f"limit_tol must be finite and >= 0, got {limit_tol!r}")
    return float(tol[0]), float(tol[1])


def _rows_text(rows) -> str:
    rows = [int(r) for r in rows]
    shown = ", ".join(map(str, rows[:10])) + (f" and {len(rows) - 10} more" if len(rows) > 10 else "")
    return f"row{'s' if len(rows) > 1 else ''} {shown}"


def _limit_arrays(table: Table, n: int, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The joint limits as arrays of shape (n,) [rad or m] (+-inf where not given)."""
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, float).reshape(-1)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, float).reshape(-1)
    for what, lim in (("lower", lo), ("upper", hi)):
        if lim.shape != (n,):
            raise CalibrationError(f"{table.source}: {what} joint limits have shape {lim.shape}, "
                                   f"expected ({n},)")
    return lo, hi


#: A radian column "looks like degrees" when at least this share of its rows is beyond +-pi
#: (where an arm's joint readings in degrees almost all are, and readings in radians never are
#: for most joints) and all of it fits the limits read as degrees; one bad cell is not a column
#: in degrees.
DEGREES_SHARE = 0.5


def _looks_like_degrees(values: np.ndarray, lo: float, hi: float, tol: float) -> bool:
    """A radian column whose values read as degrees: :data:`DEGREES_SHARE` of them beyond +-pi,
    and every one within the limits [rad] (and their tolerance) as degrees."""
    as_rad = np.deg2rad(values)
    return bool(np.mean(np.abs(values) > math.pi) >= DEGREES_SHARE
                and np.all((as_rad >= lo - tol) & (as_rad <= hi + tol)))


def _degrees_hint(values: np.ndarray, j: int, looks: bool) -> str:
    """What a radian column with an impossible value says about the column (``j`` 0-based)."""
    if looks:
        return f"; the column looks like degrees; name the column q{j + 1}_deg"
    n_out = int(np.sum(np.abs(values) > math.pi))
    return (f"; {n_out} of the column's {len(values)} rows {'is' if n_out == 1 else 'are'} beyond +-pi rad, the "
            "others read as radians: a wrong cell?")


def _check_limits(table: Table, names: list[str], q: np.ndarray, q_in_file: np.ndarray,
                  degrees: list[bool], prismatic: list[bool], lo: np.ndarray, hi: np.ndarray, limit_tol) -> None:
    tol_rad, tol_m = _limit_tolerances(limit_tol)
    for j in range(q.shape[1]):
        # the joint's own unit: a length in m (past by mm), or an angle shown in deg
        if prismatic[j]:
            tol, unit, small, scale = tol_m, "m", "mm", 1e3
            limits = f"[{lo[j]:.6g}, {hi[j]:.6g}] m"
        else:
            tol, unit, small, scale = tol_rad, "rad", "deg", 180.0 / math.pi
            limits = f"[{np.rad2deg(lo[j]):.6g}, {np.rad2deg(hi[j]):.6g}] deg"
        past = np.maximum(lo[j] - q[:, j], q[:, j] - hi[j])   # > 0 beyond the limit [rad or m]
        bad = past > max(tol, _LIMIT_ROUNDING)
        if bad.any():
            k = int(np.argmax(bad))
            if prismatic[j]:
                msg = f"{float(q_in_file[k, j])!r} m is beyond the limit of joint {j + 1} (prismatic), {limits}"
            else:
                unit = "deg" if degrees[j] else "rad"
                msg = (f"{float(q_in_file[k, j])!r} {unit} ({np.rad2deg(q[k, j]):.4g} deg) is beyond "
                       f"the limit of joint {j + 1}, {limits}")
            msg += (f", by {past[k] * scale:.3g} {small}, more than the limit tolerance of "
                    f"{tol * scale:.3g} {small} (--limit-tolerance)")
            if not prismatic[j] and not degrees[j] and np.abs(q[:, j]).max() > math.pi:
                msg += _degrees_hint(q[:, j], j, _looks_like_degrees(q[:, j], lo[j], hi[j], tol))
            raise table.error(table.rows[k], names[j], msg)
        near = past > _LIMIT_ROUNDING
        if near.any():
            rows = np.asarray(table.rows)[near]
            warnings.warn(CalibrationWarning(
                f"{table.source}: column '{names[j]}': joint {j + 1} is past its limit {limits} in "
                f"{_rows_text(rows)}, by up to {past[near].max() * scale:.3g} {small}; accepted "
                f"(within the limit tolerance of {tol * scale:.3g} {small}, --limit-tolerance)"), stacklevel=4)


def looks_like_metres(p_mm: np.ndarray) -> bool:
    """Coordinates said to be millimetres that are all tiny and nearly constant: metres.

    Parameters
    ----------
    p_mm : ndarray, shape (..., 3) [mm]
        NaN where a point was not seen (ignored).

    Returns
    -------
    bool
        Every seen |coordinate| and the spread of each axis below ``METRES_SUSPECT_MM``
        (a workspace spreads over hundreds of mm); False when nothing was seen.
    """
    p = np.asarray(p_mm, dtype=float).reshape(-1, 3)
    if np.isnan(p).all():
        return False
    spread = np.nanmax(p, axis=0) - np.nanmin(p, axis=0)
    return bool(np.nanmax(np.abs(p)) < METRES_SUSPECT_MM and np.nanmax(spread) < METRES_SUSPECT_MM)


def check_positions_mm(table: Table, p_mm: np.ndarray, columns) -> None:
    """Raise naming the first cell of ``p_mm`` (NaN: not measured, skipped) beyond
    :data:`MAX_POSITION_MM`.

    Parameters
    ----------
    table : Table
        The file, for the message (its rows number the rows of ``p_mm``).
    p_mm : ndarray, shape (N, C) [mm]
    columns : sequence of str, length C
    """
    big = np.abs(np.nan_to_num(p_mm)) > MAX_POSITION_MM
    if big.any():
        k, c = np.argwhere(big)[0]
        raise table.error(table.rows[int(k)], columns[int(c)],
                          f"{float(p_mm[k, c])!r} mm is more than {MAX_POSITION_MM:g} mm (1000 km) from the tracker, "
                          "which measures within some 100 m: a damaged cell?")


def _check_temperatures(table: Table, temp_c) -> None:
    if temp_c is None:
        return
    lo, hi = TEMPERATURE_RANGE_C
    bad = (temp_c < lo) | (temp_c > hi)
    if bad.any():
        k = int(np.argmax(bad))
        raise table.error(table.rows[k], "temp_c", f"{float(temp_c[k])!r} deg C is outside [{lo:g}, {hi:g}] deg C "
                                                   "(below absolute zero, or hotter than any arm runs)")


def _check_millimetres(table: Table, p_mm: np.ndarray) -> None:
    """All three columns tiny and nearly constant: the file holds metres."""
    if looks_like_metres(p_mm):
        k, c = np.unravel_index(np.argmax(np.abs(p_mm)), p_mm.shape)
        raise table.error(
            table.rows[int(k)], _POS[int(c)],
            f"every x, y, z is below {METRES_SUSPECT_MM:g} in size (largest "
            f"{float(p_mm[k, c])!r}, this cell) and they spread over less than "
            f"{METRES_SUSPECT_MM:g}: looks like metres; the format wants millimetres")


#: Degree columns whose values all lie within a full turn in radians and that spread over more
#: than this [deg] (the joints move, so the file is a design) look like radians: a calibration
#: design in degrees moves its joints over tens of degrees, not within +-6.3.
RADIANS_SPREAD_DEG = 1.0


def _check_radians_in_degrees(table: Table, q_in_file: np.ndarray, q_cols, prismatic: list[bool]) -> None:
    """Every revolute degree column within +-2 pi while they move: the file holds radians."""
    cols = [j for j, (_, deg) in enumerate(q_cols) if deg and not prismatic[j]]
    if not cols or len(q_in_file) < 2:
        return
    v = q_in_file[:, cols]
    spread = v.max(axis=0) - v.min(axis=0)
    if np.abs(v).max() <= _MAX_RAD and spread.max() > RADIANS_SPREAD_DEG:
        j = cols[int(np.argmax(spread))]
        k = int(np.argmax(np.abs(q_in_file[:, j])))
        names = [q_cols[c][0] for c in cols]
        what = f"column {names[0]}" if len(names) == 1 else f"columns {names[0]}..{names[-1]}"
        raise table.error(table.rows[k], q_cols[j][0],
                          f"every value of the degree {what} is within +-{_MAX_RAD:.3g} (a full turn in "
                          f"radians; largest {float(np.abs(v).max())!r}) while they move (this column over "
                          f"{spread.max():.3g}): looks like radians; name the "
                          + (f"column q{j + 1}" if len(names) == 1 else "columns q1..qN") + " (radians)")


def _read_joints(table: Table, q_cols, lower, upper, limit_tol, joint_types=None) -> np.ndarray:
    """Joint values [rad, m for a prismatic joint] from the q columns, with the degree / radian and
    limit checks."""
    # Cells, in reading order of the columns.
    names = [name for name, _ in q_cols]
    degrees = [deg for _, deg in q_cols]
    n = len(q_cols)
    if joint_types is not None and len(joint_types) != n:
        raise CalibrationError(f"{table.source}: {len(joint_types)} joint types for {n} joints")
    prismatic = [False] * n if joint_types is None else [t == "prismatic" for t in joint_types]
    for j, (name, deg) in enumerate(q_cols):
        if deg and prismatic[j]:
            raise table.error(None, name, f"joint {j + 1} is prismatic: its value is a length in m, "
                                          f"not an angle; name the column q{j + 1}")
    lo, hi = _limit_arrays(table, n, lower, upper)
    q_in_file = np.column_stack([
        table.numbers(name, "a length in m" if pris else "an angle in deg" if deg else "an angle in rad")
        for (name, deg), pris in zip(q_cols, prismatic)])
    tol_rad = _limit_tolerances(limit_tol)[0]
    for j, (name, deg) in enumerate(q_cols):
        if deg or prismatic[j]:
            continue
        big = np.abs(q_in_file[:, j]) > _MAX_RAD
        if big.any():
            k = int(np.argmax(big))
            raise table.error(table.rows[k], name,
                              f"{float(q_in_file[k, j])!r} is more than a full turn in radians"
                              + _degrees_hint(q_in_file[:, j], j,
                                              _looks_like_degrees(q_in_file[:, j], lo[j], hi[j], tol_rad)))
    _check_radians_in_degrees(table, q_in_file, q_cols, prismatic)
    q = np.where(degrees, np.deg2rad(q_in_file), q_in_file)
    _check_limits(table, names, q, q_in_file, degrees, prismatic, lo, hi, limit_tol)
    return q



def _rotation_header(table: Table) -> bool:
    """True when the file has rx, ry and rz; an error when it has only some."""
    has_rot = [c in table.col for c in _ROT]
    if any(has_rot) and not all(has_rot):
        absent = [c for c, h in zip(_ROT, has_rot) if not h]
        raise table.error(None, absent[0], f"the orientation needs rx, ry and rz; missing "
                                           f"{', '.join(absent)}")
    return all(has_rot)


def _direction_header(table: Table, n_joints: int) -> bool:
    """True when the file has dir1..dirN; an error when it has some, or more."""
    dir_idx = sorted(int(m.group(1)) for m in map(_DIR_RE.match, table.header) if m)
    if dir_idx and dir_idx != list(range(1, n_joints + 1)):
        surplus = [j for j in dir_idx if j > n_joints or j < 1]
        if surplus:
            raise table.error(None, f"dir{surplus[0]}",
                              f"the robot has {n_joints} joints, the file has "
                              f"dir1..dir{max(dir_idx)}")
        absent = [j for j in range(1, n_joints + 1) if j not in dir_idx]
        raise table.error(None, f"dir{absent[0]}",
                          f"approach directions need dir1..dir{n_joints}; missing "
                          f"{', '.join(f'dir{j}' for j in absent)}")
    return bool(dir_idx)


def _station_and_temperature(table: Table) -> tuple[np.ndarray, np.ndarray | None]:
    station = (table.text("station", "a station name") if "station" in table.col
               else np.full(len(table.rows), "0"))
    temp_c = table.numbers("temp_c", "a temperature in deg C") if "temp_c" in table.col else None
    _check_temperatures(table, temp_c)
    return station, temp_c


def _rotations(table: Table) -> np.ndarray:
    """(N, 3, 3) from the rx, ry, rz columns [deg, intrinsic XYZ]."""
    return rotation_from_euler_xyz_deg(*[table.numbers(c, "an angle in deg") for c in _ROT])


def _directions(table: Table, n_joints: int) -> np.ndarray:
    """(N, n) approach directions from dir1..dirN, each +1, -1 or 0."""
    direction = np.empty((len(table.rows), n_joints))
    for j in range(n_joints):
        name = f"dir{j + 1}"
        values = table.numbers(name, "+1, -1 or 0")
        bad = ~np.isin(values, (-1.0, 0.0, 1.0))
        if bad.any():
            k = int(np.argmax(bad))
            raise table.error(table.rows[k], name, f"{float(values[k])!r} is not an approach "
                                                   f"direction, expected +1, -1 or 0")
        direction[:, j] = values
    return direction


def read_tracker_csv(path, n_joints: int, lower=None, upper=None, *,
                     limit_tol=LIMIT_TOLERANCE, joint_types=None) -> TrackerData:
    """Read a canonical tracker CSV (see the module docstring for the columns).

    Parameters
    ----------
    path : str or Path
        The file; it is only read.
    n_joints : int
        Number of joints n of the robot; the file must have exactly ``q1..qn``.
    lower, upper : array_like, shape (n,) [rad, m for a prismatic joint], optional
        Joint limits; a reading beyond them by more than ``limit_tol`` is an error, a reading
        past them by less (and more than 1e-6, rounding) a :class:`CalibrationWarning` naming
        the joint, the rows and by how much.
    limit_tol : (float, float) or float
        Tolerance on the limits: (revolute [rad], prismatic [m]), or one number for both;
        :data:`LIMIT_TOLERANCE` (0.5 deg, 1 mm) by default.
    joint_types : sequence of str, optional
        ``"revolute"`` or ``"prismatic"`` per joint (:meth:`manipcal.arm.robot.Robot.joint_types`):
        a prismatic joint's column is a length [m] and its messages say so. Every joint is
        taken for revolute without it.

    Returns
    -------
    TrackerData

    Raises
    ------
    CalibrationError
        Missing, duplicate or surplus columns, an empty file, empty / NaN / text cells, angles
        beyond the limits (and their tolerance), degrees in a radian column, a degree column
        for a prismatic joint, metres in the millimetre columns, approach directions other
        than -1, 0, 1. The message names file, row and column.
    """
    if int(n_joints) != n_joints or n_joints < 1:
        raise CalibrationError(f"{path}: n_joints must be a positive integer, got {n_joints!r}")
    n_joints = int(n_joints)
    table = _read_table(path, n_joints)

    q_cols = _joint_columns(table, n_joints)
    missing = [c for c in _POS if c not in table.col]
    if missing:
        raise table.error(None, missing[0],
                          f"missing column(s) {', '.join(missing)}; the file has {table.header}; "
                          f"expected {_expected_columns(n_joints)}")
    has_rot = _rotation_header(table)
    dir_idx = _direction_header(table, n_joints)

    q = _read_joints(table, q_cols, lower, upper, limit_tol, joint_types)

    p_mm = np.column_stack([table.numbers(c, "a position in mm") for c in _POS])
    check_positions_mm(table, p_mm, _POS)
    _check_millimetres(table, p_mm)

    station, temp_c = _station_and_temperature(table)
    rot = _rotations(table) if has_rot else None
    direction = _directions(table, n_joints) if dir_idx else None

    p_true = None
    if all(f"{c}_true" in table.col for c in _POS):  # a simulation's noise-free points: the noise floor
        p_true_mm = np.column_stack([table.numbers(f"{c}_true", "a position in mm") for c in _POS])
        check_positions_mm(table, p_true_mm, [f"{c}_true" for c in _POS])
        p_true = 1e-3 * p_true_mm
    return TrackerData(q=q, p=p_mm * 1e-3, station=station, temp_c=temp_c, rot=rot,
                       direction=direction, source=str(path), rows=np.asarray(table.rows, int), p_true=p_true)


def read_joint_csv(path, n_joints: int, lower=None, upper=None, *,
                   limit_tol=LIMIT_TOLERANCE, joint_types=None) -> TrackerData:
    """Read the poses of a CSV that may have no measurements (input of ``predict``).

    Same rules (and parameters) as :func:`read_tracker_csv` for ``q1..qn``, ``station``,
    ``temp_c`` and ``dir1..dirn``; positions are not needed (``p`` is NaN where the file has
    none).

    Returns
    -------
    TrackerData
    """
    n_joints = int(n_joints)
    table = _read_table(path, n_joints)
    q = _read_joints(table, _joint_columns(table, n_joints), lower, upper, limit_tol, joint_types)
    N = len(table.rows)
    p = np.full((N, 3), np.nan)
    if all(c in table.col for c in _POS):
        # a blank cell is a point not measured (a contact row of a measurement file): NaN, not an error
        p_mm = np.column_stack([[table.number(r, c, cell, "a position in mm") if cell else np.nan
                                 for r, cell in table._cells(c)] for c in _POS])
        check_positions_mm(table, p_mm, _POS)
        p = p_mm * 1e-3
    station, temp_c = _station_and_temperature(table)
    direction = _directions(table, n_joints) if _direction_header(table, n_joints) else None
    return TrackerData(q=q, p=p, station=station, temp_c=temp_c, rot=None, direction=direction,
                       source=str(path), rows=np.asarray(table.rows, int))


@dataclass(frozen=True)
class TargetData:
    """Targets read by :func:`read_targets_csv`.

    Attributes
    ----------
    p : ndarray, shape (N, 3) [m]
        Target points.
    rot : ndarray, shape (N, 3, 3) or None
        Target orientations (full-pose targets), when the file has rx, ry, rz.
    q : ndarray, shape (N, n) [rad] or None
        The nominal commands to stay near, when the file has q1..qN.
    station, temp_c, direction, source, rows
        As :class:`TrackerData`.
    """

    p: np.ndarray
    rot: np.ndarray | None
    q: np.ndarray | None
    station: np.ndarray
    temp_c: np.ndarray | None
    direction: np.ndarray | None
    source: str
    rows: np.ndarray

    @property
    def n(self) -> int:
        """Number of targets N."""
        return int(self.p.shape[0])


def read_targets_csv(path, n_joints: int, lower=None, upper=None, *,
                     limit_tol=LIMIT_TOLERANCE, joint_types=None) -> TargetData:
    """Read compensation targets (input of ``manipcal compensate``).

    Columns: ``x, y, z`` [mm] (required); optional ``rx, ry, rz`` [deg, intrinsic XYZ, all three]
    for full-pose targets, ``q1..qN`` [rad] (or ``_deg``) the nominal commands to stay near
    (all of them), ``station``, ``temp_c``, ``dir1..dirN``, with the rules (and parameters) of
    :func:`read_tracker_csv`.

    Returns
    -------
    TargetData

    Raises
    ------
    CalibrationError
        Naming file, row and column, as :func:`read_tracker_csv`.
    """
    n_joints = int(n_joints)
    table = _read_table(path, n_joints)
    missing = [c for c in _POS if c not in table.col]
    if missing:
        raise table.error(None, missing[0],
                          f"missing column(s) {', '.join(missing)}; the file has {table.header}; expected "
                          f"x, y, z [mm]; optional rx, ry, rz [deg], q1..q{n_joints} [rad] (the nominal "
                          f"command), station, temp_c, dir1..dir{n_joints}")
    has_rot = _rotation_header(table)
    has_dir = _direction_header(table, n_joints)
    q = None
    if any(_Q_RE.match(name) for name in table.header):
        q = _read_joints(table, _joint_columns(table, n_joints), lower, upper, limit_tol, joint_types)
    p_mm = np.column_stack([table.numbers(c, "a position in mm") for c in _POS])
    check_positions_mm(table, p_mm, _POS)
    _check_millimetres(table, p_mm)
    station, temp_c = _station_and_temperature(table)
    return TargetData(p=p_mm * 1e-3, rot=_rotations(table) if has_rot else None, q=q, station=station,
                      temp_c=temp_c, direction=_directions(table, n_joints) if has_dir else None,
                      source=str(path), rows=np.asarray(table.rows, int))


# --- writing ----------------------------------------------------------------------------------

def _num(v) -> str:
    return repr(float(v))


def write_tracker_csv(path, data: TrackerData, *,
                      extra: dict[str, np.ndarray] | None = None) -> None:
    """Write ``data`` as a canonical tracker CSV, atomically.

    Angles in rad (``q1..qn``), positions in mm, orientation as ``rx, ry, rz`` [deg]; every float
    at full precision (``repr``) so that :func:`read_tracker_csv` gives the values back to the
    last bit of the unit conversion. The file is written to a temporary file in the same folder
    and moved into place, so a reader never sees half a file.

    Parameters
    ----------
    path : str or Path
        Destination; must not be the file ``data`` was read from.
    data : TrackerData
    extra : dict of str to ndarray, shape (N,), optional
        Additional columns (numbers written with ``repr``, anything else with ``str``), after the
        canonical ones.
    """
    path = Path(path)
    if data.source and Path(data.source).exists() and path.exists() \
            and path.resolve() == Path(data.source).resolve():
        raise CalibrationError(f"{path}: this is the file the data was read from; manipcal never "
                               f"modifies an input file, write elsewhere")
    n, nj = data.q.shape
    header = [f"q{j + 1}" for j in range(nj)] + list(_POS) + ["station"]
    columns = [data.q[:, j] for j in range(nj)] + [data.p[:, c] * 1e3 for c in range(3)]
    columns.append(np.asarray(data.station, dtype=str))
    if data.temp_c is not None:
        header.append("temp_c")
        columns.append(data.temp_c)
    if data.rot is not None:
        header += list(_ROT)
        euler = euler_xyz_deg_from_rotation(data.rot)
        columns += [euler[:, c] for c in range(3)]
    if data.direction is not None:
        header += [f"dir{j + 1}" for j in range(nj)]
        columns += [data.direction[:, j] for j in range(nj)]
    for name, values in (extra or {}).items():
        values = np.asarray(values)
        if name in header or _Q_RE.match(name) or _DIR_RE.match(name):
            raise CalibrationError(f"{path}: extra column {name!r} clashes with a canonical column")
        if values.shape != (n,):
            raise CalibrationError(f"{path}: extra column {name!r} has shape {values.shape}, "
                                   f"expected ({n},)")
        header.append(name)
        columns.append(values)
    text_cols = [np.asarray(c).dtype.kind not in "biuf" for c in columns]

    write_csv_atomic(path, header, ([str(c[k]) if is_text else _num(c[k]) for c, is_text in zip(columns, text_cols)]
                                    for k in range(n)))


# --- sanity checks ----------------------------------------------------------------------------

def check_enough_poses(data: TrackerData, n_params: int, what: str = "parameters", *, per_station: int = 0) -> None:
    """Raise when the poses give fewer position equations (3 per pose) than unknowns.

    The rows are counted, then the distinct poses among them (:func:`check_distinct_poses`): a
    pose measured again adds no equation.

    Parameters
    ----------
    data : TrackerData
    n_params : int
        Number of parameters to identify, besides the stations' own.
    what : str
        What the parameters are, for the message.
    per_station : int
        Parameters of each tracker station (a registration: 6); the message then names the
        stations and their share, so that a station column that changes on every few rows (a
        time stamp, a pose id) is not taken for too small a model.
    """
    stations = list(dict.fromkeys(str(s) for s in data.station))     # in the order of the file
    n_total = n_params + per_station * len(stations)
    n_eq = 3 * data.n
    if n_eq >= n_total:
        regs = (f", {per_station * len(stations)} for the registration{'s' if len(stations) > 1 else ''}"
                if per_station else "")
        check_distinct_poses(data.source, data.q, data.station, n_total,
                             f"parameters ({n_params} {what}{regs})" if per_station else what)
        return
    need = -(-n_total // 3)
    if not per_station:
        raise CalibrationError(f"{data.source}: {data.n} poses give {n_eq} position equations, fewer than the "
                               f"{n_total} {what} to identify; need at least {need} poses")
    shown = ", ".join(repr(str(s)) for s in stations[:5]) + (", ..." if len(stations) > 5 else "")
    msg = (f"{data.source}: {data.n} poses give {n_eq} position equations, fewer than the {n_total} parameters to "
           f"identify: {n_params} {what}")
    if len(stations) > 1:
        msg += (f" and {per_station * len(stations)} for the registrations of {len(stations)} tracker stations "
                f"({per_station} each; column 'station': {shown}; {data.n / len(stations):.3g} poses per station)")
        msg += f"; need at least {need} poses, or fewer stations (one station is one tracker set-up)"
    else:
        msg += f" and {per_station} for the registration; need at least {need} poses"
    raise CalibrationError(msg)


def distinct_poses(q: np.ndarray, station=None, tol: float = SAME_POSE) -> int:
    """The number of distinct poses among the rows of ``q``.

    Parameters
    ----------
    q : ndarray, shape (N, n) [rad; m for a prismatic joint]
    station : array-like, shape (N,), optional
        A pose seen from two tracker stations is two poses (two registrations).
    tol : float [rad or m]
        Rows within ``tol`` in every joint are one pose (rounded to a grid of ``tol``, so two
        readings astride a grid line count twice: the count errs on the generous side).

    Returns
    -------
    int
    """
    key = np.round(np.asarray(q, dtype=float) / tol)
    if station is not None:
        key = np.column_stack([key, np.unique(np.asarray(station, dtype=str), return_inverse=True)[1]])
    return int(len(np.unique(key, axis=0))) if len(key) else 0


def still_joints(q: np.ndarray, tol: float = SAME_POSE) -> list[int]:
    """The joints (1-based) whose readings span no more than ``tol`` [rad or m] over the rows of ``q``."""
    q = np.asarray(q, dtype=float)
    if not len(q):
        return list(range(1, q.shape[1] + 1))
    return [int(j) + 1 for j in np.flatnonzero(np.ptp(q, axis=0) <= tol)]


def check_distinct_poses(source, q: np.ndarray, station, n_params: int,
                         what: str = "parameters of the geometric model") -> None:
    """Refuse a degenerate design: fewer distinct poses than the parameters need.

    300 rows of one pose, or two poses repeated alternately, give the equations of one or two
    poses: 3 or 6 position equations for the 51 parameters of an iiwa's geometric model.

    Parameters
    ----------
    source : str
        The file, for the message.
    q : ndarray, shape (N, n) [rad; m for a prismatic joint]
    station : array-like, shape (N,), optional
    n_params : int
        Parameters to identify (3 position equations per distinct pose).
    what : str
        What the parameters are, for the message.

    Raises
    ------
    CalibrationError
        Naming the file, the number of rows and of distinct poses, the joints that never move,
        what cannot be identified and how many distinct poses are needed.
    """
    q = np.asarray(q, dtype=float)
    k = distinct_poses(q, station)
    if 3 * k >= n_params:
        return
    need = -(-n_params // 3)
    still = still_joints(q)
    if len(still) == q.shape[1]:
        cannot = "; no joint moves, so no joint offset and no effect of a joint angle can be identified"
    elif len(still) > 1:
        cannot = (f"; joints {', '.join(map(str, still))} never move, so neither their offsets nor any effect of "
                  "their angles can be identified")
    elif still:
        cannot = (f"; joint {still[0]} never moves, so neither its offset nor any effect of its angle can be "
                  "identified")
    else:
        cannot = ""
    raise CalibrationError(
        f"{source}: {len(q)} poses but only {k} distinct (rows within {SAME_POSE:g} rad or m in every joint are "
        f"one pose: a repeat adds no equation); {k} distinct pose{'s give' if k != 1 else ' gives'} {3 * k} "
        f"position equations for the {n_params} {what}, so at most {3 * k} of them can be identified{cannot}; "
        f"need at least {need} distinct poses, spread over the joints' ranges")
