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
* ``mass``: one column per mass and first moment (m, m c) of every body the joint carries,
  ``compliance{j}_b{k}_m``, ``_mx``, ``_my``, ``_mz`` (c times the error of that inertial
  parameter): with both parts any true mass distribution is represented exactly, and the
  columns' prior is physical (:meth:`Compliance.prior_sigma`: masses within 30 %, centres of
  mass within 3 cm), so it holds on poses unlike the training ones. (A basis shaped on the
  training poses' row space, scaled to their RMS torque, let directions those poses barely see
  grow without bound elsewhere: at 30 poses it doubled the excess error of a compliant iiwa.)

The diagnosis tries the torque part first and the mass part only on top of it: named by the
acceptance rule (on simulated robots with +-15 % mass errors and 0.01 mm noise both are
needed), or kept unproven under its prior. On real data with limited excitation the mass part
can overfit (the UR10 of the IPA set: joint 2 with both parts predicts the other series worse
than with the torque part alone).
The report quotes the equivalent compliance: the least-squares ratio of the fitted sag to the
URDF gravity torque over the data.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..core.params import Param, ParamSpace
from .effect import Effect, PoseSet, is_prismatic, joint_unit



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
    q = np.asarray(q, dtype=float)
    if len(q) * model.nv * 10 * (model.njoints - 1) * 8 <= REGRESSOR_CACHE_BYTES:
        return np.ascontiguousarray(_gravity_regressor(model, q)[:, joint - 1])
    # many poses: the regressor a block at a time, only this joint's row kept (and cached)
    key = (id(model), q.shape, hashlib.sha1(np.ascontiguousarray(q)).digest(), joint)
    hit = _REGRESSOR_ROWS.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    out = np.empty((len(q), 10 * (model.njoints - 1)))
    data, zero = model.createData(), np.zeros(model.nv)
    for k, qk in enumerate(q):
        out[k] = pin.computeJointTorqueRegressor(model, data, qk, zero, zero)[joint - 1]
    out.flags.writeable = False
    while len(_REGRESSOR_ROWS) >= _REGRESSORS_KEPT * 2:
        _REGRESSOR_ROWS.pop(next(iter(_REGRESSOR_ROWS)))
    _REGRESSOR_ROWS[key] = (model, out)
    return out


#: The last few regressors (all rows, per pose set): the diagnosis asks for rows of every joint on
#: the same poses at each linearisation (a pose-by-pose Pinocchio pass, 0.1 s on 8931 poses).
_REGRESSORS: dict = {}
_REGRESSORS_KEPT = 2
#: Above this size [bytes] a pose set's whole regressor (N x n x 10 n) is not formed or cached: the
#: rows asked for are, one joint each (200,000 iiwa poses: 784 MB whole, 112 MB a row). The
#: diagnosis's pose sets (at most manipcal.core.large_n.SEARCH_MAX_POSES poses: 78 MB) stay below.
REGRESSOR_CACHE_BYTES = 256 * 2 ** 20
_REGRESSOR_ROWS: dict = {}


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
    compliance_ref : float [rad/(N m)]
        The fitted compliance the mass part's prior is a share of (0: unknown).
    prior : tuple of float, set by :meth:`prepare`
        Prior standard deviation of each coefficient (:meth:`prior_sigma`).
    """

    joint: int
    part: str = "torque"
    basis: tuple[tuple[float, ...], ...] | None = None
    compliance_ref: float = 0.0
    prior: tuple = ()
    name = "compliance"
    kind = "joint"
    gravity_sag = True
    driver, driver_unit = "gravity torque", "N m"
    parts = ("mass", "all")   # beside the stiffness ("torque"): the carried masses, or both
    range_driver = "gravity_torque"
    beyond_range = "extrapolated linearly in the torque"

    scenario_joints = {"iiwa7": (2, 3, 4, 5, 6)}

    @classmethod
    def hidden(cls, displacement, lever, torque, link):
        return {"field": "compliance", "size": displacement / (torque * lever)}

    def refinement(self, fitted=None) -> "Compliance | None":
        """The mass part on the stiffness alone, its prior a share of the fitted compliance
        ``fitted[0]`` [rad/(N m)] (0: unknown); None for a mass part or both parts."""
        if self.part != "torque":
            return None
        ref = float(fitted[0]) if fitted is not None and len(fitted) else 0.0
        return Compliance(self.joint, "mass", compliance_ref=ref)

    @property
    def refines(self) -> bool:
        return self.part == "mass"

    @classmethod
    def example(cls, robot) -> "Compliance":
        return cls(min(2, robot.n_joints))   # joint 2 carries the arm's weight on the usual arms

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
        params = [Param(f"compliance{self.joint}", self.name, "rad/(N m)", self.joint)] if self.part != "mass" else []
        for k in range(r - len(params)):   # (m, m cx, m cy, m cz) of body joint + k // 4
            body, c = self.joint + k // 4, ("m", "mx", "my", "mz")[k % 4]
            params.append(Param(f"compliance{self.joint}_b{body}_{c}", self.name,
                                "rad kg/(N m)" if c == "m" else "rad kg m/(N m)", self.joint))
        return ParamSpace(tuple(params))

    def prepare(self, robot, poses: PoseSet) -> "Compliance":
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        pi_urdf = urdf_inertial_parameters(robot)
        tau = Y @ pi_urdf
        rms = float(np.sqrt(np.mean(tau ** 2)))
        # the mass part: the mass and first moments (m, m c) of every body the joint carries, one
        # unit column each. Gravity depends on nothing else, so any true mass distribution is
        # represented; the columns are physical (not shaped on these poses), so their prior holds
        # wherever the model predicts. Columns the poses do not see are left to identifiability.
        bodies = range(self.joint, robot.model.njoints)
        idx = [10 * (k - 1) + i for k in bodies for i in range(4)]
        E = np.zeros((len(pi_urdf), len(idx)))
        E[idx, np.arange(len(idx))] = 1.0
        cols = {"torque": pi_urdf[:, None], "mass": E, "all": np.column_stack([pi_urdf, E])}[self.part]
        prior = self._prior_columns(pi_urdf, idx, rms)
        return Compliance(self.joint, self.part, tuple(tuple(float(v) for v in row) for row in cols),
                          self.compliance_ref, tuple(prior))

    #: Prior standard deviation of the sag at the joint's RMS gravity torque [rad]. Arm joints
    #: are 1e4..1e6 N m/rad stiff under loads of 10..100 N m, sags of 0.01..10 mrad; the IPA
    #: UR10's joint 2 sags up to 1.25 mrad, ~1.2 mm at the probe (docs/ur10_findings.md).
    PRIOR_SAG_RAD = 1e-3
    #: The mass part's prior: each body's mass within this share of the URDF's, its centre of mass
    #: within this share of :data:`COM_SCALE_M` (CAD masses without cables, motors and grease are
    #: right to some 15-30 %, centres of mass to a few cm).
    MASS_SHARE = 0.3
    COM_SCALE_M = 0.1

    def _prior_columns(self, pi_urdf: np.ndarray, idx: list, rms: float) -> list:
        """Prior standard deviation of each coefficient (see :meth:`prior_sigma`)."""
        if rms <= 0:   # no gravity torque on these poses: nothing to size a prior on
            return [np.inf] * ((self.part != "mass") + (self.part != "torque") * len(idx))
        c_sd = self.PRIOR_SAG_RAD / rms   # the stiffness's own prior
        out = [c_sd] if self.part in ("torque", "all") else []
        if self.part in ("mass", "all"):
            # the coefficient of a mass column is c * (error of that inertial parameter)
            c = abs(self.compliance_ref) if self.compliance_ref else c_sd
            masses = pi_urdf[0::10]
            for i in idx:
                m = max(masses[i // 10], 1e-3 * masses.max())
                out.append(c * self.MASS_SHARE * (m if i % 10 == 0 else m * self.COM_SCALE_M))
        return out

    def prior_sigma(self) -> np.ndarray:
        """Prior standard deviation of each coefficient [rad/(N m) per unit inertial parameter].

        The stiffness: a sag of :data:`PRIOR_SAG_RAD` at the joint's RMS torque. The mass part:
        :data:`MASS_SHARE` of each body's mass and of its first moment at :data:`COM_SCALE_M`,
        times the fitted compliance (``compliance_ref``; the stiffness's prior when unknown).
        No prior before :meth:`prepare`.
        """
        if not self.prior:
            return np.full(len(self.space()), np.inf)
        return np.asarray(self.prior, dtype=float)

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        A = np.zeros((poses.n, robot.n_joints, self._basis().shape[1]))
        A[:, self.joint - 1, :] = -Y @ self._basis()
        return A

    def sag_parameters(self, values: np.ndarray) -> tuple[int, np.ndarray]:
        """(joint, pi): the sag is minus the joint's gravity torque for inertial parameters pi.

        The prediction path (:meth:`manipcal.arm.model.ArmModel.evaluate` without a Jacobian) sums the
        parts of one joint and evaluates them in one batched gravity pass.
        """
        return self.joint, self._basis() @ values

    def joint_change_rate(self, robot, poses: PoseSet, values: np.ndarray) -> np.ndarray:
        """d dq_j / d q = -d tau_j(q; pi) / d q: the sag's rate through every joint that moves the
        load (Pinocchio's analytic gravity derivatives, :func:`manipcal.arm.model.gravity_torque_rate`);
        shape (N, n, n), row j only."""
        from ..arm.model import gravity_torque_rate  # manipcal.arm imports the effects

        j, pi = self.sag_parameters(values)
        out = np.zeros((poses.n, robot.n_joints, robot.n_joints))
        out[:, j - 1, :] = -gravity_torque_rate(robot, poses.q, pi, j)[1]
        return out

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "part": self.part,
                "basis": [list(r) for r in self._basis()], "compliance_ref": self.compliance_ref,
                "prior": list(self.prior)}

    @classmethod
    def from_json(cls, d):
        return cls(int(d["joint"]), d.get("part", "all"), tuple(tuple(float(v) for v in r) for r in d["basis"]),
                   float(d.get("compliance_ref", 0.0)),
                   tuple(float(v) for v in d.get("prior", ())))

    def equivalent_compliance(self, values: np.ndarray, robot, poses: PoseSet) -> float:
        """Least-squares ratio sag / URDF gravity torque over ``poses`` [rad/(N m); m/N on a
        prismatic joint, whose gravity load is a force]."""
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        sag = Y @ (self._basis() @ values)
        tau = Y @ urdf_inertial_parameters(robot)
        return float(sag @ tau / max(tau @ tau, 1e-300))

    def describe(self, values, robot, poses):
        Y = gravity_regressor_rows(robot, poses.q, self.joint)
        sag = Y @ (self._basis() @ values)
        # a prismatic joint sags by a length under the gravity force it carries
        q_u, load, f_u = ("m", "force", "N") if is_prismatic(robot, self.joint) else ("rad", "torque", "N m")
        if self.part == "mass":
            rms = float(np.sqrt(np.mean(sag ** 2)))
            return {"value": rms, "unit": q_u,
                    "text": f"joint {self.joint}'s sag does not follow the URDF's gravity {load} (the true "
                            f"masses differ): correction {rms:.3e} {q_u} RMS, {np.max(np.abs(sag)):.3e} {q_u} at most"}
        c = self.equivalent_compliance(values, robot, poses)
        text = (f"joint {self.joint} gives way {c:.3e} {q_u} per {f_u} of its gravity {load} "
                f"(URDF masses), stiffness {1 / c if c else float('inf'):.3e} {f_u}/{q_u}; "
                f"sag up to {np.max(np.abs(sag)):.3e} {q_u} on these poses")
        return {"value": c, "unit": joint_unit("rad/(N m)", q_u == "m"), "text": text}
