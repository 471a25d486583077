"""The platform's effects of a mobile manipulator, as named blocks of the one parameter vector.

Beside the arm's effects (:mod:`manipcal.effects`: ``joint_offset``, ``geometry``,
``compliance``, ...), the joint model (:class:`manipcal.mobile_arm.problem.MobileArmModel`)
carries four kinds of block, each with its prior:

=====================  ============================  ===========  ================================
effect                 parameters                    unit         acts on
=====================  ============================  ===========  ================================
:class:`Mount`         ``mount_x, _y, _z``,          m, rad       an error frame at the arm's root:
                       ``mount_rx, _ry, _rz``                     ``p -> o + exp3(r) (p - o) + t``
:class:`OdometryBlock` the wheel effect's own names  as there     the odometry (the wheels, through
                       (``wheel_diameter1``,                      :mod:`manipcal.effects.wheels`)
                       ``wheelbase``, ...)
:class:`BaseTilt`      ``tilt_roll``, ``tilt_pitch`` rad/(N m)    the platform turns about the
                                                                  support centre by
                                                                  ``(c_roll M_x, c_pitch M_y)``,
                                                                  M the arm's gravity moment
:class:`Slip`          ``slipS_x, _y, _theta``       m, rad       the odometry poses of every row
                                                                  after the slip on the way to
                                                                  station S, re-anchored in the
                                                                  room: ``Rz(theta) (x, y) + (dx,
                                                                  dy)``, heading ``+ theta``
=====================  ============================  ===========  ================================

The base tilt follows "the TIAGo calibration study" of Nguyen, Bonnet, Fernbach, Flayols and
Lamiraux, who model the base suspension after the geometric calibration: a compliance of two
parameters driven by the whole arm's centre of mass (computed with Pinocchio:
:meth:`manipcal.mobile_arm.model.MobileManipulator.gravity_moment`).

Each block offers what the diagnosis uses of an effect: ``name``, ``label``, ``joint``,
``space()``, ``prior_sigma()``, ``describe(values, robot, poses)``; what the rest of the code
reads instead of matching its name: ``robot_part`` (the part of the robot it belongs to, as the
report shares the error: ``base odometry``, ``mount``, ``tilt``, ``slip``; the arm's effects
have none: ``arm``), ``driver`` (what its evidence plot is drawn against); and its JSON form
(``to_json``, :func:`platform_from_json`).
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..core.params import Param, ParamSpace
from ..errors import CalibrationError
from .effect import effect_class, register, registered_effects

__all__ = ["PlatformEffect", "Mount", "OdometryBlock", "BaseTilt", "Slip", "odometry_blocks", "platform_from_json",
           "robot_part"]


def robot_part(effect) -> str:
    """The part of a mobile manipulator an effect belongs to, as the report shares the error:
    a platform block's ``robot_part``, ``arm`` for the arm's effects."""
    return getattr(effect, "robot_part", "arm")


class PlatformEffect:
    """A named block of the platform's parameters (module docstring)."""

    name: ClassVar[str] = ""
    joint = None
    kind: ClassVar[str] = "platform"
    part = "torque"
    #: The part of the robot the block belongs to (:func:`robot_part`).
    robot_part: ClassVar[str] = ""
    #: What the block's evidence is drawn against ("" for none).
    driver: ClassVar[str] = ""

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if isinstance(cls.name, str) and cls.name:   # in the one registry, with the arm's and the wheels' (an adapter naming itself per instance is not a class of its own)
            register(cls, "platform")

    @property
    def label(self) -> str:
        return self.name

    def space(self) -> ParamSpace:
        raise NotImplementedError

    def space_on(self, robot) -> ParamSpace:
        return self.space()

    def prior_sigma(self) -> np.ndarray:
        raise NotImplementedError

    def describe(self, values, robot=None, poses=None) -> dict:
        sp = self.space()
        k = int(np.argmax(np.abs(values))) if len(values) else 0
        text = ", ".join(f"{p.name} = {v:+.4g} {p.unit}" for p, v in zip(sp, values))
        return {"value": float(values[k]) if len(values) else 0.0, "unit": sp.params[k].unit if len(sp) else "",
                "text": text}

    def to_json(self) -> dict:
        """JSON form (:func:`platform_from_json` reads it back)."""
        return {"effect": self.name}

    @classmethod
    def from_json(cls, d: dict) -> "PlatformEffect":
        return cls()

    @classmethod
    def example(cls, mm, obs) -> "PlatformEffect":
        """A typical instance on the mobile manipulator ``mm`` and its session ``obs`` (the
        contract tests)."""
        return cls()

    def __eq__(self, other):
        return type(self) is type(other) and self.label == other.label

    def __hash__(self):
        return hash((type(self).__name__, self.label))

    def __repr__(self):
        return f"{type(self).__name__}({self.label!r})"


class Mount(PlatformEffect):
    """The arm's base frame on the platform: an error frame at the arm's root (the origin of its
    first joint), translation then rotation vector."""

    name = "mount"
    robot_part = "mount"
    #: 5 mm / 5 mrad: where a mounting plate puts an arm on a platform (bolt-hole clearance of
    #: 1-2 mm and the flatness of a welded frame over the plate's 200 mm).
    SIGMA = (5e-3, 5e-3, 5e-3, 5e-3, 5e-3, 5e-3)

    def space(self):
        return ParamSpace(tuple(Param(f"mount_{c}", "mount", "m" if k < 3 else "rad", None)
                                for k, c in enumerate(("x", "y", "z", "rx", "ry", "rz"))))

    def prior_sigma(self):
        return np.array(self.SIGMA)

    def describe(self, values, robot=None, poses=None):
        v = np.asarray(values, dtype=float)
        t, r = np.linalg.norm(v[:3]), np.linalg.norm(v[3:])
        return {"value": float(t), "unit": "m",
                "text": f"the arm sits {t * 1e3:.2f} mm and {r * 1e3:.2f} mrad off its nominal mount ("
                        + ", ".join(f"{p.name} = {x:+.4g} {p.unit}" for p, x in zip(self.space(), v)) + ")"}


class OdometryBlock(PlatformEffect):
    """One wheel effect of :mod:`manipcal.effects.wheels` (``wheel_diameter@1``,
    ``wheelbase``, ...) as a block of the joint vector, under its own names, units and prior."""

    robot_part = "base odometry"

    def __init__(self, effect):
        self.effect = effect

    @property
    def driver(self) -> str:   # noqa: D401 - what the wheel effect's odometry error grows with
        return self.effect.grows_with

    def to_json(self) -> dict:
        return {"effect": "odometry", "wheel_effect": self.effect.name, "wheel": self.effect.wheel}

    @property
    def name(self) -> str:   # noqa: D401 - the wheel effect's
        return self.effect.name

    @property
    def joint(self):
        return self.effect.wheel

    @property
    def label(self) -> str:
        return self.effect.label

    def space(self):
        return self.effect.space()

    def prior_sigma(self):
        return self.effect.prior_sigma()


class BaseTilt(PlatformEffect):
    """The platform's roll and pitch under the arm's gravity moment about the support centre."""

    name = "base_tilt"
    robot_part = "tilt"
    driver = "gravity moment"
    #: 2e-4 rad/(N m) (2 mrad per 10 N m): a platform on pneumatic tyres or a sprung caster
    #: suspension gives 0.5-2 mrad under the 10-30 N m an arm of 15-25 kg moves about; a rigid
    #: base on hard wheels a tenth of that.
    SIGMA = 2e-4

    def space(self):
        return ParamSpace((Param("tilt_roll", "base_tilt", "rad/(N m)", None),
                           Param("tilt_pitch", "base_tilt", "rad/(N m)", None)))

    def prior_sigma(self):
        return np.full(2, self.SIGMA)

    def describe(self, values, robot=None, poses=None):
        v = np.asarray(values, dtype=float)
        k = int(np.argmax(np.abs(v)))
        return {"value": float(v[k]), "unit": "rad/(N m)",
                "text": f"the platform tilts {v[0] * 1e4:+.3f} mrad (roll) and {v[1] * 1e4:+.3f} mrad (pitch) per "
                        "10 N m of the arm's gravity moment"}


class Slip(PlatformEffect):
    """The wheels slipped once on the way to station ``segment`` (1-based, in driving order): the
    odometry of every later row is off by one planar rigid motion of the room frame.

    A slip moves the base by ``s`` (in its own frame) at a pose ``P`` the wheels do not see; every
    later odometry pose ``O`` is then truly ``P s P^-1 O``, one constant rigid motion of the room
    applied to all of them, whatever the odometry parameters. Its three parameters are that
    motion: ``(dx, dy)`` [m] and ``theta`` [rad] about the room's origin.

    Parameters
    ----------
    segment : int
        The station reached after the slip (2 .. K): rows of the stations ``segment`` .. K move.
    start : int
        The last log sample before the slip could happen (the end of station ``segment - 1``'s
        rest): every measured row after it moves.
    """

    name = "slip"
    robot_part = "slip"
    #: 50 mm / 50 mrad: a wheel slipping on a wet patch or a bump throws the base by centimetres
    #: and a few degrees; the rule, not the prior, decides whether it happened.
    SIGMA = (5e-2, 5e-2, 5e-2)

    def __init__(self, segment: int, start: int):
        self.segment, self.start = int(segment), int(start)

    @property
    def joint(self):
        return self.segment

    @property
    def label(self) -> str:
        return f"slip@{self.segment}"

    def space(self):
        s = self.segment
        return ParamSpace((Param(f"slip{s}_x", "slip", "m", None), Param(f"slip{s}_y", "slip", "m", None),
                           Param(f"slip{s}_theta", "slip", "rad", None)))

    def prior_sigma(self):
        return np.array(self.SIGMA)

    def to_json(self) -> dict:
        return {"effect": self.name, "segment": self.segment, "start": self.start}

    @classmethod
    def from_json(cls, d: dict) -> "Slip":
        return cls(int(d["segment"]), int(d["start"]))

    @classmethod
    def example(cls, mm, obs) -> "Slip":
        """A slip on the way to the third station (of at least four)."""
        return cls(3, int(obs.sample[obs.station == 1].max()))

    def describe(self, values, robot=None, poses=None):
        v = np.asarray(values, dtype=float)
        return {"value": float(np.hypot(v[0], v[1])), "unit": "m",
                "text": f"the wheels slipped on the way to station {self.segment}: every later station is off by "
                        f"{v[0] * 1e3:+.2f} mm, {v[1] * 1e3:+.2f} mm and {v[2] * 1e3:+.2f} mrad (room frame)"}


def odometry_blocks(spec, names=("wheel_diameter", "wheelbase")) -> list[OdometryBlock]:
    """The odometry candidates of a base: every wheel's diameter and the wheelbase by default
    (:func:`manipcal.effects.wheels.effects_of`)."""
    from ..effects.wheels import effects_of
    return [OdometryBlock(e) for e in effects_of(spec, names)]


def platform_from_json(d: dict) -> PlatformEffect:
    """Rebuild a platform block from its ``to_json`` form.

    Raises
    ------
    CalibrationError
        An effect the platform does not have (the known ones are listed).
    """
    name = d.get("effect")
    if "wheel_effect" in d:
        cls = effect_class(d["wheel_effect"])
        return OdometryBlock(cls(d["wheel"]) if d.get("wheel") is not None else cls())
    cls = registered_effects("platform").get(name)
    if cls is None:
        raise CalibrationError(f"unknown platform effect {name!r}; known: odometry (a wheel effect), "
                               f"{', '.join(registered_effects('platform'))}")
    return cls.from_json(d)
