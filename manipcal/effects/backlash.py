"""``backlash``: lost motion of one joint that depends on the direction it approached from.

dq_j = b_j * d_j with d_j in {-1, 0, +1} the approach direction (``dir{j}`` columns, or the
sign of the move from the previous pose in file order). Parameter ``backlash{j}`` [rad] is half
the dead band ([m] on a prismatic joint: lost motion is a length there, the effect applies as is).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.params import Param, ParamSpace
from .effect import Effect, PoseSet, is_prismatic


@dataclass(frozen=True)
class Backlash(Effect):
    joint: int
    name = "backlash"
    #: Prior standard deviation: cyclic gear and encoder errors and backlash of arm joints are tenths
    #: of a mrad (the IPA UR10's ripple: 0.3-0.4 mrad RMS, 1 mrad at its peak).
    PRIOR_BY_UNIT = {"rad": 5e-4, "m": 5e-4}
    kind = "joint"
    driver = "direction"
    inputs = ("direction",)
    scenario_joints = {"iiwa7": (1, 2, 3, 4, 5, 6)}

    @classmethod
    def hidden(cls, displacement, lever, torque, link):
        return {"field": "backlash", "size": displacement / lever}

    @classmethod
    def example(cls, robot) -> "Backlash":
        return cls(min(4, robot.n_joints))

    def space(self) -> ParamSpace:
        return ParamSpace((Param(f"backlash{self.joint}", self.name, "rad", self.joint),))

    def applicable(self, poses: PoseSet, robot=None) -> str | None:
        if poses.direction is None:
            return "no approach directions (dir columns or pose order)"
        d = poses.direction[:, self.joint - 1]
        if np.sum(d > 0) < 3 or np.sum(d < 0) < 3:
            return f"joint {self.joint} is approached from one side only"
        return None

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        A = np.zeros((poses.n, robot.n_joints, 1))
        if poses.direction is not None:
            A[:, self.joint - 1, 0] = poses.direction[:, self.joint - 1]
        return A

    def joint_change_rate(self, robot, poses: PoseSet, values: np.ndarray) -> None:
        return None  # depends on the approach direction only, not on q

    def describe(self, values, robot, poses):
        v = float(values[0])
        if is_prismatic(robot, self.joint):
            return {"value": v, "unit": "m",
                    "text": f"joint {self.joint} (prismatic) backlash: half dead band {v:+.3e} m ({v * 1e3:+.4f} mm)"}
        return {"value": v, "unit": "rad",
                "text": f"joint {self.joint} backlash: half dead band {v:+.3e} rad ({np.degrees(v) * 3600:+.1f} arcsec)"}
