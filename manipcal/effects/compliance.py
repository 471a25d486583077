"""``compliance``: one joint gives way under the gravity torque it carries.

A compliant joint j deflects by c_j tau_j(q). Gravity torque is linear in the inertial
parameters, tau_j(q) = Y_j(q) pi (Pinocchio's joint torque regressor at zero velocity and
acceleration), so the deflection is Y_j(q) (c_j pi): a free combination of the columns of row j
of the regressor. The URDF's inertias are estimates; the effect does not trust them:

* the first basis function is the URDF's own gravity torque tau_j(q) = Y_j(q) pi_URDF, and its
  coefficient ``compliance{j}`` [rad/(N m)] is the compliance if the URDF masses were right;
* the others, ``compliance{j}_m{k}``, span the rest of the row space of Y_j on the training
  poses (its right singular vectors), scaled to the same RMS torque, so any true mass
  distribution is represented exactly.

The report quotes the equivalent compliance: the least-squares ratio of the fitted deflection
to the URDF gravity torque over the data (and the true stiffness's inverse when the masses are
right).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..params import Param, ParamSpace
from .base import Effect, PoseSet

#: Relative singular-value cut-off for the row space of Y_j: structural zeros of the regressor are
#: at round-off (~1e-15 relative); genuine mass-distribution directions on 50+ spread poses are
#: above ~1e-4. The gap is wide, 1e-8 sits in it.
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
    model = robot.model
    data = model.createData()
    zero = np.zeros(model.nv)
    out = np.empty((len(q), 10 * (model.njoints - 1)))
    for k, qk in enumerate(q):
        out[k] = pin.computeJointTorqueRegressor(model, data, qk, zero, zero)[joint - 1]
    return out


def urdf_inertial_parameters(robot) -> np.ndarray:
    """The URDF's inertial parameters pi, shape (10 n,), in the regressor's order."""
    return np.concatenate([robot.model.inertias[i].toDynamicParameters()
                           for i in range(1, robot.model.njoints)])


@dataclass(frozen=True)
class Compliance(Effect):
    """Gravity compliance of joint ``joint``; ``basis`` (10 n, r) is set by :meth:`prepare`."""

    joint: int
    basis: tuple[tuple[float, ...], ...] | None = None
    name = "compliance"
    kind = "joint"

    def _basis(self) -> np.ndarray:
        if self.basis is None:
            raise RuntimeError("Compliance.prepare() must run before use")
        return self._basis_array

    @cached_property
    def _basis_array(self) -> np.ndarray:
        return np.asarray(self.basis, dtype=float)

    def joint_change(self, robot, poses: PoseSet, values: np.ndarray) -> np.ndarray:
        """Deflection by two gravity RNEA passes instead of the regressor (prediction path).

        Gravity torques are linear in each body's mass and first moment (m, m c), so with
        pi = basis @ values, tau_j(q; pi) = tau_j(q; pi + lam pi_URDF) - lam tau_j(q; pi_URDF),
        where lam makes every mass of the first model positive (the rotational inertia does not
        enter gravity, so any valid tensor will do). Exact; ~10x faster than the regressor.
        """
        model = robot.model
        shifted, lam = self._shifted_model(robot, np.asarray(values, dtype=float))
        if shifted is None:  # a body without mass in the URDF: the regressor path is exact
            return super().joint_change(robot, poses, values)
        d_s, d_r = shifted.createData(), model.createData()
        dq = np.zeros((poses.n, robot.n_joints))
        j = self.joint - 1
        for k, q in enumerate(poses.q):
            dq[k, j] = (pin.computeGeneralizedGravity(shifted, d_s, q)[j]
                        - lam * pin.computeGeneralizedGravity(model, d_r, q)[j])
        return dq

    def space(self) -> ParamSpace:
        r = 1 if self.basis is None else len(self.basis[0])
        ps = [Param(f"compliance{self.joint}", self.name, "rad/(N m)", self.joint)]
        ps += [Param(f"compliance{self.joint}_m{k}", self.name, "rad/(N m)", self.joint) for k in range(1, r)]
        return ParamSpace(tuple(ps))

    def prepare(self, robot, poses: PoseSet) -> "Compliance":
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        pi_urdf = urdf_inertial_parameters(robot)
        tau = Y @ pi_urdf
        rms = np.sqrt(np.mean(tau ** 2))
        if rms <= 1e-9:  # a joint whose axis is vertical on all poses carries no gravity torque
            return Compliance(self.joint, tuple((float(v),) for v in pi_urdf))
        # Row space of Y on the data, minus the URDF torque direction.
        u = tau / np.linalg.norm(tau)
        Yp = Y - np.outer(u, u @ Y)
        _, s, Vt = np.linalg.svd(Yp, full_matrices=False)
        keep = s > _RANK_TOL * max(s[0], np.linalg.norm(Y, 2))
        V = Vt[keep].T  # (10n, r-1)
        b = Y @ V
        V = V * (rms / np.sqrt(np.mean(b ** 2, axis=0)))
        basis = np.column_stack([pi_urdf, V])
        return Compliance(self.joint, tuple(tuple(float(v) for v in row) for row in basis))

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        B = self._basis()
        A = np.zeros((poses.n, robot.n_joints, B.shape[1]))
        A[:, self.joint - 1, :] = Y @ B
        return A

    def _shifted_model(self, robot, values: np.ndarray):
        """(model with inertias pi + lam pi_URDF, lam), cached per parameter values."""
        key = (id(robot.model), values.tobytes())
        cache = self._shift_cache
        if key not in cache:
            B = self._basis()
            pi, pi_ref = B @ values, B[:, 0]
            m, m_ref = pi[0::10], pi_ref[0::10]
            lam = 1.0 + max(0.0, float(np.max(-m / np.where(m_ref > 0, m_ref, np.inf))))
            shifted = pin.Model(robot.model)
            for i in range(1, robot.model.njoints):
                v = pi[10 * (i - 1): 10 * i] + lam * pi_ref[10 * (i - 1): 10 * i]
                if v[0] <= 0.0:
                    shifted = None
                    break
                shifted.inertias[i] = pin.Inertia(v[0], v[1:4] / v[0], np.eye(3))
            cache.clear()  # one calibration's values at a time is all prediction needs
            cache[key] = (shifted, lam)
        return cache[key]

    @cached_property
    def _shift_cache(self) -> dict:
        return {}

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "basis": [list(r) for r in self._basis()]}

    @classmethod
    def from_json(cls, d):
        return cls(int(d["joint"]), tuple(tuple(float(v) for v in r) for r in d["basis"]))

    def equivalent_compliance(self, values: np.ndarray, robot, poses: PoseSet) -> float:
        """Least-squares ratio deflection / URDF gravity torque over ``poses`` [rad/(N m)]."""
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        B = self._basis()
        dq = Y @ (B @ values)
        tau = Y @ B[:, 0]
        return float(dq @ tau / max(tau @ tau, 1e-300))

    def describe(self, values, robot, poses):
        c = self.equivalent_compliance(values, robot, poses)
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        dq = Y @ (self._basis() @ values)
        text = (f"joint {self.joint} gives way {c:.3e} rad per N m of its gravity torque "
                f"(URDF masses), stiffness {1 / c if c else float('inf'):.3e} N m/rad; "
                f"deflection up to {np.max(np.abs(dq)):.3e} rad on these poses")
        return {"value": c, "unit": "rad/(N m)", "text": text}
