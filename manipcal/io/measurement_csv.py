"""Reading the measurement-layer CSV: several points per pose, plane and socket contacts.

Columns (header required, comma-separated):

* ``q1..qN`` [rad; m for a prismatic joint];
* ``x1, y1, z1, ..., xK, yK, zK`` [mm, tracker frame] (or ``x, y, z``: one point): a blank point
  was not seen in that pose;
* ``plane`` (an id), optional: a row with a plane id and no point is a contact of the probe tip
  with that plane;
* ``socket`` (an id), optional: a row with a socket id and no point has the tip in that socket;
* ``station`` (a name), optional: the tracker station of a point row (``"0"`` by default).

Row numbers in errors are 1-based data rows (the header is row 0), as a spreadsheet shows them
after the header. The joint, ``station``, ``temp_c`` and ``dir`` columns are read by
:func:`manipcal.io.tracker.read_joint_csv` (degrees, limits and their tolerance as everywhere);
this module reads the points and contacts.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .csvtable import read_table, sniff_delimiter
from ..effects.effect import PoseSet
from ..errors import CalibrationError
from .tracker import LIMIT_TOLERANCE, METRES_SUSPECT_MM, check_positions_mm, looks_like_metres, read_joint_csv
from ..measurements.markers import MarkerModel
from ..measurements.plane import PlaneModel
from ..measurements.point import PointModel
from ..measurements.socket import SocketModel, parse_socket_distance

_POINT_RE = re.compile(r"^([xyz])(\d+)$")


def is_measurement_csv(path) -> bool:
    """True when the header has several-points (``x1``...), ``plane`` or ``socket`` columns."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            first = next((line for line in fh if line.strip()), "")
    except (OSError, UnicodeDecodeError):
        return False   # the reader that follows names the problem
    # the separator as read_table sniffs it: a ';' file was seen as one column before
    header = next(csv.reader([first], delimiter=sniff_delimiter(first)), [])
    names = {h.strip() for h in header}
    return bool({"plane", "socket"} & names) or any(_POINT_RE.match(h) for h in names)


@dataclass(frozen=True)
class MeasurementData:
    """The models of one file and where their rows came from.

    Attributes
    ----------
    models : tuple of Measurement
        In the order markers (or point), plane, socket; those present.
    rows : tuple of ndarray of int
        Per model, the 1-based data row of each of its poses (as a spreadsheet counts them).
    index : tuple of ndarray of int
        Per model, the position of each of its poses among the file's data rows (0-based).
    stations : tuple of str
    n_points : int
        K, the points per pose (0 without point rows).
    source : str
    """

    models: tuple
    rows: tuple
    index: tuple
    stations: tuple
    n_points: int
    source: str


def read_measurement_csv(path, robot, socket_distances=(), limit_tol=None) -> MeasurementData:
    """Read the file (see the module docstring) into measurement models.

    Parameters
    ----------
    path : path-like
    robot : Robot
    socket_distances : sequence of str
        ``"A,B,MM"`` known distances between sockets (:func:`parse_socket_distance`).
    limit_tol : (float, float), optional
        Tolerance on the URDF limits (revolute [rad], prismatic [m]), as
        :func:`manipcal.io.tracker.read_joint_csv` takes it.
    """
    path = Path(path)
    # the joints, station, temperature and directions as every manipcal CSV reads them (degrees,
    # limits with their tolerance, row numbers as a spreadsheet counts them)
    jt = read_joint_csv(path, robot.n_joints, robot.lower, robot.upper,
                        limit_tol=LIMIT_TOLERANCE if limit_tol is None else limit_tol,
                        joint_types=robot.joint_types())
    table = read_table(path)   # the reader read_joint_csv used: the same rows and their numbers
    by_row = dict(zip(table.rows, table.cells))
    cells = [[c.strip() for c in by_row[r]] for r in jt.rows]
    rows = np.asarray(jt.rows, dtype=int)
    K, point_cols = _point_columns(path, table.header)
    pts = _points_mm(path, table, rows, cells, point_cols)
    kind, ids = _row_kinds(path, table, rows, cells, pts)
    for m, names in enumerate(point_cols):    # 1e300 mm: a damaged cell, which would overflow in the fit
        check_positions_mm(table, pts[:, m], names)
    if looks_like_metres(pts):
        raise CalibrationError(f"{path}: every point coordinate is below {METRES_SUSPECT_MM:g} in size and they "
                               f"spread over less than {METRES_SUSPECT_MM:g}: looks like metres; the format "
                               "wants millimetres")
    station_names = np.asarray(jt.station, dtype=str)
    stations = tuple(dict.fromkeys(station_names[kind == "points"].tolist())) or ("0",)
    st = np.array([stations.index(s) if s in stations else 0 for s in station_names])
    poses = PoseSet(q=jt.q, station=st, temp_c=jt.temp_c, direction=jt.direction)
    models, model_rows = _point_models(poses, kind, pts, point_cols)
    contact_models, contact_rows = _contact_models(poses, kind, ids, socket_distances)
    models, model_rows = models + contact_models, model_rows + contact_rows
    if socket_distances and not any(isinstance(x, SocketModel) for x in models):
        raise CalibrationError(f"{path}: --socket-distance given but the file has no socket rows")
    return MeasurementData(tuple(models), tuple(rows[m] for m in model_rows), tuple(model_rows), stations, K,
                           str(path))


def _points_mm(path: Path, table, rows: np.ndarray, cells: list[list[str]], point_cols: list) -> np.ndarray:
    """The measured points of every row [mm], NaN where a point was not seen (blank on x, y and z).

    Parameters
    ----------
    path : Path
    table : Table
        The file's table: its cell reader takes finite numbers only ('nan'/'inf' are errors, not
        unseen points), with the decimal mark of the file's separator.
    rows : ndarray of int
        The row number of each record.
    cells : list of list of str
        The stripped cells of each record.
    point_cols : list of (str, str, str)
        The x, y, z columns of each point.

    Returns
    -------
    ndarray, shape (N, K, 3) [mm]
    """
    col = {h: j for j, h in enumerate(table.header)}
    pts = np.full((len(cells), len(point_cols), 3), np.nan)
    for i, (k, r) in enumerate(zip(rows, cells)):
        for m, names in enumerate(point_cols):
            v = [r[col[c]] for c in names]
            if all(c == "" for c in v):
                continue
            blank = [c for c, x in zip(names, v) if x == ""]
            if blank:
                raise CalibrationError(f"{path}, row {k}: point {m + 1} is partly blank ({', '.join(blank)}); "
                                       "a point not seen is blank on x, y and z")
            pts[i, m] = [table.number(k, c, x, "a coordinate in mm") for c, x in zip(names, v)]
    return pts


def _row_kinds(path: Path, table, rows: np.ndarray, cells: list[list[str]], pts: np.ndarray):
    """What each row measures: ``"points"``, a ``"plane"`` or a ``"socket"`` contact (one of them).

    Parameters
    ----------
    path : Path
    table : Table
    rows : ndarray of int
        The row number of each record.
    cells : list of list of str
        The stripped cells of each record.
    pts : ndarray, shape (N, K, 3) [mm]
        The points, NaN where not seen.

    Returns
    -------
    kind : ndarray of str, shape (N,)
    ids : dict
        ``"plane"``, ``"socket"``: the contact's name of each of those rows, in row order.
    """
    col = {h: j for j, h in enumerate(table.header)}
    K = pts.shape[1]
    kind = np.full(len(cells), "", dtype=object)
    ids = {"plane": [], "socket": []}
    for i, (k, r) in enumerate(zip(rows, cells)):
        contact = [(c, r[col[c]]) for c in ("plane", "socket") if c in col and r[col[c]] != ""]
        seen = not np.all(np.isnan(pts[i, :, 0])) if K else False
        if len(contact) > 1:
            raise CalibrationError(f"{path}, row {k}: both a plane and a socket; a contact is one or the other")
        if contact and seen:
            raise CalibrationError(f"{path}, row {k}, column {contact[0][0]}: a {contact[0][0]} contact with a "
                                   "measured point; a contact row leaves the points blank")
        if contact:
            kind[i] = contact[0][0]
            ids[contact[0][0]].append(contact[0][1])
        elif seen:
            kind[i] = "points"
        else:
            raise CalibrationError(f"{path}, row {k}: no point seen and no plane or socket; expected at least one "
                                   "point (x1, y1, z1, ...) or a contact")
    return kind, ids


def _point_models(poses: PoseSet, kind: np.ndarray, pts: np.ndarray, point_cols: list) -> tuple[list, list]:
    """The point rows' model: a :class:`PointModel` for one ``x, y, z`` point, else a
    :class:`MarkerModel` (points in metres).

    Returns
    -------
    models : list
        None or one model.
    model_rows : list of ndarray of int
        The records of each model.
    """
    m = np.flatnonzero(kind == "points")
    if not m.size:
        return [], []
    if pts.shape[1] == 1 and point_cols[0] == ("x", "y", "z"):
        return [PointModel(poses.subset(m), pts[m, 0] * 1e-3)], [m]
    return [MarkerModel(poses.subset(m), pts[m] * 1e-3)], [m]


def _contact_models(poses: PoseSet, kind: np.ndarray, ids: dict, socket_distances) -> tuple[list, list]:
    """The plane and socket rows' models (contacts indexed by name in order of appearance).

    Parameters
    ----------
    poses : PoseSet
        Every record's pose.
    kind : ndarray of str, shape (N,)
    ids : dict
        ``"plane"``, ``"socket"``: the contact name of each of those rows (:func:`_row_kinds`).
    socket_distances : sequence of str
        ``"A,B,MM"`` known distances between sockets.

    Returns
    -------
    models : list
    model_rows : list of ndarray of int
    """
    models, model_rows = [], []
    for c in ("plane", "socket"):
        m = np.flatnonzero(kind == c)
        if not m.size:
            continue
        names = tuple(dict.fromkeys(ids[c]))
        index = np.array([names.index(v) for v in ids[c]])
        if c == "plane":
            models.append(PlaneModel(poses.subset(m), index, names))
        else:
            dist = tuple(parse_socket_distance(t, names) for t in socket_distances)
            models.append(SocketModel(poses.subset(m), index, names, distances=dist))
        model_rows.append(m)
    return models, model_rows


def _point_columns(path, header) -> tuple[int, list[tuple[str, str, str]]]:
    """K and the (x, y, z) column names of each point; a K that differs between x, y, z is an error."""
    if {"x", "y", "z"} <= set(header) and not any(_POINT_RE.match(h) for h in header):
        return 1, [("x", "y", "z")]
    found: dict[str, set[int]] = {"x": set(), "y": set(), "z": set()}
    for h in header:
        m = _POINT_RE.match(h)
        if m:
            found[m.group(1)].add(int(m.group(2)))
    if not any(found.values()):
        return 0, []
    every = found["x"] | found["y"] | found["z"]
    K = max(every)
    for c in "xyz":
        lack = sorted(set(range(1, K + 1)) - found[c])
        if lack:
            raise CalibrationError(f"{path}: points up to {K} in the header but no column "
                                   f"{', '.join(f'{c}{i}' for i in lack)}; expected x1, y1, z1 .. x{K}, y{K}, z{K}")
    return K, [(f"x{i}", f"y{i}", f"z{i}") for i in range(1, K + 1)]
