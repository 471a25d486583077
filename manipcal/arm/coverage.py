"""Coverage: the ranges of the quantities that drive the effects, over the poses of a fit.

A calibration holds where it was measured. Each effect is driven by a quantity of the pose:

* the joint angle q_j [rad, or m for a prismatic joint]: transmission harmonics and ripple
  tables of joint j, and the learned residual (a polynomial of all angles);
* the URDF gravity torque tau_j(q) of a joint that carries gravity [N m, or N for a prismatic
  joint]: the compliance of joint j;
* the temperature [deg C]: thermal growth.

Geometry, joint offsets and backlash (b_j times the approach direction) do not depend on where
the pose is and carry over anywhere. :func:`coverage` records min and max of every driver over
the training poses (``calibration.json``, ``report.json``); :func:`outside` checks new poses
against it, and :func:`affected_effects` names the effects a driver outside its range concerns.
Outside the range transmission harmonics are held at their value at the range end and the
learned model's inputs are clamped (no extrapolation of fitted functions), a ripple table
corrects nothing, and compliance and thermal growth, physical and linear in their driver,
extrapolate: every one is a prediction that the data do not back.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..effects.effect import effect_class

#: Version of the ``coverage`` section.
COVERAGE_VERSION = 1
#: A joint carries gravity when the RMS of its URDF gravity torque over the poses is at least this
#: share of the largest joint's RMS: below it (a vertical first axis: round-off; a wrist joint)
#: its compliance is not a candidate worth a range. Measured on 500 random poses, URDF masses:
#: iiwa joints 3 and 4 carry 18 % and 25 % of joint 2's, joints 5-7 at most 2.4 %; UR10 joint 3
#: 35 %, joints 4-6 at most 0.2 %.
GRAVITY_SHARE = 0.05

#: Relative slack of the range check: a value is outside when it passes an end by more than this
#: share of the end's size. Gravity torques are recomputed at prediction time, and a torque that is
#: constant over the poses (the Tiago's lift carries the same weight at every pose) differs in its
#: last bits (~1e-16 relative) between poses; 1e-9 is far above that round-off and far below any
#: excess worth a warning (1 nN m per N m, 1 nrad per rad).
RANGE_RTOL = 1e-9

#: The learned residual model's label among a calibration's parts (it is driven by every joint
#: value), and how it behaves outside the joints' ranges.
LEARNED_LABEL = "learned"
LEARNED_BEYOND_RANGE = "inputs clamped to the range"


def beyond_range(label: str) -> str:
    """How the part ``label`` of a calibration (``transmission@3``, ``learned``) predicts outside
    its driver's fitted range: the effect's own statement (``Effect.beyond_range``)."""
    if label == LEARNED_LABEL:
        return LEARNED_BEYOND_RANGE
    return effect_class(label.partition("@")[0]).beyond_range or "does not depend on the range"


def urdf_gravity_torques(robot, q) -> np.ndarray:
    """URDF gravity torque of every joint at each pose (Pinocchio's generalized gravity).

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (N, n) [rad or m]

    Returns
    -------
    ndarray, shape (N, n) [N m, or N for a prismatic joint]
        The torque that holds the arm, with the URDF's masses.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    data = robot.model.createData()
    out = np.empty((len(q), robot.model.nv))
    for k, qk in enumerate(q):
        out[k] = pin.computeGeneralizedGravity(robot.model, data, qk)
    return out


def gravity_joints(robot, q, tau: np.ndarray | None = None) -> list[int]:
    """1-based joints that carry gravity on the poses ``q`` (:data:`GRAVITY_SHARE`).

    Parameters
    ----------
    tau : ndarray, shape (N, n), optional
        :func:`urdf_gravity_torques` of ``q`` when already computed.
    """
    tau = urdf_gravity_torques(robot, q) if tau is None else tau
    rms = np.sqrt(np.mean(tau ** 2, axis=0)) if len(tau) else np.zeros(robot.n_joints)
    if not np.any(rms > 0):
        return []
    return [j + 1 for j in range(robot.n_joints) if rms[j] >= GRAVITY_SHARE * rms.max()]


def coverage(robot, q, temp_c=None) -> dict:
    """The range of every effect driver over the poses ``q``.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (N, n) [rad, or m for a prismatic joint]
        Joint values of the poses the calibration is fitted on.
    temp_c : ndarray, shape (N,) [deg C], optional

    Returns
    -------
    dict
        ``{"version", "gravity_rule", "drivers"}``; ``drivers`` is a list of
        ``{"name", "kind", "joint", "unit", "min", "max"}``: ``q{j}`` (kind ``joint``) for every
        joint, ``tau{j}`` (kind ``gravity_torque``, the URDF gravity torque) for every joint that
        carries gravity (RMS over the poses >= :data:`GRAVITY_SHARE` of the largest joint's), and
        ``temp_c`` (kind ``temperature``) when given. JSON-ready.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    types = robot.joint_types()
    drivers = [{"name": f"q{j + 1}", "kind": "joint", "joint": j + 1,
                "unit": "m" if types[j] == "prismatic" else "rad",
                "min": float(q[:, j].min()), "max": float(q[:, j].max())} for j in range(robot.n_joints)]
    tau = urdf_gravity_torques(robot, q)
    for j in (k - 1 for k in gravity_joints(robot, q, tau)):
        drivers.append({"name": f"tau{j + 1}", "kind": "gravity_torque", "joint": int(j) + 1,
                        "unit": "N" if types[j] == "prismatic" else "N m",
                        "min": float(tau[:, j].min()), "max": float(tau[:, j].max())})
    if temp_c is not None:
        t = np.broadcast_to(np.asarray(temp_c, dtype=float), (len(q),))
        drivers.append({"name": "temp_c", "kind": "temperature", "joint": None, "unit": "deg C",
                        "min": float(t.min()), "max": float(t.max())})
    return {"version": COVERAGE_VERSION,
            "gravity_rule": f"URDF gravity torque of the joints whose RMS over the poses is >= "
                            f"{GRAVITY_SHARE:g} of the largest joint's",
            "drivers": drivers}


def joint_coverage(robot, joint_range) -> dict:
    """A coverage of the joint values alone, from ``info["joint_range_rad"]`` (older files).

    Parameters
    ----------
    robot : Robot
    joint_range : array_like, shape (n, 2) [rad or m]
    """
    rng = np.asarray(joint_range, dtype=float)
    types = robot.joint_types()
    return {"version": COVERAGE_VERSION, "gravity_rule": None,
            "drivers": [{"name": f"q{j + 1}", "kind": "joint", "joint": j + 1,
                         "unit": "m" if types[j] == "prismatic" else "rad",
                         "min": float(rng[j, 0]), "max": float(rng[j, 1])} for j in range(len(rng))]}


@dataclass(frozen=True)
class CoverageCheck:
    """New poses against a coverage.

    Attributes
    ----------
    drivers : tuple of dict
        The coverage's drivers (``name``, ``kind``, ``joint``, ``unit``, ``min``, ``max``), D of them.
    value : ndarray, shape (N, D)
        Each driver's value at each pose in the driver's unit (NaN: temperature not given).
    excess : ndarray, shape (N, D)
        How far the value is outside ``[min, max]``: ``value - max`` above (> 0),
        ``value - min`` below (< 0), 0 inside or unknown.
    effects : tuple of tuple of str
        Per driver, the labels of the effects that a pose outside its range concerns
        (:func:`affected_effects`); empty when :func:`outside` is called without effects.
    """

    drivers: tuple
    value: np.ndarray
    excess: np.ndarray
    effects: tuple = ()

    @property
    def mask(self) -> np.ndarray:
        """ndarray of bool, shape (N, D): the driver is outside its range at the pose."""
        return self.excess != 0.0

    def summary(self) -> list[dict]:
        """One dict per driver with poses outside: ``name``, ``kind``, ``joint``, ``unit``,
        ``min``, ``max``, ``n_poses``, ``worst`` (the excess of largest size) and ``effects``."""
        out = []
        for d, drv in enumerate(self.drivers):
            m = self.mask[:, d]
            if m.any():
                e = self.excess[m, d]
                out.append(dict(drv, n_poses=int(m.sum()), worst=float(e[np.argmax(np.abs(e))]),
                                effects=list(self.effects[d]) if self.effects else []))
        return out

    def details(self, rows=None) -> list[dict]:
        """One dict per pose and driver outside its range, in pose order.

        Parameters
        ----------
        rows : array_like of int, shape (N,), optional
            Row numbers to quote (the input file's 1-based data rows); 1..N by default.

        Returns
        -------
        list of dict
            ``row``, ``driver``, ``unit``, ``value``, ``min``, ``max``, ``excess``, ``effects``.
        """
        rows = np.arange(1, len(self.value) + 1) if rows is None else np.asarray(rows)
        out = []
        for k, d in zip(*np.nonzero(self.mask)):
            drv = self.drivers[d]
            out.append({"row": int(rows[k]), "driver": drv["name"], "unit": drv["unit"],
                        "value": float(self.value[k, d]), "min": drv["min"], "max": drv["max"],
                        "excess": float(self.excess[k, d]),
                        "effects": list(self.effects[d]) if self.effects else []})
        return out


def affected_effects(driver: dict, effects, learned: bool = False) -> list[str]:
    """The effects whose prediction is not backed by data when ``driver`` leaves its range.

    Parameters
    ----------
    driver : dict
        A driver of :func:`coverage`.
    effects : sequence of Effect
        The calibration's effects.
    learned : bool
        The calibration has a learned residual model (driven by every joint value).

    Returns
    -------
    list of str
        Effect labels: ``transmission@j`` (unless its fitted range spans a full turn) and
        ``ripple@j`` and ``learned`` for the joint value q_j; ``compliance@j`` (every part) for
        the gravity torque tau_j; every ``thermal@i`` for the temperature. Backlash, joint
        offsets and geometry do not depend on the range and are never named.
    """
    kind, j = driver["kind"], driver["joint"]
    # an effect states its driver (Effect.range_driver) and whether it leaves the data beyond it
    # (Effect.extrapolates: a transmission fitted over a full turn does not); the temperature
    # drives every thermal effect, a joint's value or torque only that joint's
    out = [e.label for e in effects if getattr(e, "range_driver", None) == kind and e.extrapolates()
           and (kind == "temperature" or e.joint == j)]
    return out + ([LEARNED_LABEL] if learned and kind == "joint" else [])


def outside(cov: dict, robot, q, temp_c=None, effects=None, learned: bool = False) -> CoverageCheck:
    """Which poses leave the coverage, driver by driver, and by how much.

    Parameters
    ----------
    cov : dict
        From :func:`coverage` (or :func:`joint_coverage`).
    robot : Robot
    q : ndarray, shape (N, n) [rad, or m for a prismatic joint]
    temp_c : float or ndarray, shape (N,) [deg C], optional
        Without it the temperature driver is unknown (NaN, never outside).
    effects : sequence of Effect, optional
        To name the effects each driver concerns (:func:`affected_effects`).
    learned : bool
        The calibration has a learned residual model.

    Returns
    -------
    CoverageCheck
        Values and excess of shape (N, D), D = ``len(cov["drivers"])``.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    drivers = tuple(cov["drivers"])
    value = np.full((len(q), len(drivers)), np.nan)
    tau = None
    for d, drv in enumerate(drivers):
        if drv["kind"] == "joint":
            value[:, d] = q[:, drv["joint"] - 1]
        elif drv["kind"] == "gravity_torque":
            tau = urdf_gravity_torques(robot, q) if tau is None else tau
            value[:, d] = tau[:, drv["joint"] - 1]
        elif drv["kind"] == "temperature" and temp_c is not None:
            value[:, d] = np.broadcast_to(np.asarray(temp_c, dtype=float), (len(q),))
    lo = np.array([drv["min"] for drv in drivers], dtype=float)
    hi = np.array([drv["max"] for drv in drivers], dtype=float)
    tol = RANGE_RTOL * np.maximum(np.abs(lo), np.abs(hi))
    # NaN (temperature not given) compares False: never outside
    excess = np.where(value > hi + tol, value - hi, np.where(value < lo - tol, value - lo, 0.0))
    names = tuple(tuple(affected_effects(drv, effects, learned)) for drv in drivers) if effects is not None else ()
    return CoverageCheck(drivers, value, excess, names)
