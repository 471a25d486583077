"""A simulated session of a mobile manipulator from a hidden truth.

The base drives between K stations (turn on the spot towards the next one, drive straight, turn
to the station's heading); at each station the arm moves through poses, holding each while the
tracker measures it once. The wheels turn as the *true* wheels must for that motion (the true
odometry matrix, :func:`manipcal.mobile.model.odometry_matrix` of the true wheel effects, inverted
on each sample's body displacement), so the nominal odometry of the logged wheel angles drifts
as a real one does. The measured points are the truth model's prediction
(:class:`manipcal.mobile_arm.problem.MobileArmModel` with every true effect) plus tracker noise:
the truth's own error is the noise alone (the noise floor).

Effects of the truth (:class:`MobileTruth`), under the names of the joint model:
``registration`` (the room in the tracker frame; always present), ``wheel_diameter`` (per
wheel), ``wheelbase``, ``mount``, ``base_tilt`` and the arm's ``compliance`` (per joint) and
``geometry`` (random error-frame components), and a ``slip`` of the wheels on the way to a station
(the base's actual path jumps half way along that drive; the wheels do not see it).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from ..effects import Compliance, ErrorFrames, error_frame_names
from ..mobile import model as B
from ..effects.wheels import Wheelbase, WheelDiameter, WheeledModel
from ..effects.platform import BaseTilt, Mount, OdometryBlock, Slip
from .model import MobileManipulator
from .problem import MobileArmModel, Observations

__all__ = ["MobileTruth", "TruthField", "TRUTH_FIELDS", "SimSession", "simulate_session", "observations_of", "station_poses", "drive_path",
           "wheels_for", "TRACKER_NOISE_M", "RATE_HZ"]

#: Tracker noise per axis [m]: a laser tracker at a few metres (as the arm's simulation).
TRACKER_NOISE_M = 1e-5
#: Log rate [Hz].
RATE_HZ = 50.0


@dataclass(frozen=True)
class MobileTruth:
    """The hidden truth of a simulated session.

    Attributes
    ----------
    wheel_diameter : dict[int, float]
        Wheel (1-based) -> diameter error [m].
    wheelbase : float [m]
    mount : ndarray, shape (6,) or None [m, rad]
    base_tilt : tuple of float (roll, pitch) or None [rad/(N m)]
    compliance : dict[int, float]
        Arm joint -> compliance [rad/(N m)].
    geometry_m : float
        Standard deviation of random error-frame components [m and rad] (0: none).
    slip : dict[int, tuple]
        Station (2 .. K, 1-based) -> the slip on the way there, ``(dx, dy [m], theta [rad])``,
        a rigid motion of the room frame (:class:`~manipcal.effects.platform.Slip`).
    """

    # metadata: how ``--truth`` gives each (its form, the values it takes, whether it names a
    # wheel, joint or station after "@") and the unit suffix of its key in ``as_dict``
    wheel_diameter: dict = field(default_factory=dict, metadata={"form": "wheel_diameter@I=M", "n": 1, "at": True,
                                                                 "suffix": "_m"})
    wheelbase: float = field(default=0.0, metadata={"form": "wheelbase=M", "n": 1, "suffix": "_m"})
    mount: np.ndarray | None = field(default=None, metadata={"form": "mount=X,Y,Z,RX,RY,RZ", "n": 6})
    base_tilt: tuple | None = field(default=None, metadata={"form": "base_tilt=ROLL,PITCH", "n": 2,
                                                            "suffix": "_rad_per_Nm"})
    compliance: dict = field(default_factory=dict, metadata={"form": "compliance@J=C", "n": 1, "at": True,
                                                             "suffix": "_rad_per_Nm"})
    geometry_m: float = 0.0
    slip: dict = field(default_factory=dict, metadata={"form": "slip@S=DX,DY,THETA", "n": 3, "at": True})

    def labels(self) -> set:
        """The labels of the blocks the truth hides, as a diagnosis names them (the random
        geometry aside)."""
        out = {OdometryBlock(WheelDiameter(i)).label for i in self.wheel_diameter}
        out |= {Compliance(j).label for j in self.compliance} | {Slip(s, 0).label for s in self.slip}
        for present, e in ((self.mount is not None, Mount()), (bool(self.wheelbase), OdometryBlock(Wheelbase())),
                           (self.base_tilt is not None, BaseTilt())):
            if present:
                out.add(e.label)
        return out

    def effects(self, mm: MobileManipulator, poses, rng, slip_at=None) -> tuple[list, list]:
        """The truth's effect blocks and their values (the model's order); ``slip_at``: the
        last sample before each slip (segment -> sample)."""
        fx, vals = [], []
        for s, v in sorted(self.slip.items()):
            fx.append(Slip(s, slip_at[s]))
            vals.append(np.asarray(v, dtype=float))
        if self.mount is not None:
            fx.append(Mount())
            vals.append(np.asarray(self.mount, dtype=float))
        for i, d in sorted(self.wheel_diameter.items()):
            fx.append(OdometryBlock(WheelDiameter(i)))
            vals.append([d])
        if self.wheelbase:
            fx.append(OdometryBlock(Wheelbase()))
            vals.append([self.wheelbase])
        if self.base_tilt is not None:
            fx.append(BaseTilt())
            vals.append(list(self.base_tilt))
        if self.geometry_m:
            comps = tuple(error_frame_names(mm.n_joints))
            fx.append(ErrorFrames(comps))
            vals.append(rng.normal(0.0, self.geometry_m, len(comps)))
        for j, c in sorted(self.compliance.items()):
            e = Compliance(j).prepare(mm.robot, poses)
            fx.append(e)
            v = np.zeros(len(e.space()))
            v[0] = c
            vals.append(v)
        return fx, vals

    def as_dict(self) -> dict:
        """The truth as JSON: each field under its name and unit (``wheel_diameter_m``, ...)."""
        def plain(v):
            if isinstance(v, dict):
                return {str(k): plain(a) for k, a in v.items()}
            if v is None or np.isscalar(v):
                return None if v is None else float(v)
            return [float(a) for a in v]
        return {f.name + f.metadata.get("suffix", ""): plain(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class TruthField:
    """How ``--truth`` gives one field of :class:`MobileTruth`: ``form`` (as the help shows it),
    ``n_values``, ``indexed`` (a wheel, joint or station after ``@``)."""

    form: str
    n_values: int
    indexed: bool


#: The fields ``--truth`` sets, by name (:func:`manipcal.mobile_arm.cli.parse_truth`).
TRUTH_FIELDS = {f.name: TruthField(f.metadata["form"], f.metadata["n"], f.metadata.get("at", False))
                for f in fields(MobileTruth) if "form" in f.metadata}


@dataclass(frozen=True)
class SimSession:
    """A simulated session and its truth.

    Attributes
    ----------
    t, w, q : ndarray
        The log (:class:`manipcal.mobile_arm.session.SessionLog`'s columns).
    p_meas : ndarray, shape (T, 3) [m]
        Measured points, NaN where nothing was measured.
    p_true : ndarray, shape (T, 3) [m]
        Noise-free points (NaN likewise).
    pose : ndarray, shape (T, 3) [m, m, rad]
        The base's actual pose.
    station : ndarray of int, shape (T,)
        The station of each sample (-1: driving).
    model : MobileArmModel
        The truth's model; ``x`` its parameters.
    x : ndarray
    truth : MobileTruth
    """

    t: np.ndarray
    w: np.ndarray
    q: np.ndarray
    p_meas: np.ndarray
    p_true: np.ndarray
    pose: np.ndarray
    station: np.ndarray
    model: MobileArmModel
    x: np.ndarray
    truth: MobileTruth


def station_poses(K: int, rng, room: float) -> np.ndarray:
    """K station poses (x, y, theta) in a room of ``room`` x ``room`` m, at least 1 m apart."""
    out = []
    while len(out) < K:
        p = np.array([rng.uniform(-room / 2, room / 2), rng.uniform(-room / 2, room / 2), rng.uniform(-np.pi, np.pi)])
        if all(np.hypot(*(p[:2] - o[:2])) > 1.0 for o in out):
            out.append(p)
    return np.array(out)


def drive_path(start: np.ndarray, goal: np.ndarray, dt: float, v: float = 0.4, omega: float = 0.6) -> np.ndarray:
    """Body-frame displacements (T, 3) of turn - straight - turn from ``start`` to ``goal``."""
    def turn(a):
        n = max(1, int(np.ceil(abs(a) / (omega * dt))))
        return np.tile([0.0, 0.0, a / n], (n, 1))

    d = goal[:2] - start[:2]
    heading = np.arctan2(d[1], d[0])
    a1 = np.angle(np.exp(1j * (heading - start[2])))
    dist = float(np.hypot(*d))
    n = max(1, int(np.ceil(dist / (v * dt))))
    a2 = np.angle(np.exp(1j * (goal[2] - heading)))
    return np.vstack([turn(a1), np.tile([dist / n, 0.0, 0.0], (n, 1)), turn(a2)])


def wheels_for(spec, M_true: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Wheel rotations (T, W) that move the true base by ``delta`` (T, 3): ``M_true phi = delta``
    (exact for motions the wheels allow)."""
    return np.linalg.lstsq(M_true, delta.T, rcond=None)[0].T


def _log(mm: MobileManipulator, rng, stations: int, poses_per_station: int, rate_hz: float, room_m: float,
         hold_s: float, move_s: float, limit_share: float, q_poses):
    """The commanded log: body displacements (T, 3), arm joints (T, n), measured rows (T,), the
    station of each sample (-1: driving) and the samples where each drive to a station begins."""
    dt = 1.0 / rate_hz
    robot = mm.robot
    mid, half = (robot.lower + robot.upper) / 2, (robot.upper - robot.lower) / 2 * limit_share
    if q_poses is None:
        q_poses = rng.uniform(mid - half, mid + half, size=(stations * poses_per_station, robot.n_joints))
    goals = station_poses(stations, rng, room_m)
    deltas, qs, meas, st = [np.zeros((1, 3))], [mid[None]], [np.zeros(1, bool)], [np.full(1, -1)]
    pose, k, drives = np.zeros(3), 0, []
    n_move, n_hold = max(1, int(round(move_s * rate_hz))), max(3, int(round(hold_s * rate_hz)))
    a = np.linspace(0, 1, n_move + 1)[1:, None]

    def add(d, qq, m, station):
        deltas.append(d)
        qs.append(qq)
        meas.append(m)
        st.append(np.full(len(qq), station))

    for s in range(stations):
        d = drive_path(pose, goals[s], dt)
        drives.append((sum(len(x) for x in deltas), len(d)))
        add(d, np.tile(mid, (len(d), 1)), np.zeros(len(d), bool), -1)
        pose = B.integrate(np.vstack([np.zeros((1, 3)), d]), pose)[-1]
        q_prev = mid
        for _ in range(poses_per_station):
            q_new = q_poses[k]
            k += 1
            path = np.vstack([q_prev + a * (q_new - q_prev), np.tile(q_new, (n_hold, 1))])
            m = np.zeros(len(path), bool)
            m[n_move + n_hold // 2] = True
            add(np.zeros((len(path), 3)), path, m, s)
            q_prev = q_new
        add(np.zeros((n_move, 3)), q_prev + a * (mid - q_prev), np.zeros(n_move, bool), s)
    return np.vstack(deltas), np.vstack(qs), np.concatenate(meas), np.concatenate(st), drives


def simulate_session(mm: MobileManipulator, truth: MobileTruth, *, stations: int = 8, poses_per_station: int = 30,
                     seed: int = 0, noise_m: float = TRACKER_NOISE_M, rate_hz: float = RATE_HZ,
                     room_m: float = 6.0, hold_s: float = 0.4, move_s: float = 1.0, limit_share: float = 0.8,
                     q_poses: np.ndarray | None = None) -> SimSession:
    """Simulate a session (module docstring).

    Parameters
    ----------
    mm : MobileManipulator
    truth : MobileTruth
    stations : int
    poses_per_station : int
    seed : int
        Seeds everything (stations, poses, registration, geometry, noise).
    noise_m : float
        Tracker noise per axis [m].
    rate_hz : float
    room_m : float
        Side of the square the stations lie in [m].
    hold_s, move_s : float
        How long the arm holds a pose (measured in its middle) and moves between poses [s].
    limit_share : float
        The arm's poses are uniform within this share of its joint ranges (about their middle).
    q_poses : ndarray, shape (stations * poses_per_station, n), optional
        The arm's poses (default: random).

    Returns
    -------
    SimSession
    """
    rng = np.random.default_rng(seed)
    delta, q, measured, station, drives = _log(mm, rng, stations, poses_per_station, rate_hz, room_m, hold_s,
                                               move_s, limit_share, q_poses)
    T = len(delta)
    t = np.arange(T) / rate_hz
    sample = np.flatnonzero(measured)
    moment = mm.gravity_moment(q[sample])
    obs0 = Observations(q[sample], sample, np.zeros((T, mm.n_wheels)), moment, station[sample],
                        np.zeros((len(sample), 3)))
    # a slip happens half way along its drive, unseen by the wheels
    slip_at = {s: drives[s - 1][0] + drives[s - 1][1] // 2 for s in truth.slip}
    fx, vals = truth.effects(mm, obs0.poses, rng, slip_at)
    model = MobileArmModel(mm, tuple(fx))
    w = _true_wheels(mm, fx, vals, delta)
    obs = Observations(q[sample], sample, np.vstack([np.zeros((1, mm.n_wheels)), np.diff(w, axis=0)]), moment,
                       station[sample], np.zeros((len(sample), 3)))
    ang = rng.uniform(-np.pi, np.pi)
    reg = np.concatenate([[rng.uniform(2, 4), rng.uniform(-2, 2), rng.uniform(-1.0, -0.5)],
                          [rng.normal(0, 0.01), rng.normal(0, 0.01), ang]])
    x = np.concatenate([reg, [0.0, 0.0, 0.05]] + [np.asarray(v, dtype=float) for v in vals])
    p, _ = model.evaluate(x, obs, jacobian=False)
    p_true = np.full((T, 3), np.nan)
    p_true[sample] = p
    p_meas = p_true.copy()
    p_meas[sample] += rng.normal(0.0, noise_m, p.shape)
    return SimSession(t, w, q, p_meas, p_true, _actual_path(delta, truth, slip_at), station, model, x, truth)


def _true_wheels(mm: MobileManipulator, fx, vals, delta: np.ndarray) -> np.ndarray:
    """The wheel angles (T, W) [rad] cumulative from zero that drive the true base along
    ``delta`` (the true odometry matrix of the truth's odometry blocks)."""
    odo = [(e, v) for e, v in zip(fx, vals) if isinstance(e, OdometryBlock)]
    wm = WheeledModel(mm.spec, [e.effect for e, _ in odo])
    xb = np.concatenate([np.asarray(v, dtype=float) for _, v in odo] or [np.zeros(0)])
    dphi = wheels_for(mm.spec, B.odometry_matrix(mm.spec, xb, model=wm), delta)
    dphi[0] = 0.0
    return np.cumsum(dphi, axis=0)


def _actual_path(delta: np.ndarray, truth: MobileTruth, slip_at: dict) -> np.ndarray:
    """The base's actual pose (T, 3): the commanded motion, each slip's rigid motion of the room
    applied from its sample on."""
    pose = B.integrate(delta, np.zeros(3))
    for s, k in slip_at.items():
        dx, dy, th = truth.slip[s]
        c, sn = np.cos(th), np.sin(th)
        xy = pose[k + 1:, :2].copy()
        pose[k + 1:, 0], pose[k + 1:, 1] = c * xy[:, 0] - sn * xy[:, 1] + dx, sn * xy[:, 0] + c * xy[:, 1] + dy
        pose[k + 1:, 2] += th
    return pose


def observations_of(mm: MobileManipulator, sim: SimSession, stations=None) -> Observations:
    """The measured rows of ``sim`` (of ``stations`` only, default all) as the model's input."""
    sample = np.flatnonzero(np.isfinite(sim.p_meas[:, 0]))
    if stations is not None:
        sample = sample[np.isin(sim.station[sample], list(stations))]
    dphi = np.vstack([np.zeros((1, mm.n_wheels)), np.diff(sim.w, axis=0)])
    st = sim.station[sample]
    _, st = np.unique(st, return_inverse=True)
    return Observations(sim.q[sample], sample, dphi, mm.gravity_moment(sim.q[sample]), st, sim.p_meas[sample])
