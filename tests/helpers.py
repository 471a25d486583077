"""Helpers shared by several test modules (test modules never import each other).

pytest puts this folder on ``sys.path`` itself (its default ``prepend`` import mode, for the
rootdir's ``conftest.py``), so a test imports them as ``from helpers import ...``. Fixtures
built on them are in ``conftest.py``. Plain functions and constants only; nothing here is a test.
"""
from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import manipcal
from manipcal.mobile import model as B
from manipcal.mobile.trace import RunData

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- scripts

def checkout_env(**extra) -> dict:
    """This environment for a child process, the checkout first on ``PYTHONPATH``: a script run
    by its path then imports the ``manipcal`` under test, not another installed copy."""
    path = os.pathsep.join([str(REPO)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return {**os.environ, "PYTHONPATH": path, **extra}


def run_script(name: str, *args, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python scripts/NAME ARGS`` in a child process (:func:`checkout_env`), output captured."""
    return subprocess.run([sys.executable, str(REPO / "scripts" / name), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=checkout_env())


def load_script(name: str):
    """The module of ``scripts/NAME`` loaded from its path (importlib: no ``sys.path`` change),
    its ``__main__`` block not run."""
    path = REPO / "scripts" / name
    spec = importlib.util.spec_from_file_location(f"script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------- arm inspection

def synthetic_inspection(n=40, seed=0, planted=7, planted_mm=3.0):
    """An ArmInspection of the iiwa: nominal errors ~0.3 mm, one pose (``planted``) off by ``planted_mm``."""
    from manipcal.viz import arm as viz   # here: helpers is imported by tests that need no viewer

    rng = np.random.default_rng(seed)
    robot = manipcal.load_robot("iiwa7")
    q = rng.uniform(0.8 * robot.lower, 0.8 * robot.upper, size=(n, robot.n_joints))
    measured = robot.tip_positions(q)
    nominal = measured + rng.normal(0, 0.3e-3, size=(n, 3))
    direction = np.array([0.0, 0.6, 0.8])
    nominal[planted] = measured[planted] + planted_mm * 1e-3 * direction
    calibrated = measured + rng.normal(0, 0.02e-3, size=(n, 3))
    split = np.where(np.arange(n) % 4 == 0, "test", "train")
    return viz.ArmInspection(robot=robot, q=q, station=np.full(n, "0"), measured=measured, nominal=nominal,
                             calibrated=calibrated, split=split, title="synthetic")


# --------------------------------------------------------------------------- browser screenshots

def orange_pixels(img: np.ndarray) -> int:
    """Pixels of the iiwa URDF's orange rgba(1.0, 0.42, 0.04) under any shading: a bright red
    channel with green at 0.2-0.6 of it and almost no blue. None of the overlays (viridis, the
    crimson and blue point colours, the sky background) falls in this range."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((r > 120) & (g > 0.2 * r) & (g < 0.6 * r) & (b < 0.35 * r)))


# --------------------------------------------------------------------------- OptiOdom sessions

TPR = 43.7 * 64 / (2 * np.pi)   # OptiOdom diff: gear 43.7, 64 counts per motor turn


def write_square_session(folder: Path, true_spec: B.BaseSpec, n_runs=4, side=0.75, seed=0) -> Path:
    """A simulated OptiOdom diff square session: wheel rotations of a CW/CCW square, the ticks
    rounded, and ground truth from the *true* spec (the metadata says 84 mm, 84 mm, 200 mm)."""
    rng = np.random.default_rng(seed)
    sid = "990101000000"
    d = folder / sid
    d.mkdir(parents=True)
    (d / f"{sid}_metadata.csv").write_text(f"type,diff\nngear,43.7\nencRes,64\nLi,0.2\nDi,0.084,0.084\n"
                                           f"N,{n_runs}\nL,{side}\n")
    r = true_spec.diameters / 2
    for k in range(n_runs):
        turn = 1 if k % 2 else -1
        legs = []
        for _ in range(4):
            s = np.full(60, side / 60)                                   # forward, 60 samples
            legs.append(np.stack([s / r[0], s / r[1]], axis=1))
            a = np.full(30, turn * (np.pi / 2) / 30) * true_spec.wheelbase / 2   # on the spot
            legs.append(np.stack([-a / r[0], a / r[1]], axis=1))          # right back, left forward: CCW
        dphi_cmd = np.concatenate([np.zeros((1, 2))] + legs) * (1 + rng.normal(0, 1e-3, size=(1, 2)))
        ticks = np.round(np.cumsum(dphi_cmd, axis=0) * TPR)
        ticks = np.diff(ticks, axis=0, prepend=0.0)
        pose = B.odometry(true_spec, np.zeros(len(B.param_space(true_spec))), ticks / TPR, np.zeros(3))
        t = 0.05 * np.arange(len(ticks))
        rows = np.column_stack([t, pose, ticks])
        np.savetxt(d / f"{sid}_run-{k + 1:02d}.csv", rows, delimiter=",", fmt="%.9g")
    return d


def true_diff_spec() -> B.BaseSpec:
    """The true geometry of :func:`write_square_session`'s base: wheels 83.6 / 84.1 mm (right,
    left), 202.4 mm apart; the session's metadata says 84 / 84 / 200 mm."""
    return B.BaseSpec("true", "diff", (B.Wheel("right", 0.0, -0.1012, 0.0, 0.0836, "fixed"),
                                       B.Wheel("left", 0.0, 0.1012, 0.0, 0.0841, "fixed")), TPR)


# --------------------------------------------------------------------------- an independent base simulator
# The simulator shares nothing with the calibrator but the spec: it drives the *true* geometry
# with a commanded body twist at 1 kHz (50 substeps per 20 Hz cycle), integrates the pose with the
# exact constant-twist arc of every substep, gets wheel rates from the inverse kinematics (M. H.
# Korayem and T. Bani Rostam, "Design, modelling and experimental analysis of wheeled mobile robots",
# IFAC Mechatronic Systems, Sydney, 2004 eq. 3-4: phi_dot_i = u_i . (v + omega z x p_i) / r_i, not the
# calibrator's least squares), adds random wheel slip, accumulates wheel angles continuously and
# quantises them to whole ticks, and adds motion-capture noise to the ground truth at the 20 Hz
# samples. (tests/test_base_hidden.py, test_base_evidence.py, test_base_tuning.py)

SUB = 50          # substeps per cycle: 1 kHz truth against the 20 Hz calibrator
DT = 0.05         # s, the OptiOdom differential cycle
MOCAP_MM = 0.5    # mocap position noise (1 sigma), as the brief states for OptiTrack
MOCAP_RAD = 5e-4  # heading noise: scatter of the still OptiOdom diff samples (~0.5 mrad)
SLIP = 0.002      # random relative wheel slip per cycle (1 sigma), zero mean


def sim_diff_spec() -> B.BaseSpec:
    """The simulated differential drive: OptiOdom's wheels (84 mm, 200 mm apart, 43.7:1 gear, 64 counts)."""
    return B.BaseSpec("sim_diff", "diff", (B.Wheel("right", 0.0, -0.1, 0.0, 0.084, "fixed"),
                                           B.Wheel("left", 0.0, 0.1, 0.0, 0.084, "fixed")),
                      ticks_per_rad=43.7 * 64 / (2 * np.pi))


def sim_omni_spec() -> B.BaseSpec:
    """The simulated three-wheel omni base: 102 mm wheels at 195 mm from the centre, 120 deg apart."""
    L = 0.195
    ang = np.deg2rad([-60.0, 60.0, 180.0])
    return B.BaseSpec("sim_omni3", "omni3", tuple(
        B.Wheel(f"wheel{i + 1}", L * np.cos(a), L * np.sin(a), a - np.pi / 2, 0.102, "omni")
        for i, a in enumerate(ang)), ticks_per_rad=12 * 1024 / (2 * np.pi))


def true_base_geometry(spec, d_diameter=None, d_wheelbase=0.0, d_yaw=None, scale=0.0, ref=(0.0, 0.0)):
    """True wheel positions (n, 2), yaws (n,), radii (n,) and the tracked point (2,) in the
    wheels' frame, written independently of :mod:`manipcal.mobile.model`."""
    p = np.array([[w.x, w.y] for w in spec.wheels])
    L0 = np.linalg.norm(p[0] - p[1]) if len(p) == 2 else np.mean(np.linalg.norm(p, axis=1))
    p = p * (L0 + d_wheelbase) / L0
    D = np.array([w.diameter for w in spec.wheels])
    if d_diameter is not None:
        D = D + d_diameter
    yaw = np.array([w.yaw for w in spec.wheels])
    if d_yaw is not None:
        yaw = yaw + d_yaw
    return p, yaw, D / 2 * (1.0 + scale), np.asarray(ref, dtype=float)


def twists_diff(rng, direction):
    """Square of 1 m with spot turns (direction +1 CCW, -1 CW), then a circle; (N, 3) at 1 kHz."""
    seg = [np.zeros((SUB * 10, 3))]  # 0.5 s still at the start, as the real runs
    v, w = 0.3 * rng.uniform(0.9, 1.1), 1.0 * rng.uniform(0.9, 1.1)
    for _ in range(4):
        seg.append(np.tile([v, 0.0, 0.0], (int(1.0 / v / DT * SUB), 1)))
        seg.append(np.tile([0.0, 0.0, direction * w], (int(np.pi / 2 / w / DT * SUB), 1)))
    seg.append(np.tile([0.25, 0.0, direction * 0.6], (int(2 * np.pi / 0.6 / DT * SUB), 1)))
    tw = np.vstack(seg)
    # smooth the steps (about 0.2 s ramps) so that accelerations look like a real controller's
    k = np.ones(200) / 200
    return np.stack([np.convolve(tw[:, j], k, mode="same") for j in range(3)], axis=1)


def twists_omni(rng, direction):
    """Square of 1 m by pure translations (heading kept), a spin and a translating turn."""
    seg = [np.zeros((SUB * 10, 3))]
    v = 0.25 * rng.uniform(0.9, 1.1)
    for ang in np.arange(4) * direction * np.pi / 2:
        seg.append(np.tile([v * np.cos(ang), v * np.sin(ang), 0.0], (int(1.0 / v / DT * SUB), 1)))
    seg.append(np.tile([0.0, 0.0, direction * 1.2], (int(2 * np.pi / 1.2 / DT * SUB), 1)))
    seg.append(np.tile([0.2, 0.1, direction * 0.5], (int(2 * np.pi / 0.5 / DT * SUB), 1)))
    tw = np.vstack(seg)
    k = np.ones(200) / 200
    return np.stack([np.convolve(tw[:, j], k, mode="same") for j in range(3)], axis=1)


def simulate_base_run(rng, spec, geometry, twists, name):
    """One run: 20 Hz ticks from the true geometry and noisy ground truth."""
    p, yaw, r, ref = geometry
    h = DT / SUB
    n_cyc = len(twists) // SUB
    tw = twists[: n_cyc * SUB].copy()
    if all(w.kind == "fixed" for w in spec.wheels):
        # fixed wheels yawed alike by c (a crab angle) can only roll along (cos c, sin c) of the
        # tracked body frame: the commanded forward speed is turned by c
        crab = float(np.mean(yaw - np.array([w.yaw for w in spec.wheels])))
        v = tw[:, 0].copy()
        tw[:, 0], tw[:, 1] = v * np.cos(crab), v * np.sin(crab)
    # true pose, exact arc per substep
    th0 = rng.uniform(-np.pi, np.pi)
    start = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), th0])
    dth = tw[:, 2] * h
    th = start[2] + np.concatenate([[0.0], np.cumsum(dth)])
    small = np.abs(dth) < 1e-12
    a = np.where(small, 1.0, np.sin(dth) / np.where(small, 1.0, dth))
    b = np.where(small, 0.0, (1 - np.cos(dth)) / np.where(small, 1.0, dth))
    lx = (a * tw[:, 0] - b * tw[:, 1]) * h
    ly = (b * tw[:, 0] + a * tw[:, 1]) * h
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    xy = start[:2] + np.concatenate([[[0.0, 0.0]], np.cumsum(np.stack([c * lx - s * ly,
                                                                      s * lx + c * ly], 1), 0)])
    # wheel rates by inverse kinematics, random slip per cycle
    u = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    contact_v = tw[:, None, :2] + tw[:, None, 2:3] * np.stack([-p[:, 1], p[:, 0]], 1)[None]
    rate = np.einsum("tnk,nk->tn", contact_v, u) / r
    slip = 1.0 + SLIP * rng.standard_normal((n_cyc, len(r)))
    rate = rate * np.repeat(slip, SUB, axis=0)
    phi = np.concatenate([np.zeros((1, len(r))), np.cumsum(rate * h, axis=0)])[::SUB]
    ticks = np.diff(np.floor(phi * spec.ticks_per_rad + 0.5), axis=0, prepend=0.0)
    ticks[0] = 0.0
    pose = np.column_stack([xy[::SUB], th[::SUB]])
    # the motion capture tracks a point at ref in the wheels' frame, not the wheels' centre
    cs, sn = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    pose[:, 0] += cs * ref[0] - sn * ref[1]
    pose[:, 1] += sn * ref[0] + cs * ref[1]
    pose[:, :2] += rng.normal(0.0, MOCAP_MM * 1e-3, (len(pose), 2))
    pose[:, 2] += rng.normal(0.0, MOCAP_RAD, len(pose))
    return RunData(name, ticks / spec.ticks_per_rad, pose)


def simulate_base(seed, spec, make_twists, n_runs=6, **errors) -> list:
    """``n_runs`` simulated runs (:class:`manipcal.mobile.trace.RunData`) of ``spec`` with the
    hidden ``errors`` (:func:`true_base_geometry`'s keywords), driven alternately CW and CCW
    along ``make_twists`` (:func:`twists_diff`, :func:`twists_omni`)."""
    rng = np.random.default_rng(seed)
    geo = true_base_geometry(spec, **errors)
    return [simulate_base_run(rng, spec, geo, make_twists(rng, (-1) ** k), f"sim/run-{k + 1:02d}")
            for k in range(n_runs)]


# --------------------------------------------------------------------------- measurement files

#: Marker offsets in the Tiago tip frame [m] (a non-planar 4-marker body) and the tip link.
MARKERS = np.array([[0.0, 0.0, 0.08], [0.05, 0.0, 0.10], [0.0, 0.05, 0.10], [-0.04, -0.03, 0.12]])
TIAGO_TIP = "wrist_ft_tool_link"


def write_points(path, q, pts_m) -> None:
    """A marker file: columns q1..qn [rad] and x1, y1, z1, ... [mm] of each marker (``pts_m``
    (N, K, 3) [m]; a NaN point is an empty cell: a hidden marker)."""
    K = pts_m.shape[1]
    header = [f"q{j + 1}" for j in range(q.shape[1])] + [f"{c}{k + 1}" for k in range(K) for c in "xyz"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for qk, pk in zip(q, pts_m * 1e3):
            w.writerow([repr(float(v)) for v in qk] + ["" if np.isnan(v) else f"{v:.6f}" for v in pk.ravel()])


def odometry_runs(spec, x_true, n_runs: int = 4, seed: int = 0, noise: float = 2e-4):
    """Runs of a wheeled base whose ground truth is the odometry at ``x_true`` plus motion-capture
    noise ``noise`` [m] (the plumbing of the trace problem, not the simulator: that is
    :func:`simulate_base`). Returns ``(runs, truths)``: the ``RunData`` list and each run's
    noise-free poses (n, 3) [m, m, rad]."""
    import numpy as np

    from manipcal.mobile import model as B
    from manipcal.mobile import trace as T

    rng = np.random.default_rng(seed)
    runs, truths = [], []
    for k in range(n_runs):
        rate = np.repeat(rng.normal(0.0, 1.0, (12, spec.n_wheels)), 25, axis=0) * 0.2
        dphi = np.vstack([np.zeros((5, spec.n_wheels)), rate])
        start = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)])
        pose = B.odometry(spec, x_true, dphi, start)
        truths.append(pose.copy())
        pose[:, :2] += rng.normal(0.0, noise, (len(pose), 2))
        pose[:5] = start       # still at the start, as real runs (start_pose averages these)
        runs.append(T.RunData(f"sim/run-{k + 1:02d}", dphi, pose))
    return runs, truths


# --- the import scripts' overwrite tests (issue 26) ---------------------------------------

def script_main(name):
    """The ``main`` of ``scripts/NAME.py``, loaded from its path."""
    spec = importlib.util.spec_from_file_location(f"_script_{name}", Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def one_error_line(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for n in needles:
        assert n in err[0], err
    return err[0]


def precious_file(path):
    path.write_text("a file the user keeps\n")
    return path.read_bytes()


def offsets_and_sag_model(robot, n: int = 600, seed: int = 0):
    """An arm model with every joint's offset and joint 2's compliance (stiffness and mass part),
    orientations on, on ``n`` random poses within +-2.5 rad: ``(model, poses, x)``, ``x`` the
    first 18 parameters drawn at 0.1 mm / mrad, the rest zero (the scale and reuse tests)."""
    from manipcal.arm.model import ArmModel
    from manipcal.effects import Compliance, JointOffset, PoseSet

    rng = np.random.default_rng(seed)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    q = rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5), (n, robot.n_joints))
    poses = PoseSet(q=q, station=np.zeros(n, dtype=int))
    effects = [JointOffset(j) for j in range(1, robot.n_joints + 1)]
    effects += [Compliance(2).prepare(robot, poses), Compliance(2, "mass").prepare(robot, poses)]
    model = ArmModel(robot, ("A",), tuple(effects), orientation=True)
    return model, poses, rng.normal(0.0, 1e-4, len(model.space())) * (np.arange(len(model.space())) < 18)
