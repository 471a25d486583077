"""``point``: one measured point per pose, the arm's tool point (a tracker reflector).

The residual is ``p - p_meas`` [m, tracker frame]; no nuisance parameters (the reflector offset
is the arm's ``tool_x, tool_y, tool_z``). The layer's form of what
:func:`manipcal.arm.fitting.fit_model` fits, so that tracker points mix with the other kinds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..effects.effect import PoseSet
from ..errors import CalibrationError
from ..core.params import ParamSpace
from .model import ArmOutput, Measurement


@dataclass(frozen=True, eq=False)
class PointModel(Measurement):
    """Tracker points.

    Parameters
    ----------
    poses : PoseSet
    p_meas : ndarray, shape (N, 3) [m]
        Measured points in each pose's tracker frame.
    """

    poses: PoseSet
    p_meas: np.ndarray
    kind = "point"

    @classmethod
    def example(cls, poses, rng):
        return cls(poses, rng.normal(0.0, 1.0, (poses.n, 3)))

    def __post_init__(self):
        if np.shape(self.p_meas) != (self.poses.n, 3):
            raise CalibrationError(f"point: expected ({self.poses.n}, 3) measured points, got {np.shape(self.p_meas)}")

    def space(self) -> ParamSpace:
        return ParamSpace(())

    def initial(self, out: ArmOutput):
        return self, np.zeros(0)

    def rows(self, out: ArmOutput, theta: np.ndarray, jacobian: bool = True):
        r = (out.p - self.p_meas).ravel()
        if not jacobian:
            return r, None, None
        return r, out.Jp.reshape(-1, out.Jp.shape[2]), np.zeros((len(r), 0))

    def errors(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        return np.linalg.norm(out.p - self.p_meas, axis=1)

    def subset(self, idx) -> "PointModel":
        return PointModel(self.poses.subset(idx), self.p_meas[idx])
