"""The error effects of a wheeled base, as named blocks of one parameter vector.

As an arm's effects (:mod:`manipcal.effects`) are blocks of one :class:`~manipcal.core.params.ParamSpace`,
a base's are: each :class:`WheelEffect` declares its parameters (names, units, prior standard
deviations with their reason) and how it moves the wheels' placements and radii, the
:class:`WheelGeometry` (wheel centre ``p_i``, rolling yaw ``psi_i``, radius ``r_i``) from which
:func:`manipcal.mobile.model.build_model` places the wheel joints and contact frames of the
planar Pinocchio model whose contact-frame Jacobians are the odometry
(:func:`manipcal.mobile.model.odometry_matrix`).

=====================  ==================  =====  ==========================================
effect                 parameters          unit   moves
=====================  ==================  =====  ==========================================
:class:`WheelDiameter` ``wheel_diameter{i}`` m    r_i += d / 2
:class:`Wheelbase`     ``wheelbase``       m      p_i += p_i0 d / L0: the wheel separation
                                                  (two wheels) or the mean centre distance
                                                  grows by d
:class:`WheelPosition` ``wheel{i}_x``,     m      p_i += (dx, dy)
                       ``wheel{i}_y``
:class:`WheelMountAngle` ``wheel{i}_yaw``  rad    psi_i += d
:class:`Scale`         ``scale``           1      every r_i times (1 + s)
:class:`ReferenceOffset` ``ref_x, ref_y``  m      the tracked point sits at (ref_x, ref_y) in the
                                                  nominal base frame: every p_i -= ref
=====================  ==================  =====  ==========================================

The effects act in the order of :func:`effects_of` (the order of the parameter vector): the
additive ones on the nominal geometry, then ``scale`` on the radii the diameters made, then the
reference offset. Each :meth:`WheelEffect.move` carries the derivatives of the geometry with
respect to the whole parameter vector forward (forward mode: every effect adds its own columns
and, for ``scale``, multiplies the columns of the effects before it).

The effects are deliberately redundant together (``scale`` is the mean of the diameters,
``wheelbase`` a combination of the positions); a calibration picks a subset by masking the space
(``space.mask("wheel_diameter", 2)``), and :func:`manipcal.core.identify.identifiability` says what
a data set determines.

The module knows a spec only by its attributes (``wheels``, ``positions``, ``yaws``,
``diameters``, ``wheelbase`` of :class:`manipcal.mobile.model.BaseSpec`), so that ``base`` can
import it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import ClassVar

import numpy as np

from ..errors import CalibrationError
from ..core.params import Param, ParamSpace
from .effect import register

__all__ = ["WheelGeometry", "WheelEffect", "WheelDiameter", "Wheelbase", "WheelPosition",
           "WheelMountAngle", "Scale", "ReferenceOffset", "EFFECT_ORDER", "effects_of",
           "WheeledModel", "full_model"]


@dataclass(frozen=True)
class WheelGeometry:
    """Where the wheels of a base actually are, and how that moves with the parameters.

    Attributes
    ----------
    p : ndarray, shape (n, 2) [m]
        Wheel centres (contact points) in the base frame.
    psi : ndarray, shape (n,) [rad]
        Rolling directions in the base frame.
    r : ndarray, shape (n,) [m]
        Rolling radii.
    dp, dpsi, dr : ndarray, shapes (P, n, 2), (P, n), (P, n), or None
        Their derivatives with respect to the P parameters (None: not carried).
    """

    p: np.ndarray
    psi: np.ndarray
    r: np.ndarray
    dp: np.ndarray | None = None
    dpsi: np.ndarray | None = None
    dr: np.ndarray | None = None

    @classmethod
    def nominal(cls, spec, n_params: int | None = None) -> "WheelGeometry":
        """The spec's geometry; with ``n_params``, zero derivatives for that many parameters."""
        n = spec.n_wheels
        geo = cls(spec.positions, spec.yaws, 0.5 * spec.diameters)
        if n_params is None:
            return geo
        return replace(geo, dp=np.zeros((n_params, n, 2)), dpsi=np.zeros((n_params, n)),
                       dr=np.zeros((n_params, n)))

    @property
    def with_jac(self) -> bool:
        return self.dp is not None


def _add(geo: WheelGeometry, *, p=None, psi=None, r=None, dp=None, dpsi=None, dr=None):
    """``geo`` with increments: values ``p, psi, r`` and derivative columns ``dp`` etc. as
    ``{column: increment}`` (only when ``geo`` carries derivatives)."""
    out = {"p": geo.p if p is None else geo.p + p, "psi": geo.psi if psi is None else geo.psi + psi,
           "r": geo.r if r is None else geo.r + r}
    if geo.with_jac:
        for name, inc in (("dp", dp), ("dpsi", dpsi), ("dr", dr)):
            d = getattr(geo, name)
            if inc:
                d = d.copy()
                for col, v in inc.items():
                    d[col] += v
            out[name] = d
    return replace(geo, **out)


class WheelEffect:
    """A named block of base parameters and how it moves the wheels (module docstring).

    Subclasses set :attr:`name` (the effect name of reports and masks), :attr:`unit`,
    :attr:`sigma` and :attr:`sigma_why` (the prior standard deviation of each parameter and
    its reason), and implement :meth:`names` and :meth:`move`. :attr:`wheel` is the 1-based
    wheel of a per-wheel effect, None for an effect of the whole base.
    """

    name: ClassVar[str] = ""
    unit: ClassVar[str] = ""
    #: Prior standard deviation of each parameter [unit], and why.
    sigma: ClassVar[float] = np.inf
    sigma_why: ClassVar[str] = ""
    #: What the effect says of itself, so that no module outside :mod:`manipcal.effects`
    #: matches on its name. ``driver`` -- what its evidence plot is drawn against, on the
    #: nominal odometry from a run's start: ``heading`` (the heading turned), ``wheel distance``
    #: (the distance its wheel rolled; the distance driven for a finding of no one wheel),
    #: ``distance`` (the distance driven), ``""`` (no evidence plot); ``driver_unit`` -- its unit;
    #: ``quantities`` -- the path errors it changes, one panel of the plot each (``forward``,
    #: ``lateral`` [m], ``heading`` [rad]); ``folded`` -- its parameters are in the wheel
    #: diameters and the wheelbase of a calibrated spec (a base calibration file writes them
    #: there); ``tied_on_fixed`` -- on a base of fixed wheels one wheel's parameter moves every
    #: wheel's (the mounting angle: the common crab angle), so it is one candidate there.
    driver: ClassVar[str] = ""
    driver_unit: ClassVar[str] = ""
    quantities: ClassVar[tuple[str, ...]] = ()
    folded: ClassVar[bool] = False
    tied_on_fixed: ClassVar[bool] = False
    #: ``grows_with`` -- what the effect's odometry error grows with, as a mobile manipulator's
    #: evidence draws it: the ``turn driven`` (the wheels' positions and angles act on the
    #: heading) or the ``distance driven``.
    grows_with: ClassVar[str] = "turn driven"
    wheel: int | None = None

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if cls.name:   # in the one registry of effects, arm and wheel alike
            register(cls, "wheel")

    @property
    def label(self) -> str:
        """``wheel_diameter@2``: the effect name and its wheel (as the arm's effects)."""
        return self.name if self.wheel is None else f"{self.name}@{self.wheel}"

    def names(self) -> tuple[str, ...]:
        raise NotImplementedError

    def space(self) -> ParamSpace:
        """The block's parameters (:class:`~manipcal.core.params.Param` with ``joint`` = the wheel)."""
        return ParamSpace(tuple(Param(nm, self.name, self.unit, self.wheel) for nm in self.names()))

    def prior_sigma(self) -> np.ndarray:
        """Prior standard deviation of each parameter, shape (n_params,), in its unit."""
        return np.full(len(self.names()), float(self.sigma))

    def move(self, spec, geo: WheelGeometry, values: np.ndarray, cols: np.ndarray) -> WheelGeometry:
        """The geometry moved by this block's ``values`` (n_params,) [unit]; ``cols`` are the
        block's columns in the parameter vector (where its derivatives go)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({'' if self.wheel is None else self.wheel})"

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and self.wheel == other.wheel

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.wheel))


class _PerWheel(WheelEffect):
    def __init__(self, wheel: int):
        self.wheel = int(wheel)

    def _i(self, spec) -> int:
        if not 1 <= self.wheel <= spec.n_wheels:
            raise CalibrationError(f"{self.label}: the spec {spec.name!r} has {spec.n_wheels} wheels")
        return self.wheel - 1

    def _this_wheel(self, spec, value: float = 1.0) -> np.ndarray:
        """``value`` at this wheel, 0 at the others, shape (n,)."""
        e = np.zeros(spec.n_wheels)
        e[self._i(spec)] = value
        return e


class WheelDiameter(_PerWheel):
    """The rolling diameter of one wheel: ``D_i = D_i0 + d``."""

    name = "wheel_diameter"
    driver, driver_unit, quantities = "wheel distance", "m", ("heading",)
    folded = True
    unit = "m"
    grows_with = "distance driven"
    sigma = 1e-3
    sigma_why = ("1 mm: tyre wear and manufacturing of 80-100 mm wheels (about 1 %); the "
                 "OptiOdom fits move them by 0.1-0.5 mm")

    def names(self):
        return (f"wheel_diameter{self.wheel}",)

    def move(self, spec, geo, values, cols):
        dr = self._this_wheel(spec, 0.5)          # r = D / 2
        return _add(geo, r=values[0] * dr, dr={cols[0]: dr})


class Wheelbase(WheelEffect):
    """The wheel separation (two wheels) or centre distance: every nominal position scaled by
    ``1 + d / L0`` about the base origin."""

    name = "wheelbase"
    driver, driver_unit, quantities = "heading", "rad", ("heading",)
    folded = True
    unit = "m"
    sigma = 5e-3
    sigma_why = ("5 mm: where across its 10-30 mm wide tyre a wheel really touches the floor "
                 "(the contact patch moves with load and tyre shape)")

    def names(self):
        return ("wheelbase",)

    def move(self, spec, geo, values, cols):
        unit = spec.positions / spec.wheelbase
        return _add(geo, p=unit * values[0], dp={cols[0]: unit})


class WheelPosition(_PerWheel):
    """One wheel's contact point moved by ``(dx, dy)`` in the base frame."""

    name = "wheel_position"
    unit = "m"
    sigma = 5e-3
    sigma_why = "5 mm per axis: the contact patch, as for the wheelbase"

    def names(self):
        return (f"wheel{self.wheel}_x", f"wheel{self.wheel}_y")

    def move(self, spec, geo, values, cols):
        e = self._this_wheel(spec)
        ex, ey = np.outer(e, [1.0, 0.0]), np.outer(e, [0.0, 1.0])
        return _add(geo, p=values[0] * ex + values[1] * ey, dp={cols[0]: ex, cols[1]: ey})


class WheelMountAngle(_PerWheel):
    """One wheel's rolling direction turned by ``d`` about the vertical."""

    name = "wheel_mount_angle"
    driver, driver_unit, quantities = "wheel distance", "m", ("forward", "lateral", "heading")
    tied_on_fixed = True
    unit = "rad"
    sigma = 1e-2
    sigma_why = ("10 mrad (0.6 deg): the mounting tolerance of a wheel bracket; the omni fits "
                 "reach 20 mrad only when a mounting angle stands in for the tracked-point offset")

    def names(self):
        return (f"wheel{self.wheel}_yaw",)

    def move(self, spec, geo, values, cols):
        e = self._this_wheel(spec)
        return _add(geo, psi=values[0] * e, dpsi={cols[0]: e})


class Scale(WheelEffect):
    """Every radius times ``1 + s`` (after the diameters: it scales the actual radii)."""

    name = "scale"
    driver, driver_unit, quantities = "distance", "m", ("forward",)
    folded = True   # into the diameters
    unit = "1"
    grows_with = "distance driven"
    sigma = 1e-2
    sigma_why = "1 %: tyre compression under the base's weight and floor texture"

    def names(self):
        return ("scale",)

    def move(self, spec, geo, values, cols):
        f = 1.0 + values[0]
        out = replace(geo, r=geo.r * f)
        if geo.with_jac:
            dr = geo.dr * f
            dr[cols[0]] += geo.r
            out = replace(out, dr=dr)
        return out


class ReferenceOffset(WheelEffect):
    """The tracked point (the motion-capture body) at ``(ref_x, ref_y)`` in the nominal base
    frame: the odometry is that point's, every wheel position is seen from it."""

    name = "reference_offset"
    driver, driver_unit, quantities = "heading", "rad", ("forward", "lateral")
    unit = "m"
    sigma = 5e-2
    sigma_why = ("50 mm: a motion-capture marker body is placed by hand somewhere on the "
                 "robot's top plate (the omni3 fit puts it at (-28, -33) mm)")

    def names(self):
        return ("ref_x", "ref_y")

    def move(self, spec, geo, values, cols):
        ex = np.zeros((spec.n_wheels, 2))
        ey = np.zeros((spec.n_wheels, 2))
        ex[:, 0] = -1.0
        ey[:, 1] = -1.0
        return _add(geo, p=-np.asarray(values)[None, :2] * np.ones((spec.n_wheels, 1)),
                    dp={cols[0]: ex, cols[1]: ey})


#: The canonical order of the effects (and of the full parameter vector).
EFFECT_ORDER = (WheelDiameter, Wheelbase, WheelPosition, WheelMountAngle, Scale, ReferenceOffset)


def effects_of(spec, names=None) -> tuple[WheelEffect, ...]:
    """The effects of a base in :data:`EFFECT_ORDER`, per wheel where they belong to one.

    Parameters
    ----------
    spec : BaseSpec
    names : iterable of str, optional
        Effect names to keep (all by default).
    """
    known = {cls.name for cls in EFFECT_ORDER}
    if names is not None:
        names = set(names)
        if names - known:
            raise CalibrationError(f"unknown base effects {sorted(names - known)}; known: {sorted(known)}")
    out = []
    for cls in EFFECT_ORDER:
        if names is not None and cls.name not in names:
            continue
        if issubclass(cls, _PerWheel):
            out += [cls(i) for i in range(1, spec.n_wheels + 1)]
        else:
            out.append(cls())
    return tuple(out)


class WheeledModel:
    """A base spec with effects: the parameter space and the geometry they give.

    Parameters
    ----------
    spec : BaseSpec
        Nominal geometry (all parameters zero).
    effects : sequence of WheelEffect, optional
        Default: every effect (:func:`effects_of`), the full vector of
        :func:`manipcal.mobile.model.param_space`. They act in the order given.
    """

    def __init__(self, spec, effects=None):
        self.spec = spec
        self.effects = tuple(effects_of(spec) if effects is None else effects)
        blocks = [e.space() for e in self.effects]
        self._space = ParamSpace(tuple(p for b in blocks for p in b))
        ends = np.cumsum([0] + [len(b) for b in blocks])
        self._cols = [np.arange(a, b) for a, b in zip(ends[:-1], ends[1:])]

    def space(self) -> ParamSpace:
        return self._space

    def prior_sigma(self) -> np.ndarray:
        """Prior standard deviation of every parameter, shape (P,) (each effect's, in its unit)."""
        return np.concatenate([e.prior_sigma() for e in self.effects]) if self.effects else np.zeros(0)

    def geometry(self, x: np.ndarray, *, with_jac: bool = False) -> WheelGeometry:
        """The wheels moved by the parameters ``x`` (P,), every effect in turn.

        Returns
        -------
        WheelGeometry
            With the derivatives (P rows) when ``with_jac``.
        """
        x = np.asarray(x, dtype=float)
        P = len(self._space)
        if x.shape != (P,):
            raise CalibrationError(f"expected a parameter vector of shape ({P},), got {x.shape}")
        geo = WheelGeometry.nominal(self.spec, P if with_jac else None)
        for eff, cols in zip(self.effects, self._cols):
            geo = eff.move(self.spec, geo, x[cols], cols)
        return geo


@lru_cache(maxsize=64)
def _full_model(spec) -> WheeledModel:
    return WheeledModel(spec)


def full_model(spec) -> WheeledModel:
    """The spec with every effect (the full parameter vector); built once per spec (specs are
    frozen, hashable when their wheels are a tuple)."""
    try:
        return _full_model(spec)
    except TypeError:           # unhashable (wheels given as a list)
        return WheeledModel(spec)
