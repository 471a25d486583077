"""``plane``: the probe tip touches one of a few flat surfaces whose poses are unknown.

A plane is ``{p : n . p = d}`` in the robot base frame, n a unit normal. Its three degrees of
freedom are parametrised minimally on the manifold around a reference normal n0 (set from the
first prediction, :meth:`PlaneModel.initial`):

    n(a) = exp3(B a) n0,   B (3, 2) an orthonormal basis of the plane orthogonal to n0,

``a = (a1, a2)`` [rad] and the offset ``d`` [m]; the chart covers every normal within a half
turn of n0. A contact's residual is the signed distance ``n . p - d`` [m] with

    dr/dx = n^T Jp,   dr/da = -p^T exp3(B a) [n0]x Jexp3(B a) B,   dr/dd = -1

(Pinocchio's Jexp3 is the right Jacobian: exp3(w + dw) = exp3(w) exp3(Jexp3(w) dw)).

Registration is not observable from contacts: a plane's pose in a tracker frame is another
plane's pose in the base frame. The model lives in the base frame and the plane parameters
absorb it (:class:`~manipcal.measurements.problem.Problem` holds the registration of stations
without tracker data fixed).

What plane contacts cannot see (checked in ``tests/test_measure_identifiability.py``): any
motion of the tip within the plane and any rotation about its normal leave every residual
unchanged, so with one plane the robot's errors are seen only along one direction; three
planes in general position see every translation. No plane sees an overall scale: scaling
every length of the arm, the tool and every plane offset ``d`` by one factor scales every
residual by it, so the nominal's zero residual stays zero.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..effects.effect import PoseSet
from ..errors import CalibrationError
from ..core.params import Param, ParamSpace
from .model import ArmOutput, Measurement


def tangent_basis(n0: np.ndarray) -> np.ndarray:
    """An orthonormal basis (3, 2) of the plane orthogonal to the unit vector ``n0``."""
    n0 = np.asarray(n0, dtype=float)
    e = np.eye(3)[int(np.argmin(np.abs(n0)))]
    b1 = np.cross(n0, e)
    b1 /= np.linalg.norm(b1)
    return np.column_stack([b1, np.cross(n0, b1)])


def normal_jacobian(n0: np.ndarray, a: np.ndarray) -> np.ndarray:
    """d n / d a (3, 2) of the chart n(a) = exp3(B a) n0 (see the module docstring)."""
    B = tangent_basis(n0)
    w = B @ a
    return -pin.exp3(w) @ pin.skew(n0) @ pin.Jexp3(w) @ B


#: Points whose RMS distance from their best-fitting line is below this [m] are collinear: they
#: fix no plane (1 um: far below any contact scatter, far above round-off on metre coordinates).
COLLINEAR_M = 1e-6


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal, offset) through points (M, 3) [m] by SVD.

    Raises
    ------
    CalibrationError
        Fewer than 3 points, or points on a line (RMS distance from it below
        :data:`COLLINEAR_M`): any plane through that line fits them.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise CalibrationError(f"a plane needs at least 3 points that are not on one line, got {len(points)}")
    c = points.mean(axis=0)
    _, sv, Vt = np.linalg.svd(points - c)
    off_line = np.sqrt((sv[1] ** 2 + sv[2] ** 2) / len(points))   # RMS distance from the best line
    if off_line < COLLINEAR_M:
        raise CalibrationError(f"a plane needs at least 3 points that are not on one line: its {len(points)} "
                               f"points lie within {off_line * 1e3:.2g} mm (RMS) of a line")
    n = Vt[-1]
    return n, float(n @ c)


@dataclass(frozen=True, eq=False)
class PlaneModel(Measurement):
    """Contacts with unknown planes.

    Parameters
    ----------
    poses : PoseSet
    plane : ndarray of int, shape (N,)
        Index of each contact's plane in ``ids``.
    ids : tuple of str
        Plane names (the CSV ``plane`` column).
    n0 : ndarray, shape (len(ids), 3), optional
        Reference normals of the chart; set by :meth:`initial`.
    """

    poses: PoseSet
    plane: np.ndarray
    ids: tuple
    n0: np.ndarray | None = None
    kind = "plane"
    frame = "base"

    @classmethod
    def example(cls, poses, rng):
        return cls(poses, np.arange(poses.n) % 3, ("A", "B", "C"), n0=np.linalg.qr(rng.normal(size=(3, 3)))[0])

    def __post_init__(self):
        if np.shape(self.plane) != (self.poses.n,):
            raise CalibrationError(f"plane: expected {self.poses.n} plane indices, got {np.shape(self.plane)}")

    def space(self) -> ParamSpace:
        return ParamSpace(tuple(Param(f"plane_{p}_{c}", "plane", u, None)
                                for p in self.ids for c, u in (("a1", "rad"), ("a2", "rad"), ("d", "m"))))

    def initial(self, out: ArmOutput):
        """Each plane fitted to its predicted contact points; the chart is anchored on it."""
        n0, theta = np.zeros((len(self.ids), 3)), np.zeros(3 * len(self.ids))
        for j, name in enumerate(self.ids):
            pts = out.p[self.plane == j]
            if len(pts) < 3:
                raise CalibrationError(f"plane {name!r} has {len(pts)} contacts; at least 3 are needed")
            try:
                n0[j], theta[3 * j + 2] = fit_plane(pts)
            except CalibrationError as exc:
                raise CalibrationError(f"plane {name!r}: {exc} (its contacts' predicted tip points)") from None
        return PlaneModel(self.poses, self.plane, self.ids, n0), theta

    def normals(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit normals (J, 3) and offsets (J,) [m] at theta."""
        if self.n0 is None:
            raise CalibrationError("PlaneModel.initial() must run before use")
        t = np.asarray(theta, dtype=float).reshape(-1, 3)
        n = np.array([pin.exp3(tangent_basis(n0) @ a) @ n0 for n0, a in zip(self.n0, t[:, :2])])
        return n, t[:, 2]

    def signed_distance(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        n, d = self.normals(theta)
        return np.einsum("ni,ni->n", n[self.plane], out.p) - d[self.plane]

    def rows(self, out: ArmOutput, theta: np.ndarray, jacobian: bool = True):
        r = self.signed_distance(out, theta)
        if not jacobian:
            return r, None, None
        n, _ = self.normals(theta)
        t = np.asarray(theta, dtype=float).reshape(-1, 3)
        Jx = np.einsum("ni,nip->np", n[self.plane], out.Jp)
        Jt = np.zeros((len(r), t.size))
        for j, n0 in enumerate(self.n0):
            dn_da = normal_jacobian(n0, t[j, :2])
            sel = self.plane == j
            Jt[sel, 3 * j: 3 * j + 2] = out.p[sel] @ dn_da
            Jt[sel, 3 * j + 2] = -1.0
        return r, Jx, Jt

    def row_groups(self):
        """One row per contact."""
        rows = np.arange(self.poses.n)
        return rows, rows

    def errors(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        return np.abs(self.signed_distance(out, theta))

    def scale_direction(self, theta: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Scaling about ``origin`` keeps the normals and moves each offset to d + lambda (d - n.o)."""
        n, d = self.normals(theta)
        v = np.zeros((len(self.ids), 3))
        v[:, 2] = d - n @ origin
        return v.ravel()

    def rotation_direction(self, theta: np.ndarray, axis: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Turning about the axis through o: dn = axis x n (tangent: through the chart's d n / d a),
        dd = (axis x n) . o."""
        n, _ = self.normals(theta)
        t = np.asarray(theta, dtype=float).reshape(-1, 3)
        v = np.zeros_like(t)
        for j, n0 in enumerate(self.n0):
            dn = np.cross(axis, n[j])
            v[j, :2] = np.linalg.lstsq(normal_jacobian(n0, t[j, :2]), dn, rcond=None)[0]
            v[j, 2] = dn @ origin
        return v.ravel()

    def anchored_like(self, other: "PlaneModel") -> "PlaneModel":
        if tuple(other.ids) != tuple(self.ids):
            raise CalibrationError(f"planes {self.ids} and {other.ids} differ")
        return PlaneModel(self.poses, self.plane, self.ids, other.n0)

    def subset(self, idx) -> "PlaneModel":
        return PlaneModel(self.poses.subset(idx), self.plane[idx], self.ids, self.n0)
