"""Simulated marker bodies, plane contacts and socket contacts of a "true" robot.

Everything goes through :func:`manipcal.arm.simulate.simulate` (the true robot on its own code path:
finite placement errors, gravity sag solved at the deflected pose, ...), never through the
calibrator's model:

* markers: the true tip frame of each pose is read from the simulated tool point and the noise-
  free probe orientation; each marker is placed at its offset in it, noise added per axis, a
  share hidden at random (at least one seen per pose);
* contacts: poses are drawn where the nominal arm is near the surface (a plane, a socket), then
  moved onto it by Newton steps on the *true* tool point (the simulated robot driven to the
  commands each step, :meth:`manipcal.arm.simulate.TrueRobot.points`) with the nominal arm's Jacobian.
  The contact is made with an error of ``noise_m`` per axis (along the normal for a plane): the
  probe's trigger or seating scatter, the noise floor of these data.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin

from ..arm.model import ArmModel
from ..effects.effect import PoseSet, direction_from_order
from ..errors import CalibrationError
from ..arm.simulate import SimSpec, simulate

#: Newton steps of the contact solve before a pose is replaced; each re-simulates the true
#: robot. Near the contact the nominal Jacobian differs from the true one by ~1e-3 relative, so
#: each step divides the error by ~1e3; the first steps from a few cm away are limited by
#: :data:`MAX_STEP_RAD` and the curvature.
NEWTON_STEPS = 12
#: Largest joint step of one Newton step [rad] (keeps the linearisation honest far away).
MAX_STEP_RAD = 0.2
#: A contact is made when its error is below this [m]: 1e-3 of the simulated contact noise.
CONTACT_TOL_M = 1e-8
#: Candidate configurations drawn per contact pose wanted (the nominal arm's tool points are
#: screened for those near the surface).
POOL_FACTOR = 200


def _base_points(truth, cols) -> np.ndarray:
    """True tool points in the robot base frame, (N, 3) [m]."""
    out = np.empty_like(truth.p_true)
    for s, T in truth.base_in_tracker.items():
        m = cols["station"] == s
        out[m] = (truth.p_true[m] - T.translation) @ T.rotation
    return out


def _tip_in_tracker(truth, cols) -> tuple[np.ndarray, np.ndarray]:
    """True tip frame origin (N, 3) and rotation (N, 3, 3) in each pose's tracker frame (needs a
    simulation without orientation noise)."""
    R = cols["rot"] @ truth.probe_in_tip.T
    return truth.p_true - R @ truth.tool_in_tip, R


def simulate_markers(robot, spec: SimSpec, offsets: np.ndarray, hidden: float = 0.2,
                     noise_m: float | None = None):
    """A K-marker body on the tip, seen by a tracker (motion capture).

    Parameters
    ----------
    robot : Robot
    spec : SimSpec
    offsets : ndarray, shape (K, 3) [m]
        True marker positions in the tip frame.
    hidden : float
        Share of the markers hidden (NaN), drawn at random, at least one seen per pose (a pose
        with all hidden gets one back, so the share can fall short by ``hidden^K``).
    noise_m : float, optional
        Noise per axis [m]; ``spec.noise_m`` by default.

    Returns
    -------
    cols : dict
        ``q``, ``station``, ``temp_c``, ``direction`` as :func:`manipcal.arm.simulate.simulate`;
        ``markers`` (N, K, 3) [m] measured (NaN hidden), ``markers_true`` (N, K, 3) noise-free.
    truth : manipcal.arm.simulate.Truth
    """
    cols, truth = simulate(robot, replace(spec, orientation_noise_rad=0.0))
    p0, R = _tip_in_tracker(truth, cols)
    offsets = np.asarray(offsets, dtype=float)
    true = p0[:, None, :] + np.einsum("nij,kj->nki", R, offsets)
    rng = np.random.default_rng([spec.seed, 2])
    sigma = spec.noise_m if noise_m is None else noise_m
    meas = true + rng.normal(0.0, sigma, true.shape)
    hide = np.zeros(true.shape[0] * true.shape[1], dtype=bool)
    hide[rng.permutation(hide.size)[: int(round(hidden * hide.size))]] = True
    hide = hide.reshape(true.shape[:2])
    all_hidden = np.flatnonzero(np.all(hide, axis=1))
    hide[all_hidden, rng.integers(0, len(offsets), len(all_hidden))] = False   # one stays seen
    meas[hide] = np.nan
    return {**cols, "markers": meas, "markers_true": true}, truth


def _point_jacobian(robot, q: np.ndarray, tool: np.ndarray) -> np.ndarray:
    """Nominal d p / d q of the tool point in the base frame, (N, 3, n)."""
    model, data = robot.model, robot.model.createData()
    out = np.empty((len(q), 3, robot.n_joints))
    for k, qk in enumerate(q):
        J = pin.computeFrameJacobian(model, data, qk, robot.tip_id, pin.LOCAL_WORLD_ALIGNED)
        r = data.oMf[robot.tip_id].rotation @ tool
        out[k] = J[:3] - pin.skew(r) @ J[3:]
    return out


def _draw_near(robot, spec: SimSpec, tool: np.ndarray, n: int, near, rng) -> np.ndarray:
    """``n`` configurations whose nominal tool point is nearest the surface (``near(p)`` -> (M,)
    distances), drawn from the sampled joint range."""
    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * spec.limit_fraction
    q = rng.uniform(mid - half, mid + half, size=(POOL_FACTOR * n, robot.n_joints))
    arm = ArmModel(robot, ("0",))
    x = np.zeros(len(arm.space()))
    x[arm.tool_slice] = tool
    p, _ = arm.evaluate(x, PoseSet(q=q, station=np.zeros(len(q), dtype=int)), jacobian=False, frame="base")
    return q[np.argsort(near(p))[:n]]


#: Draws per contact pose: the start and its spares.
DRAWS = 4


def _draws(robot, spec, tool, surface: np.ndarray, near: list, rng) -> np.ndarray:
    """(N, DRAWS, n) starts near each pose's surface (``near[j]`` the distance to surface j)."""
    q = np.empty((len(surface), DRAWS, robot.n_joints))
    for j, f in enumerate(near):
        m = surface == j
        qj = _draw_near(robot, spec, tool, DRAWS * int(m.sum()), f, rng)
        q[m] = rng.permutation(qj).reshape(int(m.sum()), DRAWS, -1)
    return q


def _contact_solve(robot, true_robot, q: np.ndarray, spare: np.ndarray, target, rows) -> np.ndarray:
    """Newton on the commanded joints until the true tool point meets ``target``; the commands.

    ``target(p_base)`` -> (N, c) the error to cancel, ``rows(p_base)`` -> (N, c, 3) its derivative
    in the point; min-norm steps through the nominal Jacobian, at most :data:`MAX_STEP_RAD` per
    joint, joints kept in their limits. A pose that has not met its target after
    :data:`NEWTON_STEPS` steps (a limit, a singularity) starts again from its next spare
    (``spare`` (N, M, n): M other draws near the same surface)."""
    q = np.array(q, dtype=float)
    tool = true_robot.tool_in_tip
    for _ in range(NEWTON_STEPS):
        p = true_robot.points(q, frame="base")
        e = target(p)
        done = np.max(np.abs(e), axis=1) <= CONTACT_TOL_M
        if done.all():
            return q
        A = rows(p) @ _point_jacobian(robot, q, tool)     # (N, c, n)
        dq = -np.einsum("nji,nj->ni", A, np.linalg.solve(A @ A.transpose(0, 2, 1), e[:, :, None])[:, :, 0])
        dq *= np.minimum(1.0, MAX_STEP_RAD / np.max(np.abs(dq), axis=1, initial=1e-300))[:, None]
        q = np.clip(q + dq, robot.lower, robot.upper)
    if spare.shape[1] == 0:
        raise CalibrationError(f"contact simulation: {int(np.sum(~done))} poses did not meet their contact")
    q[~done] = spare[~done, 0]   # a fresh start for the poses that did not converge
    return _contact_solve(robot, true_robot, q, spare[:, 1:], target, rows)


def _contact_columns(cols: dict, q: np.ndarray) -> dict:
    """The simulation's columns for the contact commands ``q`` (the approach order is theirs)."""
    return {"q": q, "station": cols["station"], "temp_c": cols["temp_c"], "direction": direction_from_order(q)}


def simulate_planes(robot, spec: SimSpec, planes, noise_m: float = 1e-5):
    """Tip contacts with planes given in the robot base frame.

    Parameters
    ----------
    planes : sequence of (normal (3,), offset [m])
        ``n . p = d`` in the base frame; ``spec.n_poses`` contacts dealt among them in turn.
    noise_m : float
        Contact scatter along the normal [m].

    Returns
    -------
    cols : dict
        ``q`` (N, n) the contact commands [rad], ``station``, ``temp_c`` and ``direction`` as
        :func:`manipcal.arm.simulate.simulate`, ``plane`` (N,) the plane index and ``contact_error``
        (N,) the true signed distance of each contact [m] (the noise).
    truth : Truth
    """
    N = spec.n_poses
    rng = np.random.default_rng([spec.seed, 3])
    normals = np.array([np.asarray(n, dtype=float) / np.linalg.norm(n) for n, _ in planes])
    offsets = np.array([d for _, d in planes], dtype=float)
    plane = np.arange(N) % len(planes)
    err = rng.normal(0.0, noise_m, N)
    cols, truth = simulate(robot, spec)
    q = _draws(robot, spec, truth.tool_in_tip, plane, [lambda p, j=j: np.abs(p @ normals[j] - offsets[j])
                                                        for j in range(len(planes))], rng)
    q = _contact_solve(robot, truth.robot, q[:, 0], q[:, 1:],
                       lambda p: (np.einsum("ni,ni->n", normals[plane], p) - offsets[plane] - err)[:, None],
                       lambda p: normals[plane][:, None, :])
    return {**_contact_columns(cols, q), "plane": plane, "contact_error": err}, truth


def simulate_sockets(robot, spec: SimSpec, sockets: np.ndarray, noise_m: float = 1e-5):
    """Tip contacts with fixed sockets given in the robot base frame.

    Parameters
    ----------
    sockets : ndarray, shape (S, 3) [m]
    noise_m : float
        Seating scatter per axis [m].

    Returns
    -------
    cols : dict
        ``q``, ``station``, ``temp_c``, ``direction`` as :func:`simulate_planes`, ``socket`` (N,)
        and ``contact_error`` (N, 3) [m].
    truth : Truth
    """
    N = spec.n_poses
    sockets = np.asarray(sockets, dtype=float)
    rng = np.random.default_rng([spec.seed, 4])
    socket = np.arange(N) % len(sockets)
    err = rng.normal(0.0, noise_m, (N, 3))
    cols, truth = simulate(robot, spec)
    q = _draws(robot, spec, truth.tool_in_tip, socket,
               [lambda p, s=s: np.linalg.norm(p - s, axis=1) for s in sockets], rng)
    q = _contact_solve(robot, truth.robot, q[:, 0], q[:, 1:], lambda p: p - sockets[socket] - err,
                       lambda p: np.broadcast_to(np.eye(3), (N, 3, 3)))
    return {**_contact_columns(cols, q), "socket": socket, "contact_error": err}, truth
