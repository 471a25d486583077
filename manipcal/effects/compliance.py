"""``compliance``: one joint gives way under the gravity torque it carries.

An elastic joint j holding the gravity load tau_j(q) sags by dq_j = -c_j tau_j(q) (the link lags
the motor; Pinocchio's generalized gravity g(q) is the torque that holds the arm, so the sign is
minus). Gravity torque is linear in the inertial parameters, tau_j(q) = Y_j(q) pi (Pinocchio's
joint torque regressor at zero velocity and acceleration), so the deflection is
-Y_j(q) (c_j pi): a free combination of the columns of row j of the regressor. The URDF's
inertias are estimates; the effect does not trust them. Its basis has two parts:

* ``torque``: the URDF's own gravity torque tau_j(q) = Y_j(q) pi_URDF; its coefficient
  ``compliance{j}`` [rad/(N m)] is the joint's compliance (1/stiffness) if the URDF masses were
  right: the classical one-parameter model;
* ``mass``: the rest of the row space of Y_j on the training poses (its right singular vectors,
  scaled to the same RMS torque), ``compliance{j}_m{k}``: with both parts any true mass
  distribution is represented exactly.

The diagnosis tries the torque part first and the mass part only on top of it, each by the
acceptance rule: on simulated robots with +-15 % mass errors and 0.01 mm noise both are needed;
on real data with limited excitation the mass part can overfit (the UR10 of the IPA set: joint 2
with both parts predicts the other series worse than with the torque part alone).
The report quotes the equivalent compliance: the least-squares ratio of the fitted sag to the
URDF gravity torque over the data.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..params import Param, ParamSpace
from .base import Effect, PoseSet

#: Relative singular-value cut-off for the row space of Y_j. Measured on 100 random poses (iiwa
#: joints 2-6, UR10 joints 2-5): structural zeros at most 1.4e-16, the weakest genuine
#: mass-distribution direction 0.26 (e.g. 12 directions for the iiwa's joint 2, 4 for its joint 6).
#: 1e-8 sits deep in the gap.
_RANK_TOL = 1e-8


def gravity_regressor_rows(robot, q: np.ndarray, joint: int) -> np.ndarray:
    """Row ``joint`` (1-based) of the gravity torque regressor at each pose.

    Parameters
    ----------
    q : ndarray, shape (N, n) [rad]

    Returns
    -------
    ndarray, shape (N, 10 n) [N m per unit inertial parameter]
    """
    return np.ascontiguousarray(_gravity_regressor(robot.model, np.asarray(q, dtype=float))[:, joint - 1])


#: The last few regressors (all rows, per pose set): the diagnosis asks for rows of every joint on
#: the same poses at each linearisation (a pose-by-pose Pinocchio pass, 0.1 s on 8931 poses).
_REGRESSORS: dict = {}
_REGRESSORS_KEPT = 2


def _gravity_regressor(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Pinocchio's joint torque regressor at rest, shape (N, n, 10 n), read-only, cached."""
    key = (id(model), q.shape, hashlib.sha1(np.ascontiguousarray(q)).digest())
    hit = _REGRESSORS.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    data = model.createData()
    zero = np.zeros(model.nv)
    out = np.empty((len(q), model.nv, 10 * (model.njoints - 1)))
    for k, qk in enumerate(q):
        out[k] = pin.computeJointTorqueRegressor(model, data, qk, zero, zero)
    out.flags.writeable = False
    while len(_REGRESSORS) >= _REGRESSORS_KEPT:
        _REGRESSORS.pop(next(iter(_REGRESSORS)))
    _REGRESSORS[key] = (model, out)  # the model is kept with it, so its id is not reused meanwhile
    return out


def urdf_inertial_parameters(robot) -> np.ndarray:
    """The URDF's inertial parameters pi, shape (10 n,), in the regressor's order."""
    return np.concatenate([robot.model.inertias[i].toDynamicParameters()
                           for i in range(1, robot.model.njoints)])


@dataclass(frozen=True)
class Compliance(Effect):
    """Gravity compliance of joint ``joint``.

    Parameters
    ----------
    joint : int
    part : {"torque", "mass", "all"}
        Which basis columns (see the module docstring); the label is ``compliance@j``,
        ``compliance@j+mass`` or ``compliance@j+all``.
    basis : tuple of tuples, shape (10 n, r), set by :meth:`prepare`
    """

    joint: int
    part: str = "torque"
    basis: tuple[tuple[float, ...], ...] | None = None
    name = "compliance"
    kind = "joint"

    @property
    def label(self) -> str:
        return f"compliance@{self.joint}" + ("" if self.part == "torque" else f"+{self.part}")

    def _basis(self) -> np.ndarray:
        if self.basis is None:
            raise RuntimeError("Compliance.prepare() must run before use")
        return self._basis_array

    @cached_property
    def _basis_array(self) -> np.ndarray:
        return np.asarray(self.basis, dtype=float)

    def space(self) -> ParamSpace:
        r = 1 if self.basis is None else len(self.basis[0])
        names = [f"compliance{self.joint}"] if self.part in ("torque", "all") else []
        names += [f"compliance{self.joint}_m{k}" for k in range(1, 1 + r - len(names))]
        return ParamSpace(tuple(Param(nm, self.name, "rad/(N m)", self.joint) for nm in names))

    def prepare(self, robot, poses: PoseSet) -> "Compliance":
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        pi_urdf = urdf_inertial_parameters(robot)
        tau = Y @ pi_urdf
        rms = np.sqrt(np.mean(tau ** 2))
        if rms <= 1e-9:  # a joint whose axis is vertical on all poses carries no gravity torque
            V = np.zeros((len(pi_urdf), 0))
        else:
            # row space of Y on the data, minus the URDF torque direction
            u = tau / np.linalg.norm(tau)
            Yp = Y - np.outer(u, u @ Y)
            _, s, Vt = np.linalg.svd(Yp, full_matrices=False)
            keep = s > _RANK_TOL * max(s[0], np.linalg.norm(Y, 2))
            V = Vt[keep].T  # (10n, r-1)
            V = V * (rms / np.sqrt(np.mean((Y @ V) ** 2, axis=0)))
        cols = {"torque": pi_urdf[:, None], "mass": V, "all": np.column_stack([pi_urdf, V])}[self.part]
        if cols.shape[1] == 0:  # nothing to fit: a zero column, left to identifiability
            cols = np.zeros((len(pi_urdf), 1))
        return Compliance(self.joint, self.part, tuple(tuple(float(v) for v in row) for row in cols))

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        A = np.zeros((poses.n, robot.n_joints, self._basis().shape[1]))
        A[:, self.joint - 1, :] = -Y @ self._basis()
        return A

    def sag_parameters(self, values: np.ndarray) -> tuple[int, np.ndarray]:
        """(joint, pi): the sag is minus the joint's gravity torque for inertial parameters pi.

        The prediction path (:meth:`manipcal.arm.ArmModel.evaluate` without a Jacobian) sums the
        parts of one joint and evaluates them in one batched gravity pass.
        """
        return self.joint, self._basis() @ values

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "part": self.part,
                "basis": [list(r) for r in self._basis()]}

    @classmethod
    def from_json(cls, d):
        return cls(int(d["joint"]), d.get("part", "all"), tuple(tuple(float(v) for v in r) for r in d["basis"]))

    def equivalent_compliance(self, values: np.ndarray, robot, poses: PoseSet) -> float:
        """Least-squares ratio sag / URDF gravity torque over ``poses`` [rad/(N m)]."""
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        sag = Y @ (self._basis() @ values)
        tau = Y @ urdf_inertial_parameters(robot)
        return float(sag @ tau / max(tau @ tau, 1e-300))

    def describe(self, values, robot, poses):
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        sag = Y @ (self._basis() @ values)
        if self.part == "mass":
            rms = float(np.sqrt(np.mean(sag ** 2)))
            return {"value": rms, "unit": "rad",
                    "text": f"joint {self.joint}'s sag does not follow the URDF's gravity torque (the true "
                            f"masses differ): correction {rms:.3e} rad RMS, {np.max(np.abs(sag)):.3e} rad at most"}
        c = self.equivalent_compliance(values, robot, poses)
        text = (f"joint {self.joint} gives way {c:.3e} rad per N m of its gravity torque "
                f"(URDF masses), stiffness {1 / c if c else float('inf'):.3e} N m/rad; "
                f"sag up to {np.max(np.abs(sag)):.3e} rad on these poses")
        return {"value": c, "unit": "rad/(N m)", "text": text}
