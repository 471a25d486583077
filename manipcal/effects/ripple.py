"""``ripple``: a joint-angle error table, for cyclic errors a few harmonics do not describe.

dq_j(q_j) is linear between knots ``step`` apart (hat functions). ``prepare`` lays the knots over
the training range of q_j (less the ``trim`` share of poses at each end, where a knot would rest
on a handful of poses) and drops knots supported by fewer than ``min_support`` poses; the hat
functions vanish one step beyond the end knots, so the table corrects nothing outside the range
it was measured on (a ripple of unknown phase is better left alone than extrapolated). With
``detrend`` = d >= 0 the knot values are constrained orthogonal to the polynomials of degree <= d
over the knots, so the table carries only the ripple and cannot trade smooth trends with the
geometry or the compliance. Parameters ``ripple{j}_{k}`` [rad] (coordinates in that subspace).

Defaults (4 deg knots, trend of degree 1 removed, every knot the data touch) come from the IPA
UR10 (docs/ur10_findings.md): with compliance@2 and orientations, tables on joints 1-3 took the
held-out error of series C from 0.44 to 0.157 mm and of series B (other poses, same station)
from 0.64 to 0.46 mm, where harmonics of the joint angle explained < 1 %. With no trend removed
the tables trade their linear part with the geometry and extrapolate worse (B 1.02 mm averaged
over 10 draws, against 0.62). A table is for ripple: a slow error (a few harmonics over the whole
range, a gear-ratio scale) is ``transmission``'s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.params import Param, ParamSpace
from ..io.tracker import distinct_poses
from .effect import Effect, PoseSet

#: Default fewest training poses under a knot's hat: 1 keeps every knot the data touch (a knot
#: without poses is a zero column, eliminated by identifiability). On the IPA UR10 tables 10 was
#: used, against knots fitted to the noise of a handful of poses at the ends of the range; on
#: uniformly spread poses it opens holes in the table (a simulated cyclic error: 0.063 mm held-out
#: mean with 10, 0.017 with 1, noise floor 0.016).
MIN_SUPPORT = 1


@dataclass(frozen=True)
class Ripple(Effect):
    """Joint-angle error table of joint ``joint`` (see the module docstring).

    Parameters
    ----------
    joint : int
    step : float [rad]
        Knot spacing.
    detrend : int
        Degree of the polynomial trend removed (-1: none).
    knots, width : set by :meth:`prepare`
    wrap : bool
        Treat q_j modulo one turn.
    trim : float
        Share of poses left out at each end of the range when laying the knots.
    min_support : int
        Fewest poses under a kept knot's hat.
    """

    joint: int
    step: float = float(np.deg2rad(4.0))
    detrend: int = 1
    knots: tuple = ()
    wrap: bool = False
    trim: float = 0.0
    width: float = 0.0
    min_support: int = MIN_SUPPORT
    name = "ripple"
    #: Prior standard deviation: cyclic gear and encoder errors and backlash of arm joints are tenths
    #: of a mrad (the IPA UR10's ripple: 0.3-0.4 mrad RMS, 1 mrad at its peak).
    PRIOR_BY_UNIT = {"rad": 5e-4, "m": 5e-4}
    kind = "joint"
    angular = True  # a table over q_j as an angle (knots in deg, wrap): not for a prismatic joint
    driver, driver_unit = "angle", "rad"
    range_driver = "joint"
    beyond_range = "no correction"
    shaped = True

    @classmethod
    def example(cls, robot) -> "Ripple":
        return cls(min(4, robot.n_joints))

    def _n_params(self) -> int:
        return max(1, len(self.knots) - (self.detrend + 1))

    def space(self) -> ParamSpace:
        return ParamSpace(tuple(Param(f"ripple{self.joint}_{k}", self.name, "rad", self.joint)
                                for k in range(self._n_params())))

    def applicable(self, poses: PoseSet, robot=None) -> str | None:
        why = super().applicable(poses, robot)  # not on a prismatic joint
        if why:
            return why
        span = float(np.ptp(poses.q[:, self.joint - 1])) if poses.n else 0.0
        need = (self.detrend + 3) * self.step
        if span < need:
            # fewer knots than the trend removed plus two leave no ripple to fit
            return (f"joint {self.joint} moves over {np.degrees(span):.1f} deg, less than the "
                    f"{np.degrees(need):.0f} deg ({self.detrend + 3} knots) a ripple table needs")
        knots, _ = self._lay_knots(poses.q[:, self.joint - 1])
        if len(knots) < self.detrend + 3:
            # e.g. a joint measured at two angles only: the two end knots, no ripple left to fit
            n_values = distinct_poses(poses.q[:, [self.joint - 1]])
            return (f"joint {self.joint} takes {n_values} distinct value{'s' if n_values != 1 else ''}: "
                    f"{len(knots)} of the table's knots ({np.degrees(self.step):.0f} deg apart) have poses under "
                    f"them, fewer than the {self.detrend + 3} a ripple table needs")
        return None

    def _lay_knots(self, qj: np.ndarray) -> tuple[np.ndarray, float]:
        """The knots over the range of ``qj`` [rad] that keep ``min_support`` poses under their
        hats, and the hat half-width [rad]."""
        lo, hi = (float(v) for v in np.quantile(qj, [self.trim, 1.0 - self.trim]))
        n = max(self.detrend + 3, int(np.ceil((hi - lo) / self.step)) + 1)
        knots = np.linspace(lo, hi, n)
        width = float(knots[1] - knots[0])
        # a knot whose hat covers fewer than min_support poses is dropped: the table is zero in a
        # gap of the training range as it is outside it
        support = np.sum(np.abs(qj[:, None] - knots[None, :]) < width, axis=0)
        return knots[support >= self.min_support], width

    def prepare(self, robot, poses: PoseSet) -> "Ripple":
        knots, width = self._lay_knots(poses.q[:, self.joint - 1])
        return Ripple(self.joint, self.step, self.detrend, tuple(float(v) for v in knots),
                      self.wrap, self.trim, width, self.min_support)

    def _subspace(self) -> np.ndarray:
        k = np.asarray(self.knots)
        if self.detrend < 0:
            return np.eye(len(k))
        u = (k - k.mean()) / (np.ptp(k) / 2)
        V = np.vander(u, self.detrend + 1)
        U, _, _ = np.linalg.svd(V, full_matrices=True)
        return U[:, self.detrend + 1:]

    def values_at_knots(self, x: np.ndarray) -> np.ndarray:
        """Table values [rad] at the knots from the effect's parameters."""
        return self._subspace() @ x

    def basis(self, qj: np.ndarray) -> np.ndarray:
        k = np.asarray(self.knots)
        h = self.width
        if self.wrap:  # the same physical angle one turn away: into [first knot - h, + 2 pi)
            qj = k[0] - h + np.mod(qj - (k[0] - h), 2 * np.pi)
        return np.clip(1.0 - np.abs(qj[:, None] - k[None, :]) / h, 0.0, None) @ self._subspace()

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        A = np.zeros((poses.n, robot.n_joints, self._n_params()))
        A[:, self.joint - 1, :] = self.basis(poses.q[:, self.joint - 1])
        return A

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "step": self.step, "detrend": self.detrend,
                "knots": list(self.knots), "wrap": self.wrap, "trim": self.trim, "width": self.width,
                "min_support": self.min_support}

    @classmethod
    def from_json(cls, d):
        return cls(int(d["joint"]), float(d["step"]), int(d["detrend"]), tuple(float(v) for v in d["knots"]),
                   bool(d.get("wrap", False)), float(d.get("trim", 0.0)), float(d["width"]),
                   int(d.get("min_support", MIN_SUPPORT)))

    def describe(self, values, robot, poses):
        qj = poses.q[:, self.joint - 1]
        dq = self.basis(qj) @ values
        rms = float(np.sqrt(np.mean(dq ** 2)))
        lo, hi = (np.degrees(self.knots[0]), np.degrees(self.knots[-1])) if self.knots else (0.0, 0.0)
        return {"value": rms, "unit": "rad",
                "text": f"joint {self.joint} ripple over {lo:.0f}..{hi:.0f} deg: {rms:.3e} rad RMS, "
                        f"{np.max(np.abs(dq)) if len(dq) else 0.0:.3e} rad at most ({len(self.knots)} knots)"}
