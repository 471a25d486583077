"""Identifiability of the iiwa's error frames: "Reduced Error Model for Learning-based Calibration
of Serial Manipulators", eq. (15) counts, eq. (10)-(12) rules."""
import json
import subprocess
import sys

import numpy as np
import pytest

from manipcal.arm.model import ArmModel
from manipcal.arm.dh import dh_redundancies
from manipcal.effects import ErrorFrames, PoseSet, error_frame_names
from manipcal.core.identify import identifiability

# the reduced-error-model paper, Table 1 [m, rad]
D = [0.340, 0.0, 0.400, 0.0, 0.400, 0.0, 0.126]
A = [0.0] * 7
ALPHA = [-np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, 0.0]


def frame_jacobian(robot, model_name, q):
    """Position-only Jacobian of the flange origin w.r.t. the error frames: no base frame, no tool."""
    n = robot.n_joints
    model = ArmModel(robot, (), (ErrorFrames(tuple(error_frame_names(n, model_name))),))
    poses = PoseSet(q=q, station=np.zeros(len(q), dtype=int))
    _, J = model.evaluate(np.zeros(len(model.space())), poses, frame="base")
    sp = model.space()
    keep = np.arange(3, len(sp))  # drop the 3 tool columns: the measured point is the flange origin
    return J.reshape(-1, len(sp))[:, keep], sp.subset(np.isin(np.arange(len(sp)), keep))


@pytest.fixture(scope="module")
def random_q(iiwa):
    return np.random.default_rng(0).uniform(iiwa.lower, iiwa.upper, (200, 7))


@pytest.mark.parametrize("model_name, expected", [("rotxyz", 12), ("full", 25)])
def test_counts_of_seed_eq_15(iiwa, random_q, model_name, expected):
    J, sp = frame_jacobian(iiwa, model_name, random_q)
    assert identifiability(J, sp).n_identifiable == expected


@pytest.mark.parametrize("model_name", ["rotxyz", "full"])
def test_analytic_rules_agree_with_numerical_rank(iiwa, random_q, model_name):
    J, sp = frame_jacobian(iiwa, model_name, random_q)
    rules = dh_redundancies(D, A, ALPHA, model_name)
    names = sp.names
    # each rule is an identity between columns (exact: residual at round-off)
    for elim, combo in rules.items():
        rhs = sum(f * J[:, names.index(k)] for k, f in combo.items()) if combo else 0.0
        np.testing.assert_allclose(J[:, names.index(elim)], rhs, atol=1e-12, err_msg=elim)
    # and the rules are all there is: the rest has full rank
    kept = [i for i, nm in enumerate(names) if nm not in rules]
    assert len(kept) == identifiability(J, sp).n_identifiable
    assert np.linalg.matrix_rank(J[:, kept], tol=1e-8 * np.linalg.norm(J, 2)) == len(kept)


def test_numerical_folds_reproduce_columns(iiwa, random_q):
    J, sp = frame_jacobian(iiwa, "full", random_q)
    ident = identifiability(J, sp)
    recon = J[:, ident.kept] @ ident.fold
    np.testing.assert_allclose(recon, J[:, ident.eliminated], atol=1e-9)  # exact redundancies, lstsq round-off


def test_q3_fixed_has_fewer(iiwa, random_q):
    """The seed's experiment holds q3 = 0: joint 3 never moves, so E_2 A_3(0) E_3 is one rigid error.

    The full model loses the directions that only joint 3's motion separated (25 -> 21). In the
    rotxyz model the rotations of E_2 and E_3 stay apart through their lever arms (the frames are
    0.4 m apart and there is no translation to trade with), so its count stays at the 12 of a
    moving q3, whatever set is eliminated. Both counts are checked against the numerical rank of
    the Jacobian (singular values above 1e-8 of the largest; the next ones are below 1e-15 of it).
    """
    q = random_q.copy()
    q[:, 2] = 0.0
    for model_name, expected in (("full", 21), ("rotxyz", 12)):
        J, sp = frame_jacobian(iiwa, model_name, q)
        assert identifiability(J, sp).n_identifiable == expected, model_name
        assert np.linalg.matrix_rank(J, tol=1e-8 * np.linalg.norm(J, 2)) == expected, model_name


def test_cli_json():
    out = subprocess.run([sys.executable, "-m", "manipcal", "identifiability", "--urdf", "iiwa7", "--model", "rotxyz",
                          "--json"], capture_output=True, text=True, check=True)
    res = json.loads(out.stdout)
    assert res["identifiable"] == 12 and len(res["eliminated"]) == 9
