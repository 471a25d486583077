"""Run FIGAROH's geometric calibration on one data set, for a side-by-side benchmark.

FIGAROH (PyPI ``figaroh``) is an optional peer, installed in its own virtual environment
(see ``benchmarks/FIGAROH.md``); of manipcal this file takes only ``CalibrationError``
(from ``manipcal/errors.py``, read by path in the FIGAROH venv), and manipcal never imports it. Run it with the interpreter that has FIGAROH::

    /tmp/figaroh-venv/bin/python -m benchmarks.figaroh_compare --npz IN.npz --json OUT.json

``IN.npz`` holds ``urdf_path`` (str), ``tip_frame`` (str), ``q_train`` (N, n) [rad],
``p_train`` (N, 3) [m] (measured marker positions in the measurement frame), ``q_test``,
``p_test`` and ``mode`` (``full_params`` or ``joint_offset``). The driver writes the
configuration and CSV files FIGAROH reads into a temporary folder, runs FIGAROH's own
pipeline (``BaseCalibration.initialize`` for its parameter selection, ``solve`` for its
Levenberg-Marquardt), predicts the test poses with ``calc_updated_fkm`` and the fitted
parameter vector, and writes ``OUT.json``::

    {"tool": "figaroh", "version", "mode", "n_params", "train_rms_mm", "test_mean_mm",
     "test_max_mm", "fit_wall_s", "status": "ok" | "failed", "error", "note", ...}

Error figures are 3-D distances between predicted and measured positions:
``train_rms_mm`` = sqrt(mean_i |e_i|^2) over the training poses, ``test_mean_mm`` and
``test_max_mm`` the mean and the maximum of |e_i| over the test poses.

``--simulate OUT.npz`` instead writes such an input from a URDF whose revolute joint
origins it perturbs (a few mm / mrad), seen from a random measurement frame through a
marker offset from the tip, with Gaussian noise: the end-to-end check of the driver.
That part needs only numpy and pinocchio, so manipcal's environment can run it too.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import os
import sys
import tempfile
import time
import traceback
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MODES = ("full_params", "joint_offset")
REQUIRED_KEYS = ("urdf_path", "tip_frame", "q_train", "p_train", "q_test", "p_test", "mode")
# FIGAROH names the measured position columns x1, y1, z1 (marker 1) in its CSV layout.
POSITION_COLUMNS = ("x1", "y1", "z1")


def _calibration_error_type():
    """manipcal's ``CalibrationError``, read from its file when manipcal is not installed.

    The FIGAROH venv has no manipcal; ``manipcal/errors.py`` has no imports, so it is
    loaded on its own there (not through ``manipcal/__init__``, which may pull in the rest).
    """
    try:
        from manipcal.errors import CalibrationError
    except ImportError:
        pass
    else:
        return CalibrationError
    path = REPO / "manipcal" / "errors.py"
    if path.is_file():
        spec = importlib.util.spec_from_file_location("_manipcal_errors", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.CalibrationError

    class CalibrationError(ValueError):  # the repository is always there; belt and braces
        """Bad input (stand-in for manipcal.errors.CalibrationError)."""

    return CalibrationError


CalibrationError = _calibration_error_type()


# ---------------------------------------------------------------------------------------
# Input


def read_inputs(npz_path):
    """Read and check a benchmark input file.

    Parameters
    ----------
    npz_path : str or Path
        ``.npz`` with the keys listed in the module docstring.

    Returns
    -------
    dict
        ``urdf_path`` (str), ``tip_frame`` (str), ``mode`` (str), ``q_train`` (N, n) [rad],
        ``p_train`` (N, 3) [m], ``q_test`` (M, n) [rad], ``p_test`` (M, 3) [m], float64.

    Raises
    ------
    CalibrationError
        A key is missing, an array has the wrong shape or non-finite entries, the mode is
        unknown, the URDF does not exist, has no frame ``tip_frame``, or is not a chain of
        1-dof joints with one column of ``q`` each. The message names the file and the key.
    """
    npz_path = Path(npz_path)
    try:
        raw = np.load(npz_path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise CalibrationError(f"{npz_path}: cannot read as .npz ({exc})") from exc
    missing = [k for k in REQUIRED_KEYS if k not in raw.files]
    if missing:
        raise CalibrationError(f"{npz_path}: missing key(s) {missing}; expected {list(REQUIRED_KEYS)}")
    out = {k: str(raw[k]) for k in ("urdf_path", "tip_frame", "mode")}
    if out["mode"] not in MODES:
        raise CalibrationError(f"{npz_path}: key 'mode' is {out['mode']!r}; expected one of {MODES}")
    if not Path(out["urdf_path"]).is_file():
        raise CalibrationError(f"{npz_path}: key 'urdf_path' names {out['urdf_path']}, which does not exist")
    for split in ("train", "test"):
        q = np.asarray(raw[f"q_{split}"], dtype=float)
        p = np.asarray(raw[f"p_{split}"], dtype=float)
        if q.ndim != 2:
            raise CalibrationError(f"{npz_path}: key 'q_{split}' expected shape (N, n), got {q.shape}")
        if p.shape != (q.shape[0], 3):
            raise CalibrationError(
                f"{npz_path}: key 'p_{split}' expected shape ({q.shape[0]}, 3) [m], got {p.shape}"
            )
        for key, arr in ((f"q_{split}", q), (f"p_{split}", p)):
            bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
            if bad.size:
                raise CalibrationError(f"{npz_path}: key '{key}' row {bad[0] + 1} is not finite")
        out[f"q_{split}"], out[f"p_{split}"] = q, p
    if out["q_train"].shape[1] != out["q_test"].shape[1]:
        raise CalibrationError(
            f"{npz_path}: 'q_train' has {out['q_train'].shape[1]} joints, 'q_test' {out['q_test'].shape[1]}"
        )
    _check_model(npz_path, out)
    return out


def _check_model(npz_path, inputs):
    """The URDF has the tip frame and one 1-dof joint per column of ``q`` (pinocchio only)."""
    import pinocchio as pin

    try:
        model = pin.buildModelFromUrdf(inputs["urdf_path"])
    except (RuntimeError, ValueError) as exc:
        raise CalibrationError(f"{npz_path}: key 'urdf_path': pinocchio cannot read it ({exc})") from exc
    n = inputs["q_train"].shape[1]
    if model.nq != n or any(model.joints[j].nq != 1 for j in range(1, model.njoints)):
        raise CalibrationError(
            f"{npz_path}: key 'q_train' has {n} columns; {inputs['urdf_path']} has nq={model.nq} "
            f"over {model.njoints - 1} joints; expected one column per 1-dof joint")
    if not model.existFrame(inputs["tip_frame"]):
        raise CalibrationError(
            f"{npz_path}: key 'tip_frame' is {inputs['tip_frame']!r}, not a frame of {inputs['urdf_path']}")


def _atomic_write_text(path, text):
    """Write ``text`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def strip_geometry(urdf_in, urdf_out):
    """Copy a URDF without its ``<visual>`` and ``<collision>`` elements.

    Kinematic calibration needs no meshes, and FIGAROH's ``Robot`` loads the geometry
    (``RobotWrapper.initFromURDF``), which fails on ``package://`` meshes it cannot
    resolve. The joints, links and inertias are copied unchanged.

    Parameters
    ----------
    urdf_in, urdf_out : str or Path
        Input URDF (not modified) and the mesh-free copy to write.
    """
    tree = ET.parse(urdf_in)
    for link in tree.getroot().iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    tree.write(urdf_out)


# ---------------------------------------------------------------------------------------
# FIGAROH run


def _config_yaml(model, tip_frame, mode, train_csv, test_csv, outlier_threshold_m, estimation):
    """FIGAROH's unified configuration (1.0 schema) for one position-only marker."""
    joints = [model.names[j] for j in range(1, model.njoints)]
    threshold = "null" if outlier_threshold_m is None else repr(float(outlier_threshold_m))
    return f"""# Written by manipcal benchmarks/figaroh_compare.py; FIGAROH unified config format.
robot:
  name: "{model.name or 'robot'}"
  properties:
    joints:
      active_joints: {json.dumps(joints)}
tasks:
  calibration:
    enabled: true
    type: kinematic_calibration
    parameters:
      calibration_level: "{mode}"
      include_non_geometric: false
      outlier_threshold: {threshold}
      random_seed: 0
      estimation:
        method: "{estimation}"
    kinematics:
      base_frame: "universe"
      tool_frame: "{tip_frame}"
    measurements:
      markers:
        - name: "marker"
          measurable_dof: [true, true, true, false, false, false]
      poses:
        base_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        tool_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    data:
      source_file: {json.dumps(str(train_csv))}
      validation_data_file: {json.dumps(str(test_csv))}
      number_of_samples: 0
"""


def _write_csv(path, joint_names, q, p):
    """FIGAROH's calibration CSV: x1, y1, z1 [m], then one column per joint [rad]."""
    header = ",".join(POSITION_COLUMNS + tuple(joint_names))
    table = np.column_stack([p, q])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")


def _position_errors(model, data, x, q, calib_config, p_measured, calc_updated_fkm):
    """Distances [m], shape (N,), between FIGAROH's predicted and measured positions."""
    config = dict(calib_config, NbSample=len(q))
    predicted = calc_updated_fkm(model, data, np.asarray(x), q, config).reshape(3, len(q)).T
    return np.linalg.norm(predicted - p_measured, axis=1)


def identifiable_candidates(calib):
    """FIGAROH's data-level count of identifiable parameters, over every candidate.

    The candidates are the base frame, every joint parameter of the calibration level and
    the marker position; the columns of FIGAROH's ``measurement_jacobian`` at the training
    postures go through its
    ``select_identifiable_parameters`` (unit columns, residual tolerance 1e-4).

    Parameters
    ----------
    calib : figaroh.calibration.BaseCalibration
        An initialised calibrator (data loaded).

    Returns
    -------
    list of str
        The identifiable candidates, in candidate order.
    """
    from figaroh.calibration.calibration_tools import (
        measurement_jacobian,
        select_identifiable_parameters,
    )
    from figaroh.calibration.estimation import joint_candidates
    from figaroh.calibration.parameter import BASE_TPL, EE_TPL

    cfg = calib.calib_config
    frames = list(BASE_TPL) + [f"{e}_1" for e in EE_TPL[:3]]
    names = frames[:6] + joint_candidates(calib.model, cfg) + frames[6:]
    # nominal joints, frames at FIGAROH's closed-form guess: the point its own
    # eliminate_absorbed_parameters uses
    guess = calib.initial_frame_guess()
    values = np.array([guess.get(n, 0.0) for n in names])
    J = measurement_jacobian(calib.model, calib.data, values, calib.q_measured,
                             dict(cfg, param_name=names))
    kept, _ = select_identifiable_parameters(J, names, frames)
    return kept


def run_figaroh(inputs, estimation="excitation", outlier_threshold_m=None, workdir=None):
    """Calibrate with FIGAROH and score the test poses.

    Parameters
    ----------
    inputs : dict
        As returned by :func:`read_inputs`.
    estimation : str
        FIGAROH's parameter selection (``parameters.estimation.method``). ``excitation``
        (the driver's default): identifiable columns of FIGAROH's full measurement
        Jacobian on the training postures, then backward elimination of poorly excited
        ones. ``structural`` (FIGAROH's own default): base parameters of the tip-frame
        origin's regressor at random postures, whose first six names are then overwritten
        by the base frame and the marker appended; with an unknown base and an offset
        marker it loses identifiable parameters (see ``benchmarks/FIGAROH.md``). Also
        ``map``, ``map_cv``, ``cv_subset``.
    outlier_threshold_m : float or None
        FIGAROH's outlier rejection (``parameters.outlier_threshold``, metres of 3-D
        error, refits up to 3 times without the worse poses). ``None`` (default) turns it
        off, so every training pose is fitted, as the other tools of the benchmark do.
    workdir : str or Path or None
        Folder for the files FIGAROH reads; a temporary folder when ``None``.

    Returns
    -------
    dict
        The JSON record (see the module docstring), ``status`` ``"ok"`` or ``"failed"``;
        on failure ``stage`` and ``error`` say which step raised and why.
    """
    result = {"tool": "figaroh", "version": None, "mode": inputs["mode"], "status": "failed",
              "estimation": estimation,
              "n_train": int(len(inputs["q_train"])), "n_test": int(len(inputs["q_test"]))}
    notes = []
    stage = "import figaroh"
    with contextlib.ExitStack() as stack:
        if workdir is None:
            workdir = stack.enter_context(tempfile.TemporaryDirectory(prefix="figaroh_"))
        workdir = Path(workdir)
        figaroh_log = io.StringIO()
        try:
            import warnings

            import pinocchio as pin

            with warnings.catch_warnings():
                # ndcurves re-registers a boost converter on import (harmless RuntimeWarning)
                warnings.simplefilter("ignore", RuntimeWarning)
                import figaroh
                from figaroh.calibration import BaseCalibration
                from figaroh.calibration.calibration_tools import calc_updated_fkm
                from figaroh.tools.load_robot import load_robot
            result["version"] = figaroh.__version__
            result["pinocchio_version"] = pin.__version__

            stage = "load robot"
            urdf = workdir / "robot_no_meshes.urdf"
            strip_geometry(inputs["urdf_path"], urdf)
            notes.append("URDF copied without <visual>/<collision>: FIGAROH's Robot loads "
                         "meshes and fails on unresolvable package:// paths; kinematics unchanged")
            robot = load_robot(str(urdf), load_by_urdf=True)
            model = robot.model
            # columns of q follow the configuration vector (pinocchio's idx_q order)
            joint_names = [model.names[j] for j in sorted(range(1, model.njoints),
                                                           key=lambda j: model.joints[j].idx_q)]

            stage = "write config"
            train_csv, test_csv = workdir / "train.csv", workdir / "test.csv"
            _write_csv(train_csv, joint_names, inputs["q_train"], inputs["p_train"])
            _write_csv(test_csv, joint_names, inputs["q_test"], inputs["p_test"])
            config = workdir / "calibration.yaml"
            config.write_text(_config_yaml(model, inputs["tip_frame"], inputs["mode"],
                                           train_csv, test_csv, outlier_threshold_m, estimation))
            notes.append("FIGAROH reads only a YAML config and CSV files: both written to a "
                         "temporary folder (unified 1.0 schema, position-only marker)")

            class _PositionCalibration(BaseCalibration):
                """World-frame position residuals [m], unweighted (one measured point)."""

                def cost_function(self, var):
                    estimated = calc_updated_fkm(self.model, self.data, var, self.q_measured,
                                                 self.calib_config)
                    return self._compute_logmap_residuals(self.PEE_measured, estimated,
                                                          position_frame="world")

            stage = "initialize (parameter selection)"
            start = time.perf_counter()
            with contextlib.redirect_stdout(figaroh_log):
                calib = _PositionCalibration(robot, str(config))
                cfg = calib.calib_config
                # FIGAROH 1.0.2's config parser never sets these two keys, yet
                # create_param_list reads them; every FIGAROH example sets them by hand.
                cfg["known_baseframe"] = False
                cfg["known_tipframe"] = False
                notes.append("calib_config['known_baseframe'/'known_tipframe'] = False set by "
                             "hand: FIGAROH 1.0.2's YAML parser does not set them (as in its examples)")
                calib.initialize()
                select_s = time.perf_counter() - start
                stage = "solve (Levenberg-Marquardt)"
                fit = calib.solve(method="lm", max_iterations=3, outlier_threshold=outlier_threshold_m,
                                  enable_logging=False, plotting=False, save_results=False)
            fit_s = time.perf_counter() - start
            if outlier_threshold_m is None:
                notes.append("FIGAROH's outlier rejection off (parameters.outlier_threshold: null)")

            stage = "predict"
            x = np.asarray(calib.var_)
            names = list(cfg["param_name"])
            e_train = _position_errors(calib.model, calib.data, x, calib.q_measured, cfg,
                                       inputs["p_train"], calc_updated_fkm)
            # every joint is active and 1-dof, so q is FIGAROH's full configuration
            e_test = _position_errors(calib.model, calib.data, x, inputs["q_test"], cfg,
                                      inputs["p_test"], calc_updated_fkm)
            # before calibration: nominal joints, base and marker at FIGAROH's closed-form guess
            guess = calib.initial_frame_guess()
            x_nominal = np.array([guess.get(n, 0.0) for n in names])
            e_nominal = _position_errors(calib.model, calib.data, x_nominal, inputs["q_test"], cfg,
                                         inputs["p_test"], calc_updated_fkm)
            validation = calib.results_data.get("validation_metrics") or {}
            stage = "identifiability check"
            identifiable = identifiable_candidates(calib)
            # add_base_name overwrites the first six structural names with base_*; only
            # the first joint's placement is equivalent to the base frame
            first = model.names[cfg["actJoint_idx"][0]]
            overwritten = [n for n in cfg.get("base_frame_row_names", [])
                           if not n.endswith("_" + first)]
            if overwritten:
                notes.append(f"FIGAROH's add_base_name overwrote {overwritten} with base-frame "
                             "parameters: they are not estimated")
            missed = len(identifiable) - len(names)
            removed = [n for n, _ in (cfg.get("estimation_report") or {}).get("removal_order", [])]
            if missed > 0:
                if estimation == "structural":
                    why = (": it takes base parameters of the tip-frame origin's regressor, so "
                           "rotations that only move an offset marker are dropped; --estimation "
                           "excitation keeps them")
                elif removed:
                    why = f" ({removed} removed as poorly excited for their prior sizes)"
                else:
                    why = ""
                notes.append(
                    f"FIGAROH's '{estimation}' selection kept {len(names)} parameters where its own "
                    f"measurement Jacobian on these postures has {len(identifiable)} identifiable "
                    f"directions{why}")
            result.update({
                "status": "ok" if fit.success else "failed",
                "n_params": len(names),
                "train_rms_mm": float(np.sqrt(np.mean(e_train ** 2)) * 1e3),
                "test_mean_mm": float(np.mean(e_test) * 1e3),
                "test_max_mm": float(np.max(e_test) * 1e3),
                "test_rms_mm": float(np.sqrt(np.mean(e_test ** 2)) * 1e3),
                "fit_wall_s": fit_s,
                "select_wall_s": select_s,
                "lm_nfev": int(fit.nfev),
                "lm_message": str(fit.message),
                "excluded_train_poses": [int(i) for i in calib.outlier_indices],
                # FIGAROH's own held-out figure (same test CSV, its validation code)
                "figaroh_validation_rmse_mm": validation.get("pos_rmse_calibrated_mm"),
                "test_mean_nominal_mm": float(np.mean(e_nominal) * 1e3),
                "param_names": names,
                "param_values": [float(v) for v in x],
                "absorbed_params": list(cfg.get("absorbed_param_name", [])),
                "n_identifiable": len(identifiable),
                "overwritten_by_base": overwritten,
                "excitation_removed": removed,
            })
            if not fit.success:
                result["error"] = f"scipy least_squares did not converge: {fit.message}"
        except Exception as exc:  # the point of the driver: say which step failed and why
            result["stage"] = stage
            result["error"] = f"{type(exc).__name__}: {exc}"
            result["traceback_tail"] = traceback.format_exc().strip().splitlines()[-6:]
        log = figaroh_log.getvalue().strip().splitlines()
        if log:
            result["figaroh_stdout_tail"] = log[-12:]
    result["note"] = "; ".join(notes)
    return result


# ---------------------------------------------------------------------------------------
# Simulation (numpy + pinocchio only)


def perturb_urdf(urdf_in, urdf_out, rng, translation_m=3e-3, rotation_rad=3e-3, kind="placement"):
    """Write a copy of a URDF whose revolute/prismatic joint origins are perturbed.

    Parameters
    ----------
    urdf_in, urdf_out : str or Path
        Nominal URDF (not modified) and the perturbed copy to write.
    rng : numpy.random.Generator
        Source of the perturbations.
    translation_m : float
        Standard deviation of each origin ``xyz`` change [m] (``kind="placement"``).
    rotation_rad : float
        Standard deviation of each origin ``rpy`` change, or of the joint-angle offset
        for ``kind="joint_offset"`` [rad].
    kind : {"placement", "joint_offset"}
        ``placement``: all six origin coordinates change; ``joint_offset``: the origin
        only turns about the joint axis (a zero error of the joint angle).

    Returns
    -------
    dict
        Joint name -> (dxyz [m], drpy [rad]) applied to the origin.
    """
    import pinocchio as pin

    if kind not in ("placement", "joint_offset"):
        raise CalibrationError(f"perturbation kind {kind!r}; expected 'placement' or 'joint_offset'")
    tree = ET.parse(urdf_in)
    applied = {}
    for joint in tree.getroot().iter("joint"):
        if joint.get("type") not in ("revolute", "continuous", "prismatic"):
            continue
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in origin.get("rpy", "0 0 0").split()])
        if kind == "placement":
            dxyz, drpy = rng.normal(0.0, translation_m, 3), rng.normal(0.0, rotation_rad, 3)
        else:
            axis_el = joint.find("axis")
            axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None
                                                 else "1 0 0").split()])
            if joint.get("type") == "prismatic":
                continue
            turned = pin.rpy.rpyToMatrix(rpy) @ pin.exp3(rng.normal(0.0, rotation_rad)
                                                           * axis / np.linalg.norm(axis))
            dxyz, drpy = np.zeros(3), pin.rpy.matrixToRpy(turned) - rpy
        origin.set("xyz", " ".join(f"{v:.17g}" for v in xyz + dxyz))
        origin.set("rpy", " ".join(f"{v:.17g}" for v in rpy + drpy))
        applied[joint.get("name")] = (dxyz, drpy)
    tree.write(urdf_out)
    return applied


def simulate_measurements(true_urdf, tip_frame, q, base_in_world, marker_in_tip, noise_m, rng):
    """Marker positions [m], shape (N, 3), measured in the world (tracker) frame.

    ``p_i = base_in_world * tip_in_base(q_i) * marker_in_tip + noise``, the chain taken from
    ``true_urdf``; ``base_in_world`` is a 4x4 homogeneous matrix, ``marker_in_tip`` (3,) [m],
    ``noise_m`` the standard deviation of each coordinate.
    """
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(true_urdf))
    data = model.createData()
    frame = model.getFrameId(tip_frame)
    base_in_world = pin.SE3(np.asarray(base_in_world))
    out = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        out[i] = base_in_world.act(data.oMf[frame].act(np.asarray(marker_in_tip)))
    return out + rng.normal(0.0, noise_m, out.shape)


def simulate_benchmark(urdf_path, tip_frame, out_npz, mode="full_params", n_train=300, n_test=300,
                       noise_m=1e-5, seed=0, translation_m=3e-3, rotation_rad=3e-3,
                       kind="placement"):
    """Write a benchmark input from a perturbed copy of ``urdf_path``.

    The revolute joint origins get N(0, ``translation_m``) and N(0, ``rotation_rad``)
    changes (``kind="placement"``) or only N(0, ``rotation_rad``) turns about their axes
    (``kind="joint_offset"``, see :func:`perturb_urdf`), the measurement frame a random placement (uniform rotation, translation
    within 1 m), the marker a random offset from ``tip_frame`` (within 0.1 m), each
    coordinate N(0, ``noise_m``) noise; joint angles uniform within the limits, clipped
    to [-pi, pi]. The npz keeps the nominal ``urdf_path``; the truth is stored alongside
    (``true_urdf``, ``true_base_in_world``, ``true_marker_in_tip``, ``noise_m``).

    Returns
    -------
    Path
        ``out_npz``.
    """
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    out_npz = Path(out_npz)
    true_urdf = out_npz.with_suffix(".true.urdf")
    perturb_urdf(urdf_path, true_urdf, rng, translation_m, rotation_rad, kind)
    model = pin.buildModelFromUrdf(str(urdf_path))
    lower = np.maximum(model.lowerPositionLimit, -np.pi)
    upper = np.minimum(model.upperPositionLimit, np.pi)
    q = rng.uniform(lower, upper, (n_train + n_test, model.nq))
    axis_angle = rng.normal(size=3)
    base_in_world = pin.SE3(pin.exp3(axis_angle / np.linalg.norm(axis_angle) * rng.uniform(0, np.pi)),
                            rng.uniform(-1.0, 1.0, 3)).homogeneous
    marker_in_tip = rng.uniform(-0.1, 0.1, 3)
    p = simulate_measurements(true_urdf, tip_frame, q, base_in_world, marker_in_tip, noise_m, rng)
    buffer = io.BytesIO()
    np.savez(buffer, urdf_path=str(urdf_path), tip_frame=tip_frame, mode=mode,
             q_train=q[:n_train], p_train=p[:n_train], q_test=q[n_train:], p_test=p[n_train:],
             true_urdf=str(true_urdf), true_base_in_world=base_in_world,
             true_marker_in_tip=marker_in_tip, noise_m=noise_m, seed=seed, perturbation=kind)
    fd, tmp = tempfile.mkstemp(dir=out_npz.parent, prefix=f".{out_npz.name}.", suffix=".tmp")
    with os.fdopen(fd, "wb") as handle:
        handle.write(buffer.getvalue())
    os.replace(tmp, out_npz)
    return out_npz


def default_ur10_urdf():
    """Path of example-robot-data's ``ur10_robot.urdf`` in this interpreter's site-packages."""
    import site

    for folder in site.getsitepackages():
        path = (Path(folder) / "cmeel.prefix/share/example-robot-data/robots/ur_description"
                / "urdf/ur10_robot.urdf")
        if path.is_file():
            return path
    raise CalibrationError("example-robot-data's ur10_robot.urdf not found in site-packages")


# ---------------------------------------------------------------------------------------
# Command line


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--npz", help="benchmark input (.npz)")
    parser.add_argument("--json", help="where to write the result (.json)")
    parser.add_argument("--estimation", default="excitation",
                        choices=("structural", "excitation", "map", "map_cv", "cv_subset"),
                        help="FIGAROH's parameter selection (default excitation; FIGAROH's own "
                             "default, structural, loses parameters here: see FIGAROH.md)")
    parser.add_argument("--outlier-threshold-mm", type=float, default=None,
                        help="turn FIGAROH's outlier rejection on at this 3-D error [mm]")
    parser.add_argument("--simulate", metavar="OUT.npz",
                        help="write a simulated UR10 input instead of calibrating")
    parser.add_argument("--urdf", help="nominal URDF for --simulate (default: example-robot-data UR10)")
    parser.add_argument("--tip-frame", default="tool0")
    parser.add_argument("--mode", choices=MODES, default="full_params")
    parser.add_argument("--n-train", type=int, default=300)
    parser.add_argument("--n-test", type=int, default=300)
    parser.add_argument("--noise-mm", type=float, default=0.01)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--perturbation", choices=("placement", "joint_offset"), default="placement",
                        help="--simulate: perturb whole joint origins or only joint-angle zeros")
    args = parser.parse_args(argv)

    if args.simulate:
        urdf = Path(args.urdf) if args.urdf else default_ur10_urdf()
        out = simulate_benchmark(urdf, args.tip_frame, args.simulate, args.mode, args.n_train,
                                 args.n_test, args.noise_mm * 1e-3, args.seed,
                                 kind=args.perturbation)
        print(f"wrote {out}")
        return 0
    if not (args.npz and args.json):
        parser.error("--npz and --json are required (or --simulate OUT.npz)")
    try:
        inputs = read_inputs(args.npz)
    except CalibrationError as exc:
        result = {"tool": "figaroh", "version": None, "mode": None, "status": "failed",
                  "stage": "read input", "error": f"CalibrationError: {exc}", "note": ""}
    else:
        threshold = None if args.outlier_threshold_mm is None else args.outlier_threshold_mm * 1e-3
        result = run_figaroh(inputs, estimation=args.estimation, outlier_threshold_m=threshold)
    _atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    keys = ("status", "version", "mode", "n_params", "train_rms_mm", "test_mean_mm", "test_max_mm",
            "fit_wall_s", "error")
    print(json.dumps({k: result.get(k) for k in keys if k in result}))
    return 0 if result["status"] == "ok" else 1


if __name__ == "__main__":
    sys.exit(main())
