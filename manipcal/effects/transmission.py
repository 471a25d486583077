"""``transmission``: cyclic gear transmission error of one joint.

dq_j = sum_{k=1..K} a_k sin(k q_j) + b_k cos(k q_j), parameters ``transmission{j}_s{k}`` and
``transmission{j}_c{k}`` [rad]. Harmonics of the joint angle, K = 3 by default.

The harmonics never extrapolate: ``prepare`` records the range of q_j on the training poses and
the effect is evaluated at q_j clamped to it (constant continuation beyond the ends: the
correction is held at its value at the nearest end). A range of a full turn or more determines
the periodic error everywhere and is not clamped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.params import Param, ParamSpace
from .effect import Effect, PoseSet

#: Smallest range of motion [rad] on which transmission harmonics are tried: half a turn.
MIN_SPAN_RAD = np.pi


@dataclass(frozen=True)
class Transmission(Effect):
    """Transmission harmonics of joint ``joint``.

    Parameters
    ----------
    joint : int
    harmonics : int
        K, the highest harmonic.
    q_range : (float, float) [rad], set by :meth:`prepare`
        The fitted range of q_j, to which q_j is clamped; None (an effect not prepared, or read
        from a calibration file written before the range was recorded): evaluated unclamped.
    """

    joint: int
    harmonics: int = 3
    q_range: tuple[float, float] | None = None
    name = "transmission"
    #: Prior standard deviation: cyclic gear and encoder errors and backlash of arm joints are tenths
    #: of a mrad (the IPA UR10's ripple: 0.3-0.4 mrad RMS, 1 mrad at its peak).
    PRIOR_BY_UNIT = {"rad": 5e-4, "m": 5e-4}
    kind = "joint"
    angular = True  # harmonics of q_j as an angle: not for a prismatic joint
    driver, driver_unit = "angle", "rad"
    range_driver = "joint"
    beyond_range = "held at its value at the range end"
    shaped = True
    scenario_joints = {"iiwa7": (1, 2, 3, 4, 5, 6)}

    @classmethod
    def hidden(cls, displacement, lever, torque, link):
        return {"field": "transmission", "size": displacement / lever}

    @classmethod
    def example(cls, robot) -> "Transmission":
        return cls(min(3, robot.n_joints))

    def extrapolates(self) -> bool:
        return not self.covers_a_turn

    def applicable(self, poses: PoseSet, robot=None) -> str | None:
        why = super().applicable(poses, robot)  # not on a prismatic joint
        if why:
            return why
        span = float(np.ptp(poses.q[:, self.joint - 1]))
        if span < MIN_SPAN_RAD:
            # over a short arc sin/cos(k q) are nearly constants and lines: their coefficients
            # are ill-determined and blow up outside the measured range (seen on the IPA UR10)
            return (f"joint {self.joint} moves over {np.degrees(span):.0f} deg, less than the "
                    f"{np.degrees(MIN_SPAN_RAD):.0f} deg a cyclic error needs to be told from geometry")
        return None

    def prepare(self, robot, poses: PoseSet) -> "Transmission":
        qj = poses.q[:, self.joint - 1]
        return Transmission(self.joint, self.harmonics, (float(qj.min()), float(qj.max())))

    @property
    def covers_a_turn(self) -> bool:
        """True when the fitted range spans a full turn: the periodic error is known everywhere."""
        return self.q_range is not None and self.q_range[1] - self.q_range[0] >= 2 * np.pi

    def space(self) -> ParamSpace:
        ps = []
        for k in range(1, self.harmonics + 1):
            ps.append(Param(f"transmission{self.joint}_s{k}", self.name, "rad", self.joint))
            ps.append(Param(f"transmission{self.joint}_c{k}", self.name, "rad", self.joint))
        return ParamSpace(tuple(ps))

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        qj = poses.q[:, self.joint - 1]
        if self.q_range is not None and not self.covers_a_turn:
            qj = np.clip(qj, *self.q_range)  # constant continuation beyond the fitted range
        A = np.zeros((poses.n, robot.n_joints, 2 * self.harmonics))
        for k in range(1, self.harmonics + 1):
            A[:, self.joint - 1, 2 * k - 2] = np.sin(k * qj)
            A[:, self.joint - 1, 2 * k - 1] = np.cos(k * qj)
        return A

    def joint_change_rate(self, robot, poses: PoseSet, values: np.ndarray) -> np.ndarray:
        """d dq_j / d q_j = sum_k k (a_k cos(k q_j) - b_k sin(k q_j)), zero where q_j is clamped
        (the correction is constant beyond the fitted range); shape (N, n, n)."""
        qj = poses.q[:, self.joint - 1]
        inside = np.ones(poses.n, dtype=bool)
        if self.q_range is not None and not self.covers_a_turn:
            inside = (qj > self.q_range[0]) & (qj < self.q_range[1])
        rate = np.zeros(poses.n)
        for k in range(1, self.harmonics + 1):
            a, b = values[2 * k - 2], values[2 * k - 1]
            rate += k * (a * np.cos(k * qj) - b * np.sin(k * qj))
        out = np.zeros((poses.n, robot.n_joints, robot.n_joints))
        out[:, self.joint - 1, self.joint - 1] = np.where(inside, rate, 0.0)
        return out

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "harmonics": self.harmonics,
                "q_range": None if self.q_range is None else list(self.q_range)}

    @classmethod
    def from_json(cls, d):
        # files of format version 1 have no range: their harmonics are evaluated unclamped, as
        # they were fitted and used then
        rng = d.get("q_range")
        return cls(int(d["joint"]), int(d.get("harmonics", 3)),
                   None if rng is None else (float(rng[0]), float(rng[1])))

    def describe(self, values, robot, poses):
        amps = np.hypot(values[0::2], values[1::2])
        k = int(np.argmax(amps))
        return {"value": float(amps[k]), "unit": "rad",
                "text": f"joint {self.joint} cyclic error, amplitudes per harmonic "
                        + ", ".join(f"k={i + 1}: {a:.3e} rad" for i, a in enumerate(amps))}
