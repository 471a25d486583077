"""compensate for a mobile manipulator: a world target and the base's odometry -> arm commands."""
import numpy as np
import pytest

from manipcal.mobile_arm.compensate import compensate_mobile
from manipcal.mobile_arm.model import load_mobile
from manipcal.mobile_arm.scenarios import COMPLIANCE, SHOULDER
from manipcal.mobile_arm.simulate import MobileTruth, simulate_session


@pytest.mark.parametrize("name", ["tiago", "iiwa7_omni"])
def test_commands_put_the_calibrated_point_on_world_targets(name):
    mm = load_mobile(name)
    truth = MobileTruth(wheel_diameter={1: 0.005 * mm.spec.diameters[0]},
                        mount=np.array([2e-3, -1e-3, 1e-3, 2e-3, -2e-3, 1e-3]), base_tilt=(1e-4, 1e-4),
                        compliance={SHOULDER[name]: COMPLIANCE[name]}, geometry_m=2e-4)
    sim = simulate_session(mm, truth, stations=3, poses_per_station=5, seed=3)
    # the base at its third station: the wheel log up to there; targets the points measured there
    rows = np.flatnonzero((sim.station == 2) & np.isfinite(sim.p_true[:, 0]))
    dphi = np.vstack([np.zeros((1, mm.n_wheels)), np.diff(sim.w[: rows[0] + 1], axis=0)])
    targets = sim.p_true[rows]
    rng = np.random.default_rng(0)
    q_near = sim.q[rows] + rng.normal(0, 0.05, sim.q[rows].shape)      # the taught commands, 3 deg off
    q_near = np.clip(q_near, mm.robot.lower, mm.robot.upper)
    comp = compensate_mobile(sim.model, sim.x, targets, dphi, q_near)
    # the whole calibrated model (odometry, tilt, mount, arm) puts its point on the targets (the
    # arm solver's 1 um tolerance; it reaches ~1e-12 m)
    assert np.all(comp.status == "ok") and comp.residual_m.max() < 1e-6
    # the base pose is the odometry's: the actual one (the truth's wheels)
    np.testing.assert_allclose(comp.base_pose[:2], sim.pose[rows[0], :2], atol=1e-9)
    # the tilt moved with the commands: more than one arm solve was needed (the tilt of q_near
    # alone leaves 14-260 um here on the TIAGo)
    assert comp.rounds >= 2


def test_compensate_command_on_a_mobile_calibration(tmp_path):
    from manipcal.__main__ import main
    from manipcal.mobile_arm.cli import load_mobile_calibration
    from manipcal.mobile_arm.compensate import observations_at
    from manipcal.mobile_arm.session import read_session_csv

    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--truth", "wheel_diameter@1=0.000985",
                 "--poses", "60", "--n-stations", "4", "--out", str(s)]) == 0
    cal = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(cal), "--no-plots"]) == 0
    # the base's log up to the middle of station 3 (the calibrated odometry puts it there) and
    # two world targets near the points measured there, with the measured commands to stay near
    lines = s.read_text().splitlines()
    log = read_session_csv(s, 2, 8)
    k = int(np.flatnonzero(log.measured)[40])
    (tmp_path / "wheels.csv").write_text("\n".join(lines[: k + 2]) + "\n")
    head = lines[0].split(",")
    tg = ["x,y,z," + ",".join(f"q{j}" for j in range(1, 9))]
    for dz in (0.0, 5.0):
        c = lines[k + 1].split(",")
        xyz = [float(c[head.index(a)]) for a in "xyz"]
        tg.append(",".join(f"{v:.5f}" for v in (xyz[0], xyz[1], xyz[2] + dz)) + "," +
                  ",".join(c[head.index(f"q{j}")] for j in range(1, 9)))
    (tmp_path / "targets.csv").write_text("\n".join(tg) + "\n")
    out = tmp_path / "cmd.csv"
    assert main(["compensate", str(cal / "calibration.json"), str(tmp_path / "targets.csv"),
                 "--wheels", str(tmp_path / "wheels.csv"), "--out", str(out)]) == 0
    res = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert list(res["status"]) == ["ok", "ok"]
    # the commands put the calibrated model's point on the targets, at the base of the log's end
    model, x = load_mobile_calibration(cal / "calibration.json")
    q = np.column_stack([res[f"q{j}"] for j in range(1, 9)])
    dphi = np.vstack([np.zeros((1, 2)), np.diff(log.w[: k + 1], axis=0)])
    p, _ = model.evaluate(x, observations_at(model, q, dphi), jacobian=False)
    t = np.array([[float(v) for v in row.split(",")[:3]] for row in tg[1:]]) * 1e-3
    assert np.abs(p - t).max() < 1e-6


def test_compensate_mobile_needs_the_wheel_log(tmp_path):
    import json

    from manipcal.__main__ import main
    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps({"kind": "mobile_manipulator", "robot": "tiago", "effects": [], "parameters": {}}))
    (tmp_path / "t.csv").write_text("x,y,z\n1,2,3\n")
    assert main(["compensate", str(cal), str(tmp_path / "t.csv"), "--out", str(tmp_path / "o.csv")]) == 2
