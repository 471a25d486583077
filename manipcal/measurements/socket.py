"""``socket``: the tool tip is pushed into a fixed socket (a cone, a ball cup) from many poses.

Socket j is at an unknown point ``s_j`` [m] of the robot base frame; a contact's residual is
``p - s_j`` (3 rows) with dr/dx = Jp, dr/ds_j = -I. Like planes, sockets see no registration
(their positions absorb it; the model lives in the base frame).

**Scale.** Without a known length sockets cannot see the arm's overall scale: scaling every
length of the arm, the tool and every socket position by one factor scales every residual by it,
so the nominal's zero residual stays zero, one direction of the parameters the data do not
determine (tests/test_measure_identifiability.py counts it). A known distance D between two
sockets (``--socket-distance A,B,MM``) adds the row ``w (|s_A - s_B| - D)`` and removes it; its
weight ``w`` (1 by default) weighs it as one more contact coordinate of the same noise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..effects.effect import PoseSet
from ..errors import CalibrationError
from ..core.params import Param, ParamSpace
from .model import ArmOutput, Measurement


def parse_socket_distance(text: str, ids) -> tuple[int, int, float]:
    """``"A,B,MM"`` -> (index of A, index of B, distance [m]) among the socket ``ids``."""
    parts = [s.strip() for s in str(text).split(",")]
    if len(parts) != 3:
        raise CalibrationError(f"--socket-distance {text!r}: expected A,B,MM (two socket ids and a distance in mm)")
    a, b, mm = parts
    ids = [str(i) for i in ids]
    for s in (a, b):
        if s not in ids:
            raise CalibrationError(f"--socket-distance {text!r}: no socket {s!r}; sockets in the data: {ids}")
    try:
        D = float(mm) * 1e-3
    except ValueError:
        raise CalibrationError(f"--socket-distance {text!r}: distance {mm!r} is not a number (mm)") from None
    if a == b or not 0 < D < np.inf:   # 'nan' and 'inf' parse as floats
        raise CalibrationError(f"--socket-distance {text!r}: expected two different sockets and a finite positive distance in mm")
    return ids.index(a), ids.index(b), D


@dataclass(frozen=True, eq=False)
class SocketModel(Measurement):
    """Contacts with fixed sockets.

    Parameters
    ----------
    poses : PoseSet
    socket : ndarray of int, shape (N,)
        Index of each contact's socket in ``ids``.
    ids : tuple of str
    distances : tuple of (int, int, float)
        Known distances (socket index, socket index, [m]).
    distance_weight : float
        Weight of a known distance's row (its residual is in metres, as a contact's).
    """

    poses: PoseSet
    socket: np.ndarray
    ids: tuple
    distances: tuple = ()
    distance_weight: float = 1.0
    kind = "socket"
    frame = "base"

    @classmethod
    def example(cls, poses, rng):
        return cls(poses, np.arange(poses.n) % 2, ("s", "t"), distances=((0, 1, 0.3),), distance_weight=2.0)

    def __post_init__(self):
        if np.shape(self.socket) != (self.poses.n,):
            raise CalibrationError(f"socket: expected {self.poses.n} socket indices, got {np.shape(self.socket)}")

    def space(self) -> ParamSpace:
        return ParamSpace(tuple(Param(f"socket_{s}_{c}", "socket", "m", None) for s in self.ids for c in "xyz"))

    def initial(self, out: ArmOutput):
        """Each socket at the mean of its predicted contact points."""
        s = np.zeros((len(self.ids), 3))
        for j, name in enumerate(self.ids):
            m = self.socket == j
            if not m.any():
                raise CalibrationError(f"socket {name!r} has no contact")
            s[j] = out.p[m].mean(axis=0)
        return self, s.ravel()

    def rows(self, out: ArmOutput, theta: np.ndarray, jacobian: bool = True):
        s = np.asarray(theta, dtype=float).reshape(-1, 3)
        r = np.concatenate([(out.p - s[self.socket]).ravel(), self._distance_rows(s)])
        if not jacobian:
            return r, None, None
        N, P = self.poses.n, out.Jp.shape[2]
        Jx = np.zeros((len(r), P))
        Jx[: 3 * N] = out.Jp.reshape(-1, P)
        Jt = np.zeros((len(r), s.size))
        for j in range(len(self.ids)):
            rows = np.flatnonzero(self.socket == j)
            for c in range(3):
                Jt[3 * rows + c, 3 * j + c] = -1.0
        for k, (a, b, _) in enumerate(self.distances):
            u = (s[a] - s[b]) / np.linalg.norm(s[a] - s[b])
            Jt[3 * N + k, 3 * a: 3 * a + 3] = self.distance_weight * u
            Jt[3 * N + k, 3 * b: 3 * b + 3] = -self.distance_weight * u
        return r, Jx, Jt

    def _distance_rows(self, s: np.ndarray) -> np.ndarray:
        return np.array([self.distance_weight * (np.linalg.norm(s[a] - s[b]) - D) for a, b, D in self.distances])

    def row_groups(self):
        """3 rows per contact, then one row of no pose per known distance."""
        rows = np.concatenate([np.repeat(np.arange(self.poses.n), 3), np.full(len(self.distances), -1)])
        return rows, rows

    def errors(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        s = np.asarray(theta, dtype=float).reshape(-1, 3)
        return np.linalg.norm(out.p - s[self.socket], axis=1)

    def scale_direction(self, theta: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Scaling about ``origin`` moves each socket to s + lambda (s - o)."""
        return (np.asarray(theta, dtype=float).reshape(-1, 3) - origin).ravel()

    def rotation_direction(self, theta: np.ndarray, axis: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Turning about the axis moves each socket by axis x (s - o)."""
        return np.cross(axis, np.asarray(theta, dtype=float).reshape(-1, 3) - origin).ravel()

    def subset(self, idx) -> "SocketModel":
        return SocketModel(self.poses.subset(idx), self.socket[idx], self.ids, self.distances, self.distance_weight)
