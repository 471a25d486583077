"""The effect contract and the pose set effects are evaluated on."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from ..errors import CalibrationError
from ..core.params import ParamSpace


@dataclass(frozen=True)
class PoseSet:
    """The inputs of a prediction, validated once at the boundary.

    Attributes
    ----------
    q : ndarray, shape (N, n) [rad]
        Measured (commanded) joint angles.
    station : ndarray of int, shape (N,)
        Index of each pose's tracker station in the model's station list.
    temp_c : ndarray, shape (N,) [deg C] or None
    direction : ndarray, shape (N, n) in {-1, 0, 1} or None
        Approach direction of each joint (for backlash).
    """

    q: np.ndarray
    station: np.ndarray
    temp_c: np.ndarray | None = None
    direction: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.q)

    def subset(self, idx) -> "PoseSet":
        """The poses selected by an index array or boolean mask."""
        return PoseSet(
            q=self.q[idx],
            station=self.station[idx],
            temp_c=None if self.temp_c is None else self.temp_c[idx],
            direction=None if self.direction is None else self.direction[idx],
        )


def direction_from_order(q: np.ndarray) -> np.ndarray:
    """Approach direction of each joint from the pose order: sign(q_k - q_{k-1}).

    The first pose takes the direction of the move to the second. Shape (N, n), values -1/0/1.
    """
    dq = np.diff(q, axis=0)
    d = np.sign(np.vstack([dq[:1], dq])) if len(q) > 1 else np.zeros_like(q)
    return d




def is_prismatic(robot, joint: int | None) -> bool:
    """Whether 1-based ``joint`` of ``robot`` is prismatic (False for ``joint`` None)."""
    return joint is not None and robot.joint_types()[joint - 1] == "prismatic"


def joint_unit(unit: str, prismatic: bool) -> str:
    """``unit`` of a joint-space parameter written for a revolute joint, on a prismatic one.

    On a prismatic joint q_j is a length [m] and the generalized force that holds it a force [N]
    (on a revolute joint an angle [rad] and a torque [N m]): ``rad`` -> ``m``, ``rad/(N m)`` ->
    ``m/N`` (``rad kg/(N m)`` -> ``m kg/N``); units without ``rad`` (``1/K``) are kept.
    """
    if not prismatic or not unit.startswith("rad"):
        return unit
    return "m" + unit[3:].replace("/(N m)", "/N")


#: Every effect class by name, arm, wheel and platform alike (:func:`register`).
_REGISTRY: dict[str, type] = {}
#: The family of each registered name: ``arm`` (:class:`Effect`: joint and frame effects of an
#: arm), ``wheel`` (:class:`manipcal.effects.wheels.WheelEffect`: a wheeled base's odometry),
#: ``platform`` (a mobile manipulator's mount and base tilt).
_FAMILY: dict[str, str] = {}


def register(cls: type, family: str) -> type:
    """Add an effect class to the one registry under its ``name`` (a subclass hook calls it).

    Raises
    ------
    TypeError
        Another class already holds the name: two effects of one name could not be told apart in
        a report or a calibration file.
    """
    name = cls.name
    if name in _REGISTRY and _REGISTRY[name].__qualname__ != cls.__qualname__:
        raise TypeError(f"effect name {name!r} is taken by {_REGISTRY[name].__qualname__}")
    _REGISTRY[name], _FAMILY[name] = cls, family
    return cls


def registered_effects(family: str | None = None) -> dict[str, type]:
    """The registered effect classes by name, of one ``family`` (``arm``, ``wheel``,
    ``platform``) or all, in the order they were defined (the arm's: geometry, joint offset, then
    the physical effects, as ``--effects`` lists them). The modules that define them must have been imported
    (:mod:`manipcal.effects` imports the arm's and the wheels')."""
    return {n: c for n, c in _REGISTRY.items() if family is None or _FAMILY[n] == family}


def effect_trait(name: str, trait: str, default=None):
    """What effect ``name`` says of itself (``geometric``, ``kind``, ``driver``, ...: the class
    attributes of :class:`Effect`), ``default`` for a name no effect has or a family without
    the trait (a wheel's effects have no driver)."""
    return getattr(_REGISTRY.get(name), trait, default)


def effect_class(name: str) -> type:
    """The registered class of effect ``name`` (``compliance``, ``wheel_diameter``, ...).

    Raises
    ------
    CalibrationError
        No effect has that name (the known names are listed).
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        raise CalibrationError(f"unknown effect {name!r}; known: {', '.join(sorted(_REGISTRY))}") from None


class Effect:
    """Base class: a named block of parameters with a physical meaning.

    Subclasses set ``name`` (the effect name used in reports), ``kind`` (``joint`` or
    ``frame``), and implement :meth:`space` and :meth:`joint_map` or :meth:`frame_map`.
    ``joint`` is the 1-based joint of a per-joint effect, ``None`` otherwise.
    """

    name: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    #: True for an effect that is a function of q_j as an angle (periodic in it): it does not
    #: apply to a prismatic joint (:meth:`applicable` says so when given the robot).
    angular: ClassVar[bool] = False
    joint: int | None = None

    #: What the effect provides beyond its kind's map, declared (callers read these flags,
    #: they never probe for methods): ``constant_frame`` -- a frame effect whose map does not
    #: depend on the pose, :meth:`constant_frame_map`; ``gravity_sag`` -- a joint effect that is
    #: minus the joint's gravity torque for inertial parameters, :meth:`sag_parameters` (the
    #: prediction path sums those of one joint into one batched gravity pass). Checked when a
    #: subclass is defined: a declared capability must be implemented and an implemented one
    #: declared.
    constant_frame: ClassVar[bool] = False
    gravity_sag: ClassVar[bool] = False

    #: What the effect describes about itself, so that no module outside :mod:`manipcal.effects`
    #: matches on its name. ``driver`` -- the quantity that drives it, as the evidence plots
    #: label their x axis and coverage reports its range (``""``: none, a constant);
    #: ``driver_unit`` -- its unit; ``inputs`` -- the :class:`PoseSet` fields it needs beyond the
    #: joint values (``temp_c``, ``direction``); ``beyond_range`` -- how its prediction behaves
    #: outside the driver's fitted range (``predict``'s extrapolation warning), None where it
    #: does not depend on a range; ``geometric`` -- part of the arm's geometry (error frames,
    #: joint offsets): drawn on the geometry's evidence plot and folded into a calibrated URDF;
    #: ``shaped`` -- a function of the joint angle with a shape of its own (harmonics, tables),
    #: whose prediction uncertainty is computed per pose, not as a constant.
    driver: ClassVar[str] = ""
    driver_unit: ClassVar[str] = ""
    #: The coverage driver whose fitted range bounds the effect (:func:`manipcal.arm.coverage.coverage`
    #: kinds: ``joint`` -- the value of the effect's joint, ``gravity_torque`` -- its gravity
    #: torque, ``temperature``), None for an effect that does not depend on a range.
    range_driver: ClassVar[str | None] = None
    inputs: ClassVar[tuple[str, ...]] = ()
    beyond_range: ClassVar[str | None] = None
    geometric: ClassVar[bool] = False
    shaped: ClassVar[bool] = False
    #: The parts a label may name after ``+`` (``compliance@2+mass``), none for most effects.
    parts: ClassVar[tuple[str, ...]] = ()
    #: True for an effect that acts along its joint's link (thermal growth): the diagnosis
    #: tries no candidate of it where that link has no length.
    on_link: ClassVar[bool] = False
    #: The joints of a robot (by its name) where a hidden-effect scenario hides the effect
    #: (:func:`manipcal.arm.simulate.hidden_joints`); left out are joints where it would not show
    #: or would be another block (the iiwa's: joint 1's axis is vertical, no gravity torque, and
    #: its offset is a registration yaw; joint 7's offset and the tip link's growth are a
    #: reflector offset; links of zero length, after joints 2, 4, 6, neither grow nor lengthen,
    #: and a length error of link 1, along joint 1's axis, is a registration height).
    scenario_joints: ClassVar[dict[str, tuple[int, ...]]] = {}
    _CAPABILITIES: ClassVar[dict] = {"constant_frame": "constant_frame_map",
                                     "gravity_sag": "sag_parameters"}

    def __init_subclass__(cls, register_as: str | None = "arm", **kw):
        """Check the declared capabilities and register the class by its name (``register_as``:
        the family; None for an internal helper that no calibration file names)."""
        super().__init_subclass__(**kw)
        for flag, method in Effect._CAPABILITIES.items():
            implemented = getattr(cls, method) is not getattr(Effect, method)
            if implemented != bool(getattr(cls, flag)):
                raise TypeError(f"effect {cls.__name__}: {flag} = {getattr(cls, flag)} but "
                                f"{method} is {'' if implemented else 'not '}implemented")
        if cls.kind and cls.kind not in ("joint", "frame"):
            raise TypeError(f"effect {cls.__name__}: kind must be 'joint' or 'frame', got {cls.kind!r}")
        if cls.name and register_as:
            register(cls, register_as)

    @property
    def label(self) -> str:
        """``compliance@2``: the effect name and its joint, as candidates are listed."""
        return self.name if self.joint is None else f"{self.name}@{self.joint}"

    def space(self) -> ParamSpace:
        raise NotImplementedError

    @classmethod
    def hidden(cls, displacement: float, lever: float, torque: float, link: float) -> dict | None:
        """How the simulator hides this effect at a joint: the :class:`manipcal.arm.simulate.SimSpec`
        fields and the per-joint size that moves the reflector by about ``displacement`` [m]
        (``{"field": name, "size": value}`` plus other fields), given the joint's typical lever arm
        [m], RMS gravity torque [N m] and the length of its link [m]; None where the simulator
        does not model the effect."""
        return None

    def refinement(self, fitted: np.ndarray | None = None) -> "Effect | None":
        """The effect the diagnosis tries on top of this one once this one is in the model (a
        compliance's mass part on its stiffness), None for most effects. ``fitted``: this
        effect's fitted values in the current model (None: not fitted), which may size the
        refinement's prior."""
        return None

    @property
    def refines(self) -> bool:
        """Whether this effect is the :meth:`refinement` of another (the diagnosis takes a
        passing refinement before any new cause)."""
        return False

    def extrapolates(self) -> bool:
        """Whether the prediction leaves what the data backed when :attr:`range_driver` leaves its
        fitted range (a table over a full turn does not)."""
        return self.range_driver is not None

    @classmethod
    def example(cls, robot) -> "Effect":
        """A typical instance of this effect on ``robot`` (its joint chosen where the effect shows:
        a joint carrying gravity for a compliance), for the contract tests and the docs."""
        raise NotImplementedError(f"effect {cls.__name__} has no example")

    def space_on(self, robot) -> ParamSpace:
        """:meth:`space` with the units of ``robot``'s joint: a joint effect's ``rad`` is ``m``
        (``rad/(N m)`` is ``m/N``) on a prismatic joint. :class:`manipcal.arm.model.ArmModel` lists
        these, so reports and ``calibration.json`` carry them."""
        sp = self.space()
        if self.kind != "joint" or not is_prismatic(robot, self.joint):
            return sp
        return ParamSpace(tuple(replace(p, unit=joint_unit(p.unit, True)) for p in sp))

    def prepare(self, robot, poses: PoseSet) -> "Effect":
        """Configure data-dependent parts (bases, reference temperature) on training data."""
        return self

    def applicable(self, poses: PoseSet, robot=None) -> str | None:
        """``None`` if the effect can be fitted on these poses, else the reason it cannot.

        Parameters
        ----------
        poses : PoseSet
        robot : Robot, optional
            With it, an :attr:`angular` effect on a prismatic joint is not applicable.
        """
        if self.angular and robot is not None and is_prismatic(robot, self.joint):
            return (f"joint {self.joint} ({robot.joint_names[self.joint - 1]}) is prismatic and "
                    f"{self.name} is periodic in a joint angle")
        return None

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        """(N, n_joints, n_params): joint-angle change per unit parameter."""
        raise NotImplementedError

    def joint_change(self, robot, poses: PoseSet, values: np.ndarray) -> np.ndarray:
        """(N, n_joints): the joint-angle change for parameter ``values`` (prediction path)."""
        return self.joint_map(robot, poses) @ values

    #: Step [rad or m] of the central differences of :meth:`joint_change_rate`'s default: their
    #: truncation error is ~h^2/6 times the change's third derivative (1e-13 of its size for
    #: harmonics), their round-off ~eps |dq| / h (~1e-10 of it).
    RATE_STEP: ClassVar[float] = 1e-6

    def joint_change_rate(self, robot, poses: PoseSet, values: np.ndarray) -> np.ndarray | None:
        """d(joint change)/d(commanded joint values) at each pose, for compensation's Jacobian.

        Parameters
        ----------
        robot : Robot
        poses : PoseSet
        values : ndarray, shape (n_params,)

        Returns
        -------
        ndarray, shape (N, n, n), or None
            ``[k, i, j]`` = d dq_i / d q_j at pose k [rad/rad]; None when the change does not
            depend on the joint values (joint offsets, backlash). This default takes central
            differences of :meth:`joint_change` in the effect's own joint (every joint for an
            effect of no joint), step :data:`RATE_STEP` (exact for a piecewise linear table away
            from its knots); effects with a closed form override it.
        """
        N, n = poses.n, robot.n_joints
        out = np.zeros((N, n, n))
        for j in ([self.joint - 1] if self.joint is not None else range(n)):
            h = np.zeros(n)
            h[j] = self.RATE_STEP
            up = self.joint_change(robot, replace(poses, q=poses.q + h), values)
            down = self.joint_change(robot, replace(poses, q=poses.q - h), values)
            out[:, :, j] = (up - down) / (2 * self.RATE_STEP)
        return out

    def frame_map(self, robot, poses: PoseSet) -> np.ndarray:
        """(N, n_joints, 6, n_params): error twist of each frame per unit parameter."""
        raise NotImplementedError

    def constant_frame_map(self, n_joints: int) -> np.ndarray:
        """(n_joints, 6, n_params): the pose-independent frame map (only with
        :attr:`constant_frame`)."""
        raise NotImplementedError(f"{self.name} declares no constant frame map")

    def sag_parameters(self, values: np.ndarray) -> tuple[int, np.ndarray]:
        """(joint, inertial parameters) of a gravity sag (only with :attr:`gravity_sag`)."""
        raise NotImplementedError(f"{self.name} declares no gravity sag")

    def to_json(self) -> dict:
        """JSON form; the default serves effects described by their joint alone."""
        return {"effect": self.name, "joint": self.joint}

    @classmethod
    def from_json(cls, d: dict) -> "Effect":
        return cls(int(d["joint"]))

    #: Prior standard deviation per parameter unit (:meth:`prior_sigma`): machining and
    #: mastering tolerances of an industrial arm, 1 mm and 1 mrad per error component.
    PRIOR_BY_UNIT: ClassVar[dict] = {"m": 1e-3, "rad": 1e-3, "1/K": 3e-5}

    def prior_sigma(self) -> np.ndarray:
        """Prior standard deviation of each parameter, shape (n_params,), in its unit.

        The default looks the unit up in :attr:`PRIOR_BY_UNIT` (``inf``: no prior). 1 mm and
        1 mrad are the size of the machining and mastering errors of industrial arms (five times
        the 0.2 mm / 0.2 mrad the simulated robots carry); 3e-5 1/K is a thermal expansion
        coefficient between steel's (1.2e-5) and aluminium's (2.3e-5) with room to spare.
        """
        return np.array([self.PRIOR_BY_UNIT.get(p.unit, np.inf) for p in self.space()], dtype=float)

    def describe(self, values: np.ndarray, robot, poses: PoseSet) -> dict:
        """Physical summary of fitted values: ``{"value", "unit", "text"}`` for reports."""
        sp = self.space_on(robot)
        i = int(np.argmax(np.abs(values))) if len(values) else 0
        return {"value": float(values[i]) if len(values) else 0.0, "unit": sp.params[i].unit if len(sp) else "",
                "text": ", ".join(f"{p.name} = {v:.4g} {p.unit}" for p, v in zip(sp, values))}


def effect_from_json(d: dict) -> Effect:
    """Rebuild an arm's effect from :meth:`Effect.to_json` output."""
    name = d.get("effect")
    if _FAMILY.get(name) != "arm":
        raise CalibrationError(f"unknown effect {name!r} in calibration file; an arm's effects are "
                               f"{', '.join(registered_effects('arm'))}")
    return _REGISTRY[name].from_json(d)
