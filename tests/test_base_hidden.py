"""Hidden-effect tests for bases: simulate a base with a hidden error, the diagnosis must name it.

Every base effect of the diagnosis (``manipcal.mobile.diagnose.BASE_EFFECTS``) has one: a wheel
diameter, the wheelbase / centre distance, the common scale, a mounting angle (per omni wheel;
the common crab angle of a differential drive) and the tracked-point offset.

The simulator shares nothing with the calibrator but the spec: it drives the *true* geometry
with a commanded body twist at 1 kHz (50 substeps per 20 Hz cycle), integrates the pose with the
exact constant-twist arc of every substep, gets wheel rates from the inverse kinematics (M. H.
Korayem and T. Bani Rostam, "Design, modelling and experimental analysis of wheeled mobile robots",
IFAC Mechatronic Systems, Sydney, 2004 eq. 3-4: phi_dot_i = u_i . (v + omega z x p_i) / r_i, not the
calibrator's least squares), adds random wheel slip, accumulates wheel angles continuously and
quantises them to whole ticks, and adds motion-capture noise to the ground truth at the 20 Hz
samples.
"""
from __future__ import annotations

import numpy as np
import pytest

from manipcal.mobile import model as B
from manipcal.mobile.diagnose import diagnose
from manipcal.mobile.trace import RunData

SUB = 50          # substeps per cycle: 1 kHz truth against the 20 Hz calibrator
DT = 0.05         # s, the OptiOdom differential cycle
MOCAP_MM = 0.5    # mocap position noise (1 sigma), as the brief states for OptiTrack
MOCAP_RAD = 5e-4  # heading noise: scatter of the still OptiOdom diff samples (~0.5 mrad)
SLIP = 0.002      # random relative wheel slip per cycle (1 sigma), zero mean
FOLDS = 3         # grouped folds of the diagnosis (two runs per fold); keeps the file < 30 s


def _diff_spec():
    return B.BaseSpec("sim_diff", "diff", (B.Wheel("right", 0.0, -0.1, 0.0, 0.084, "fixed"),
                                           B.Wheel("left", 0.0, 0.1, 0.0, 0.084, "fixed")),
                      ticks_per_rad=43.7 * 64 / (2 * np.pi))


def _omni_spec():
    L = 0.195
    ang = np.deg2rad([-60.0, 60.0, 180.0])
    return B.BaseSpec("sim_omni3", "omni3", tuple(
        B.Wheel(f"wheel{i + 1}", L * np.cos(a), L * np.sin(a), a - np.pi / 2, 0.102, "omni")
        for i, a in enumerate(ang)), ticks_per_rad=12 * 1024 / (2 * np.pi))


def _true_geometry(spec, d_diameter=None, d_wheelbase=0.0, d_yaw=None, scale=0.0, ref=(0.0, 0.0)):
    """True wheel positions (n, 2), yaws (n,), radii (n,) and the tracked point (2,) in the
    wheels' frame, written independently of base.py."""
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


def _twists_diff(rng, direction):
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


def _twists_omni(rng, direction):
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


def simulate_run(rng, spec, geometry, twists, name):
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


def simulate(seed, spec, make_twists, n_runs=6, **errors):
    rng = np.random.default_rng(seed)
    geo = _true_geometry(spec, **errors)
    return [simulate_run(rng, spec, geo, make_twists(rng, (-1) ** k), f"sim/run-{k + 1:02d}")
            for k in range(n_runs)]


CASES = {"diff": (_diff_spec, _twists_diff), "omni3": (_omni_spec, _twists_omni)}


@pytest.mark.parametrize("kind", ["diff", "omni3"])
def test_nominal_has_no_finding(kind):
    make_spec, tw = CASES[kind]
    spec = make_spec()
    d = diagnose(simulate(10, spec, tw), spec, n_folds=FOLDS)
    assert d.findings == [], d.findings
    assert d.rejected and all(r["reason"] for r in d.rejected)


@pytest.mark.parametrize("kind", ["diff", "omni3"])
def test_hidden_wheel_diameter(kind):
    make_spec, tw = CASES[kind]
    spec = make_spec()
    rng = np.random.default_rng({"diff": 1, "omni3": 2}[kind])
    wheel = int(rng.integers(1, spec.n_wheels + 1))
    size = rng.choice([-1, 1]) * rng.uniform(0.2e-3, 0.6e-3)   # m, 0.2-0.7 % of the diameter
    dD = np.zeros(spec.n_wheels)
    dD[wheel - 1] = size
    d = diagnose(simulate(20 + wheel, spec, tw, d_diameter=dD), spec, n_folds=FOLDS)
    assert len(d.findings) >= 1, d.rejected
    f = d.findings[0]
    assert (f["effect"], f["wheel"]) == ("wheel_diameter", wheel), d.findings
    # Monte Carlo of this simulator (8 seeds, six runs): the diameter estimate scatters by
    # ~4 um (diff) / ~10 um (omni3) around the truth, almost all from the random slip (without
    # it < 3 um); Fit.std underestimates that ~5x as path residuals are correlated. 40 um is
    # 4 sigma of the worse case (and 7-20 % of the 0.2-0.6 mm effect).
    assert f["value"] == pytest.approx(size, abs=40e-6), (f, size)
    assert len(d.findings) == 1, d.findings


@pytest.mark.parametrize("kind", ["diff", "omni3"])
def test_hidden_wheelbase(kind):
    make_spec, tw = CASES[kind]
    spec = make_spec()
    rng = np.random.default_rng({"diff": 3, "omni3": 4}[kind])
    size = rng.choice([-1, 1]) * rng.uniform(1e-3, 3e-3)       # m, 0.5-1.5 % of L
    d = diagnose(simulate(30, spec, tw, d_wheelbase=size), spec, n_folds=FOLDS)
    assert len(d.findings) >= 1, d.rejected
    f = d.findings[0]
    assert f["effect"] == "wheelbase", d.findings
    # Same Monte Carlo: the wheelbase scatters by ~35 um (diff, heading random walk from the
    # slip) / ~15 um (omni3); 150 um is 4 sigma of the worse case (5-15 % of the effect).
    assert f["value"] == pytest.approx(size, abs=150e-6), (f, size)
    assert len(d.findings) == 1, d.findings


@pytest.mark.parametrize("kind", ["diff", "omni3"])
def test_hidden_scale(kind):
    """All wheels larger by the same factor (tyre pressure, a common radius error)."""
    make_spec, tw = CASES[kind]
    spec = make_spec()
    rng = np.random.default_rng({"diff": 5, "omni3": 6}[kind])
    size = rng.choice([-1, 1]) * rng.uniform(0.004, 0.008)      # 0.4-0.8 % of every radius
    d = diagnose(simulate(40, spec, tw, scale=size), spec, n_folds=FOLDS)
    assert [f["effect"] for f in d.findings] == ["scale"], (d.findings, d.rejected)
    # Monte Carlo of this simulator (diff, seeds 40-45, scale 0.72 %): the estimate scatters by
    # 2.6e-4 around the truth, all from the random slip (without it < 3e-5: the tick
    # quantisation and the 20 Hz midpoint integration); 1e-3 is 4 sigma (12-25 % of the effect)
    assert d.findings[0]["value"] == pytest.approx(size, abs=1e-3), d.findings


def test_hidden_wheel_mount_angle_omni():
    """One omni wheel mounted off its nominal rolling direction."""
    make_spec, tw = CASES["omni3"]
    spec = make_spec()
    rng = np.random.default_rng(7)
    wheel = int(rng.integers(1, 4))
    size = rng.choice([-1, 1]) * rng.uniform(0.015, 0.03)      # rad, 1-2 degrees
    dyaw = np.zeros(3)
    dyaw[wheel - 1] = size
    d = diagnose(simulate(50, spec, tw, d_yaw=dyaw), spec, n_folds=FOLDS)
    assert len(d.findings) >= 1, d.rejected
    f = d.findings[0]
    assert (f["effect"], f["wheel"]) == ("wheel_mount_angle", wheel), d.findings
    # Monte Carlo of this simulator (seeds 50-55, wheel 2 at 20 mrad, the angle alone fitted):
    # the estimate scatters by 1.5e-4 rad (from the slip); 8e-4 is 5 sigma (3-5 % of the effect)
    assert f["value"] == pytest.approx(size, abs=8e-4), (f, size)
    assert len(d.findings) == 1, d.findings


def test_hidden_crab_angle_diff():
    """Both fixed wheels yawed alike: the differential drive crabs against its tracked heading."""
    make_spec, tw = CASES["diff"]
    spec = make_spec()
    size = -0.02                                              # rad, ~1.1 degrees
    d = diagnose(simulate(60, spec, tw, d_yaw=np.full(2, size)), spec, n_folds=FOLDS)
    assert [(f["effect"], f["wheel"]) for f in d.findings] == [("wheel_mount_angle", None)], \
        (d.findings, d.rejected)
    # Monte Carlo (seeds 50-55, -20 mrad, the angle alone fitted): error +0.4 +- 0.55 mrad, the
    # slip's heading walk felt by every later leg; 2 mrad is 3 sigma beyond the mean offset
    # (10 % of the effect)
    assert d.findings[0]["value"] == pytest.approx(size, abs=2e-3), d.findings


@pytest.mark.parametrize("kind", ["diff", "omni3"])
def test_hidden_reference_offset(kind):
    """The motion-capture body sits off the wheels' centre (the OptiOdom omni3 case)."""
    make_spec, tw = CASES[kind]
    spec = make_spec()
    rng = np.random.default_rng({"diff": 8, "omni3": 9}[kind])
    ang = rng.uniform(-np.pi, np.pi)
    ref = 0.03 * np.array([np.cos(ang), np.sin(ang)])          # m, 3 cm (OptiOdom omni3: 4 cm)
    d = diagnose(simulate(70, spec, tw, ref=ref), spec, n_folds=FOLDS)
    assert [f["effect"] for f in d.findings] == ["reference_offset"], (d.findings, d.rejected)
    # every heading change moves the tracked point on a 3 cm circle. Monte Carlo (seeds 50-55,
    # (30, -10) mm, the offset alone fitted): it scatters by 0.13 mm (omni3) / 0.3 mm (diff)
    # per coordinate; 1.5 mm is 5 sigma of the worse case (5 % of the offset)
    np.testing.assert_allclose(d.findings[0]["value"], ref, atol=1.5e-3)
