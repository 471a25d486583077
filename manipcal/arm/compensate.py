"""Compensation: the joint commands that put the calibrated robot's tool where a target says.

A calibration predicts where the robot goes for a command (:meth:`Calibration.predict`);
compensation inverts it. For each target point (optionally with an orientation) it finds the
command ``q`` whose *calibrated* prediction is the target, closest to a given nominal command
``q_near`` (the taught or planned one: it picks the redundancy and the IK branch)::

    minimise |q - q_near|^2  subject to  p_cal(q) = p_target  [, R_cal(q) = R_target],
    lower <= q <= upper,  q_j = v_j for the held joints

**The model inverted** is the calibration's whole prediction:
``p_cal(q) = oMtip(q + dq(q); placements * exp6(e)) * tool + learned(q)`` with
``dq(q) = offsets + backlash(direction) + transmission / ripple(q_j) - sum_j c_j tau_j(q)``
(compliance sags with the commanded pose, backlash needs the approach direction, which can be
given) and thermal error twists at the given temperature.

**Jacobian.** ``d p_cal / d q = J_chain(q + dq) (I + d dq / d q)``: ``J_chain`` is the analytic
point (and angular) Jacobian of the calibrated chain, error frames included, from the batched
chain that predicts (:meth:`manipcal.arm.model.ArmModel.evaluate`'s ``_kinematics``); ``d dq / d q``
is each effect's :meth:`~manipcal.effects.effect.Effect.joint_change_rate` (the compliance sag's
through Pinocchio's analytic gravity derivatives, held within :data:`RATE_REFRESH_RAD`;
transmission harmonics in closed form; a ripple table by central differences). A
learned residual model (``--effects ...,learned``) is in the residual but not in the Jacobian:
the iteration is then a quasi-Newton fixed point whose contraction ratio is the residual's
slope over the arm's, ~1e-4 (0.1 mm of residual varying over a radian against ~0.5 m/rad of
arm); it converges to the same tolerance in one or two more iterations (checked in the tests).
Checked against central differences of :meth:`Calibration.predict` in the tests.

**Solver.** Damped Gauss-Newton (Levenberg-Marquardt), batched over targets: with ``r`` the
residual, ``J`` its Jacobian on the free joints and ``z = q_near - q``, the step

    d = J^T (J J^T + lam I)^{-1} (-r) + gamma (I - J^+ J) z

is the damped solution of the linearised problem ``min |q + d - q_near|`` s.t. ``r + J d = 0``
(the minimum-distance Gauss-Newton step: its range part closes the residual, its null-space
part pulls the redundant joints back toward ``q_near``). ``lam`` [m^2] starts at
:data:`LAMBDA0`, is divided by 10 after an accepted step and multiplied by 10 after a rejected
one (a trial is accepted when it lowers ``|r|``, or leaves it below :data:`ACCEPT_M`). The pull
is projected on the null space of ``J`` undamped (regularised at :data:`NULL_EPS` only) and
joins once ``|r|`` is below :data:`PULL_BELOW_M` (or :data:`EARLY_PULL_M` far from a
singularity); the steps before are the minimum-norm damped steps from ``q_near``, closest to
first order. Pulling from the start, or with the pull damped along with ``J``, dragged back the
joints a task needs where the Jacobian is nearly singular (a stretched iiwa: 1000 iterations and
still 0.03 mm off; as done here: 127 iterations to 1e-13 m). A pull trial is accepted when it
leaves ``|r|`` below :data:`PULL_ACCEPT_M` (``gamma`` halved otherwise); the plain steps then
close ``|r|`` again, and the best solution within :data:`ACCEPT_M` is kept. At convergence
``q - q_near`` has no null-space component (first-order optimality, checked in the tests).
Joints at a limit whose step points out of the range are frozen for that step
(active set) and every step is clipped into the limits; held joints (``fixed``) never move.
Orientation residuals are the rotation vector ``log3(R R_target^T)`` (base frame) times
:data:`ORIENTATION_LENGTH_M`, their Jacobian through the inverse left Jacobian of SO(3).

**Status.** ``ok``: the calibrated model puts the point within ``tolerance`` of the target
(and the orientation within ``tolerance / ORIENTATION_LENGTH_M``); ``limit``: not ok, but reached
when the joint limits are lifted (a second solve from where the first stopped): the target
needs the joints listed in ``at_limit`` beyond their limits; ``unreachable``: not even then
(out of reach, or the held joints make it so), the residual is the distance left. Targets out
of reach are reported, never silently approximated.

**Cartesian pre-distortion** (:func:`cartesian_targets`): for a controller that takes only
Cartesian targets on its own nominal model, the target to send is the nominal forward
kinematics of the compensated joints, in the robot's base frame (the URDF's root, the
frame of the controller's own model), for the controller's TCP (by default the calibrated
tool point in the tip frame): the controller's nominal IK of it returns the compensated joints
(as long as it picks the same branch).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from .model import skew
from ..effects.effect import PoseSet
from ..errors import CalibrationError

__all__ = ["Compensation", "compensate", "cartesian_targets", "ORIENTATION_LENGTH_M", "DEFAULT_TOLERANCE_M",
           "MILLIMETRE_SUSPECT_M"]

#: An orientation error of 1 rad counts as this length [m] in the residual and the tolerance:
#: 1 mrad weighs as 0.1 mm, what it moves a point 0.1 m from the wrist (a probe or a tool tip).
ORIENTATION_LENGTH_M = 0.1
#: Default tolerance of status ``ok`` [m]: 1 um, ten times below a laser tracker's noise (the
#: solver reaches ~1e-12 m on reachable targets; what is left is the calibration's accuracy).
DEFAULT_TOLERANCE_M = 1e-6
#: A trial that leaves the residual below this [m] is accepted even if it grew (the pull toward
#: q_near may add a few pm while it moves the redundant joints): far below any tolerance.
ACCEPT_M = 1e-9
#: Initial damping [m^2]: an arm's position Jacobian has singular values ~0.1-1 m, so 1e-6
#: damps only near singularities; bounds of the adaptive damping.
LAMBDA0, LAMBDA_MIN, LAMBDA_MAX = 1e-6, 1e-12, 1e4
#: The pull toward q_near is tried once the residual is below PULL_BELOW_M [m]; a pull trial is
#: accepted when it brings q nearer q_near and leaves the residual below PULL_ACCEPT_M (the
#: next plain steps close it again, quadratically: 0.1 mm -> 1e-8 m -> 1e-16 m).
PULL_BELOW_M, PULL_ACCEPT_M = ACCEPT_M, 1e-4
#: ... or once it is below EARLY_PULL_M [m] where the Jacobian's smallest singular value is at
#: least EARLY_PULL_SIGMA [m/rad] (far from a singularity: the pull's second-order remainder is
#: closed by the same steps; 10,000 iiwa targets: 5-6 iterations instead of 7-8).
EARLY_PULL_M, EARLY_PULL_SIGMA = 1e-5, 0.05
#: The compliance sag's rate is evaluated again when a command has moved more than this [rad]
#: from where it was last evaluated (see ``_CalibratedArm.__call__``).
RATE_REFRESH_RAD = 1e-3
#: Regularisation of the null-space projector of the pull [m^2]: exact for every direction
#: the task moves by more than ~1e-7 m/rad (a singular value of 1e-7, 1e4 below the smallest
#: met near a stretched iiwa), and finite at an exact singularity.
NULL_EPS = 1e-14
#: At most this many pull steps per target: each leaves a second-order remainder, so a few
#: suffice (6-9 with q_near 0.05 rad per joint off a solution: a cap of 5 changed the result,
#: 10 and 30 did not); near a singularity the pull and the plain steps can trade a small
#: remainder for ever (1000 iterations on a stretched iiwa).
MAX_PULLS = 10
#: A target has converged when an accepted step moves no joint by more than this [rad or m].
STEP_TOL = 1e-10
#: Random restarts for targets not reached from the default start when no q_near is given.
RESTARTS = 8
#: Targets all farther than this from the robot's base [m] are refused as millimetres: the largest
#: industrial arms reach some 4 m, so 50 m is out of any reach, while a millimetre target of an arm's
#: workspace (0.1 m and more from its base) reads as 100 m and more.
MILLIMETRE_SUSPECT_M = 50.0


@dataclass(frozen=True)
class Compensation:
    """Compensated commands for a batch of targets.

    Attributes
    ----------
    q : ndarray, shape (N, n) [rad, m for a prismatic joint]
        The commands.
    q_near : ndarray, shape (N, n), or None
        The given nominal commands (None when none were given).
    point : ndarray, shape (N, 3) [m]
        Where the calibrated model puts the point at ``q``, in the targets' frame.
    residual_m : ndarray, shape (N,) [m]
        Its distance to the target.
    residual_rad : ndarray, shape (N,) [rad], or None
        Angle between the predicted and the target orientation (full-pose targets).
    status : ndarray of str, shape (N,)
        ``ok``, ``limit`` or ``unreachable`` (module docstring).
    at_limit : ndarray of bool, shape (N, n)
        For status ``limit``: the joints the target needs beyond their limits.
    iterations : ndarray of int, shape (N,)
    frame : str
        The targets' frame, ``tracker`` or ``base``.
    """

    q: np.ndarray
    q_near: np.ndarray | None
    point: np.ndarray
    residual_m: np.ndarray
    residual_rad: np.ndarray | None
    status: np.ndarray
    at_limit: np.ndarray
    iterations: np.ndarray
    frame: str

    @property
    def dq(self) -> np.ndarray | None:
        """``q - q_near``, shape (N, n), or None without ``q_near``."""
        return None if self.q_near is None else self.q - self.q_near

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of the targets reached (status ``ok``)."""
        return self.status == "ok"


class _CalibratedArm:
    """The calibration's prediction in the base frame with its joint-space Jacobian, for a fixed
    batch of poses (stations, temperatures, approach directions), evaluated on subsets of it."""

    def __init__(self, cal, poses: PoseSet):
        arm = cal.model
        robot = arm.robot
        x = np.asarray(cal.x, dtype=float)
        n, N = robot.n_joints, poses.n
        self.arm, self.robot, self.poses, self.n = arm, robot, poses, n
        self.tool = x[arm.tool_slice]
        S = len(arm.stations)
        self.R_tool = pin.exp3(x[6 * S + 3: 6 * S + 6]) if arm.orientation else np.eye(3)
        tw = np.zeros((n, 6))
        pose_tw = None
        self.joint_effects, sag = [], {}
        for e, sl in zip(arm.effects, arm.effect_slices()):
            v = x[sl]
            if e.gravity_sag:    # compliance parts of one joint: one gravity pass
                j, pi = e.sag_parameters(v)
                sag[j] = sag.get(j, 0.0) + pi
            elif e.kind == "joint":
                self.joint_effects.append((e, v))
            elif e.constant_frame:
                tw = tw + e.constant_frame_map(n) @ v
            else:                               # thermal growth: the temperature's, not q's
                g = e.frame_map(robot, poses) @ v
                pose_tw = g if pose_tw is None else pose_tw + g
        self.constant = pose_tw is None
        self.tw = np.broadcast_to(tw, (N, n, 6)) if pose_tw is None else tw + pose_tw
        self.sag = sorted(sag.items())
        # the sag's rate d tau / d q, evaluated at each pose's first call and held (NaN: not yet)
        self._sag_rate = {j: np.full((N, n), np.nan) for j, _ in self.sag}
        self._rate_at = np.full((N, n), np.nan)
        self.learned = cal.learned

    def __call__(self, q: np.ndarray, idx: np.ndarray):
        """Predicted point and probe rotation (base frame) at commands ``q`` (M, n) of the poses
        ``idx`` (M,), with their Jacobians: p (M, 3), R (M, 3, 3), Jp, Jw (M, 3, n).

        The compliance sag's rate is Pinocchio's analytic gravity derivative, evaluated again
        only when a pose's command has moved by more than :data:`RATE_REFRESH_RAD` since: it then
        changes by ~1e-3 of itself, and the sag's rate is itself ~1e-3 of the arm's
        (2e-5 rad/(N m) x ~50 N m/rad), so the Jacobian is right to ~1e-6 relative (the steps stay
        Newton's to that order); holding it halves the cost of a step (the derivatives cost
        twice the torque)."""
        ps = self.poses.subset(idx)
        ps = PoseSet(q=q, station=ps.station, temp_c=ps.temp_c, direction=ps.direction)
        M, n = q.shape
        dq = np.zeros((M, n))
        D = np.broadcast_to(np.eye(n), (M, n, n)).copy()    # d (q + dq) / d q
        for e, v in self.joint_effects:
            dq += e.joint_change(self.robot, ps, v)
            rate = e.joint_change_rate(self.robot, ps, v)
            if rate is not None:
                D += rate
        for j, pi in self.sag:                   # the joint gives way: minus the torque holding it
            held = self._sag_rate[j]
            new = np.max(np.abs(q - self._rate_at[idx]), axis=1) > RATE_REFRESH_RAD   # NaN: never
            new |= np.isnan(held[idx, 0])
            if new.all():
                tau, rate = self.arm.gravity_torque_rate(q, pi, j)
            else:
                tau = self.arm._gravity_torque(q, pi, j)
                rate = held[idx]
                if new.any():
                    rate[new] = self.arm.gravity_torque_rate(q[new], pi, j)[1]
            held[idx[new]] = rate[new]
            self._rate_at[idx[new]] = q[new]
            dq[:, j - 1] -= tau
            D[:, j - 1, :] -= rate
        kin = self.arm._kinematics(q + dq, self.tw[idx], self.constant, self.tool, frames=False)
        p = kin["p"]
        if self.learned is not None:             # in the residual, not in the Jacobian (quasi-Newton)
            p = p + self.learned.predict(q)
        return p, kin["R_tip"] @ self.R_tool, kin["Jq"] @ D, kin["Jw"] @ D


def _log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotations (M, 3, 3) -> (M, 3) [rad]."""
    return Rotation.from_matrix(R).as_rotvec()


def _left_jacobian_inverse(theta: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3), (M, 3) -> (M, 3, 3): log(exp(w) exp(theta)) = theta + Jl^-1 w."""
    a = np.linalg.norm(theta, axis=1)
    K = skew(theta)
    small = a < 1e-6
    safe = np.where(small, 1.0, a)
    coef = np.where(small, 1.0 / 12.0, 1.0 / safe ** 2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    return np.eye(3) - 0.5 * K + coef[:, None, None] * (K @ K)


def _residual(model: _CalibratedArm, q, idx, p_target, R_target):
    """Residual r (M, m) [m] and its Jacobian (M, m, n); m = 3, or 6 with orientations."""
    p, R, Jp, Jw = model(q, idx)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(Jp)) and np.all(np.isfinite(Jw))):
        raise CalibrationError("the calibrated model's prediction or Jacobian is not finite at some commands: "
                               "the calibration cannot be inverted there")
    r = p - p_target[idx]
    if R_target is None:
        return r, Jp
    theta = _log3(R @ np.transpose(R_target[idx], (0, 2, 1)))
    L = ORIENTATION_LENGTH_M
    Jr = L * (_left_jacobian_inverse(theta) @ Jw)
    return np.concatenate([r, L * theta], axis=1), np.concatenate([Jp, Jr], axis=1)


def _step(J, r, q, z, free, lam, gamma, lo, hi):
    """The damped step toward ``r = 0`` plus the pull ``z`` in the null space (module docstring),
    with the active set of the limits."""
    M, m, n = J.shape
    eye = np.eye(m)
    for _ in range(2):                           # once more with the joints the limits stop frozen
        Jf = J * free[:, None, :]
        A = Jf @ np.transpose(Jf, (0, 2, 1)) + lam[:, None, None] * eye
        d = np.einsum("kmn,km->kn", Jf, np.linalg.solve(A, -r[..., None])[..., 0])
        # the pull, projected on the null space of the free columns, undamped: a direction the
        # task needs, however weakly (near a singularity), is never pulled back
        zf = z * free * gamma[:, None]
        dz = np.zeros_like(zf)
        k = np.flatnonzero(gamma > 0)
        if len(k):   # (I - J^+ J) z with J^+ = J^T (J J^T)^-1, regularised at NULL_EPS only
            Jk = Jf[k]
            Ak = Jk @ np.transpose(Jk, (0, 2, 1)) + NULL_EPS * eye
            w = np.linalg.solve(Ak, np.einsum("kmn,kn->km", Jk, zf[k])[..., None])[..., 0]
            dz[k] = zf[k] - np.einsum("kmn,km->kn", Jk, w)
        d += dz
        out = free & (((q <= lo) & (d < 0)) | ((q >= hi) & (d > 0)))
        if not out.any():
            break
        free = free & ~out
    return d, np.max(np.abs(dz), axis=1)


def _solve(model, p_target, R_target, q0, pull, free, lo, hi, max_iter):
    """Batched damped Gauss-Newton from ``q0`` (module docstring); returns q, residual vectors,
    Jacobians, iterations."""
    N = len(q0)
    q = q0.copy()
    idx = np.arange(N)
    r, J = _residual(model, q, idx, p_target, R_target)
    phi = np.einsum("km,km->k", r, r)
    lam = np.full(N, LAMBDA0)
    gamma = np.ones(N)                            # share of the pull tried (halved on rejection)
    pulls = np.zeros(N, dtype=int)                # pull steps accepted
    done = np.zeros(N, dtype=bool)
    iters = np.zeros(N, dtype=int)
    best = np.where(phi <= ACCEPT_M ** 2, np.linalg.norm(q - pull, axis=1), np.inf)
    q_best, r_best, J_best = q.copy(), r.copy(), J.copy()
    for _ in range(max_iter):
        act = np.flatnonzero(~done)
        if not len(act):
            break
        pulling = phi[act] <= PULL_BELOW_M ** 2
        early = ~pulling & (phi[act] <= EARLY_PULL_M ** 2)
        if early.any():   # well away from a singularity the pull may join sooner (fewer steps)
            Jf = J[act[early]] * free[act[early]][:, None, :]
            sing = np.linalg.eigvalsh(Jf @ np.transpose(Jf, (0, 2, 1)))[:, 0]
            pulling[np.flatnonzero(early)[sing >= EARLY_PULL_SIGMA ** 2]] = True
        g = np.where(pulling, gamma[act], 0.0)
        d, dz = _step(J[act], r[act], q[act], pull[act] - q[act], free[act], lam[act], g, lo, hi)
        # nothing left to pull and the residual closed: converged
        settled = pulling & (dz < STEP_TOL) & (gamma[act] == 1.0) & (phi[act] <= ACCEPT_M ** 2)
        done[act[settled]] = True
        act, pulling, d, g = act[~settled], pulling[~settled], d[~settled], g[~settled]
        if not len(act):
            break
        q_t = np.clip(q[act] + d, lo, hi)
        r_t, J_t = _residual(model, q_t, act, p_target, R_target)
        phi_t = np.einsum("km,km->k", r_t, r_t)
        iters[act] += 1
        dist_t = np.linalg.norm(q_t - pull[act], axis=1)
        acc = np.where(pulling, phi_t <= PULL_ACCEPT_M ** 2, (phi_t < phi[act]) | (phi_t <= ACCEPT_M ** 2))
        moved = np.max(np.abs(q_t - q[act]), axis=1)
        a, rej = act[acc], act[~acc]
        q[a], r[a], J[a], phi[a] = q_t[acc], r_t[acc], J_t[acc], phi_t[acc]
        lam[a] = np.maximum(lam[a] / 10.0, LAMBDA_MIN)
        gamma[a] = 1.0
        pulls[act[acc & pulling]] += 1
        lam[rej[~pulling[~acc]]] *= 10.0         # a plain step failed: damp more
        gamma[rej[pulling[~acc]]] /= 2.0         # a pull failed: pull less
        # done: a plain step that moves nothing and cannot reach the pull's threshold (out of
        # reach), a damping that has grown useless, a pull that has shrunk to nothing
        done[a[(moved[acc] < STEP_TOL) & (phi_t[acc] > PULL_BELOW_M ** 2)]] = True
        done[rej[lam[rej] > LAMBDA_MAX]] = True
        done[rej[gamma[rej] < 1e-6]] = True
        done[act[pulls[act] >= MAX_PULLS]] = True
        feasible = acc & (phi_t <= ACCEPT_M ** 2) & (dist_t < best[act])
        k = act[feasible]
        best[k], q_best[k], r_best[k], J_best[k] = dist_t[feasible], q_t[feasible], r_t[feasible], J_t[feasible]
    # a run that stopped just after a pull (residual up to PULL_ACCEPT_M) returns its best solution
    back = np.isfinite(best) & (phi > ACCEPT_M ** 2)
    q[back], r[back], J[back] = q_best[back], r_best[back], J_best[back]
    return q, r, J, iters


def _reached(r, tolerance, has_rot) -> np.ndarray:
    """True where the residual is within the tolerance (position, and orientation x L)."""
    ok = np.linalg.norm(r[:, :3], axis=1) <= tolerance
    if has_rot:
        ok &= np.linalg.norm(r[:, 3:], axis=1) <= tolerance
    return ok


def compensate(cal, targets, q_near=None, *, rotation=None, station=None, frame: str = "tracker",
               temp_c=None, direction=None, fixed: dict | None = None,
               tolerance_m: float = DEFAULT_TOLERANCE_M, max_iter: int = 200, seed: int = 0) -> Compensation:
    """Joint commands that put the calibrated robot's point on each target (module docstring).

    Parameters
    ----------
    cal : Calibration
    targets : ndarray, shape (N, 3) [m]
        Target points in ``frame``, in metres (what :meth:`Calibration.predict` returns). When
        every one is farther than :data:`MILLIMETRE_SUSPECT_M` from the robot's base, they are
        refused as millimetres.
    q_near : ndarray, shape (N, n) [rad], optional
        Nominal commands to stay closest to (and to start from). Without them the solve starts
        at the middle of the joint ranges, stays closest to it, and retries the targets it does
        not reach from :data:`RESTARTS` seeded random configurations.
    rotation : ndarray, shape (N, 3, 3), optional
        Target orientations of the probe frame in ``frame`` (full-pose targets): the calibrated
        probe frame when the calibration fitted orientations, else the tip frame.
    station : str or sequence of str, optional
        Tracker station of each target (the first by default); unused in the base frame.
    frame : {"tracker", "base"}
    temp_c : float or ndarray, shape (N,) [deg C], optional
        Needed when the calibration has a thermal effect.
    direction : ndarray, shape (N, n), optional
        Approach direction of each joint (-1/0/1) for backlash; else from the order of the
        starting commands, with a warning (as :meth:`Calibration.predict`).
    fixed : dict[int, float], optional
        Held joints, 1-based joint -> value [rad]: they never move.
    tolerance_m : float [m]
        Residual below which a target is ``ok``.
    max_iter : int
        Most iterations per target. Interior targets take 4-10; a target at the edge of the
        workspace (the arm stretched, the Jacobian's smallest singular value ~2e-3 m) took 127
        on a simulated iiwa (1 of 1000 targets): the damped steps zigzag along the fold.
    seed : int
        Seeds the restarts (only without ``q_near``).

    Returns
    -------
    Compensation
    """
    robot = cal.model.robot
    n = robot.n_joints
    lo, hi = np.asarray(robot.lower, dtype=float), np.asarray(robot.upper, dtype=float)
    p_t, R_t = _checked_targets(targets, rotation, frame)
    N = len(p_t)
    fixed = _checked_fixed(fixed, lo, hi)
    q_near = _checked_q_near(q_near, N, n)
    pull, free = _pull_and_free(q_near, fixed, lo, hi, N)
    q0 = np.clip(pull, lo, hi)
    # stations, temperatures, directions validated once (the directions from the starting order)
    poses = cal.poses(q0, None if frame == "base" else station, temp_c, direction)
    p_base, R_base = _targets_in_base(cal, poses, p_t, R_t, frame)
    _refuse_millimetres(p_base)
    job = _Solves(cal, poses, p_base, R_base, pull, free, max_iter)
    q, r, iters = job.solve(None, q0, lo, hi)
    has_rot = R_t is not None
    ok = _reached(r, tolerance_m, has_rot)
    if q_near is None:
        _restart_misses(job, q0, (lo, hi), tolerance_m, has_rot, seed, (q, r, ok, iters))
    status, at_limit = _status_of(job, q, ok, (lo, hi), tolerance_m, has_rot)
    S = len(cal.model.stations)
    point = cal.model.to_frame(r[:, :3] + p_base, cal.x[: 6 * S].reshape(S, 6), poses.station, frame)
    res_rad = None if R_t is None else np.linalg.norm(r[:, 3:], axis=1) / ORIENTATION_LENGTH_M
    return Compensation(q=q, q_near=q_near, point=point, residual_m=np.linalg.norm(r[:, :3], axis=1),
                        residual_rad=res_rad, status=status, at_limit=at_limit, iterations=iters, frame=frame)


def _checked_targets(targets, rotation, frame: str) -> tuple[np.ndarray, np.ndarray | None]:
    """The target points and orientations of :func:`compensate`, validated.

    Parameters
    ----------
    targets : array_like, shape (N, 3) [m]
    rotation : array_like, shape (N, 3, 3), or None
    frame : str
        Must be ``"tracker"`` or ``"base"``.

    Returns
    -------
    p_t : ndarray, shape (N, 3) [m]
    R_t : ndarray, shape (N, 3, 3), or None
    """
    p_t = np.atleast_2d(np.asarray(targets, dtype=float))
    if p_t.ndim != 2 or p_t.shape[1] != 3 or not np.all(np.isfinite(p_t)):
        raise CalibrationError(f"expected finite target points of shape (N, 3) [m], got shape {p_t.shape}")
    N = len(p_t)
    if frame not in ("tracker", "base"):
        raise CalibrationError(f"unknown frame {frame!r}; expected 'tracker' or 'base'")
    R_t = None
    if rotation is not None:
        R_t = np.asarray(rotation, dtype=float).reshape(-1, 3, 3)
        if len(R_t) != N:
            raise CalibrationError(f"{len(R_t)} target orientations for {N} target points")
        if not np.all(np.isfinite(R_t)):   # else scipy's SVD fails inside the solve
            raise CalibrationError("expected finite target orientations (N, 3, 3)")
    return p_t, R_t


def _checked_fixed(fixed: dict | None, lo: np.ndarray, hi: np.ndarray) -> dict:
    """A copy of the held joints (1-based joint -> value [rad; m prismatic]), each a joint within its limits.

    Parameters
    ----------
    fixed : dict[int, float] or None
    lo, hi : ndarray, shape (n,) [rad; m prismatic]
        The joint limits.
    """
    n = len(lo)
    fixed = dict(fixed or {})
    for j, v in fixed.items():
        if not 1 <= int(j) <= n:
            raise CalibrationError(f"fixed joint {j}: the robot has joints 1..{n}")
        if not lo[j - 1] <= v <= hi[j - 1]:
            raise CalibrationError(f"fixed joint {j} = {v!r} is outside its limits [{lo[j - 1]:.6g}, {hi[j - 1]:.6g}]")
    return fixed


def _checked_q_near(q_near, N: int, n: int) -> np.ndarray | None:
    """The nominal commands of :func:`compensate` as a float array of shape (N, n) [rad], or None.

    Refused when of another shape or not finite (else the solve fails later as "the calibration
    cannot be inverted").
    """
    if q_near is None:
        return None
    q_near = np.atleast_2d(np.asarray(q_near, dtype=float))
    if q_near.shape != (N, n):
        raise CalibrationError(f"expected q_near of shape ({N}, {n}), got {q_near.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(q_near), axis=1))
    if len(bad):
        raise CalibrationError(f"q_near is not finite at target(s) {', '.join(str(k) for k in bad[:5])}"
                               f"{' ...' if len(bad) > 5 else ''} (0-based)")
    return q_near


def _pull_and_free(q_near, fixed: dict, lo: np.ndarray, hi: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """The commands each solve stays closest to, and the joints it may move.

    Parameters
    ----------
    q_near : ndarray, shape (N, n) [rad], or None
        None: the middle of the joint ranges.
    fixed : dict[int, float]
        Held joints (1-based) and their values [rad; m prismatic].
    lo, hi : ndarray, shape (n,)
        Joint limits.
    N : int
        Number of targets.

    Returns
    -------
    pull : ndarray, shape (N, n) [rad]
    free : ndarray, shape (N, n), bool
    """
    n = len(lo)
    if q_near is not None:
        pull = q_near.copy()
    else:
        mid = np.clip((lo + hi) / 2, lo, hi)
        pull = np.broadcast_to(mid, (N, n)).copy()
    free = np.ones((N, n), dtype=bool)
    for j, v in fixed.items():
        pull[:, j - 1] = v
        free[:, j - 1] = False
    return pull, free


def _targets_in_base(cal, poses: PoseSet, p_t: np.ndarray, R_t, frame: str):
    """The targets in the robot's base frame (from the tracker frame of each one's station).

    Parameters
    ----------
    cal : Calibration
    poses : PoseSet
        The starting poses (their stations).
    p_t : ndarray, shape (N, 3) [m]
    R_t : ndarray, shape (N, 3, 3), or None
    frame : {"tracker", "base"}

    Returns
    -------
    p_base : ndarray, shape (N, 3) [m]
    R_base : ndarray, shape (N, 3, 3), or None
    """
    if frame != "tracker":
        return p_t, R_t
    S = len(cal.model.stations)
    reg = cal.x[: 6 * S].reshape(S, 6)
    R_s = np.array([pin.exp3(w) for w in reg[:, 3:]])[poses.station]
    p_base = np.einsum("kji,kj->ki", R_s, p_t - reg[poses.station, :3])
    R_base = None if R_t is None else np.transpose(R_s, (0, 2, 1)) @ R_t
    return p_base, R_base


def _refuse_millimetres(p_base: np.ndarray) -> None:
    """Refuse targets all beyond :data:`MILLIMETRE_SUSPECT_M` of the base: a unit slip, not N unreachable targets.

    Parameters
    ----------
    p_base : ndarray, shape (N, 3) [m]
    """
    N = len(p_base)
    reach = np.linalg.norm(p_base, axis=1)      # from the robot's base [m]
    if reach.min() > MILLIMETRE_SUSPECT_M:
        raise CalibrationError(f"targets look like millimetres: {'all ' if N > 1 else ''}{N} target(s) are "
                               f"{reach.min():.4g} m or more from the robot's base, and no arm reaches "
                               f"{MILLIMETRE_SUSPECT_M:g} m; the API takes metres (as predict returns them): "
                               "divide millimetres by 1000")


@dataclass(frozen=True)
class _Solves:
    """What every solve of one :func:`compensate` call shares.

    Attributes
    ----------
    cal : Calibration
    poses : PoseSet
        The starting poses (stations, temperatures, directions).
    p_base : ndarray, shape (N, 3) [m]
        Targets in the base frame.
    R_base : ndarray, shape (N, 3, 3), or None
    pull : ndarray, shape (N, n) [rad]
        The commands to stay closest to.
    free : ndarray, shape (N, n), bool
        The joints a solve may move.
    max_iter : int
    """

    cal: object
    poses: PoseSet
    p_base: np.ndarray
    R_base: np.ndarray | None
    pull: np.ndarray
    free: np.ndarray
    max_iter: int

    def solve(self, idx, start: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`_solve` for the targets ``idx`` (None: all) from ``start``, within ``lo``..``hi``.

        Returns
        -------
        q : ndarray, shape (M, n) [rad]
        r : ndarray, shape (M, 3) or (M, 6) [m]
            Residual vectors (orientation x :data:`ORIENTATION_LENGTH_M`).
        iters : ndarray, shape (M,), int
        """
        if idx is None:
            model, R = _CalibratedArm(self.cal, self.poses), self.R_base
            p, pull, free = self.p_base, self.pull, self.free
        else:
            model = _CalibratedArm(self.cal, self.poses.subset(idx))
            R = None if self.R_base is None else self.R_base[idx]
            p, pull, free = self.p_base[idx], self.pull[idx], self.free[idx]
        q, r, _, iters = _solve(model, p, R, start, pull, free, lo, hi, self.max_iter)
        return q, r, iters


def _restart_misses(job: _Solves, q0: np.ndarray, limits, tolerance_m: float, has_rot: bool, seed: int,
                    state) -> None:
    """Retry the targets not reached from :data:`RESTARTS` seeded random configurations.

    Parameters
    ----------
    job : _Solves
    q0 : ndarray, shape (N, n) [rad]
        The first starts (the held joints keep their values).
    limits : (ndarray, ndarray)
        Joint limits ``lo``, ``hi``, shape (n,).
    tolerance_m : float [m]
    has_rot : bool
        Full-pose targets.
    seed : int
    state : (q, r, ok, iters)
        The solutions so far, updated in place where a restart lowers the residual (``iters``
        counts every restart's iterations).
    """
    q, r, ok, iters = state
    lo, hi = limits
    free = job.free
    rng = np.random.default_rng(seed)
    for _ in range(RESTARTS):
        miss = np.flatnonzero(~ok)
        if not len(miss):
            break
        start = rng.uniform(lo, hi, (len(miss), len(lo)))
        start[~free[miss]] = q0[miss][~free[miss]]
        q2, r2, it2 = job.solve(miss, start, lo, hi)
        better = np.einsum("km,km->k", r2, r2) < np.einsum("km,km->k", r[miss], r[miss])
        k = miss[better]
        q[k], r[k] = q2[better], r2[better]
        ok[k] = _reached(r2[better], tolerance_m, has_rot)
        iters[miss] += it2


def _status_of(job: _Solves, q: np.ndarray, ok: np.ndarray, limits, tolerance_m: float, has_rot: bool):
    """Each target's status, and the joints a "limit" one needs beyond their limits.

    A target not reached is "limit" when the calibrated model reaches it with the limits lifted
    (the joints that solution puts beyond them are marked), else "unreachable".

    Parameters
    ----------
    job : _Solves
    q : ndarray, shape (N, n) [rad]
        The solutions (the starts of the unlimited solves).
    ok : ndarray, shape (N,), bool
        Reached within the tolerance.
    limits : (ndarray, ndarray)
        Joint limits ``lo``, ``hi``, shape (n,).
    tolerance_m : float [m]
    has_rot : bool

    Returns
    -------
    status : ndarray, shape (N,), str
    at_limit : ndarray, shape (N, n), bool
    """
    lo, hi = limits
    N, n = q.shape
    status = np.where(ok, "ok", "unreachable").astype("<U11")
    at_limit = np.zeros((N, n), dtype=bool)
    miss = np.flatnonzero(~ok)
    if len(miss):
        inf = np.full(n, np.inf)
        q_u, r_u, _ = job.solve(miss, q[miss], -inf, inf)
        beyond = (q_u < lo) | (q_u > hi)
        need = _reached(r_u, tolerance_m, has_rot) & beyond.any(axis=1)
        status[miss[need]] = "limit"
        at_limit[miss[need]] = beyond[need]
    return status, at_limit


def cartesian_targets(cal, q, tcp=None) -> tuple[np.ndarray, np.ndarray]:
    """Cartesian targets to send a controller that runs its own nominal model (pre-distortion).

    Parameters
    ----------
    cal : Calibration
    q : ndarray, shape (N, n) [rad]
        Compensated commands (:attr:`Compensation.q`).
    tcp : array_like, shape (3,) [m], optional
        The controller's tool centre point in the tip frame; the calibrated tool point (the
        point the targets refer to) by default.

    Returns
    -------
    p : ndarray, shape (N, 3) [m]
        The nominal forward kinematics (the URDF without calibration) of the TCP at ``q``, in
        the robot's base frame (the URDF root: the frame of the controller's own model).
    R : ndarray, shape (N, 3, 3)
        The nominal tip rotation at ``q`` (times the calibrated probe rotation when the
        calibration fitted orientations), same frame.
    """
    robot = cal.model.robot
    arm = cal.model
    x = np.asarray(cal.x, dtype=float)
    tcp = x[arm.tool_slice] if tcp is None else np.asarray(tcp, dtype=float)
    S = len(arm.stations)
    R_tool = pin.exp3(x[6 * S + 3: 6 * S + 6]) if arm.orientation else np.eye(3)
    t, R_tip = robot.tip_poses(q)
    return t + R_tip @ tcp, R_tip @ R_tool
