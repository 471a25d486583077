"""The FIGAROH benchmark driver (benchmarks/figaroh_compare.py).

FIGAROH lives in its own virtual environment, never in manipcal's: the end-to-end tests run
the driver with that interpreter (``$FIGAROH_PYTHON``, else ``/tmp/figaroh-venv/bin/python``)
and skip when no interpreter with ``figaroh`` is found. The input checks and the simulator
need only numpy and pinocchio and always run.
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

REPO = Path(__file__).resolve().parents[1]
DRIVER = REPO / "benchmarks" / "figaroh_compare.py"

spec = importlib.util.spec_from_file_location("figaroh_compare", DRIVER)
fc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fc)

NOISE_M = 1e-5  # 0.01 mm per coordinate, the brief's tracker noise
# Mean 3-D distance of N(0, s^2 I3) noise: s * sqrt(8 / pi); a perfect model's test mean.
NOISE_FLOOR_MEAN_MM = NOISE_M * np.sqrt(8 / np.pi) * 1e3


def _figaroh_python():
    """An interpreter that imports figaroh: ``$FIGAROH_PYTHON`` alone when set."""
    if os.environ.get("FIGAROH_PYTHON"):
        candidates = [os.environ["FIGAROH_PYTHON"]]
    else:
        candidates = ["/tmp/figaroh-venv/bin/python", sys.executable]
    for exe in candidates:
        # find_spec, not import: importing figaroh takes seconds
        probe = "import importlib.util, sys; sys.exit(importlib.util.find_spec('figaroh') is None)"
        if Path(exe).is_file() and subprocess.run([exe, "-c", probe], capture_output=True).returncode == 0:
            return exe
    return None


def _ur10_urdf():
    try:
        return fc.default_ur10_urdf()
    except fc.CalibrationError:
        pytest.skip("example-robot-data's ur10_robot.urdf is not installed")


@pytest.fixture(scope="module")
def figaroh_python():
    exe = _figaroh_python()
    if exe is None:
        pytest.skip("figaroh is not installed (see benchmarks/FIGAROH.md)")
    return exe


def _run(exe, npz, out_json, *extra):
    proc = subprocess.run([exe, str(DRIVER), "--npz", str(npz), "--json", str(out_json), *extra],
                          capture_output=True, text=True, timeout=120)
    return proc, json.loads(Path(out_json).read_text())


# ---------------------------------------------------------------------------------------
# Without FIGAROH


def _valid_npz(tmp_path, **override):
    arrays = dict(urdf_path=str(_ur10_urdf()), tip_frame="tool0", mode="full_params",
                  q_train=np.zeros((5, 6)), p_train=np.zeros((5, 3)),
                  q_test=np.zeros((4, 6)), p_test=np.zeros((4, 3)))
    arrays.update(override)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    path = tmp_path / "in.npz"
    np.savez(path, **arrays)
    return path


def test_read_inputs_accepts_a_well_formed_file(tmp_path):
    inputs = fc.read_inputs(_valid_npz(tmp_path))
    assert inputs["q_train"].shape == (5, 6) and inputs["p_test"].shape == (4, 3)
    assert inputs["mode"] == "full_params" and inputs["tip_frame"] == "tool0"


def test_read_inputs_names_a_missing_key(tmp_path):
    with pytest.raises(fc.CalibrationError, match=r"missing key\(s\) \['p_test'\]"):
        fc.read_inputs(_valid_npz(tmp_path, p_test=None))


def test_read_inputs_rejects_positions_of_the_wrong_shape(tmp_path):
    with pytest.raises(fc.CalibrationError, match=r"'p_train' expected shape \(5, 3\) \[m\], got \(5, 2\)"):
        fc.read_inputs(_valid_npz(tmp_path, p_train=np.zeros((5, 2))))


def test_read_inputs_names_the_first_non_finite_row(tmp_path):
    q = np.zeros((5, 6))
    q[3, 2] = np.nan
    with pytest.raises(fc.CalibrationError, match=r"'q_train' row 4 is not finite"):
        fc.read_inputs(_valid_npz(tmp_path, q_train=q))


def test_read_inputs_rejects_an_unknown_mode(tmp_path):
    with pytest.raises(fc.CalibrationError, match="'mode' is 'dh'"):
        fc.read_inputs(_valid_npz(tmp_path, mode="dh"))


def test_read_inputs_rejects_an_unknown_tip_frame(tmp_path):
    with pytest.raises(fc.CalibrationError, match="'tip_frame' is 'no_such_frame', not a frame"):
        fc.read_inputs(_valid_npz(tmp_path, tip_frame="no_such_frame"))


def test_read_inputs_rejects_a_joint_count_that_does_not_match_the_urdf(tmp_path):
    with pytest.raises(fc.CalibrationError, match="'q_train' has 5 columns; .* nq=6"):
        fc.read_inputs(_valid_npz(tmp_path, q_train=np.zeros((5, 5)), q_test=np.zeros((4, 5))))


def test_joint_offset_perturbation_only_turns_each_origin_about_its_axis(tmp_path):
    urdf = _ur10_urdf()
    fc.perturb_urdf(urdf, tmp_path / "t.urdf", np.random.default_rng(3), kind="joint_offset")
    nominal, true = pin.buildModelFromUrdf(str(urdf)), pin.buildModelFromUrdf(str(tmp_path / "t.urdf"))
    turns = []
    for j in range(1, nominal.njoints):
        delta = nominal.jointPlacements[j].actInv(true.jointPlacements[j])
        axis = {"RX": 0, "RY": 1, "RZ": 2}[nominal.joints[j].shortname()[-2:]]
        w = pin.log3(delta.rotation)
        # 1e-12: rpy <-> matrix round trip in double precision
        np.testing.assert_allclose(delta.translation, 0.0, atol=1e-12)
        np.testing.assert_allclose(np.delete(w, axis), 0.0, atol=1e-12)
        turns.append(w[axis])
    # six N(0, 3 mrad) draws: some must be far from zero, or nothing was perturbed
    assert np.max(np.abs(turns)) > 1e-3


def test_simulated_positions_come_from_the_true_chain(tmp_path):
    npz = fc.simulate_benchmark(_ur10_urdf(), "tool0", tmp_path / "sim.npz", n_train=20, n_test=10,
                                noise_m=0.0, seed=4)
    sim = np.load(npz)
    again = fc.simulate_measurements(str(sim["true_urdf"]), "tool0", sim["q_test"],
                                     sim["true_base_in_world"], sim["true_marker_in_tip"], 0.0,
                                     np.random.default_rng(0))
    np.testing.assert_allclose(again, sim["p_test"], atol=1e-12)  # same computation, no noise
    nominal = fc.simulate_measurements(str(sim["urdf_path"]), "tool0", sim["q_test"],
                                       sim["true_base_in_world"], sim["true_marker_in_tip"], 0.0,
                                       np.random.default_rng(0))
    # 3 mm / 3 mrad origin errors over a 1.3 m arm move the marker by millimetres
    assert np.mean(np.linalg.norm(nominal - sim["p_test"], axis=1)) > 1e-3


# ---------------------------------------------------------------------------------------
# With FIGAROH (its own interpreter)


@pytest.fixture(scope="module")
def placement_npz(tmp_path_factory):
    folder = tmp_path_factory.mktemp("figaroh")
    return fc.simulate_benchmark(_ur10_urdf(), "tool0", folder / "placement.npz", "full_params",
                                 n_train=80, n_test=60, noise_m=NOISE_M, seed=0)


def test_full_params_reaches_the_noise_floor(figaroh_python, placement_npz, tmp_path):
    proc, out = _run(figaroh_python, placement_npz, tmp_path / "out.json")
    assert proc.returncode == 0, out.get("error")
    assert out["estimation"] == "excitation"  # the driver's default
    assert out["status"] == "ok" and out["tool"] == "figaroh" and out["version"]
    # 6 base + 18 joint + 3 marker: 4 per revolute joint + 6 base - 3 unseen tool rotations
    assert out["n_params"] == out["n_identifiable"] == 27
    # calibration must matter: the nominal chain is off by millimetres (3 mm / 3 mrad errors)
    assert out["test_mean_nominal_mm"] > 1.0
    # 1.5x the perfect-model mean: 27 parameters from 240 coordinates inflate the test error
    # by ~6 %, and the mean of 60 distances fluctuates by ~5 % (their spread is 0.42 x mean)
    assert out["test_mean_mm"] < 1.5 * NOISE_FLOOR_MEAN_MM
    # our prediction path and FIGAROH's own validation code agree (same FK, same data)
    assert out["figaroh_validation_rmse_mm"] == pytest.approx(out["test_rms_mm"], rel=1e-9)


def test_figaroh_default_structural_selection_loses_identifiable_parameters(figaroh_python,
                                                                           placement_npz, tmp_path):
    proc, out = _run(figaroh_python, placement_npz, tmp_path / "out.json", "--estimation", "structural")
    assert proc.returncode == 0, out.get("error")
    assert out["estimation"] == "structural"
    # which ones it loses depends on the pivoting of a QR at NbSample random postures
    # (25 kept at 300 poses, 24 at 120); that it loses some does not
    assert out["n_params"] < out["n_identifiable"] == 27
    assert "--estimation excitation keeps them" in out["note"]
    # the two missing directions leave a systematic error well above the noise floor
    assert out["test_mean_mm"] > 2 * NOISE_FLOOR_MEAN_MM


def test_joint_offset_model_recovers_joint_angle_zeros(figaroh_python, tmp_path):
    npz = fc.simulate_benchmark(_ur10_urdf(), "tool0", tmp_path / "jo.npz", "joint_offset",
                                n_train=60, n_test=60, noise_m=NOISE_M, seed=1, kind="joint_offset")
    proc, out = _run(figaroh_python, npz, tmp_path / "out.json")
    assert proc.returncode == 0, out.get("error")
    # 6 base + 4 joint offsets + 3 marker: the first offset is base yaw, the last one the marker
    assert out["n_params"] == 13
    assert "offsetRZ_wrist_2_joint" in out["param_names"]
    assert out["test_mean_mm"] < 1.5 * NOISE_FLOOR_MEAN_MM  # same margin as full_params


def test_bad_input_gives_a_failed_record_naming_the_step(figaroh_python, tmp_path):
    npz = _valid_npz(tmp_path, mode="dh")
    proc, out = _run(figaroh_python, npz, tmp_path / "out.json")
    assert proc.returncode == 1
    assert out["status"] == "failed" and out["stage"] == "read input"
    assert "'mode' is 'dh'" in out["error"]


