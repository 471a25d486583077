"""The measurement protocol: what a model needs from the arm and what it gives back.

A measurement model turns the arm's prediction for its poses into residual rows. The arm gives
(:class:`ArmOutput`) the tool point of each pose and, when the model asks for it, the probe
orientation, both with their Jacobians with respect to the arm's parameters x (from
:meth:`manipcal.arm.model.ArmModel.evaluate` or :meth:`~manipcal.arm.model.ArmModel.evaluate_frames`). The
model adds its own *nuisance* parameters theta (marker offsets, plane poses, socket positions)
and returns

    r (m,),  dr/dx (m, P) = dr/dp Jp (+ dr/dR Jr),  dr/dtheta (m, p_theta),

the chain rule written once per model. :class:`manipcal.measurements.problem.Problem` stacks the
models of one data set over one parameter vector ``z = [x, theta_1, theta_2, ...]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..effects.effect import PoseSet
from ..core.params import ParamSpace


@dataclass(frozen=True)
class ArmOutput:
    """The arm's prediction for the poses of one measurement model.

    Attributes
    ----------
    p : ndarray, shape (N, 3) [m]
        Tool point, in the model's frame (``"tracker"``: each pose's station; ``"base"``).
    Jp : ndarray, shape (N, 3, P)
        d p / d x.
    R : ndarray, shape (N, 3, 3) or None
        Probe orientation in the tracker frame, ``base_in_tracker R_tip exp3(tool_r)``, when the
        model needs it.
    Jr : ndarray, shape (N, 3, P) or None
        Local rotation Jacobian: R(x + dx) = R(x) exp3(Jr dx).
    """

    p: np.ndarray
    Jp: np.ndarray | None
    R: np.ndarray | None = None
    Jr: np.ndarray | None = None


class Measurement:
    """Base of the measurement models (see the module docstring).

    Subclasses set the class attributes and implement :meth:`space`, :meth:`initial`,
    :meth:`rows` and :meth:`errors`.

    Attributes
    ----------
    kind : str
        ``"point"``, ``"markers"``, ``"plane"``, ``"socket"``.
    frame : {"tracker", "base"}
        Where the model's quantities live. Tracker-frame models make their stations'
        registration observable; base-frame ones (contacts with no tracker) fold it into their
        own parameters (a plane's pose in the tracker frame is a plane's pose in the base frame).
    needs_rotation : bool
        The model reads the probe orientation (the arm must have ``orientation=True``).
    uses_tool_point : bool
        The model's point is the arm's tool point (a reflector, the probe tip); markers are
        placed by their own offsets instead, and with markers alone the tool is held at zero.
    """

    kind = ""
    frame = "tracker"
    needs_rotation = False
    uses_tool_point = True
    poses: PoseSet

    def space(self) -> ParamSpace:
        """The nuisance parameters."""
        raise NotImplementedError

    @classmethod
    def example(cls, poses: PoseSet, rng: np.random.Generator) -> "Measurement":
        """A typical model of this kind on ``poses`` (measured values drawn from ``rng``, of the size
        of the arm's reach), for the contract tests: every kind has one."""
        raise NotImplementedError(f"measurement model {cls.__name__} has no example")

    def initial(self, out: ArmOutput) -> tuple["Measurement", np.ndarray]:
        """The model anchored on a first prediction (a plane's reference normal) and theta0."""
        raise NotImplementedError

    def rows(self, out: ArmOutput, theta: np.ndarray, jacobian: bool = True):
        """Residual rows.

        Returns
        -------
        r : ndarray, shape (m,) [m]
        Jx : ndarray, shape (m, P), or None
        Jtheta : ndarray, shape (m, len(space())), or None
        """
        raise NotImplementedError

    def errors(self, out: ArmOutput, theta: np.ndarray) -> np.ndarray:
        """One error per observation [m] (a marker's distance, a contact's distance to its plane,
        a socket contact's distance to the socket): what held-out scores average."""
        raise NotImplementedError

    def subset(self, idx) -> "Measurement":
        """The same model (same nuisance parameters) on the poses ``idx``."""
        raise NotImplementedError

    def row_groups(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose and observation of each residual row of :meth:`rows`, both (m,) int.

        Observations are numbered as :meth:`errors` lists them; -1 marks a row of no pose (a
        known distance between sockets: a constraint in every fit, held out and scored never).
        The default: one observation of 3 rows per pose (a point)."""
        rows = np.repeat(np.arange(self.poses.n), 3)
        return rows, rows

    def scale_direction(self, theta: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """d theta / d lambda when every length of the set-up grows by the factor (1 + lambda)
        about the point ``origin`` [m, base frame] (see :meth:`Problem.scale_direction`); zero for
        models that do not move with the arm's lengths (tracker-frame data measure them)."""
        return np.zeros(len(self.space()))

    def rotation_direction(self, theta: np.ndarray, axis: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """d theta / d angle when everything turns about ``axis`` through ``origin`` [base frame]
        (see :meth:`Problem.gauge`); zero for tracker-frame models."""
        return np.zeros(len(self.space()))

    def anchored_like(self, other: "Measurement") -> "Measurement":
        """This model (its data) with the anchors :meth:`initial` set on ``other`` (a model of the
        same kind and ids, e.g. the one fitted on training poses); most models have none."""
        return self

    @property
    def stations(self) -> set[int]:
        """Stations whose registration this model observes."""
        return set(np.unique(self.poses.station).tolist()) if self.frame == "tracker" else set()
