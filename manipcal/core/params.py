"""Named, maskable parameter vectors.

Every calibration in manipcal (arm or wheeled base) is one flat vector of physical parameters,
made of blocks contributed by *effects*. Each scalar has a stable name (``e2_rx``,
``compliance3_w1``, ``wheel_diameter2``) that appears in every report, a unit, the effect it
belongs to and, where it has one, the 1-based joint (or wheel) it belongs to.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Protocol, Sequence, runtime_checkable

import numpy as np

from ..errors import CalibrationError


@dataclass(frozen=True)
class Param:
    """One scalar parameter.

    Attributes
    ----------
    name : str
        Stable name, unique in its space (``e2_rx``).
    effect : str
        Effect that owns it (``geometry``, ``compliance``, ``wheel_diameter``...).
    unit : str
        Physical unit of the value (``m``, ``rad``, ``rad/(N m)``, ``1``).
    joint : int or None
        1-based joint (or wheel) index, ``None`` for effects without one.
    """

    name: str
    effect: str
    unit: str
    joint: int | None = None


@dataclass(frozen=True)
class ParamSpace:
    """An ordered tuple of :class:`Param` with lookups by name, effect and joint."""

    params: tuple[Param, ...] = field(default_factory=tuple)

    def __post_init__(self):
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise CalibrationError(f"duplicate parameter names: {dup}")

    def __len__(self) -> int:
        return len(self.params)

    def __iter__(self):
        return iter(self.params)

    def __add__(self, other: "ParamSpace") -> "ParamSpace":
        return ParamSpace(self.params + other.params)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def index(self, name: str) -> int:
        """Position of the parameter called ``name``."""
        for i, p in enumerate(self.params):
            if p.name == name:
                return i
        raise CalibrationError(f"no parameter named {name!r}; known: {self.names}")

    def mask(self, effect: str | Iterable[str] | None = None, joint: int | None = None) -> np.ndarray:
        """Boolean mask, shape (n,), of the parameters of ``effect`` (and ``joint``)."""
        effects = {effect} if isinstance(effect, str) else (set(effect) if effect is not None else None)
        return np.array(
            [
                (effects is None or p.effect in effects) and (joint is None or p.joint == joint)
                for p in self.params
            ],
            dtype=bool,
        )

    def subset(self, mask: Sequence[bool] | np.ndarray) -> "ParamSpace":
        """The parameters where ``mask`` is true, in order."""
        mask = np.asarray(mask, dtype=bool)
        return ParamSpace(tuple(p for p, m in zip(self.params, mask) if m))

    def as_dict(self, x: np.ndarray) -> dict[str, float]:
        """``{name: value}`` for a vector ``x`` of shape (n,)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self),):
            raise CalibrationError(f"expected a parameter vector of shape ({len(self)},), got {x.shape}")
        return {p.name: float(v) for p, v in zip(self.params, x)}


@runtime_checkable
class Block(Protocol):
    """What every effect is, of an arm (:class:`manipcal.effects.effect.Effect`) or of a wheeled
    base (:class:`manipcal.effects.wheels.WheelEffect`): a named block of one parameter
    vector with its priors. How it moves the model is the kind's own (an arm effect's joint or
    frame map, a base effect's wheel placements); the selection sees only this.

    Attributes
    ----------
    name : str
        The effect's name in reports and masks (``compliance``, ``wheel_diameter``).
    label : str
        ``name@j`` for the effect of joint (or wheel) j, ``name`` for one of the whole robot.
    """

    name: str

    @property
    def label(self) -> str: ...

    def space(self) -> ParamSpace:
        """The block's parameters."""

    def prior_sigma(self) -> np.ndarray:
        """Prior standard deviation of each parameter, shape (len(space()),), in its unit."""
