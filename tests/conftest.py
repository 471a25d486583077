"""Shared fixtures (shared plain helpers: helpers.py). Tests that read ../shared skip cleanly when it is absent."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def iiwa():
    from manipcal.arm.robot import load_robot
    return load_robot("iiwa7")


@pytest.fixture(scope="session")
def shared_data():
    path = SHARED / "data"
    if not path.is_dir():
        pytest.skip(f"{path} is absent: real-data tests skipped")
    return path


#: Committed OptiOdom slices (tests/data/README.md, made by tests/data/make_optiodom_slices.py).
OPTIODOM_SLICES = REPO / "tests" / "data" / "optiodom"


def expand_optiodom_slices(dst: Path) -> Path:
    """Expand the committed slices (gzip run files) into ``dst`` in the OptiOdom layout.

    Returns ``dst``, which then holds ``diff/square/ID/ID_metadata.csv``, ``ID_run-NN.csv`` ...
    """
    import gzip
    import shutil

    for src in OPTIODOM_SLICES.rglob("*"):
        if src.is_dir():
            continue
        rel = src.relative_to(OPTIODOM_SLICES)
        out = dst / rel.parent
        out.mkdir(parents=True, exist_ok=True)
        if src.suffix == ".gz":
            (out / src.stem).write_bytes(gzip.decompress(src.read_bytes()))
        else:
            shutil.copyfile(src, out / src.name)
    return dst


@pytest.fixture(scope="session")
def optiodom_slices(tmp_path_factory):
    """Root of the OptiOdom slices, expanded (needs no /work/shared)."""
    return expand_optiodom_slices(tmp_path_factory.mktemp("optiodom"))


@pytest.fixture(scope="module")
def sim_session(tmp_path_factory):
    """``(session folder, base.json)``: a simulated OptiOdom diff square session
    (helpers.write_square_session of helpers.true_diff_spec) and a ``calibrate-base`` result
    beside it with the true geometry, in the file layout from before ``wheel_names``."""
    import json

    from helpers import true_diff_spec, write_square_session

    folder = tmp_path_factory.mktemp("optiodom")
    d = write_square_session(folder, true_diff_spec())
    doc = {"method": "trace", "session": d.name, "session_path": str(d),
           "wheel_diameters_m": [0.0841, 0.0836],      # [left, right]: a file from before wheel_names
           "wheelbase_m": 0.2024, "parameters": {}}
    (folder / "base.json").write_text(json.dumps(doc))
    return d, folder / "base.json"


@pytest.fixture(scope="session")
def hidden_compliance_run(iiwa, tmp_path_factory):
    """``run(seed) -> (joint, Result, out folder)``: the default pipeline on a simulated iiwa with
    a hidden compliance (manipcal.arm.simulate.hidden_effect_scenario: 300 training + 100 held-out
    poses, 0.01 mm tracker noise per axis), the noise-free points given (the noise floor). Run once
    per seed and shared (test_evidence, test_learning_curve); the folder is only read."""
    import numpy as np

    from manipcal.pipeline.run import run_calibrate
    from manipcal.arm.simulate import IIWA_HIDDEN_JOINTS, hidden_effect_scenario, simulate
    from manipcal.io.tracker import TrackerData

    cache = {}

    def run(seed):
        if seed not in cache:
            joint, spec = hidden_effect_scenario(iiwa, "compliance", seed, joints=IIWA_HIDDEN_JOINTS["compliance"])
            cols, truth = simulate(iiwa, spec)
            n = spec.n_poses
            data = TrackerData(q=cols["q"], p=cols["p"], station=np.array(["0"] * n), temp_c=cols["temp_c"],
                               rot=None, direction=cols["direction"], source="sim", rows=np.arange(1, n + 1),
                               p_true=truth.p_true)
            out = tmp_path_factory.mktemp(f"compliance{seed}")
            cache[seed] = (joint, run_calibrate(iiwa, data, out, seed=seed), out)
        return cache[seed]

    return run


# Property-based fuzzing of the readers (tests/test_fuzz_*.py, tests/fuzzing.py). "ci" (default):
# the CI share, derandomized (the same inputs every run, so a failure reproduces; no example
# database; about 20 s on the 2-core machine); "long": 10 times the inputs, random each run, on demand:
#     HYPOTHESIS_PROFILE=long python -m pytest tests/test_fuzz_*.py --hypothesis-show-statistics
# No deadline: a CLI run takes up to seconds. Each property takes a share of max_examples
# (fuzzing.examples). Without hypothesis installed (it is in the test extras) nothing is registered.
def _register_hypothesis_profiles():
    import os

    try:
        from hypothesis import HealthCheck, settings
    except ImportError:
        return

    common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                        HealthCheck.function_scoped_fixture],
                  print_blob=True)
    settings.register_profile("ci", max_examples=100, derandomize=True, database=None, **common)
    settings.register_profile("long", max_examples=1000, **common)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


_register_hypothesis_profiles()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The inputs the bad-argument cases refer to (:func:`cli_cases.make_files`)."""
    from cli_cases import make_files

    return make_files(tmp_path_factory)
