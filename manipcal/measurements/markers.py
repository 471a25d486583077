"""``markers``: a rigid body of K markers on the tip, some hidden in some poses (motion capture).

Marker k sits at ``o_k`` [m] in the tip frame, relative to the arm's tool point (which is held
at zero when markers are the only tracker data: the offsets then start at the tip frame's
origin). In each pose's tracker frame

    p_k = p + R o_k,       p, R: the arm's tool point and probe orientation,

with the Jacobians (R's local perturbation R exp3(Jr dx), see :class:`~manipcal.measurements.model.ArmOutput`)

    dp_k/dx = Jp - R [o_k]x Jr,       dp_k/do_k = R.

Three or more markers seen in a pose carry the marker body's orientation: the fit uses it
through these rows (the arm's orientation Jacobian enters every marker's rows), not as a
separate rotation residual. A hidden marker (NaN) gives no rows.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..arm.model import skew
from ..effects.effect import PoseSet
from ..errors import CalibrationError
from ..core.params import Param, ParamSpace
from .model import ArmOutput, Measurement


@dataclass(frozen=True, eq=False)
class MarkerModel(Measurement):
    """Several markers per pose.

    Parameters
    ----------
    poses : PoseSet
    p_meas : ndarray, shape (N, K, 3) [m]
        Measured markers in each pose's tracker frame; NaN where a marker was not seen.
    """

    poses: PoseSet
    p_meas: np.ndarray
    kind = "markers"
    needs_rotation = True
    uses_tool_point = False

    @classmethod
    def example(cls, poses, rng):
        markers = rng.normal(0.0, 1.0, (poses.n, 4, 3))
        markers[rng.random((poses.n, 4)) < 0.25] = np.nan   # a quarter hidden, one always seen
        markers[:, 0] = rng.normal(0.0, 1.0, (poses.n, 3))
        return cls(poses, markers)

    def __post_init__(self):
        m = np.asarray(self.p_meas, dtype=float)
        if m.ndim != 3 or m.shape[0] != self.poses.n or m.shape[2] != 3:
            raise CalibrationError(f"markers: expected ({self.poses.n}, K, 3) measured points, got {m.shape}")
        partly = np.any(np.isnan(m), axis=2) & ~np.all(np.isnan(m), axis=2)
        if np.any(partly):
            i, k = np.argwhere(partly)[0]
            raise CalibrationError(f"markers: pose {i + 1}, marker {k + 1} is partly blank")

    @property
    def n_markers(self) -> int:
        return self.p_meas.shape[1]

    @cached_property
    def seen(self) -> np.ndarray:
        """(N, K) bool: the marker was seen in the pose."""
        return ~np.any(np.isnan(self.p_meas), axis=2)

    def space(self) -> ParamSpace:
        return ParamSpace(tuple(Param(f"marker{k + 1}_{c}", "markers", "m", None)
                                for k in range(self.n_markers) for c in "xyz"))

    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """(pose indices, points) of the most seen marker: the closed-form registration's data."""
        k = int(np.argmax(self.seen.sum(axis=0)))
        idx = np.flatnonzero(self.seen[:, k])
        return idx, self.p_meas[idx, k]

    def initial(self, out: ArmOutput):
        """Offsets by least squares given the arm: o_k = mean over seen poses of R^T (p_k - p)."""
        local = np.einsum("nji,nkj->nki", out.R, self.p_meas - out.p[:, None, :])   # (N, K, 3)
        o = np.array([local[self.seen[:, k], k].mean(axis=0) if self.seen[:, k].any() else np.zeros(3)
                      for k in range(self.n_markers)])
        return self, o.ravel()

    def predict(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        """Every marker in every pose, shape (N, K, 3) [m, tracker frame]."""
        o = np.asarray(theta, dtype=float).reshape(-1, 3)
        return out.p[:, None, :] + np.einsum("nij,kj->nki", out.R, o)

    def rows(self, out: ArmOutput, theta: np.ndarray, jacobian: bool = True):
        o = np.asarray(theta, dtype=float).reshape(-1, 3)
        n_idx, k_idx = np.nonzero(self.seen)   # pose-major: the rows of a pose together
        r = (self.predict(out, theta)[n_idx, k_idx] - self.p_meas[n_idx, k_idx]).ravel()
        if not jacobian:
            return r, None, None
        R = out.R[n_idx]
        # dp_k/dx = Jp - R [o_k]x Jr, one (3, P) block per observation
        Jx = out.Jp[n_idx] - (R @ skew(o[k_idx])) @ out.Jr[n_idx]
        Jt = np.zeros((len(n_idx), 3, o.size))
        for k in range(self.n_markers):
            sel = k_idx == k
            Jt[sel, :, 3 * k: 3 * k + 3] = R[sel]
        return r, Jx.reshape(-1, Jx.shape[2]), Jt.reshape(-1, o.size)

    def row_groups(self):
        """3 rows per seen marker, pose-major (as :meth:`rows`)."""
        n_idx, _ = np.nonzero(self.seen)
        return np.repeat(n_idx, 3), np.repeat(np.arange(len(n_idx)), 3)

    def errors(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(self.predict(out, theta) - self.p_meas, axis=2)
        return d[self.seen]

    def subset(self, idx) -> "MarkerModel":
        return MarkerModel(self.poses.subset(idx), self.p_meas[idx])
