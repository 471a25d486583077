"""calibrated.urdf travels (issue 20): the source URDF with the calibrated joint origins and the
reflector link, nothing else changed, mesh references as the source wrote them (or copied beside
it with ``--copy-meshes``), read by ROS's ``check_urdf`` and by Pinocchio.

Each end-to-end case is one or two CLI runs on geometry alone (~2-4 s each).
"""
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"
IIWA = REPO / "urdf" / "iiwa7.urdf"


def cli(*args):
    return subprocess.run([sys.executable, "-m", "manipcal", *map(str, args)], capture_output=True, text=True,
                          check=True, cwd=REPO)


def parse(path):
    return ET.parse(path, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))).getroot()


def differences(src, cal, where="robot"):
    """Paths where two elements differ (tag, attributes, stripped text, children), recursively;
    the ``<origin>`` of a ``<joint>`` may differ and is listed under ``origins``."""
    out, origins = [], []
    if (src.tag, src.attrib, (src.text or "").strip()) != (cal.tag, cal.attrib, (cal.text or "").strip()):
        out.append(where)
    if len(src) != len(cal):
        return out + [f"{where}: {len(src)} children against {len(cal)}"], origins
    for k, (a, b) in enumerate(zip(src, cal)):
        if a.tag == b.tag == "origin" and src.tag == "joint":
            if a.attrib != b.attrib:
                origins.append(src.get("name"))
            if set(a.attrib) - {"xyz", "rpy"} or set(b.attrib) - {"xyz", "rpy"} or len(a) or len(b):
                out.append(f"{where}/origin")
            continue
        o, g = differences(a, b, f"{where}/{a.tag}[{a.get('name', k)}]")
        out += o
        origins += g
    return out, origins


def compare_with_source(source: Path, calibrated: Path):
    """Differences other than joint origins (list of paths), the joints whose origin changed and
    the elements appended after the source's last one."""
    src, cal = parse(source), parse(calibrated)
    n = len(src)
    head = ET.Element(cal.tag, cal.attrib)
    head.text = cal.text
    head.extend(list(cal)[:n])
    other, origins = differences(src, head)
    return other, origins, list(cal)[n:]


@pytest.fixture(scope="module")
def ur10(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ur10")
    cli("simulate", "--urdf", "ur10", "--tip", "tool0", "--poses", 300, "--out", tmp / "u.csv")
    cli("calibrate", tmp / "u.csv", "--urdf", "ur10", "--tip", "tool0", "--effects", "geometry",
        "--out", tmp / "out", "--no-plots")
    from manipcal.arm.robot import resolve_urdf
    return resolve_urdf("ur10")[0], tmp / "out"


def test_ur10_differs_from_source_only_in_joint_origins_and_reflector(ur10):
    source, out = ur10
    other, origins, added = compare_with_source(source, out / "calibrated.urdf")
    assert other == []
    # the geometry moves the origins of joints 2..6 (error frames 1..5); the last error frame is
    # not identifiable apart from the tool on positions alone and stays zero
    assert origins == ["shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    assert [(e.tag, e.get("name")) for e in added] == [("link", "reflector"), ("joint", "reflector_joint")]
    assert added[1].find("parent").get("link") == "tool0"
    cal = parse(out / "calibrated.urdf")
    # what a yourdfpy round trip lost: the ROS-control elements and the package:// meshes
    assert len(cal.findall("transmission")) == 6 and len(cal.findall("gazebo")) >= 1
    meshes = [m.get("filename") for m in cal.iter("mesh")]
    assert len(meshes) == 14 and all(m.startswith("package://example-robot-data/robots/ur_description/meshes/")
                                     for m in meshes)
    # the changed origins are the calibration: Pinocchio reads the same joints in the same order
    # and puts the reflector where the geometric model does
    import manipcal
    from manipcal.effects import PoseSet
    from manipcal.arm.robot import load_robot

    cal = manipcal.load_calibration(out / "calibration.json")
    back = load_robot(out / "calibrated.urdf", "reflector")
    assert back.joint_names == load_robot("ur10", "tool0").joint_names
    keep = [(e, sl) for e, sl in zip(cal.model.effects, cal.model.effect_slices())
            if e.name in ("geometry", "joint_offset")]
    x_geo = np.concatenate([cal.x[: cal.model.head_size]] + [cal.x[sl] for _, sl in keep])
    geo_model = cal.model.with_effects([e for e, _ in keep])
    q = np.random.default_rng(0).uniform(back.lower, back.upper, (20, back.n_joints))
    p_model, _ = geo_model.evaluate(x_geo, PoseSet(q=q, station=np.zeros(20, dtype=int)),
                                    jacobian=False, frame="base")
    # repr-printed origins are exact doubles; the xyz/rpy round trip and the 8-frame chain add a
    # few 1e-16 m per frame: 1e-9 m is the bound, as in tests/test_cli.py
    np.testing.assert_allclose(back.tip_positions(q), p_model, atol=1e-9)




def check_urdf_command():
    """Debian's check_urdf (liburdfdom-tools), else any on PATH (cmeel's urdfdom: the same parser)."""
    return "/usr/bin/check_urdf" if Path("/usr/bin/check_urdf").is_file() else shutil.which("check_urdf")


def test_check_urdf_parses_the_calibrated_urdf(ur10):
    """ROS's parser reads the edited XML (prolog, comments, gazebo plugins kept) with the reflector
    on tool0."""
    exe = check_urdf_command()
    if exe is None:
        pytest.skip("check_urdf is not installed (Debian: apt-get install liburdfdom-tools)")
    _, out = ur10
    res = subprocess.run([exe, str(out / "calibrated.urdf")], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Successfully Parsed XML" in res.stdout
    assert "child(1):  reflector" in res.stdout  # the reflector hangs on tool0


def iiwa_with_meshes(tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the iiwa URDF whose link 1 names meshes four ways: two absolute paths with the
    same file name in different folders, a package:// URI and a path relative to the URDF."""
    meshes = tmp_path / "cad"
    for sub in ("visual", "collision"):
        (meshes / sub).mkdir(parents=True)
        (meshes / sub / "link1.stl").write_text(f"solid {sub}\nendsolid {sub}\n")
    text = IIWA.read_text()
    anchor = '<link name="iiwa_link_1">'
    assert text.count(anchor) == 1
    extra = (f'\n    <visual><geometry><mesh filename="{meshes}/visual/link1.stl"/></geometry></visual>'
             f'\n    <collision><geometry><mesh filename="{meshes}/collision/link1.stl"/></geometry></collision>'
             '\n    <visual><geometry><mesh filename="package://iiwa_description/meshes/link1.dae"/></geometry></visual>'
             '\n    <visual><geometry><mesh filename="meshes/link1.dae"/></geometry></visual>')
    urdf = tmp_path / "src" / "iiwa7_meshes.urdf"
    urdf.parent.mkdir()
    urdf.write_text(text.replace(anchor, anchor + extra))
    return urdf, meshes


def mesh_names(path):
    return [m.get("filename") for m in parse(path).iter("mesh")]


def test_absolute_meshes_kept_with_a_warning(tmp_path):
    urdf, meshes = iiwa_with_meshes(tmp_path)
    res = cli("calibrate", EXAMPLE, "--urdf", urdf, "--tip", "flange", "--effects", "geometry", "--out", tmp_path / "o", "--no-plots")
    assert "warning: " in res.stdout and "keeps 2 absolute mesh path(s)" in res.stdout
    assert "--copy-meshes" in res.stdout
    assert mesh_names(tmp_path / "o" / "calibrated.urdf") == mesh_names(urdf)
    assert not (tmp_path / "o" / "meshes").exists()
    other, origins, added = compare_with_source(urdf, tmp_path / "o" / "calibrated.urdf")
    assert other == [] and len(origins) >= 6 and len(added) == 2


def test_copy_meshes_writes_them_beside_the_urdf(tmp_path):
    urdf, meshes = iiwa_with_meshes(tmp_path)
    out = tmp_path / "o"
    for _ in range(2):  # a second run replaces the meshes/ folder of the first
        res = cli("calibrate", EXAMPLE, "--urdf", urdf, "--tip", "flange", "--effects", "geometry", "--out", out, "--no-plots",
                  "--copy-meshes")
        assert "warning" not in res.stdout
        assert "calibrated.urdf, meshes/ (2 files)" in res.stdout
        names = mesh_names(out / "calibrated.urdf")
        # the absolute ones now relative to the output (the layout under their common folder kept);
        # package:// and relative references as the source wrote them
        assert names == ["meshes/visual/link1.stl", "meshes/collision/link1.stl",
                         "package://iiwa_description/meshes/link1.dae", "meshes/link1.dae"]
        for sub in ("visual", "collision"):
            assert (out / "meshes" / sub / "link1.stl").read_bytes() == (meshes / sub / "link1.stl").read_bytes()
        # no temporary leftovers; the one hidden file is the marker naming the set
        assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".manipcal-output.json"]
    # only the mesh references differ from the source besides the origins and the reflector
    src, cal = parse(urdf), parse(out / "calibrated.urdf")
    for m in cal.iter("mesh"):
        if m.get("filename").startswith("meshes/visual/") or m.get("filename").startswith("meshes/collision/"):
            m.set("filename", str(meshes / m.get("filename")[len("meshes/"):]))
    fixed = tmp_path / "fixed.urdf"
    ET.ElementTree(cal).write(fixed)
    other, _, _ = compare_with_source(urdf, fixed)
    assert other == []
