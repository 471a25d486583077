"""Hidden-effect tests for bases: simulate a base with a hidden error, the diagnosis must name it.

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

from manipcal.mobile import base as B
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


def _true_geometry(spec, d_diameter=None, d_wheelbase=0.0):
    """True wheel positions (n, 2), yaws (n,), radii (n,), written independently of base.py."""
    p = np.array([[w.x, w.y] for w in spec.wheels])
    L0 = np.linalg.norm(p[0] - p[1]) if len(p) == 2 else np.mean(np.linalg.norm(p, axis=1))
    p = p * (L0 + d_wheelbase) / L0
    D = np.array([w.diameter for w in spec.wheels])
    if d_diameter is not None:
        D = D + d_diameter
    return p, np.array([w.yaw for w in spec.wheels]), D / 2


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
    p, yaw, r = geometry
    h = DT / SUB
    n_cyc = len(twists) // SUB
    tw = twists[: n_cyc * SUB]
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
