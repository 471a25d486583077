"""Hidden-effect tests for bases: simulate a base with a hidden error, the diagnosis must name it.

Every base effect of the diagnosis (``manipcal.mobile.diagnose.BASE_EFFECTS``) has one: a wheel
diameter, the wheelbase / centre distance, the common scale, a mounting angle (per omni wheel;
the common crab angle of a differential drive) and the tracked-point offset.

The simulator (tests/helpers.py, ``simulate_base``) shares nothing with the calibrator but the
spec: it drives the *true* geometry at 1 kHz with exact arcs, wheel rates from the inverse
kinematics, random slip, whole ticks and motion-capture noise at the 20 Hz samples.
"""
from __future__ import annotations

import numpy as np
import pytest

from manipcal.mobile.diagnose import diagnose

from helpers import sim_diff_spec, sim_omni_spec, simulate_base, twists_diff, twists_omni

FOLDS = 3         # grouped folds of the diagnosis (two runs per fold); keeps the file < 30 s


CASES = {"diff": (sim_diff_spec, twists_diff), "omni3": (sim_omni_spec, twists_omni)}


@pytest.mark.parametrize("kind", ["diff", "omni3"])
def test_nominal_has_no_finding(kind):
    make_spec, tw = CASES[kind]
    spec = make_spec()
    d = diagnose(simulate_base(10, spec, tw), spec, n_folds=FOLDS)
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
    d = diagnose(simulate_base(20 + wheel, spec, tw, d_diameter=dD), spec, n_folds=FOLDS)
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
    d = diagnose(simulate_base(30, spec, tw, d_wheelbase=size), spec, n_folds=FOLDS)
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
    d = diagnose(simulate_base(40, spec, tw, scale=size), spec, n_folds=FOLDS)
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
    d = diagnose(simulate_base(50, spec, tw, d_yaw=dyaw), spec, n_folds=FOLDS)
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
    d = diagnose(simulate_base(60, spec, tw, d_yaw=np.full(2, size)), spec, n_folds=FOLDS)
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
    d = diagnose(simulate_base(70, spec, tw, ref=ref), spec, n_folds=FOLDS)
    assert [f["effect"] for f in d.findings] == ["reference_offset"], (d.findings, d.rejected)
    # every heading change moves the tracked point on a 3 cm circle. Monte Carlo (seeds 50-55,
    # (30, -10) mm, the offset alone fitted): it scatters by 0.13 mm (omni3) / 0.3 mm (diff)
    # per coordinate; 1.5 mm is 5 sigma of the worse case (5 % of the offset)
    np.testing.assert_allclose(d.findings[0]["value"], ref, atol=1.5e-3)
