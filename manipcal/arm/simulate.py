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

from ..effects.effect import direction_from_order, registered_effects
from ..errors import CalibrationError
from .model import joint_axis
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
    robot : TrueRobot
        The true robot itself, to drive to other commands (:meth:`TrueRobot.points`).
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
    robot: "TrueRobot | None" = None


@dataclass(frozen=True, eq=False)
class TrueRobot:
    """The simulated true robot, to be driven to any joint command (the simulator's own code path).

    :func:`simulate` measures its poses through it; a test drives it to the commands a
    calibration computed (``manipcal compensate``) and measures where the reflector really goes.

    Attributes
    ----------
    model : pin.Model
        The true placements (geometric errors applied) and masses.
    tip_placement : pin.SE3
        The true tip frame in the last joint's frame.
    compliance : ndarray, shape (n,) [rad/(N m)]
    joint_offset, backlash : dict[int, float] [rad]
    transmission : dict[int, ndarray]
        Per joint, (K, 2) amplitudes of sin(k q), cos(k q) [rad].
    harmonics : tuple of int
    thermal : dict[int, float] [1/K]
    t_ref_c : float [deg C]
        The temperature at which the placements are as in ``model``.
    tool_in_tip : ndarray, shape (3,) [m]
    base_in_tracker : dict[str, pin.SE3]
    probe_in_tip : ndarray, shape (3, 3)
    """

    model: pin.Model
    tip_placement: pin.SE3
    compliance: np.ndarray
    joint_offset: dict
    backlash: dict
    transmission: dict
    harmonics: tuple
    thermal: dict
    t_ref_c: float
    tool_in_tip: np.ndarray
    base_in_tracker: dict
    probe_in_tip: np.ndarray

    def tip_frames(self, q_cmd, direction=None, temp_c=None, jitter=None) -> list:
        """The true tip frame in the base frame at each command.

        Parameters
        ----------
        q_cmd : ndarray, shape (N, n) [rad]
            Joint commands.
        direction : ndarray, shape (N, n), optional
            Approach directions (-1/0/1) for backlash; from the command order by default.
        temp_c : ndarray, shape (N,) [deg C], optional
            Temperature for link growth; ``t_ref_c`` (no growth) by default.
        jitter : ndarray, shape (N, n) [rad], optional
            Repeatability jitter added to the joints (none by default).

        Returns
        -------
        list of pin.SE3
            ``oMtip`` of each command: the joints move by the offsets, backlash and transmission
            error, then sag under the true gravity at the deflected pose (a fixed point).
        """
        q_cmd = np.atleast_2d(np.asarray(q_cmd, dtype=float))
        N, n = q_cmd.shape
        if direction is None:
            direction = direction_from_order(q_cmd)
        model = pin.Model(self.model)   # thermal growth changes placements: on a copy
        data = model.createData()
        nominal_t = {j: (self.model.jointPlacements[j + 1].translation.copy() if j < n
                         else self.tip_placement.translation.copy()) for j in self.thermal}
        out = []
        for k in range(N):
            dT = 0.0 if temp_c is None else float(np.broadcast_to(temp_c, (N,))[k]) - self.t_ref_c
            tip_M = self.tip_placement.copy()
            for j, kappa in self.thermal.items():
                if j < n:
                    M = model.jointPlacements[j + 1]
                    model.jointPlacements[j + 1] = pin.SE3(M.rotation, nominal_t[j] * (1 + kappa * dT))
                else:
                    tip_M = pin.SE3(tip_M.rotation, nominal_t[j] * (1 + kappa * dT))
            q = q_cmd[k].copy()
            for j, v in self.joint_offset.items():
                q[j - 1] += v
            for j, b in self.backlash.items():
                q[j - 1] += b * direction[k, j - 1]
            for j, amp in self.transmission.items():
                qj = q_cmd[k, j - 1]
                q[j - 1] += sum(amp[h - 1, 0] * np.sin(h * qj) + amp[h - 1, 1] * np.cos(h * qj)
                                for h in self.harmonics)
            if jitter is not None:
                q += jitter[k]
            q_def = q.copy()
            if np.any(self.compliance):
                for _ in range(5):  # fixed point: the arm sags at the deflected pose
                    g = pin.computeGeneralizedGravity(model, data, q_def)  # the torque holding the arm
                    q_def = q - self.compliance * g
            pin.forwardKinematics(model, data, q_def)
            out.append(data.oMi[n] * tip_M)
        return out

    def points(self, q_cmd, station=None, direction=None, temp_c=None, frame: str = "tracker") -> np.ndarray:
        """Noise-free reflector positions at the commands ``q_cmd`` (N, n) [rad].

        Parameters
        ----------
        station : str, optional
            Tracker station (the first by default); ignored in the base frame.
        direction, temp_c
            As :meth:`tip_frames`.
        frame : {"tracker", "base"}

        Returns
        -------
        ndarray, shape (N, 3) [m]
        """
        frames = self.tip_frames(q_cmd, direction, temp_c)
        p = np.array([M.act(self.tool_in_tip) for M in frames]).reshape(-1, 3)
        if frame == "base":
            return p
        if frame != "tracker":
            raise CalibrationError(f"unknown frame {frame!r}; expected 'tracker' or 'base'")
        M = self.base_in_tracker[station if station is not None else next(iter(self.base_in_tracker))]
        return p @ M.rotation.T + M.translation



#: The :class:`SimSpec` fields that map a joint (1-based) to a hidden effect size.
PER_JOINT_EFFECTS = ("compliance", "transmission", "joint_offset", "link_length", "backlash", "thermal")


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


def random_commands(robot: Robot, n: int, rng, limit_fraction: float = 0.9, q_fixed=None) -> np.ndarray:
    """Joint commands as :func:`simulate` draws them.

    Parameters
    ----------
    robot : Robot
    n : int
    rng : numpy.random.Generator
    limit_fraction : float
        Share of each joint's range, around its middle, drawn uniformly.
    q_fixed : dict[int, float], optional
        Joints (1-based) held at a value [rad].

    Returns
    -------
    ndarray, shape (n, n_joints) [rad]
    """
    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * limit_fraction
    q = rng.uniform(mid - half, mid + half, size=(n, robot.n_joints))
    for j, v in (q_fixed or {}).items():
        q[:, j - 1] = v
    return q


def _check_spec(robot: Robot, spec: SimSpec) -> None:
    """Refuse a simulation ``spec`` the robot cannot carry (joints named, harmonics, temperatures).

    Raises
    ------
    CalibrationError
        Naming the field and what was expected.
    """
    n = robot.n_joints
    if spec.n_poses < 1:
        raise CalibrationError("n_poses must be positive")
    for name in PER_JOINT_EFFECTS + ("q_fixed",):
        for j in getattr(spec, name):
            if not (isinstance(j, (int, np.integer)) and 1 <= j <= n):
                raise CalibrationError(f"{name}: joint {j!r} is not a joint of {robot.source_name} "
                                       f"(1..{n})")
    if not spec.harmonics or any(int(h) != h or h < 1 for h in spec.harmonics):
        raise CalibrationError(f"harmonics: expected positive integers, got {spec.harmonics!r}")
    if len(spec.temp_range_c) != 2:
        raise CalibrationError(f"temp_range_c: expected (from, to) [deg C], got {spec.temp_range_c!r}")


def _transmission_amplitudes(spec: SimSpec, rng: np.random.Generator) -> dict[int, np.ndarray]:
    """Joint -> (max harmonic, 2) cosine and sine amplitudes [rad] of its transmission error:
    ``spec.transmission``'s amplitude at each of ``spec.harmonics``, at a random phase (drawn from
    ``rng`` first for every joint, then used)."""
    phases = {j: rng.uniform(0, 2 * np.pi, len(spec.harmonics)) for j in spec.transmission}
    trans_amp = {}
    for j, a in spec.transmission.items():
        amp = np.zeros((max(spec.harmonics), 2))
        for h, ph in zip(spec.harmonics, phases[j]):
            amp[h - 1] = a * np.cos(ph), a * np.sin(ph)
        trans_amp[j] = amp
    return trans_amp


def _stations_in_tracker(spec: SimSpec, rng: np.random.Generator) -> dict[str, pin.SE3]:
    """Station name -> the robot base in the tracker frame: 2-4 m in front of the tracker (uniform
    +-1 m per axis about (3, 0, 0)), any yaw, tilted by 0.2 rad (standard deviation) about x and y."""
    base_in_tracker = {}
    for s in spec.stations:
        R = pin.exp3(rng.normal(size=3) * np.array([0.2, 0.2, np.pi]))
        t_s = rng.uniform(-1.0, 1.0, 3) + np.array([3.0, 0.0, 0.0])
        base_in_tracker[s] = pin.SE3(R, t_s)
    return base_in_tracker


def simulate(robot: Robot, spec: SimSpec, q: np.ndarray | None = None):
    """Simulate tracker measurements.

    Parameters
    ----------
    robot : Robot
        The nominal robot; the true one is derived from it (see the module docstring).
    spec : SimSpec
    q : ndarray, shape (spec.n_poses, n) [rad], optional
        Commanded poses to measure (a plan) instead of random ones; the random ones are drawn
        all the same, so the true robot, tracker and noise are those of the same ``spec``.
        ``spec.q_fixed`` is not applied to them.

    Returns
    -------
    columns : dict[str, ndarray]
        ``q`` (N, n) [rad], ``p`` (N, 3) [m] measured in the tracker frame, ``station`` (N,)
        str, ``temp_c`` (N,), ``direction`` (N, n), ``rot`` (N, 3, 3) the measured probe
        orientation in the tracker frame.
    truth : Truth
    """
    _check_spec(robot, spec)
    rng = np.random.default_rng(spec.seed)
    n = robot.n_joints
    N = spec.n_poses
    model, errors = _true_model(robot, spec, rng)
    tip_placement = robot.model.frames[robot.tip_id].placement * errors[n - 1]

    q_cmd = random_commands(robot, N, rng, spec.limit_fraction, spec.q_fixed)
    if q is not None:   # a plan: the random draw above still keeps the rng stream of this spec
        q = np.asarray(q, dtype=float)
        if q.shape != (N, n):
            raise CalibrationError(f"expected commanded poses of shape ({N}, {n}), got {q.shape}")
        q_cmd = q.copy()
    direction = direction_from_order(q_cmd)
    t = np.linspace(0.0, 1.0, N)
    T0, T1 = spec.temp_range_c
    temp_c = T0 + (T1 - T0) * (1.0 - np.exp(-4.0 * t)) / (1.0 - np.exp(-4.0))

    trans_amp = _transmission_amplitudes(spec, rng)
    tool_in_tip = rng.normal(0.0, 0.03, 3) + np.array([0.0, 0.0, 0.05])
    # orientations draw from their own stream, so adding them left every position draw unchanged
    rng_rot = np.random.default_rng([spec.seed, 1])
    probe_in_tip = pin.exp3(rng_rot.normal(0.0, 1.0, 3))
    base_in_tracker = _stations_in_tracker(spec, rng)
    station = np.array([spec.stations[k % len(spec.stations)] for k in range(N)])

    compliance = np.zeros(n)
    for j, c in spec.compliance.items():
        compliance[j - 1] = c
    true_robot = TrueRobot(model, tip_placement, compliance, dict(spec.joint_offset), dict(spec.backlash),
                           trans_amp, tuple(spec.harmonics), dict(spec.thermal), float(T0), tool_in_tip,
                           base_in_tracker, probe_in_tip)
    # the joints' repeatability jitter: the last draws of the stream before the tracker noise
    jitter = rng.normal(0.0, spec.jitter_rad, (N, n))
    oMtip = true_robot.tip_frames(q_cmd, direction, temp_c, jitter)
    p_true = np.empty((N, 3))
    rot = np.empty((N, 3, 3))
    for k in range(N):
        p_true[k] = base_in_tracker[station[k]].act(oMtip[k].act(tool_in_tip))
        rot[k] = (base_in_tracker[station[k]].rotation @ oMtip[k].rotation @ probe_in_tip
                  @ pin.exp3(rng_rot.normal(0.0, spec.orientation_noise_rad, 3)))
    p_meas = p_true + rng.normal(0.0, spec.noise_m, (N, 3))
    truth = Truth(errors, dict(spec.compliance), trans_amp, dict(spec.joint_offset), dict(spec.backlash),
                  dict(spec.thermal), base_in_tracker, tool_in_tip, probe_in_tip, p_true, true_robot)
    cols = {"q": q_cmd, "p": p_meas, "station": station, "temp_c": temp_c, "direction": direction, "rot": rot}
    return cols, truth


def hidden_joints(robot_name: str = "iiwa7") -> dict[str, tuple[int, ...]]:
    """The joints of robot ``robot_name`` that can show each hidden effect, for scenarios and
    tests: each registered arm effect's own :attr:`~manipcal.effects.effect.Effect.scenario_joints`
    (its reasons there), in the order the effects are registered; effects the simulator does
    not hide on that robot are left out."""
    return {name: cls.scenario_joints[robot_name] for name, cls in registered_effects("arm").items()
            if robot_name in cls.scenario_joints}


#: Joints of the iiwa that can show each hidden effect (:func:`hidden_joints`).
IIWA_HIDDEN_JOINTS = hidden_joints("iiwa7")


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


def compliant_scenario(robot: Robot, n_poses: int, seed: int, joints=(2, 4), displacement: float = 3e-4) -> SimSpec:
    """A simulated robot with a hidden compliance at each of ``joints``, each sized as
    :func:`hidden_effect_scenario` sizes one: ``c = displacement / (tau * lever)`` (the joint's
    RMS gravity torque and typical lever arm, :func:`lever_and_torque` drawing from
    ``default_rng(1000 + seed)``), so each moves the reflector by about ``displacement`` [m].

    Returns
    -------
    SimSpec
        ``n_poses`` poses of ``seed``, the default geometry errors and mass scatter.
    """
    rng = np.random.default_rng(1000 + seed)
    comp = {}
    for j in joints:
        lever, tau = lever_and_torque(robot, j, rng)
        comp[int(j)] = displacement / (tau * lever)
    return SimSpec(n_poses=n_poses, seed=seed, compliance=comp)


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
    M = robot.model.jointPlacements[joint + 1] if joint < robot.n_joints else robot.model.frames[robot.tip_id].placement
    # the effect says how it is hidden (Effect.hidden): which SimSpec field, at what size
    how = registered_effects("arm")[effect].hidden(displacement, lever, tau, float(np.linalg.norm(M.translation))) \
        if effect in registered_effects("arm") else None
    if how is None:
        raise CalibrationError(f"unknown hidden effect {effect!r}; the simulator hides "
                               f"{', '.join(n for n, c in registered_effects('arm').items() if c.hidden(1, 1, 1, 1))}")
    kw = {k: v for k, v in how.items() if k not in ("field", "size")}
    kw[how["field"]] = {joint: how["size"]}
    return joint, SimSpec(n_poses=n_poses, seed=seed, **kw)
