"""Simulated tracker measurements of a "true" robot, for tests, examples and benchmarks.

The true robot is built on its own code path so that no shortcut of the calibrator can make a
wrong model pass:

* geometric errors are applied to the URDF joint placements as finite transforms (not the
  calibrator's parameter layout): every joint origin and the tip get a random rigid error;
* gravity compliance uses the true robot's own masses (the URDF's, each link's mass scaled by a
  random factor and its centre of mass moved), Pinocchio's RNEA gravity, and the deflection is
  solved at the deflected configuration (fixed point), not linearised at the commanded one;
* the cyclic transmission error has random phases at the chosen harmonics;
* backlash follows the approach direction of the pose order;
* links grow with a simulated warm-up temperature profile;
* the measured point is a reflector at a random offset from the tip, the tracker stands at a
  random place several metres away, and each pose gets repeatability jitter on the joints and
  0.01 mm tracker noise per axis.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .effects.base import direction_from_order
from .errors import CalibrationError
from .arm import joint_axis
from .robot import Robot

#: Tracker noise per axis [m], as a FARO/Leica tracker at a few metres.
TRACKER_NOISE_M = 1e-5


@dataclass(frozen=True)
class Truth:
    """What the simulator hid, for tests to compare against.

    Attributes
    ----------
    placements_error : list of pin.SE3
        Error right-multiplied on each placement after joint i (index 0 = after joint 1).
    compliance : dict[int, float]
        True compliance per joint [rad/(N m)] of the true masses.
    transmission : dict[int, ndarray]
        Per joint, (K, 2) amplitudes of sin(k q), cos(k q) [rad].
    joint_offset, backlash, thermal : dict[int, float]
        [rad], [rad], [1/K].
    base_in_tracker : dict[str, pin.SE3]
    tool_in_tip : ndarray, shape (3,) [m]
    probe_in_tip : ndarray, shape (3, 3)
        Rotation of the probe frame in the tip frame.
    p_true : ndarray, shape (N, 3) [m]
        Noise-free reflector positions in the tracker frame (the noise floor's reference).
    """

    placements_error: list
    compliance: dict
    transmission: dict
    joint_offset: dict
    backlash: dict
    thermal: dict
    base_in_tracker: dict
    tool_in_tip: np.ndarray
    probe_in_tip: np.ndarray
    p_true: np.ndarray


@dataclass(frozen=True)
class SimSpec:
    """What to simulate.

    Attributes
    ----------
    n_poses : int
    seed : int
    geometry_m, geometry_rad : float
        Standard deviation of the random geometric error per placement component (translation
        [m], rotation [rad]); 0 for a perfect geometry.
    compliance, joint_offset, backlash, thermal : dict[int, float]
        Per joint (1-based) hidden effect sizes, units as in :class:`Truth`.
    link_length : dict[int, float]
        Per joint, a length error [m] of the link after it, along the link (the placement's
        translation), on top of the random geometry.
    transmission : dict[int, float]
        Per joint amplitude of each harmonic [rad] (random phase), harmonics ``harmonics``.
    harmonics : tuple of int
    mass_scatter : float
        Relative scatter of the true link masses around the URDF's (0.15: +-15 % sd) and COM
        shift [m] of the same order times 0.1 m.
    jitter_rad : float
        Repeatability jitter per joint [rad].
    noise_m : float
        Tracker noise per axis [m].
    orientation_noise_rad : float
        Noise of the measured probe orientation per axis [rad] (a 6-DOF probe: ~0.003 deg).
    q_fixed : dict[int, float]
        Joints held at a value [rad] (the experiment of "Reduced Error Model for Learning-based
        Calibration of Serial Manipulators" keeps q3 = 0).
    limit_fraction : float
        Fraction of the joint range sampled.
    stations : tuple of str
        Tracker stations; poses are split evenly among them.
    temp_range_c : tuple of float
        Warm-up from the first to the second temperature [deg C] over the pose order.
    """

    n_poses: int = 800
    seed: int = 0
    geometry_m: float = 2e-4
    geometry_rad: float = 2e-4
    compliance: dict = field(default_factory=dict)
    transmission: dict = field(default_factory=dict)
    harmonics: tuple = (1, 2, 3)
    joint_offset: dict = field(default_factory=dict)
    link_length: dict = field(default_factory=dict)
    backlash: dict = field(default_factory=dict)
    thermal: dict = field(default_factory=dict)
    mass_scatter: float = 0.15
    jitter_rad: float = 2e-6
    noise_m: float = TRACKER_NOISE_M
    orientation_noise_rad: float = 5e-5
    q_fixed: dict = field(default_factory=dict)
    limit_fraction: float = 0.9
    stations: tuple = ("0",)
    temp_range_c: tuple = (20.0, 20.0)


def _true_model(robot: Robot, spec: SimSpec, rng) -> tuple[pin.Model, list]:
    model = pin.Model(robot.model)
    n = robot.n_joints
    errors = []
    for i in range(n):
        dt = rng.normal(0.0, spec.geometry_m, 3)
        dw = rng.normal(0.0, spec.geometry_rad, 3)
        if i + 1 in spec.link_length:
            M = model.jointPlacements[i + 2] if i < n - 1 else robot.model.frames[robot.tip_id].placement
            t = M.translation
            if np.linalg.norm(t) < 1e-9:
                raise CalibrationError(f"link_length: the link after joint {i + 1} has no length")
            # along the link, expressed in the frame after the error (placement * E)
            dt = dt + spec.link_length[i + 1] * (M.rotation.T @ t) / np.linalg.norm(t)
        E = pin.SE3(pin.exp3(dw), dt)
        errors.append(E)
        if i < n - 1:
            model.jointPlacements[i + 2] = model.jointPlacements[i + 2] * E
    # true masses: scaled and COM moved, so the URDF inertias are only estimates
    for i in range(1, model.njoints):
        I = model.inertias[i]
        scale = max(0.2, 1.0 + spec.mass_scatter * rng.normal())
        com = I.lever + spec.mass_scatter * 0.1 * rng.normal(size=3)
        model.inertias[i] = pin.Inertia(I.mass * scale, com, I.inertia * scale)
    return model, errors


def simulate(robot: Robot, spec: SimSpec):
    """Simulate tracker measurements.

    Parameters
    ----------
    robot : Robot
        The nominal robot; the true one is derived from it (see the module docstring).
    spec : SimSpec

    Returns
    -------
    columns : dict[str, ndarray]
        ``q`` (N, n) [rad], ``p`` (N, 3) [m] measured in the tracker frame, ``station`` (N,)
        str, ``temp_c`` (N,), ``direction`` (N, n), ``rot`` (N, 3, 3) the measured probe
        orientation in the tracker frame.
    truth : Truth
    """
    rng = np.random.default_rng(spec.seed)
    n = robot.n_joints
    N = spec.n_poses
    if N < 1:
        raise CalibrationError("n_poses must be positive")
    model, errors = _true_model(robot, spec, rng)
    data = model.createData()
    tip_placement = robot.model.frames[robot.tip_id].placement * errors[n - 1]

    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * spec.limit_fraction
    q_cmd = rng.uniform(mid - half, mid + half, size=(N, n))
    for j, v in spec.q_fixed.items():
        q_cmd[:, j - 1] = v
    direction = direction_from_order(q_cmd)
    t = np.linspace(0.0, 1.0, N)
    T0, T1 = spec.temp_range_c
    temp_c = T0 + (T1 - T0) * (1.0 - np.exp(-4.0 * t)) / (1.0 - np.exp(-4.0))

    phases = {j: rng.uniform(0, 2 * np.pi, len(spec.harmonics)) for j in spec.transmission}
    trans_amp = {}
    for j, a in spec.transmission.items():
        amp = np.zeros((max(spec.harmonics), 2))
        for h, ph in zip(spec.harmonics, phases[j]):
            amp[h - 1] = a * np.cos(ph), a * np.sin(ph)
        trans_amp[j] = amp

    tool_in_tip = rng.normal(0.0, 0.03, 3) + np.array([0.0, 0.0, 0.05])
    # orientations draw from their own stream, so adding them left every position draw unchanged
    rng_rot = np.random.default_rng([spec.seed, 1])
    probe_in_tip = pin.exp3(rng_rot.normal(0.0, 1.0, 3))
    base_in_tracker = {}
    for s in spec.stations:
        R = pin.exp3(rng.normal(size=3) * np.array([0.2, 0.2, np.pi]))
        t_s = rng.uniform(-1.0, 1.0, 3) + np.array([3.0, 0.0, 0.0])
        base_in_tracker[s] = pin.SE3(R, t_s)
    station = np.array([spec.stations[k % len(spec.stations)] for k in range(N)])

    compliance = np.zeros(n)
    for j, c in spec.compliance.items():
        compliance[j - 1] = c
    # placements with thermal growth are set per pose
    nominal_t = {j: (model.jointPlacements[j + 1].translation.copy() if j < n else tip_placement.translation.copy())
                 for j in spec.thermal}
    p_true = np.empty((N, 3))
    rot = np.empty((N, 3, 3))
    for k in range(N):
        dT = temp_c[k] - T0
        tip_M = tip_placement.copy()
        for j, kappa in spec.thermal.items():
            if j < n:
                M = model.jointPlacements[j + 1]
                model.jointPlacements[j + 1] = pin.SE3(M.rotation, nominal_t[j] * (1 + kappa * dT))
            else:
                tip_M = pin.SE3(tip_M.rotation, nominal_t[j] * (1 + kappa * dT))
        q = q_cmd[k].copy()
        for j, v in spec.joint_offset.items():
            q[j - 1] += v
        for j, b in spec.backlash.items():
            q[j - 1] += b * direction[k, j - 1]
        for j, amp in trans_amp.items():
            qj = q_cmd[k, j - 1]
            q[j - 1] += sum(amp[h - 1, 0] * np.sin(h * qj) + amp[h - 1, 1] * np.cos(h * qj) for h in spec.harmonics)
        q += rng.normal(0.0, spec.jitter_rad, n)
        q_def = q.copy()
        if np.any(compliance):
            for _ in range(5):  # fixed point: the arm sags at the deflected pose
                g = pin.computeGeneralizedGravity(model, data, q_def)  # the torque holding the arm
                q_def = q - compliance * g
        pin.forwardKinematics(model, data, q_def)
        oMtip = data.oMi[n] * tip_M
        p_base = oMtip.act(tool_in_tip)
        p_true[k] = base_in_tracker[station[k]].act(p_base)
        rot[k] = (base_in_tracker[station[k]].rotation @ oMtip.rotation @ probe_in_tip
                  @ pin.exp3(rng_rot.normal(0.0, spec.orientation_noise_rad, 3)))
    p_meas = p_true + rng.normal(0.0, spec.noise_m, (N, 3))
    truth = Truth(errors, dict(spec.compliance), trans_amp, dict(spec.joint_offset), dict(spec.backlash),
                  dict(spec.thermal), base_in_tracker, tool_in_tip, probe_in_tip, p_true)
    cols = {"q": q_cmd, "p": p_meas, "station": station, "temp_c": temp_c, "direction": direction, "rot": rot}
    return cols, truth


#: Joints of the iiwa that can show each hidden effect, for scenarios and tests. Left out for
#: physical reasons: joint 1's axis is vertical (no gravity torque) and its offset is a
#: registration yaw; joint 7's offset and the tip link's growth are a reflector offset; links of
#: zero length (after joints 2, 4, 6) neither grow nor lengthen, and a length error of link 1
#: (along joint 1's axis) is a registration height.
IIWA_HIDDEN_JOINTS = {
    "compliance": (2, 3, 4, 5, 6),
    "transmission": (1, 2, 3, 4, 5, 6),
    "joint_offset": (2, 3, 4, 5, 6),
    "geometry": (3, 5),
    "thermal": (1, 3, 5),
    "backlash": (1, 2, 3, 4, 5, 6),
}


def lever_and_torque(robot: Robot, joint: int, rng, tool_in_tip=(0.0, 0.0, 0.05), n: int = 200):
    """Typical lever arm of a joint and the gravity torque it carries.

    Returns
    -------
    lever : float [m]
        Mean distance from the joint's axis to the reflector over random configurations.
    torque : float [N m]
        RMS gravity torque of the joint (URDF masses).
    """
    model, data = robot.model, robot.model.createData()
    lev, tau = [], []
    for _ in range(n):
        q = rng.uniform(robot.lower, robot.upper)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        p = data.oMf[robot.tip_id].act(np.asarray(tool_in_tip, dtype=float))
        o = data.oMi[joint].translation
        _, axis = joint_axis(model.joints[joint])
        z = data.oMi[joint].rotation @ axis
        lev.append(np.linalg.norm(np.cross(p - o, z)))
        tau.append(pin.computeGeneralizedGravity(model, data, q)[joint - 1])
    return float(np.mean(lev)), float(np.sqrt(np.mean(np.square(tau))))


def hidden_effect_scenario(robot: Robot, effect: str, seed: int, joints=None, n_poses: int = 400,
                           displacement: float = 3e-4) -> tuple[int, SimSpec]:
    """A simulated robot with one hidden effect at a joint drawn by ``seed``.

    The effect is sized to move the reflector by about ``displacement`` [m] at the joint's
    typical lever arm (x3 for a joint offset and x4 for a link length, to stand above the random
    0.2 mm / 0.2 mrad geometry); thermal growth over a 15 K warm-up.

    Parameters
    ----------
    robot : Robot
    effect : {"compliance", "transmission", "joint_offset", "geometry", "thermal", "backlash"}
    seed : int
    joints : sequence of int, optional
        Joints to draw from (all by default; see :data:`IIWA_HIDDEN_JOINTS`).

    Returns
    -------
    joint : int
    spec : SimSpec
    """
    rng = np.random.default_rng(1000 + seed)
    joint = int(rng.choice(list(joints or range(1, robot.n_joints + 1))))
    lever, tau = lever_and_torque(robot, joint, rng)
    kw: dict = {}
    if effect == "compliance":
        kw["compliance"] = {joint: displacement / (tau * lever)}
    elif effect == "transmission":
        kw["transmission"] = {joint: displacement / lever}
    elif effect == "joint_offset":
        kw["joint_offset"] = {joint: 3 * displacement / lever}
    elif effect == "backlash":
        kw["backlash"] = {joint: displacement / lever}
    elif effect == "geometry":
        kw["link_length"] = {joint: 4 * displacement}
    elif effect == "thermal":
        M = robot.model.jointPlacements[joint + 1] if joint < robot.n_joints else robot.model.frames[robot.tip_id].placement
        kw["thermal"] = {joint: displacement / (15.0 * np.linalg.norm(M.translation))}
        kw["temp_range_c"] = (20.0, 35.0)
    else:
        raise CalibrationError(f"unknown hidden effect {effect!r}")
    return joint, SimSpec(n_poses=n_poses, seed=seed, **kw)
