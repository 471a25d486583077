"""``thermal``: a link grows with temperature.

The translation t_i of the fixed placement after joint i (the link from joint i to joint i+1, or
to the tip for the last joint) becomes t_i (1 + k_i (T - T0)), T from the ``temp_c`` column and
T0 the mean training temperature. Parameter ``thermal{i}`` [1/K] is the linear expansion
coefficient (aluminium ~2.3e-5 /K, steel ~1.2e-5 /K). As an error twist on frame i
(placement * exp6(e)), the translation part is e_t = k_i (T - T0) R_i^T t_i.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.params import Param, ParamSpace
from .effect import Effect, PoseSet

#: Links shorter than this carry no measurable growth and are not candidates [m].
MIN_LINK_LENGTH = 1e-3
#: A temperature spread below this cannot separate growth from geometry [K].
MIN_TEMP_SPREAD = 0.5


def link_translation(robot, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation of the fixed placement after ``joint`` (1-based)."""
    model = robot.model
    if joint < robot.n_joints:
        M = model.jointPlacements[joint + 1]
    else:
        M = model.frames[robot.tip_id].placement
    return np.array(M.rotation), np.array(M.translation)


@dataclass(frozen=True)
class Thermal(Effect):
    joint: int
    t0_c: float | None = None
    name = "thermal"
    kind = "frame"
    driver, driver_unit = "temperature", "deg C"
    range_driver = "temperature"
    beyond_range = "extrapolated linearly in the temperature"
    inputs = ("temp_c",)
    on_link = True
    scenario_joints = {"iiwa7": (1, 3, 5)}

    @classmethod
    def hidden(cls, displacement, lever, torque, link):
        # a 15 K warm-up grows the link by ``displacement``
        return {"field": "thermal", "size": displacement / (15.0 * link), "temp_range_c": (20.0, 35.0)}

    @classmethod
    def example(cls, robot) -> "Thermal":
        return cls(min(3, robot.n_joints))

    def space(self) -> ParamSpace:
        return ParamSpace((Param(f"thermal{self.joint}", self.name, "1/K", self.joint),))

    def applicable(self, poses: PoseSet, robot=None) -> str | None:
        if poses.temp_c is None:
            return "no temp_c column"
        if np.ptp(poses.temp_c) < MIN_TEMP_SPREAD:
            return f"temperature spread {np.ptp(poses.temp_c):.2f} K is below {MIN_TEMP_SPREAD} K"
        return None

    def prepare(self, robot, poses: PoseSet) -> "Thermal":
        return Thermal(self.joint, float(np.mean(poses.temp_c)))

    def frame_map(self, robot, poses: PoseSet) -> np.ndarray:
        R, t = link_translation(robot, self.joint)
        G = np.zeros((poses.n, robot.n_joints, 6, 1))
        if poses.temp_c is not None:
            dT = poses.temp_c - (self.t0_c or 0.0)
            G[:, self.joint - 1, :3, 0] = dT[:, None] * (R.T @ t)[None, :]
        return G

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "t0_c": self.t0_c}

    @classmethod
    def from_json(cls, d):
        return cls(int(d["joint"]), d.get("t0_c"))

    def describe(self, values, robot, poses):
        k = float(values[0])
        _, t = link_translation(robot, self.joint)
        return {"value": k, "unit": "1/K",
                "text": f"link after joint {self.joint} ({np.linalg.norm(t) * 1e3:.0f} mm) grows "
                        f"{k:.3e} per K ({k * np.linalg.norm(t) * 1e6:.2f} um/K) around {self.t0_c:.2f} C"}
