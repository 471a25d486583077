"""``manipcal simulate --mobile``, ``calibrate`` and ``predict`` on a session file."""
import json

import numpy as np

from manipcal.__main__ import main
from manipcal.mobile.model import load_spec


def test_simulate_calibrate_predict(tmp_path):
    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--truth", "wheel_diameter@1=0.000985",
                 "--poses", "120", "--n-stations", "6", "--out", str(s)]) == 0
    out = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(out)]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["named"] == ["wheel_diameter@1"]
    # recovered to 1 % of the hidden 0.985 mm (noise 0.01 mm over metres driven: far better)
    assert abs(doc["parameters"]["wheel_diameter1"] - 0.000985) < 1e-5
    assert doc["error_share_mm"]["base odometry"] > 10 * doc["error_share_mm"]["arm"]
    spec = load_spec(out / "base.toml")
    assert abs(spec.diameters[0] - (0.197 + 0.000985)) < 1e-5
    assert "Where the error comes from" in (out / "report.md").read_text()
    # the calibrated URDF holds the tool (nothing of the arm or the mount was named: tool only)
    assert doc["calibrated_urdf"]["folded"] == ["tool"] and (out / "calibrated.urdf").is_file()
    pred = tmp_path / "p.csv"
    assert main(["predict", str(out / "calibration.json"), str(s), "--out", str(pred)]) == 0
    p = np.genfromtxt(pred, delimiter=",", names=True)
    m = np.genfromtxt(s, delimiter=",", names=True)
    ok = np.isfinite(m["x"])
    d = np.sqrt(sum((p[c][ok] - m[c][ok]) ** 2 for c in "xyz"))
    # every measured row predicted within the noise: 0.01 mm per axis, mean distance 0.016 mm
    assert d.mean() < 0.03 and len(p) == len(m)
    # a calibration.json written before the platform effects' own JSON form still loads, to the
    # same model: the effects in the earlier form ({"type": "OdometryBlock", "effect": class name})
    from manipcal.effects import wheels
    from manipcal.mobile_arm.cli import load_mobile_calibration
    earlier = dict(doc)
    earlier["effects"] = []
    for e in doc["effects"]:
        if e.get("type") != "platform":
            earlier["effects"].append(e)
        elif "wheel_effect" in e:
            cls = next(c for c in vars(wheels).values()
                       if isinstance(c, type) and getattr(c, "name", None) == e["wheel_effect"])
            earlier["effects"].append({"type": "OdometryBlock", "effect": cls.__name__, "wheel": e["wheel"]})
        else:
            earlier["effects"].append({"type": {"mount": "Mount", "base_tilt": "BaseTilt"}[e["effect"]]})
    assert any(e["type"] == "OdometryBlock" for e in earlier["effects"])
    old = tmp_path / "earlier.json"
    old.write_text(json.dumps(earlier))
    (m_new, x_new), (m_old, x_old) = load_mobile_calibration(out / "calibration.json"), load_mobile_calibration(old)
    assert [e.name for e in m_old.effects] == [e.name for e in m_new.effects] and np.array_equal(x_old, x_new)


def test_slipping_station_is_flagged_not_lost(tmp_path):
    s = tmp_path / "s.csv"
    assert main(["simulate", "--mobile", "--urdf", "tiago", "--poses", "120", "--n-stations", "6",
                 "--out", str(s)]) == 0
    lines = s.read_text().splitlines()
    head = lines[0].split(",")
    ix = head.index("x")
    # station 4's points 30 mm off: as if the wheels slipped on the way there and back
    from manipcal.mobile_arm.session import find_stations, read_session_csv
    st = find_stations(read_session_csv(s, 2, 8))
    rows = st.sample[st.station == 3]
    for k in rows:
        cells = lines[k + 1].split(",")
        cells[ix] = f"{float(cells[ix]) + 30.0:.5f}"
        lines[k + 1] = ",".join(cells)
    s.write_text("\n".join(lines) + "\n")
    before = s.read_text()
    out = tmp_path / "cal"
    assert main(["calibrate", str(s), "--urdf", "tiago", "--out", str(out)]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    assert [f["station"] for f in doc["flagged_stations"]] == [4]
    assert "slipped" in (out / "report.md").read_text()
    assert s.read_text() == before           # the input is never modified
    assert doc["named"] == []                # a clean robot once the slipping station is out
