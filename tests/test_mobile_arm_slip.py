"""A slip of the wheels on the way to a station (issue 28): found, named with its segment, and
modelled so that the later stations are predicted to the noise; never named where there is none.

The simulated slip (manipcal.mobile_arm.simulate, ``MobileTruth.slip``) throws the base half way
along one drive, unseen by the wheels: every later station's odometry is off by one rigid motion
of the room. The session goes through ``calibrate_session_file`` as a user's would.
"""
from __future__ import annotations

import numpy as np
import pytest

from manipcal.core.problem import jacobian_error
from manipcal.mobile_arm.cli import calibrate_session_file, load_mobile_calibration
from manipcal.mobile_arm.diagnosis import fit_mobile
from manipcal.effects.platform import Mount, Slip, odometry_blocks
from manipcal.mobile_arm.model import load_mobile
from manipcal.mobile_arm.problem import MobileArmModel, MobileProblem
from manipcal.mobile_arm.session import find_stations, observations_from_log, read_session_csv, write_session_csv
from manipcal.mobile_arm.simulate import MobileTruth, TRACKER_NOISE_M, observations_of, simulate_session


@pytest.fixture(scope="module")
def tiago():
    return load_mobile("tiago")


def test_slip_jacobian_against_finite_differences(tiago):
    sim = simulate_session(tiago, MobileTruth(), stations=4, poses_per_station=4, seed=1)
    obs = observations_of(tiago, sim)
    k = int(obs.sample[obs.station == 1][0]) - 1
    # two slips (the later one composes with the earlier) and the odometry beside them
    model = MobileArmModel(tiago, (Mount(), *odometry_blocks(tiago.spec), Slip(2, k), Slip(3, k + 2000)))
    z = np.random.default_rng(0).normal(0, 1e-2, len(model.space()))
    # central differences at 1e-7 on metre-sized residuals: round-off ~1e-9 (jacobian_error); 1e-7: a factor 100
    assert jacobian_error(MobileProblem(model, obs), z) < 1e-7


def _calibrate(mm, truth, tmp_path, seed=0, stations=7):
    sim = simulate_session(mm, truth, stations=stations, poses_per_station=20, seed=seed)
    f = tmp_path / "s.csv"
    write_session_csv(f, sim.t, sim.w, sim.q, sim.p_meas)
    return sim, f, calibrate_session_file(f, mm.name, tmp_path / "cal", plots=False, seed=seed)


@pytest.mark.parametrize("name,segment,slip", [("tiago", 4, (0.03, -0.01, 0.02)),        # 30 mm: over SLIP_M
                                               ("tiago", 3, (0.004, 0.002, 0.003)),      # 4 mm: under it
                                               ("iiwa7_omni", 5, (-0.01, 0.015, -0.01))])
def test_a_slip_is_found_named_with_its_segment_and_the_later_stations_predicted(name, segment, slip, tmp_path):
    mm = load_mobile(name)
    sim, f, res = _calibrate(mm, MobileTruth(slip={segment: slip}), tmp_path)
    assert res["named"] == [f"slip@{segment}"] and res["flagged"] == []
    (found,) = res["slips"]
    assert found["segment"] == [segment - 1, segment]
    # recovered to a tenth of a millimetre / milliradian (the noise is 0.01 mm)
    np.testing.assert_allclose([found["dx_mm"], found["dy_mm"], found["dtheta_mrad"]], np.array(slip) * 1e3,
                               atol=0.1)
    assert f"between station {segment - 1} and station {segment}" in (tmp_path / "cal" / "report.md").read_text()
    # held out, each station from the slip on predicted from the others by the calibrated model:
    # the mean error over their rows near the noise floor of the same rows (the truth's own error)
    model, x = load_mobile_calibration(tmp_path / "cal" / "calibration.json")
    session = read_session_csv(f, mm.n_wheels, mm.n_joints)
    obs = observations_from_log(mm, session, find_stations(session))
    err, floor = [], []
    for k in range(segment - 1, int(obs.station.max()) + 1):
        m = obs.station == k
        xk = fit_mobile(model, obs, x, row_weight=(~m).astype(float))   # every parameter of the model refitted
        err.append(np.linalg.norm(model.evaluate(xk, obs, jacobian=False)[0] - obs.p_meas, axis=1)[m])
        floor.append(np.linalg.norm(sim.p_meas[obs.sample[m]] - sim.p_true[obs.sample[m]], axis=1))
    err, floor = np.concatenate(err).mean(), np.concatenate(floor).mean()
    assert floor == pytest.approx(TRACKER_NOISE_M * 1.6, rel=0.15)   # a 3-D normal's mean norm: 1.6 sigma
    # 1.10x: the bound on whole held-out stations
    assert err < 1.10 * floor, (err, floor)


@pytest.mark.parametrize("name,truth", [("tiago", MobileTruth()),
                                        ("tiago", MobileTruth(wheel_diameter={1: 0.001})),
                                        ("iiwa7_omni", MobileTruth(wheelbase=0.004))])
def test_no_slip_is_named_without_one(name, truth, tmp_path):
    mm = load_mobile(name)
    _, _, res = _calibrate(mm, truth, tmp_path, seed=1)
    assert not any(n.startswith("slip") for n in res["named"]) and res["slips"] == []
