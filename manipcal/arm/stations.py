"""A tracker station given by its name or by its index, as the Python API takes it.

A calibration's stations are names (strings: the tracker file's ``station`` column, ``"0"`` for
a file without one); a caller may also count them, ``cal.point_predictor(0)``. Both forms are
accepted where one reading exists; where the stations are themselves numbers and the two
readings differ (stations ``("1", "0")`` and ``0``: the first station, or the station named
"0"?) the call is refused and asks for the name.
"""
from __future__ import annotations

import numbers

import numpy as np

from ..errors import CalibrationError

__all__ = ["station_index", "station_indices"]


def _known(stations) -> str:
    return f"this calibration knows {list(stations)} (a name, or an index 0..{len(stations) - 1})"


def station_index(stations, station) -> int:
    """The 0-based index of ``station`` among ``stations``.

    Parameters
    ----------
    stations : sequence of str
        The calibration's station names, in order.
    station : str or int
        A name, or an index 0..S-1 (``numpy`` integers too).

    Returns
    -------
    int

    Raises
    ------
    CalibrationError
        An unknown name, an index out of range, an integer that reads as two different stations
        (index and name), or another type; the message lists the stations.
    """
    stations = [str(s) for s in stations]
    if isinstance(station, (str, np.str_)):
        if str(station) in stations:
            return stations.index(str(station))
        raise CalibrationError(f"unknown tracker station {str(station)!r}; {_known(stations)}")
    if isinstance(station, numbers.Integral) and not isinstance(station, (bool, np.bool_)):
        k = int(station)
        by_name = stations.index(str(k)) if str(k) in stations else None
        by_index = k if 0 <= k < len(stations) else None
        if by_name is not None and by_index is not None and by_name != by_index:
            raise CalibrationError(f"tracker station {k}: the station at index {k} is {stations[k]!r}, and "
                                   f"another station is named {str(k)!r}; give the name as a string "
                                   f"({_known(stations)})")
        if by_index is None and by_name is None:
            raise CalibrationError(f"unknown tracker station {k}; {_known(stations)}")
        return by_index if by_index is not None else by_name
    raise CalibrationError(f"tracker station {station!r}: expected a name (str) or an index (int); "
                           f"{_known(stations)}")


def station_indices(stations, station, n: int) -> np.ndarray:
    """:func:`station_index` of one station for ``n`` poses, or of one per pose.

    Parameters
    ----------
    stations : sequence of str
    station : str or int, or sequence of them, length n
    n : int
        Number of poses.

    Returns
    -------
    ndarray of int, shape (n,)

    Raises
    ------
    CalibrationError
        As :func:`station_index`, naming every unknown station; a sequence whose length is not n.
    """
    arr = np.asarray(station, dtype=object)
    if arr.ndim == 0:
        return np.full(n, station_index(stations, arr.item()), dtype=int)
    if arr.shape != (n,):
        raise CalibrationError(f"expected one tracker station or one per pose ({n}), got shape {arr.shape}")
    values = [v.item() if isinstance(v, np.generic) else v for v in arr]
    found, bad = {}, []
    for v in dict.fromkeys(values):          # each distinct value once, in order
        try:
            found[v] = station_index(stations, v)
        except CalibrationError:
            bad.append(v)
    if bad:
        if len(bad) == 1:                    # one: its own message (an ambiguous index says why)
            station_index(stations, bad[0])
        raise CalibrationError(f"unknown tracker stations {[str(b) for b in bad]}; {_known(stations)}")
    return np.array([found[v] for v in values], dtype=int)
