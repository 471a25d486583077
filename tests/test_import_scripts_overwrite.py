"""The import scripts never write over a file they did not make without ``--force``, and never
over an input (issue 26, "Inputs lost": the rule the manipcal commands follow).

``scripts/import_ipa.py``, ``scripts/import_mocap.py`` and ``scripts/import_rosbag.py arm``
replaced an existing OUT.csv in silence; ``import_rosbag.py base`` refused any existing session
folder, with no way to replace one (now: a folder it wrote is replaced as a whole, another only
with ``--force``, one holding a bag never).
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _script(name):
    spec = importlib.util.spec_from_file_location(f"_script_{name}", REPO / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def _one_error_line(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for n in needles:
        assert n in err[0], err
    return err[0]


def _precious(path):
    path.write_text("a file the user keeps\n")
    return path.read_bytes()


def test_import_ipa_needs_force_to_replace_a_file_and_never_writes_over_its_input(tmp_path, capsys):
    from test_import_ipa import GOOD_HEADER, GOOD_ROW, write

    main = _script("import_ipa")
    src = write(tmp_path, f"{GOOD_HEADER}\n{GOOD_ROW}\n{GOOD_ROW}\n")
    out = tmp_path / "out.csv"
    before = _precious(out)
    assert main([str(src), str(out)]) == 2
    _one_error_line(capsys, str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main([str(src), str(out), "--force"]) == 0
    assert out.read_text().startswith("q1,") and out.read_text().count("\n") == 3   # header + 2 poses
    src_before = src.read_bytes()
    assert main([str(src), str(src), "--force"]) == 2        # --force never covers an input
    assert src.read_bytes() == src_before
    capsys.readouterr()


def test_import_mocap_needs_force_to_replace_a_file_and_never_writes_over_its_input(tmp_path, capsys):
    from test_import_mocap import frames, joint_log, marker_table

    main = _script("import_mocap")
    joint_log(tmp_path / "joints.csv", np.arange(0.0, 1.0, 0.01))
    t, p = frames()
    marker_table(tmp_path / "markers.csv", t, p)
    out = tmp_path / "points.csv"
    before = _precious(out)
    args = [str(tmp_path / "markers.csv"), str(tmp_path / "joints.csv"), str(out)]
    assert main(args) == 2
    _one_error_line(capsys, str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main(args + ["--force"]) == 0
    assert out.read_text().startswith("q1,") and out.read_text().count("\n") == 1 + len(t)
    joints_before = (tmp_path / "joints.csv").read_bytes()
    assert main(args[:2] + [args[1], "--force"]) == 2
    assert (tmp_path / "joints.csv").read_bytes() == joints_before
    capsys.readouterr()


def test_import_rosbag_arm_needs_force_to_replace_a_file(iiwa, tmp_path, capsys):
    pytest.importorskip("rosbags")
    from test_rosbag import arm_bag_messages, write_bag

    from manipcal.arm.simulate import SimSpec, simulate

    cols, _ = simulate(iiwa, SimSpec(n_poses=5, seed=3))
    bag = write_bag(tmp_path / "cell", arm_bag_messages(iiwa, cols, False))
    main = _script("import_rosbag")
    out = tmp_path / "tracker.csv"
    before = _precious(out)
    assert main(["arm", str(bag), str(out)]) == 2
    _one_error_line(capsys, "import_rosbag.py arm: error: ", str(out), "exists", "--force")
    assert out.read_bytes() == before
    assert main(["arm", str(bag), str(out), "--force"]) == 0
    assert out.read_text().count("\n") == 1 + 5
    capsys.readouterr()


def test_import_rosbag_base_replaces_its_own_session_and_another_folder_only_with_force(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from test_rosbag import base_bag_messages, write_bag
    from test_viz import TPR, true_diff_spec, write_square_session

    from manipcal.io.optiodom import read_session

    original = read_session(write_square_session(tmp_path / "sim", true_diff_spec(), n_runs=2))
    bags = [str(write_bag(tmp_path / f"b{i}", base_bag_messages(r, TPR))) for i, r in enumerate(original.runs)]
    spec_toml = REPO / "mobile" / "robots" / "optiodom_diff.toml"
    main = _script("import_rosbag")
    out = tmp_path / "s" / "990101000001"
    topics = ["--joint-topic", "/wheels/joint_states", "--pose-topic", "/mocap/base"]
    out.mkdir(parents=True)
    keep = _precious(out / "notes.txt")                   # a folder the script did not write
    assert main(["base", *bags, "--spec", str(spec_toml), "--out", str(out), *topics]) == 2
    _one_error_line(capsys, "import_rosbag.py base: error: ", str(out), "--force")
    assert (out / "notes.txt").read_bytes() == keep and sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert main(["base", *bags, "--spec", str(spec_toml), "--out", str(out), *topics, "--force"]) == 0
    assert not (out / "notes.txt").exists() and len(read_session(out).runs) == 2   # replaced as a whole
    # a session the script wrote is replaced without --force, by the new set alone (one run now)
    assert main(["base", bags[0], "--spec", str(spec_toml), "--out", str(out), *topics]) == 0
    assert len(read_session(out).runs) == 1
    assert not any(p.name.endswith("run-02.csv") for p in out.iterdir())
    # a folder holding the spec, or a bag, holds an input: never replaced, even with --force
    spec_dir = tmp_path / "specs"
    spec_dir.mkdir()
    (spec_dir / "mine.toml").write_bytes(spec_toml.read_bytes())
    assert main(["base", bags[0], "--spec", str(spec_dir / "mine.toml"), "--out", str(spec_dir), *topics,
                 "--force"]) == 2
    _one_error_line(capsys, "input --spec", "mine.toml")
    assert (spec_dir / "mine.toml").read_bytes() == spec_toml.read_bytes()
    assert main(["base", bags[0], "--spec", str(spec_toml), "--out", str(Path(bags[0])), *topics, "--force"]) == 2
    _one_error_line(capsys, "input", bags[0])
    assert (Path(bags[0]) / "metadata.yaml").is_file()
