"""The calibrated URDF of a mobile manipulator: the mount and the arm's geometry folded in."""
import numpy as np
import pytest

from manipcal.mobile_arm.export import write_mobile_urdf
from manipcal.mobile_arm.model import MOBILE_ROBOTS, load_mobile
from manipcal.mobile_arm.problem import MobileArmModel
from manipcal.mobile_arm.simulate import MobileTruth, observations_of, simulate_session


@pytest.mark.parametrize("name", ["tiago", "iiwa7_omni"])
def test_calibrated_urdf_predicts_as_the_calibration(tmp_path, name):
    mm = load_mobile(name)
    truth = MobileTruth(mount=np.array([2e-3, -1e-3, 1.5e-3, 2e-3, -1e-3, 1.5e-3]), geometry_m=3e-4)
    sim = simulate_session(mm, truth, stations=2, poses_per_station=6, seed=1)
    path = tmp_path / "calibrated.urdf"
    info = write_mobile_urdf(sim.model, sim.x, path)
    assert info["folded"][:2] == ["mount", "tool"] and "geometry" in info["folded"]
    # the calibrated URDF, tip at its reflector, with no effect and no tool: the calibration's points
    cal = load_mobile(str(path), tip="reflector", wheels=MOBILE_ROBOTS[name][2])
    obs = observations_of(cal, sim)
    plain = MobileArmModel(cal)
    x = np.concatenate([sim.x[:6], np.zeros(3)])
    p, _ = plain.evaluate(x, obs, jacobian=False)
    # printed with 9+ significant digits (urdf_xml.set_origin): far below the tracker's 0.01 mm
    np.testing.assert_allclose(p, sim.p_true[obs.sample], atol=1e-8)
    # and without the mount folded in, the points are mm off (the test can fail)
    plain_nom = MobileArmModel(load_mobile(name))
    p0, _ = plain_nom.evaluate(np.concatenate([sim.x[:6], sim.x[6:9]]), obs, jacobian=False)
    assert np.abs(p0 - sim.p_true[obs.sample]).max() > 1e-3
