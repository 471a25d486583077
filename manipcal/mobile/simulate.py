"""A simulated differential base driven by motor pulses: ground truth for the procedures.

The simulator is the *world*, not a model of it: it shares nothing with the calibrator
(:mod:`manipcal.mobile.model`, :mod:`~manipcal.mobile.trace`, :mod:`~manipcal.mobile.papers.procedures`)
but the :class:`~manipcal.mobile.model.BaseSpec` data class that describes the TRUE robot. In
particular it does not call ``base.odometry`` (midpoint heading, least-squares rolling
constraints); it has its own closed-form wheel kinematics and integrates the SE(2) exponential.

What one run does
-----------------
A :class:`Program` is a list of :class:`Move` (whole motor pulses per wheel; e.g. a straight
leg ``(N, N)``, a spot turn ``(N, -N)``, a circle ``(alpha N, N)``). For each move

1. both motors follow one trapezoidal speed profile scaled to their pulse counts (so the
   speed ratio is constant over the move), the faster one peaking at ``pulse_rate``;
2. every ``substep`` (1 ms by default) the pulses emitted so far are counted,
   ``floor(|N_i| u(t))`` with ``u`` the profile's progress: a stepper wheel moves in whole steps,
   ``pulses / ticks_per_rad`` radians of the TRUE spec (pulses are not lost);
3. each wheel rolls ``r_i dphi_i (1 + slip)`` on the floor, ``slip`` a zero-mean Gaussian drawn
   per wheel per ``cycle`` (the random, non-systematic error of M. Habibnejad Korayem and A.
   Nakhaei, "Design and performance tests of a mobile mechanical manipulator", Sec. 6-6-2);
4. the axle-frame rolling constraint of two fixed wheels on one axle gives, for rolled distances
   ``ds_R``, ``ds_L`` of wheels at lateral positions ``y_R < y_L`` (axle frame),
   ``dtheta = (ds_R - ds_L) / (y_L - y_R)``, forward ``du = (ds_R y_L - ds_L y_R) / (y_L - y_R)``,
   sideways ``dn = -dtheta x_axle`` (axle ahead of the reference point), rotated by the
   wheels' common yaw into the base frame;
5. the pose moves by the exact constant-twist arc of the substep,
   ``p += R(theta) V(dtheta) (dx, dy)``, ``V = [[sin a / a, -(1 - cos a) / a],
   [(1 - cos a) / a, sin a / a]]``.

Measurements
------------
* ``ticks`` and ``dphi``: the commanded pulses per ``cycle`` (open-loop steppers: what the
  controller sent is what the odometry knows);
* ``pose``: a motion-capture track at every cycle, truth plus Gaussian noise (``mocap_m``,
  ``mocap_rad``);
* ``tape_end``: the end pose measured by hand in the frame of the start *mark*, as in the Sweeper paper
  (the robot is put on the mark with a random placement error, ``placement_m``,
  ``placement_rad``; the end is measured with ``tape_m``, ``tape_rad``).

A :class:`SimRun` has ``.pose``, ``.ticks`` and ``.dphi``, so it is at once a run-like for
:mod:`~manipcal.mobile.papers.procedures` and a :class:`~manipcal.mobile.trace.RunData` for
:func:`~manipcal.mobile.diagnose.diagnose`.

Units: metres, radians, seconds; pulses are integers.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import CalibrationError
from .model import BaseSpec

__all__ = ["Move", "Program", "NoiseModel", "SimRun", "true_spec", "simulate_run",
           "simulate_runs", "NO_NOISE"]


@dataclass(frozen=True)
class Move:
    """One motion of a program: whole motor pulses per wheel, in the spec's wheel order.

    Attributes
    ----------
    pulses : tuple of int
        Signed pulses of each motor (positive rolls the wheel forward).
    label : str
        ``"straight"``, ``"turn"``, ``"circle"``... (informational).
    """

    pulses: tuple
    label: str = ""


@dataclass(frozen=True)
class Program:
    """A commanded run.

    Attributes
    ----------
    name : str
    moves : tuple of Move
    target : ndarray, shape (3,) [m, m, rad]
        Where the run should end, in the frame of the start mark (x along the start heading,
        y to its left; heading change CCW positive, unwrapped: a full circle is 2 pi).
    meta : dict
        Free annotations (``alpha``, ``side_m``, ``direction``...).
    """

    name: str
    moves: tuple
    target: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def total_pulses(self) -> np.ndarray:
        """Signed pulses per wheel over the whole program, shape (n,)."""
        return np.sum([m.pulses for m in self.moves], axis=0)


@dataclass(frozen=True)
class NoiseModel:
    """Random (non-systematic) errors of a simulated run; all 1-sigma, zero mean.

    Attributes
    ----------
    slip : float [1]
        Relative slip of each wheel per control cycle.
    placement_m, placement_rad : float [m], [rad]
        Error of putting the robot on the start mark (per axis, heading).
    tape_m, tape_rad : float [m], [rad]
        Error of measuring the end pose by hand.
    mocap_m, mocap_rad : float [m], [rad]
        Motion-capture noise of the tracked pose.
    """

    slip: float = 0.005
    placement_m: float = 0.005
    placement_rad: float = np.deg2rad(0.2)
    tape_m: float = 0.003
    tape_rad: float = np.deg2rad(0.2)
    mocap_m: float = 0.0005
    mocap_rad: float = 0.0005


#: Every noise source off (the systematic errors alone).
NO_NOISE = NoiseModel(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SimRun:
    """One simulated run.

    Attributes
    ----------
    name : str
    program : Program
    ticks : ndarray, shape (T, n) [pulses]
        Commanded pulses per cycle; row 0 (before the start) is zero.
    dphi : ndarray, shape (T, n) [rad]
        ``ticks`` in nominal wheel radians (``ticks / ticks_per_rad``).
    pose : ndarray, shape (T, 3) [m, m, rad]
        Motion-capture track in the mark frame, heading unwrapped.
    pose_true : ndarray, shape (T, 3)
        The same without measurement noise.
    tape_end : ndarray, shape (3,) [m, m, rad]
        Hand-measured end pose in the mark frame (heading unwrapped).
    dt : float [s]
        Cycle of ``ticks`` and ``pose``.
    """

    name: str
    program: Program
    ticks: np.ndarray = field(repr=False)
    dphi: np.ndarray = field(repr=False)
    pose: np.ndarray = field(repr=False)
    pose_true: np.ndarray = field(repr=False)
    tape_end: np.ndarray
    dt: float


def true_spec(spec: BaseSpec, d_diameter=None, d_wheelbase: float = 0.0) -> BaseSpec:
    """A TRUE spec with hidden errors, built from the nominal one (the nominal is untouched).

    Parameters
    ----------
    spec : BaseSpec
        Nominal differential drive.
    d_diameter : array_like, shape (n,) [m], optional
        Added to each wheel's diameter.
    d_wheelbase : float [m]
        Added to the wheel separation, both wheels moving away from the centre line.

    Returns
    -------
    BaseSpec
    """
    n = spec.n_wheels
    dD = np.zeros(n) if d_diameter is None else np.asarray(d_diameter, dtype=float)
    if dD.shape != (n,):
        raise CalibrationError(f"true_spec: d_diameter needs shape ({n},), got {dD.shape}")
    p = np.array([[w.x, w.y] for w in spec.wheels])
    centre = p.mean(axis=0)
    sep = float(np.linalg.norm(p[0] - p[-1]))
    p = centre + (p - centre) * (sep + d_wheelbase) / sep
    wheels = tuple(replace(w, x=float(p[i, 0]), y=float(p[i, 1]),
                           diameter=float(w.diameter + dD[i])) for i, w in enumerate(spec.wheels))
    return replace(spec, name=f"{spec.name}_true", wheels=wheels)


def _axle(spec: BaseSpec):
    """Axle-frame geometry of a differential drive: (yaw, x_axle, y (2,), radii (2,))."""
    if spec.n_wheels != 2 or any(w.kind != "fixed" for w in spec.wheels):
        raise CalibrationError(f"simulate: needs a differential drive (two fixed wheels), got "
                               f"{spec.n_wheels} wheels {[w.kind for w in spec.wheels]}")
    if spec.ticks_per_rad is None:
        raise CalibrationError(f"simulate: the spec {spec.name!r} has no ticks_per_rad")
    w0, w1 = spec.wheels
    if not np.isclose(w0.yaw, w1.yaw, atol=1e-12):
        raise CalibrationError(f"simulate: wheels of one axle need the same yaw, got {w0.yaw}, {w1.yaw}")
    c, s = np.cos(w0.yaw), np.sin(w0.yaw)
    # wheel positions in the axle frame (u along the rolling direction, n along the axle)
    u = np.array([c * w.x + s * w.y for w in (w0, w1)])
    n = np.array([-s * w.x + c * w.y for w in (w0, w1)])
    if not np.isclose(u[0], u[1], atol=1e-9):
        raise CalibrationError("simulate: the two wheels are not on one axle (they would slip)")
    if np.isclose(n[0], n[1]):
        raise CalibrationError("simulate: the two wheels coincide")
    radii = np.array([w0.diameter, w1.diameter]) / 2.0
    return w0.yaw, float(u[0]), n, radii


def _profile(n_sub: int, ramp: int) -> np.ndarray:
    """Progress u in [0, 1] at the end of each of ``n_sub`` substeps of a trapezoidal speed."""
    ramp = max(1, min(ramp, n_sub // 2))
    speed = np.ones(n_sub)
    up = (np.arange(ramp) + 0.5) / ramp
    speed[:ramp] = up
    speed[n_sub - ramp:] = up[::-1]
    u = np.cumsum(speed)
    return u / u[-1]


def _wheel_steps(program: Program, n_wheels: int, pulse_rate: float, h: float, ramp_s: float,
                 pause_s: float, still_s: float) -> np.ndarray:
    """Cumulative pulse count of each motor at every substep, shape (S + 1, n)."""
    pieces = [np.zeros((int(round(still_s / h)), n_wheels))]
    done = np.zeros(n_wheels)
    for mv in program.moves:
        N = np.asarray(mv.pulses, dtype=float)
        if N.shape != (n_wheels,):
            raise CalibrationError(f"{program.name}: move {mv.label!r} has {N.size} pulse counts, "
                                   f"the robot has {n_wheels} motors")
        top = np.max(np.abs(N))
        if top == 0:
            continue
        ramp = int(round(ramp_s / h))
        n_sub = int(np.ceil(top / (pulse_rate * h))) + ramp
        u = _profile(n_sub, ramp)
        counts = np.sign(N) * np.floor(np.abs(N)[None, :] * u[:, None] + 1e-9)
        pieces.append(done + counts)
        done = done + N
        pieces.append(np.tile(done, (int(round(pause_s / h)), 1)))
    pieces.append(np.tile(done, (int(round(still_s / h)), 1)))
    return np.vstack([np.zeros((1, n_wheels))] + pieces)


def _se2_walk(start: np.ndarray, d_body: np.ndarray) -> np.ndarray:
    """Poses after each body displacement (dx, dy, dtheta) taken as a constant twist, (S+1, 3)."""
    a = d_body[:, 2]
    small = np.abs(a) < 1e-9
    safe = np.where(small, 1.0, a)
    sa = np.where(small, 1.0 - a ** 2 / 6.0, np.sin(a) / safe)
    ca = np.where(small, a / 2.0, (1.0 - np.cos(a)) / safe)
    lx = sa * d_body[:, 0] - ca * d_body[:, 1]
    ly = ca * d_body[:, 0] + sa * d_body[:, 1]
    theta = start[2] + np.concatenate([[0.0], np.cumsum(a)])
    c, s = np.cos(theta[:-1]), np.sin(theta[:-1])
    xy = start[:2] + np.concatenate([[[0.0, 0.0]],
                                     np.cumsum(np.stack([c * lx - s * ly, s * lx + c * ly], 1), 0)])
    return np.column_stack([xy, theta])


def simulate_run(program: Program, truth: BaseSpec, rng: np.random.Generator, *,
                 noise: NoiseModel = NoiseModel(), pulse_rate: float = 1000.0,
                 dt: float = 0.05, substep: float = 1e-3, ramp_s: float = 0.3,
                 pause_s: float = 0.3, still_s: float = 0.5, name: str | None = None,
                 lag_s: float = 0.0) -> SimRun:
    """Drive the TRUE robot through a program (module docstring, steps 1-5).

    Parameters
    ----------
    program : Program
    truth : BaseSpec
        The TRUE differential drive (e.g. :func:`true_spec`); its ``ticks_per_rad`` converts
        pulses to wheel radians.
    rng : numpy.random.Generator
    noise : NoiseModel
    pulse_rate : float [pulses/s]
        Peak pulse rate of the faster motor of a move.
    dt : float [s]
        Control cycle: slip draws, tick counts and motion-capture samples.
    substep : float [s]
        Integration step; ``dt`` must be a whole number of substeps.
    ramp_s, pause_s, still_s : float [s]
        Speed ramp of each move, pause between moves, still time at the start and the end.
    name : str, optional
        Default ``program.name``.
    lag_s : float [s]
        Clock lag of the motion capture behind the ticks: ``pose`` at cycle ``k`` is the track
        at ``k dt - lag_s`` (rounded to a substep, held at the first / last pose; the still time
        at the ends covers lags up to ``still_s``). ``pose_true`` stays on the tick clock.

    Returns
    -------
    SimRun
    """
    yaw, x_axle, y_ax, radii = _axle(truth)
    sub = int(round(dt / substep))
    if sub < 1 or not np.isclose(sub * substep, dt):
        raise CalibrationError(f"simulate: dt = {dt} s is not a whole number of substeps of {substep} s")
    steps = _wheel_steps(program, 2, pulse_rate, substep, ramp_s, pause_s, still_s)
    pad = (-(len(steps) - 1)) % sub                        # whole cycles
    steps = np.vstack([steps, np.tile(steps[-1], (pad, 1))])
    n_cyc = (len(steps) - 1) // sub
    dphi_true = np.diff(steps, axis=0) / truth.ticks_per_rad           # (S, 2) [rad]
    slip = 1.0 + noise.slip * rng.standard_normal((n_cyc, 2))
    ds = radii * dphi_true * np.repeat(slip, sub, axis=0)              # rolled on the floor [m]
    track = y_ax[1] - y_ax[0]
    dth = (ds[:, 0] - ds[:, 1]) / track
    du = (ds[:, 0] * y_ax[1] - ds[:, 1] * y_ax[0]) / track
    dn = -dth * x_axle
    c, s = np.cos(yaw), np.sin(yaw)
    d_body = np.column_stack([c * du - s * dn, s * du + c * dn, dth])
    start = np.array([rng.normal(0.0, noise.placement_m), rng.normal(0.0, noise.placement_m),
                      rng.normal(0.0, noise.placement_rad)])
    walk = _se2_walk(start, d_body)
    pose_true = walk[::sub]
    seen = np.clip(np.arange(0, len(walk), sub) - int(round(lag_s / substep)), 0, len(walk) - 1)
    pose = walk[seen].copy()
    pose[:, :2] += rng.normal(0.0, noise.mocap_m, (len(pose), 2))
    pose[:, 2] += rng.normal(0.0, noise.mocap_rad, len(pose))
    ticks = np.diff(steps[::sub], axis=0, prepend=steps[:1])
    tape = walk[-1] + np.array([rng.normal(0.0, noise.tape_m), rng.normal(0.0, noise.tape_m),
                                rng.normal(0.0, noise.tape_rad)])
    return SimRun(name or program.name, program, ticks, ticks / truth.ticks_per_rad, pose,
                  pose_true, tape, dt)


def simulate_runs(programs, truth: BaseSpec, seed: int, *, noise: NoiseModel = NoiseModel(),
                  **kw) -> list[SimRun]:
    """Simulate several programs with one seeded generator, in order.

    Parameters
    ----------
    programs : sequence of Program
    truth : BaseSpec
    seed : int
        Seed of ``np.random.default_rng``.
    noise : NoiseModel
    **kw
        Passed to :func:`simulate_run`.

    Returns
    -------
    list of SimRun
    """
    rng = np.random.default_rng(seed)
    return [simulate_run(p, truth, rng, noise=noise, **kw) for p in programs]
