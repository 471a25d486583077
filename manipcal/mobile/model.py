"""A wheeled base as a Pinocchio model, its error parameters and its odometry.

The base is a planar root joint (``pin.JointModelPlanar``: x, y, theta) carrying one revolute
joint per wheel, placed at the wheel centre ``(x_i, y_i, r_i)`` and turned by the wheel's
rolling yaw ``psi_i`` (the wheel frame's x axis is the rolling direction, its y axis the axle,
so a positive wheel rotation rolls forward along x).

**Rolling constraints** ("Calibration of wheeled mobile robots with differential drive mechanisms:
an experimental approach", eq. 1-3 and 15; "Localization of redundant robotic systems with wheeled
mobile base: Theory and experiment", eq. 8; M. H. Korayem and T. Bani Rostam, "Design, modelling and
experimental analysis of wheeled mobile robots", IFAC Mechatronic Systems, Sydney, 2004, eq. 3-4).
For a base twist ``xi = (v_x, v_y, omega)`` in the base frame, the velocity of wheel i's contact
point is ``v + omega z x p_i``. No slip along the rolling direction ``u_i = (cos psi_i, sin
psi_i)``::

    [cos psi_i, sin psi_i, x_i sin psi_i - y_i cos psi_i] . xi = r_i phi_dot_i        (roll)

and, for a fixed (conventional) wheel only, none sideways (``n_i = (-sin psi_i, cos psi_i)``)::

    [-sin psi_i, cos psi_i, x_i cos psi_i + y_i sin psi_i] . xi = 0                  (lateral)

An omni wheel's rollers leave the sideways velocity free, so it contributes the first row only.
Stacking the rows gives ``A xi = W phi_dot`` with ``W = [diag(r); 0]``; odometry is the least-
squares solution ``xi = A^+ W phi_dot = M phi_dot``. For a differential drive (right wheel at
``y = -b/2``, left at ``+b/2``) this is exactly the differential-drive paper, eq. (1)-(3); for the
three-wheel omni it inverts the omni-base paper, eq. (8) / the wheeled-mobile-robots paper, eq.
(3)-(4). One code path for every drive type.

**Odometry from the Pinocchio model.** :func:`odometry_matrix` builds this planar model with
the wheels where the error effects put them (:mod:`manipcal.effects.wheels`), reads ``A``
and ``W`` off the LOCAL Jacobians of the contact frames (:func:`contact_constraints`) and their
parameter derivatives through the wheel placements (``-ad(delta) J`` of a frame Jacobian whose
placement moves by ``delta``), then takes ``M = A^+ W`` and its derivative in closed form.
:func:`constraint_matrices` writes the rolling rows out: the check of that route.

**Error parameters** (deviations from the nominal spec, all zero at nominal): the blocks of the
effects of :mod:`manipcal.effects.wheels`, in this order:

=====================  ==================  =====  ==========================================
name                   effect              unit   acts on
=====================  ==================  =====  ==========================================
``wheel_diameter{i}``  ``wheel_diameter``  m      D_i = D_i0 + d
``wheelbase``          ``wheelbase``       m      p_i = p_i0 (1 + d / L0): wheel separation
                                                  (diff) or centre distance (omni) grows by d
``wheel{i}_x``,        ``wheel_position``  m      p_i += (dx, dy)
``wheel{i}_y``
``wheel{i}_yaw``       ``wheel_mount_angle`` rad  psi_i += d
``scale``              ``scale``           1      all radii times (1 + s)
``ref_x``, ``ref_y``   ``reference_offset`` m     the tracked point sits at (ref_x, ref_y) in
                                                  the nominal base frame: p_i -= (ref_x, ref_y)
=====================  ==================  =====  ==========================================

The whole space is redundant on purpose (``scale`` is the sum of the diameters, ``wheelbase`` a
combination of the positions); callers pick subsets, and :func:`manipcal.core.identify.identifiability`
says what a data set determines.

**Integration** per sample with the midpoint heading: ``theta_k = theta_{k-1} + dtheta_k``,
``(x, y)_k = (x, y)_{k-1} + R(theta_{k-1} + dtheta_k / 2) (dx_k, dy_k)``. Analytic derivatives of
the whole trajectory w.r.t. the parameters are propagated through that recursion.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..core.params import ParamSpace
from ..effects.wheels import WheeledModel, WheelGeometry, full_model

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Wheel", "BaseSpec", "read_toml", "spec_from_toml", "load_spec", "spec_from_session", "param_space", "geometry",
    "build_model", "model_from_geometry", "constraint_matrices", "contact_constraints",
    "constraint_matrices_from_model", "odometry_matrix", "integrate", "odometry", "apply",
    "wheel_angles_from_ticks",
]

_DRIVES = {"diff": "diff", "differential": "diff", "omni3": "omni3", "omni4": "omni4",
           "omni": "omni"}


@dataclass(frozen=True)
class Wheel:
    """One wheel of a base, nominal geometry.

    Attributes
    ----------
    name : str
    x, y : float [m]
        Wheel centre (contact point) in the base frame, x forward, y left.
    yaw : float [rad]
        Rolling direction in the base frame (0: rolls along +x).
    diameter : float [m]
    kind : str
        ``"fixed"`` (conventional wheel, no sideways slip) or ``"omni"`` (free rollers).
    """

    name: str
    x: float
    y: float
    yaw: float
    diameter: float
    kind: str = "fixed"


@dataclass(frozen=True)
class BaseSpec:
    """Nominal description of a wheeled base; wheels in encoder-column order.

    Attributes
    ----------
    name : str
    drive : str
        ``"diff"``, ``"omni3"``, ``"omni4"`` or ``"omni"`` (informational; the kinematics follow
        from the wheels alone).
    wheels : tuple of Wheel
    ticks_per_rad : float or None
        Encoder ticks per wheel radian (gear ratio x counts per motor turn / 2 pi).
    """

    name: str
    drive: str
    wheels: tuple
    ticks_per_rad: float | None = None

    @property
    def n_wheels(self) -> int:
        return len(self.wheels)

    @property
    def positions(self) -> np.ndarray:
        """Nominal wheel positions, shape (n, 2) [m]."""
        return np.array([[w.x, w.y] for w in self.wheels], dtype=float)

    @property
    def diameters(self) -> np.ndarray:
        """Nominal diameters, shape (n,) [m]."""
        return np.array([w.diameter for w in self.wheels], dtype=float)

    @property
    def yaws(self) -> np.ndarray:
        return np.array([w.yaw for w in self.wheels], dtype=float)

    @property
    def wheelbase(self) -> float:
        """Nominal L0 [m]: wheel separation for two wheels, mean centre distance otherwise."""
        p = self.positions
        if self.n_wheels == 2:
            return float(np.linalg.norm(p[0] - p[1]))
        return float(np.mean(np.linalg.norm(p - p.mean(axis=0), axis=1)))


def checked_spec(spec: BaseSpec, where: str) -> BaseSpec:
    """``spec`` after the checks every base passes (at least two wheels, positive diameters, ...);
    a failure names ``where`` (the file or the session it came from).

    Raises
    ------
    CalibrationError
    """
    if spec.n_wheels < 2:
        raise CalibrationError(f"{where}: a base needs at least 2 wheels, got {spec.n_wheels}")
    for i, w in enumerate(spec.wheels, start=1):
        if w.kind not in ("fixed", "omni"):
            raise CalibrationError(f"{where}: wheel {i} kind must be 'fixed' or 'omni', got {w.kind!r}")
        if not w.diameter > 0:
            raise CalibrationError(f"{where}: wheel {i} diameter must be positive, got {w.diameter}")
    if not spec.wheelbase > 1e-9:
        raise CalibrationError(f"{where}: the wheels coincide (wheelbase {spec.wheelbase} m)")
    with np.errstate(all="ignore"):
        A, _ = constraint_matrices(spec, np.zeros(len(param_space(spec))))
    if not (np.isfinite(spec.wheelbase) and np.all(np.isfinite(A))):   # 1e300 m: overflows on the way
        raise CalibrationError(f"{where}: the wheel positions ({spec.positions.tolist()} m) are too large "
                               f"to compute with (wheelbase {spec.wheelbase} m)")
    if np.linalg.matrix_rank(A) < 3:
        raise CalibrationError(f"{where}: the wheels do not determine the base twist "
                               f"(rolling constraints of rank {np.linalg.matrix_rank(A)} < 3)")
    return spec


def read_toml(path: str | Path) -> dict:
    """The TOML document of a robot spec file, or a :class:`CalibrationError` naming the file.

    The one reader of ``mobile/robots/*.toml`` (:func:`load_spec`,
    :func:`manipcal.mobile.papers.sweeper_stats.geometry_from_toml`).
    """
    from ..io.resources import data_dir, spec_names

    path = Path(path)
    if not path.exists() and path.suffix == "" and path.parent == Path("."):
        if str(path) not in spec_names():
            raise CalibrationError(f"{path}: no such spec file, and not a shipped spec name "
                                   f"({', '.join(spec_names())})")
        path = data_dir("robots") / f"{path}.toml"
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read TOML spec: {exc.strerror or exc}") from None
    try:    # a BOM (a spec saved by Windows Notepad) is no part of the document
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: cannot read TOML spec: not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{path}: cannot read TOML spec: {exc}") from None


#: Keys of a ``[[wheels]]`` table; any other is an error (a misspelt ``yaw_deg`` would turn the
#: wheel to yaw 0 in silence).
WHEEL_KEYS = ("name", "x_m", "y_m", "yaw_rad", "yaw_deg", "diameter_m", "kind")
#: Top-level keys of the spec files: those :func:`spec_from_toml` reads, and those of the
#: files' other readers (the Sweeper's drive train and arm, :mod:`manipcal.mobile.papers.sweeper_stats`)
#: or for the record (``source``, ``mass_kg``). Any other is named in a
#: :class:`~manipcal.errors.CalibrationWarning`.
SPEC_KEYS = ("name", "drive", "source", "gear_ratio", "encoder_counts_per_motor_turn", "ticks_per_rad", "wheels",
             "mass_kg", "step_angle_deg", "arm")


def _nearest(key: str, known) -> str:
    import difflib

    near = difflib.get_close_matches(key.strip().lower(), list(known), n=1, cutoff=0.6)
    return f" (did you mean {near[0]!r}?)" if near else ""


def _toml_number(value, where: str, unit: str, *, positive: bool = False) -> float:
    """A TOML int or float, finite (and > 0 with ``positive``); else an error naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"{where}: expected a number [{unit}], got {value!r} ({type(value).__name__})")
    v = float(value)
    if not np.isfinite(v) or (positive and v <= 0):
        raise CalibrationError(f"{where}: expected a {'positive' if positive else 'finite'} number [{unit}], "
                               f"got {value!r}")
    return v


def spec_from_toml(doc: dict, path: str | Path) -> BaseSpec:
    """A :class:`BaseSpec` from a parsed spec document (see :func:`load_spec` for the keys).

    Parameters
    ----------
    doc : dict
        What :func:`read_toml` returned.
    path : str or Path
        The file, named in errors and giving the default ``name``.

    Raises
    ------
    CalibrationError
        Naming the file and the key: an unknown drive, ``wheels`` that are not ``[[wheels]]``
        tables, a missing or unknown wheel key, a value that is not a finite number (a
        diameter, gear ratio, encoder count or ``ticks_per_rad`` that is not positive), both
        ``yaw_rad`` and ``yaw_deg``, ``gear_ratio`` without ``encoder_counts_per_motor_turn``
        (or the reverse), wheels that do not determine the base twist. Unknown top-level keys
        are named in a :class:`~manipcal.errors.CalibrationWarning`.
    """
    import warnings

    from ..errors import CalibrationWarning

    path = Path(path)
    unknown = [k for k in doc if k not in SPEC_KEYS]
    if unknown:
        warnings.warn(CalibrationWarning(
            f"{path}: key{'s' if len(unknown) > 1 else ''} {', '.join(repr(k) + _nearest(k, SPEC_KEYS) for k in unknown)} "
            f"not read (the spec keys are {', '.join(SPEC_KEYS)})"), stacklevel=3)
    drive = _DRIVES.get(doc.get("drive", "").lower()) if isinstance(doc.get("drive", ""), str) else None
    if drive is None:
        raise CalibrationError(f"{path}: key 'drive': expected one of {sorted(_DRIVES)}, "
                               f"got {doc.get('drive')!r}")
    tables = doc.get("wheels", [])
    if not isinstance(tables, list) or not all(isinstance(w, dict) for w in tables):
        raise CalibrationError(f"{path}: key 'wheels': expected [[wheels]] tables, one per wheel, got {tables!r}")
    wheels = []
    for i, w in enumerate(tables, start=1):
        where = f"{path}: wheel {i}"
        extra = [k for k in w if k not in WHEEL_KEYS]
        if extra:
            raise CalibrationError(f"{where}: unknown key {extra[0]!r}{_nearest(extra[0], WHEEL_KEYS)}; a wheel has "
                                   f"{', '.join(WHEEL_KEYS)}")
        missing = [k for k in ("x_m", "y_m", "diameter_m") if k not in w]
        if missing:
            raise CalibrationError(f"{where}: missing key {missing[0]!r}")
        if "yaw_rad" in w and "yaw_deg" in w:
            raise CalibrationError(f"{where}: both 'yaw_rad' and 'yaw_deg'; give one")
        yaw = (_toml_number(w["yaw_rad"], f"{where}: key 'yaw_rad'", "rad") if "yaw_rad" in w
               else float(np.deg2rad(_toml_number(w.get("yaw_deg", 0.0), f"{where}: key 'yaw_deg'", "deg"))))
        for key in ("name", "kind"):
            if key in w and not isinstance(w[key], str):
                raise CalibrationError(f"{where}: key {key!r}: expected a string, got {w[key]!r}")
        wheels.append(Wheel(name=w.get("name", f"wheel{i}"), x=_toml_number(w["x_m"], f"{where}: key 'x_m'", "m"),
                            y=_toml_number(w["y_m"], f"{where}: key 'y_m'", "m"), yaw=yaw,
                            diameter=_toml_number(w["diameter_m"], f"{where}: key 'diameter_m'", "m", positive=True),
                            kind=w.get("kind", "fixed")))
    tpr = None
    train = ("gear_ratio", "encoder_counts_per_motor_turn")
    if "ticks_per_rad" in doc:
        tpr = _toml_number(doc["ticks_per_rad"], f"{path}: key 'ticks_per_rad'", "ticks/rad", positive=True)
    elif any(k in doc for k in train):
        if not all(k in doc for k in train):
            given, absent = (train if train[0] in doc else train[::-1])
            raise CalibrationError(f"{path}: key {given!r} without {absent!r}: the ticks per wheel radian need both "
                                   "(or give 'ticks_per_rad')")
        tpr = (_toml_number(doc["gear_ratio"], f"{path}: key 'gear_ratio'", "motor turns per wheel turn", positive=True)
               * _toml_number(doc["encoder_counts_per_motor_turn"], f"{path}: key 'encoder_counts_per_motor_turn'",
                              "counts", positive=True) / (2 * np.pi))
        if not np.isfinite(tpr):
            raise CalibrationError(f"{path}: gear_ratio x encoder_counts_per_motor_turn overflows: {tpr}")
    spec = BaseSpec(name=str(doc.get("name", path.stem)), drive=drive, wheels=tuple(wheels),
                    ticks_per_rad=tpr)
    return checked_spec(spec, str(path))


def load_spec(path: str | Path) -> BaseSpec:
    """Read a base spec from TOML, by path or by the name of a shipped spec.

    Format (the one of ``mobile/robots/*.toml``)::

        name = "optiodom_diff"
        drive = "diff"                       # or differential / omni3 / omni4
        gear_ratio = 43.7                    # optional, with encoder_counts_per_motor_turn
        encoder_counts_per_motor_turn = 64
        [[wheels]]                           # in encoder-column order
        name = "right"
        x_m = 0.0
        y_m = -0.1
        yaw_rad = 0.0                        # or yaw_deg
        diameter_m = 0.084
        kind = "fixed"                       # or omni

    Parameters
    ----------
    path : str or Path
        A ``.toml`` file, or the name of a spec shipped with manipcal (a file of
        ``mobile/robots/`` without ``.toml``: ``optiodom_diff``, ``optiodom_omni3``, ``sweeper``,
        ...; :func:`manipcal.io.resources.spec_names`).

    Returns
    -------
    BaseSpec
    """
    return spec_from_toml(read_toml(path), path)


#: OptiOdom omni3 layout: wheel i at polar angle a_i, rolling clockwise-tangential
#: (yaw a_i - 90 deg), so that all wheels turning positive spin the base clockwise. This is the
#: geometry whose least-squares inverse is the OptiOdom omni3 Jacobian.
_OMNI3_ANGLES = np.deg2rad([-60.0, 60.0, 180.0])


def spec_from_session(session, name: str | None = None) -> BaseSpec:
    """Nominal spec from an OptiOdom session's metadata (``Di``, ``Li``, ``ngear``, ``encRes``).

    Differential: column 1 is the right wheel at ``y = -Li/2``, column 2 the left at ``+Li/2``.
    Omni3: wheels at polar angles -60, 60, 180 deg and radius ``Li``, rolling clockwise
    (see :data:`_OMNI3_ANGLES`).

    Parameters
    ----------
    session : manipcal.io.optiodom.Session

    Returns
    -------
    BaseSpec
    """
    D = session.wheel_diameters_m
    L = session.wheelbase_m
    if session.kind == "diff":
        wheels = (Wheel("right", 0.0, -L / 2, 0.0, float(D[0]), "fixed"),
                  Wheel("left", 0.0, L / 2, 0.0, float(D[1]), "fixed"))
    elif session.kind == "omni3":
        wheels = tuple(Wheel(f"wheel{i + 1}", float(L * np.cos(a)), float(L * np.sin(a)),
                             float(a - np.pi / 2), float(D[i]), "omni")
                       for i, a in enumerate(_OMNI3_ANGLES))
    else:
        raise CalibrationError(f"{session.path}: no built-in geometry for type {session.kind!r}; "
                               f"give a TOML spec")
    return checked_spec(BaseSpec(name or f"optiodom_{session.kind}", session.kind, wheels,
                                session.ticks_per_rad), str(session.path))


def param_space(spec: BaseSpec) -> ParamSpace:
    """The full error-parameter space of a base, shape (4n + 4,): the blocks of every effect of
    :func:`manipcal.effects.wheels.effects_of` in their order (the module table)."""
    return full_model(spec).space()


def geometry(spec: BaseSpec, x: np.ndarray, *, with_jac: bool = False) -> WheelGeometry:
    """The actual wheel centres, yaws and radii for the full parameter vector ``x`` (P,), and
    with ``with_jac`` their derivatives (:meth:`manipcal.effects.wheels.WheeledModel.geometry`)."""
    return full_model(spec).geometry(x, with_jac=with_jac)


def _rows(spec: BaseSpec):
    """Row layout: one rolling row per wheel, then one lateral row per fixed wheel."""
    fixed = np.array([w.kind == "fixed" for w in spec.wheels])
    return np.flatnonzero(fixed)


def constraint_matrices(spec: BaseSpec, x: np.ndarray):
    """Stacked rolling constraints ``A xi = W phi_dot``, written out (module docstring).

    The papers' closed form: the check of the Pinocchio route the odometry takes
    (:func:`contact_constraints`, tests/test_base_model.py) and the rank check of a spec.

    Parameters
    ----------
    spec : BaseSpec
    x : ndarray, shape (P,)
        Full error-parameter vector (:func:`param_space`).

    Returns
    -------
    A : ndarray, shape (m, 3)
        Rows act on the base twist (v_x [m/s], v_y [m/s], omega [rad/s]) in the base frame;
        m = n wheels + number of fixed wheels.
    W : ndarray, shape (m, n) [m]
        ``[diag(r); 0]``.
    """
    geo = geometry(spec, x)
    p, psi, r = geo.p, geo.psi, geo.r
    fixed = _rows(spec)
    c, s = np.cos(psi), np.sin(psi)
    roll = np.stack([c, s, p[:, 0] * s - p[:, 1] * c], axis=1)
    lat = np.stack([-s, c, p[:, 0] * c + p[:, 1] * s], axis=1)
    A = np.vstack([roll, lat[fixed]])
    W = np.vstack([np.diag(r), np.zeros((len(fixed), spec.n_wheels))])
    return A, W


def _placements(geo: WheelGeometry, i: int):
    """Wheel ``i``'s joint placement in the base (``pin.SE3``: at the centre ``(x_i, y_i, r_i)``,
    turned by the rolling yaw) and its contact frame's in the wheel (``(0, 0, -r_i)``)."""
    import pinocchio as pin

    c, s = np.cos(geo.psi[i]), np.sin(geo.psi[i])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return (pin.SE3(R, np.array([geo.p[i, 0], geo.p[i, 1], geo.r[i]])),
            pin.SE3(np.eye(3), np.array([0.0, 0.0, -geo.r[i]])))


def _placement_twists(geo: WheelGeometry, i: int, joint_in_base):
    """Per parameter, the local (body) twists that move wheel ``i``'s placements of
    :func:`_placements`: ``delta_j`` of the joint in the base and ``delta_c`` of the contact frame
    in the wheel, ``M' = M exp(delta)``, shape (P, 6) each (linear, angular; Pinocchio's order).

    The joint's origin moves by ``(dx_i, dy_i, dr_i)`` in the base, seen in the joint frame
    ``R^T (.)``, and turns by ``dpsi_i`` about the vertical; the contact point moves by ``-dr_i``
    along the wheel's z.
    """
    P = len(geo.dp)
    z = np.zeros(P)
    dt = np.stack([geo.dp[:, i, 0], geo.dp[:, i, 1], geo.dr[:, i]], axis=1)
    delta_j = np.hstack([dt @ joint_in_base.rotation, np.stack([z, z, geo.dpsi[:, i]], axis=1)])
    delta_c = np.stack([z, z, -geo.dr[:, i], z, z, z], axis=1)
    return delta_j, delta_c


@lru_cache(maxsize=1)
def _unit_ads() -> np.ndarray:
    """``ad(e_c)`` of the six unit twists (``pin.Motion.action``, linear first), (6, 6, 6)."""
    import pinocchio as pin

    ads = np.stack([pin.Motion(e).action for e in np.eye(6)])
    ads.flags.writeable = False       # shared by every call
    return ads


def _ad_columns(J: np.ndarray) -> np.ndarray:
    """``ad(e_c) J`` for the six unit twists e_c, shape (6, 6, k):
    ``ad(delta) J = sum_c delta_c ad(e_c) J`` for a twist ``delta`` (6,)."""
    return np.einsum("cij,jk->cik", _unit_ads(), J)


def model_from_geometry(spec: BaseSpec, geo: WheelGeometry):
    """The base as a ``pin.Model`` with the wheels where ``geo`` puts them (:func:`build_model`)."""
    import pinocchio as pin

    model = pin.Model()
    model.name = spec.name
    root = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "root_joint")
    model.appendBodyToJoint(root, pin.Inertia.FromBox(10.0, 0.4, 0.4, 0.2), pin.SE3.Identity())
    for i in range(spec.n_wheels):
        joint_in_base, contact_in_wheel = _placements(geo, i)
        jid = model.addJoint(root, pin.JointModelRY(), joint_in_base, f"wheel{i + 1}")
        model.appendBodyToJoint(jid, pin.Inertia.FromCylinder(0.3, geo.r[i], 0.03), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"wheel{i + 1}_contact", jid, 0, contact_in_wheel,
                                 pin.FrameType.OP_FRAME))
    return model


def build_model(spec: BaseSpec, x: np.ndarray | None = None):
    """The base as a ``pin.Model``: planar root joint plus one revolute (about local y) per wheel.

    Wheel i's joint sits at ``(x_i, y_i, r_i)`` turned by its rolling yaw; a frame
    ``wheel{i}_contact`` sits at the contact point ``(0, 0, -r_i)`` of the wheel body. This is
    the model the odometry is read from (:func:`odometry_matrix`).

    Parameters
    ----------
    spec : BaseSpec
    x : ndarray, shape (P,), optional
        Error parameters to build the actual (not nominal) geometry.

    Returns
    -------
    pin.Model
    """
    x = np.zeros(len(param_space(spec))) if x is None else np.asarray(x, dtype=float)
    return model_from_geometry(spec, geometry(spec, x))


def contact_constraints(model, spec: BaseSpec, geo: WheelGeometry | None = None):
    """``A`` and ``W`` read off Pinocchio's contact-frame Jacobians at the neutral pose, and
    with a geometry carrying derivatives (:attr:`WheelGeometry.with_jac`) their derivatives.

    The contact point, fixed to the wheel body, must not slip: its LOCAL x velocity (rolling
    direction) is ``J_x,base xi + J_x,wheel phi_dot = 0`` and, for a fixed wheel, its y velocity
    ``J_y,base xi = 0``. Hence ``A = J_base`` rows and ``W = -J_x,wheel``.

    **Derivatives** (the chain through the wheel placements). A LOCAL frame Jacobian column is
    ``Ad(X^-1) S`` with X the frame's placement relative to the column's joint; moving X by a
    local twist ``delta`` (``X exp(delta)``) changes the column by ``-ad(delta)`` of itself.
    For the base columns X is the contact frame in the base, ``M_j M_c`` (joint in base, contact
    in wheel), moved by ``Ad(M_c^-1) delta_j + delta_c``; for the wheel's own column X is
    ``M_c``, moved by ``delta_c`` (:func:`_placement_twists`).

    Parameters
    ----------
    model : pin.Model
        From :func:`build_model` / :func:`model_from_geometry`.
    spec : BaseSpec
    geo : WheelGeometry, optional
        The geometry the model was built from, with derivatives for P parameters.

    Returns
    -------
    A : ndarray, shape (m, 3)
    W : ndarray, shape (m, n) [m]
    dA : ndarray, shape (P, m, 3), only with ``geo``
    dW : ndarray, shape (P, m, n), only with ``geo``
    """
    import pinocchio as pin

    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    n = spec.n_wheels
    fixed = _rows(spec)
    lat_row = {int(i): n + k for k, i in enumerate(fixed)}
    m = n + len(fixed)
    A, W = np.zeros((m, 3)), np.zeros((m, n))
    jac = geo is not None and geo.with_jac
    if jac:
        P = len(geo.dp)
        dA, dW = np.zeros((P, m, 3)), np.zeros((P, m, n))
    for i in range(n):
        fid = model.getFrameId(f"wheel{i + 1}_contact")
        frame = model.frames[fid]
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL)           # (6, nv)
        Jb, Jw = J[:, :3], J[:, model.joints[frame.parentJoint].idx_v]
        A[i], W[i, i] = Jb[0], -Jw[0]
        if i in lat_row:
            A[lat_row[i]] = Jb[1]
        if not jac:
            continue
        joint_in_base = model.jointPlacements[frame.parentJoint]
        delta_j, delta_c = _placement_twists(geo, i, joint_in_base)
        delta_f = delta_j @ frame.placement.inverse().action.T + delta_c
        dJb = -np.einsum("pc,cij->pij", delta_f, _ad_columns(Jb))
        dJw = -np.einsum("pc,ci->pi", delta_c, _ad_columns(Jw[:, None])[:, :, 0])
        dA[:, i], dW[:, i, i] = dJb[:, 0], -dJw[:, 0]
        if i in lat_row:
            dA[:, lat_row[i]] = dJb[:, 1]
    return (A, W, dA, dW) if jac else (A, W)


def constraint_matrices_from_model(model, spec: BaseSpec):
    """``A`` and ``W`` of a Pinocchio base model (:func:`contact_constraints` without derivatives)."""
    return contact_constraints(model, spec)


def odometry_matrix(spec: BaseSpec, x: np.ndarray, *, with_jac: bool = False, model: WheeledModel | None = None):
    """``M = A^+ W``: wheel rotations [rad] -> base displacement (dx, dy [m], dtheta [rad]).

    The wheels are placed by the effects (:mod:`manipcal.effects.wheels`), the planar
    Pinocchio model built there (:func:`model_from_geometry`) and ``A``, ``W`` read off its
    contact-frame Jacobians (:func:`contact_constraints`). Computed once per parameter vector:
    pass it to :func:`odometry` (``matrix=``) for many runs.

    Parameters
    ----------
    spec : BaseSpec
    x : ndarray, shape (P,)
    with_jac : bool
        Also return dM, shape (P, 3, n): the placements' chain of :func:`contact_constraints`,
        then ``d(A^+) = -A^+ dA A^+ + (A^T A)^-1 dA^T (I - A A^+)`` (A has full column rank).
    model : WheeledModel, optional
        The effects ``x`` is a vector of (default all of them, :func:`param_space`).

    Returns
    -------
    M : ndarray, shape (3, n)
    """
    wm = full_model(spec) if model is None else model
    geo = wm.geometry(x, with_jac=with_jac)
    pm = model_from_geometry(spec, geo)
    if not with_jac:
        A, W = contact_constraints(pm, spec)
        return np.linalg.lstsq(A, W, rcond=None)[0]
    A, W, dA, dW = contact_constraints(pm, spec, geo)
    AtA_inv = np.linalg.inv(A.T @ A)
    Ap = AtA_inv @ A.T
    proj = np.eye(len(A)) - A @ Ap
    dAp = (-np.einsum("ij,pjk,kl->pil", Ap, dA, Ap)
           + np.einsum("ij,pkj,kl->pil", AtA_inv, dA, proj))
    M = Ap @ W
    dM = np.einsum("pij,jk->pik", dAp, W) + np.einsum("ij,pjk->pik", Ap, dW)
    return M, dM


def wheel_angles_from_ticks(ticks: np.ndarray, ticks_per_rad: float) -> np.ndarray:
    """Ticks per cycle -> wheel rotation per cycle [rad], same shape."""
    return np.asarray(ticks, dtype=float) / float(ticks_per_rad)


def integrate(delta: np.ndarray, start_pose: np.ndarray, ddelta: np.ndarray | None = None):
    """Dead-reckon body-frame displacements with the midpoint heading.

    Parameters
    ----------
    delta : ndarray, shape (T, 3) [m, m, rad]
        Body displacement of each sample; row 0 is ignored (the start).
    start_pose : ndarray, shape (3,)
        Pose at sample 0 (x, y [m], theta [rad]).
    ddelta : ndarray, shape (P, T, 3), optional
        Derivatives of ``delta`` w.r.t. P parameters.

    Returns
    -------
    pose : ndarray, shape (T, 3)
    dpose : ndarray, shape (T, 3, P), only when ``ddelta`` is given
    """
    delta = np.asarray(delta, dtype=float)
    T = len(delta)
    d = delta.copy()
    d[0] = 0.0
    theta = start_pose[2] + np.cumsum(d[:, 2])
    theta_prev = np.concatenate([[start_pose[2]], theta[:-1]])
    theta_mid = theta_prev + 0.5 * d[:, 2]
    c, s = np.cos(theta_mid), np.sin(theta_mid)
    step_x = c * d[:, 0] - s * d[:, 1]
    step_y = s * d[:, 0] + c * d[:, 1]
    pose = np.empty((T, 3))
    pose[:, 0] = start_pose[0] + np.cumsum(step_x)
    pose[:, 1] = start_pose[1] + np.cumsum(step_y)
    pose[:, 2] = theta
    if ddelta is None:
        return pose
    dd = np.array(ddelta, dtype=float)
    dd[:, 0] = 0.0
    dtheta = np.cumsum(dd[:, :, 2], axis=1)                      # (P, T)
    dtheta_prev = np.concatenate([np.zeros((len(dd), 1)), dtheta[:, :-1]], axis=1)
    dtheta_mid = dtheta_prev + 0.5 * dd[:, :, 2]
    dstep_x = c * dd[:, :, 0] - s * dd[:, :, 1] - step_y * dtheta_mid
    dstep_y = s * dd[:, :, 0] + c * dd[:, :, 1] + step_x * dtheta_mid
    dpose = np.stack([np.cumsum(dstep_x, axis=1), np.cumsum(dstep_y, axis=1), dtheta], axis=1)
    return pose, np.transpose(dpose, (2, 1, 0))


def odometry(spec: BaseSpec, x: np.ndarray, dphi: np.ndarray, start_pose: np.ndarray,
             *, with_jac: bool = False, matrix=None):
    """Odometry trajectory of one run.

    Parameters
    ----------
    spec : BaseSpec
    x : ndarray, shape (P,)
        Full error-parameter vector.
    dphi : ndarray, shape (T, n) [rad]
        Wheel rotation during each sample (row 0: before the start, ignored).
    start_pose : ndarray, shape (3,) [m, m, rad]
    with_jac : bool
        Also return the derivatives, shape (T, 3, P).
    matrix : ndarray (3, n) or tuple (M, dM), optional
        :func:`odometry_matrix` of ``x`` (with its Jacobian when ``with_jac``), computed once for
        many runs; computed here when not given.

    Returns
    -------
    pose : ndarray, shape (T, 3) [m, m, rad]
    """
    if with_jac:
        M, dM = odometry_matrix(spec, x, with_jac=True) if matrix is None else matrix
        delta = dphi @ M.T
        ddelta = np.einsum("tn,pin->pti", dphi, dM)
        return integrate(delta, start_pose, ddelta)
    if matrix is None:
        M = odometry_matrix(spec, x)
    else:
        M = matrix[0] if isinstance(matrix, tuple) else matrix
    return integrate(dphi @ M.T, start_pose)


def apply(spec: BaseSpec, x: np.ndarray) -> BaseSpec:
    """A new spec with the error parameters folded into the nominal geometry.

    The caller's spec is not modified. ``scale`` is folded into the diameters.
    """
    geo = geometry(spec, x)
    wheels = tuple(replace(w, x=float(geo.p[i, 0]), y=float(geo.p[i, 1]), yaw=float(geo.psi[i]),
                           diameter=float(2 * geo.r[i])) for i, w in enumerate(spec.wheels))
    return replace(spec, wheels=wheels)
