"""Per-joint error frames ("Reduced Error Model for Learning-based Calibration of Serial
Manipulators", eq. 3-5) and joint offsets.

Error frame ``E_i`` is a twist ``e_i = (tx, ty, tz, rx, ry, rz)`` (m, rad) right-multiplied on
the frame after joint i: with the placement convention of this project (joint i+1's origin holds
the fixed part of DH transform A_i), the next joint's placement becomes ``placement * exp6(e_i)``,
and the tip frame's for the last joint, so that ``A_E = prod_i A_i E_i`` (the reduced-error-model
paper, eq. 4). To first order ``exp6(e_i)`` is the matrix of the reduced-error-model paper, eq. (3);
the reduced-error-model paper, eq. (5) is the ``rotxyz`` mask.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError
from ..core.params import Param, ParamSpace
from .effect import Effect, PoseSet, is_prismatic

#: Twist components in Pinocchio's Motion order (linear first), the reduced-error-model paper's e_i1..e_i6.
ERROR_FRAME_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
_MODELS = {"rotxyz": (3, 4, 5), "full": (0, 1, 2, 3, 4, 5)}


def error_frame_names(n_joints: int, model: str = "full") -> list[tuple[int, int]]:
    """``(joint, component)`` pairs of an error model, joint 1-based, component 0..5.

    Parameters
    ----------
    n_joints : int
    model : {"rotxyz", "full"}
        3 rotations per joint (the reduced-error-model paper, eq. 5) or all 6 components (the
        reduced-error-model paper, eq. 3).
    """
    if model not in _MODELS:
        raise CalibrationError(f"unknown error model {model!r}; expected one of {sorted(_MODELS)}")
    return [(j, c) for j in range(1, n_joints + 1) for c in _MODELS[model]]


@dataclass(frozen=True)
class ErrorFrames(Effect):
    """The ``geometry`` effect: a chosen subset of error-frame components.

    Parameters
    ----------
    components : tuple of (int, int)
        ``(joint, component)`` pairs, joint 1-based, component index into
        :data:`ERROR_FRAME_COMPONENTS`. Parameter names are ``e{joint}_{component}`` (``e2_rx``).
    """

    components: tuple[tuple[int, int], ...]
    name = "geometry"
    kind = "frame"
    constant_frame = True
    geometric = True
    scenario_joints = {"iiwa7": (3, 5)}

    @classmethod
    def hidden(cls, displacement, lever, torque, link):
        # a link length error, x4 to stand above the random 0.2 mm / 0.2 mrad geometry
        return {"field": "link_length", "size": 4 * displacement}

    @classmethod
    def example(cls, robot) -> "ErrorFrames":
        return cls(tuple(error_frame_names(robot.n_joints, "full")))

    def space(self) -> ParamSpace:
        return ParamSpace(tuple(
            Param(f"e{j}_{ERROR_FRAME_COMPONENTS[c]}", "geometry", "m" if c < 3 else "rad", j)
            for j, c in self.components
        ))

    def constant_frame_map(self, n_joints: int) -> np.ndarray:
        """(n_joints, 6, n_params): the pose-independent map of this effect."""
        G = np.zeros((n_joints, 6, len(self.components)))
        for k, (j, c) in enumerate(self.components):
            G[j - 1, c, k] = 1.0
        return G

    def frame_map(self, robot, poses: PoseSet) -> np.ndarray:
        G = self.constant_frame_map(robot.n_joints)
        return np.broadcast_to(G, (poses.n,) + G.shape)

    def to_json(self) -> dict:
        return {"effect": self.name, "components": [list(c) for c in self.components]}

    @classmethod
    def from_json(cls, d: dict) -> "ErrorFrames":
        return cls(tuple((int(j), int(c)) for j, c in d["components"]))

    def describe(self, values, robot, poses):
        per_joint: dict[int, list[str]] = {}
        for (j, c), v in zip(self.components, values):
            unit, scale = ("mm", 1e3) if c < 3 else ("mrad", 1e3)
            per_joint.setdefault(j, []).append(f"{ERROR_FRAME_COMPONENTS[c]} {v * scale:+.3f} {unit}")
        text = "; ".join(f"frame {j}: " + ", ".join(t) for j, t in sorted(per_joint.items()))
        i = int(np.argmax(np.abs(values))) if len(values) else 0
        c = self.components[i][1] if len(values) else 0
        return {"value": float(values[i]) if len(values) else 0.0, "unit": "m" if c < 3 else "rad", "text": text}


@dataclass(frozen=True)
class JointOffset(Effect):
    """``joint_offset``: a constant error of joint ``joint``'s zero (mastering/encoder offset).

    Parameter ``offset{j}`` [rad] (or [m] for a prismatic joint, :meth:`Effect.space_on`):
    q_true = q_measured + offset.
    """

    joint: int
    name = "joint_offset"
    kind = "joint"
    geometric = True
    driver, driver_unit = "angle", "rad"   # a constant: a flat line against the joint's angle
    scenario_joints = {"iiwa7": (2, 3, 4, 5, 6)}

    @classmethod
    def hidden(cls, displacement, lever, torque, link):
        # x3 to stand above the random 0.2 mrad geometry
        return {"field": "joint_offset", "size": 3 * displacement / lever}

    @classmethod
    def example(cls, robot) -> "JointOffset":
        return cls(min(2, robot.n_joints))

    def space(self) -> ParamSpace:
        return ParamSpace((Param(f"offset{self.joint}", self.name, "rad", self.joint),))

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        A = np.zeros((poses.n, robot.n_joints, 1))
        A[:, self.joint - 1, 0] = 1.0
        return A

    def joint_change_rate(self, robot, poses: PoseSet, values: np.ndarray) -> None:
        return None  # a constant: no dependence on q

    def describe(self, values, robot, poses):
        v = float(values[0])
        if is_prismatic(robot, self.joint):
            return {"value": v, "unit": "m",
                    "text": f"joint {self.joint} (prismatic) zero is off by {v:+.3e} m ({v * 1e3:+.4f} mm)"}
        return {"value": v, "unit": "rad",
                "text": f"joint {self.joint} zero is off by {v:+.3e} rad ({np.degrees(v):+.4f} deg)"}
