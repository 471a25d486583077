"""Hidden effects recovered from each measurement kind alone, and from a mix (issue 14).

The cases are :mod:`manipcal.measurements.scenarios` (seeds 21 and 22): an iiwa with a compliant
joint and a UR10 with a 1.2 mm link-length error, as in tests/test_diagnose_hidden.py
(``hidden_effect_scenario``), data of one kind each (4 markers with 20 % hidden, contacts with 3
planes, 4 sockets with one known distance) or a mix.

Figures: ``python -m benchmarks.measure_models`` (benchmarks/results/measure_models.json).

The search is the arm's diagnosis (:func:`manipcal.measurements.diagnosis.diagnose_problem`: robust
weights, geometry under priors weighed by CV, every physical effect family, effects kept
unproven, ripple tables, drop-one findings) on the measurement layer, default settings (2-8 s a
case). A quarter of the poses (blocks) is held out; each kind's held-out error (mean per
observation: marker distance, distance to the plane, distance to the socket) must be within
NEAR_FLOOR of the noise floor (the same mean of the true errors of those observations), and the
hidden effect must be in the diagnosis's ``findings``.
"""
import pytest

from manipcal.arm.robot import load_robot
from manipcal.measurements.scenarios import KINDS, recovery_case

NEAR_FLOOR = 1.25   # held-out error within 25 % of the noise floor (issue 4, issue 14)


@pytest.fixture(scope="module")
def robots():
    return {"iiwa7": load_robot("iiwa7"), "ur10": load_robot("ur10")}


#: Seed 22 puts the compliance on the iiwa's joint 6: a wrist joint with 2 % of joint 2's gravity
#: torque (the candidates once left it out: 30x the floor).
CASES = [("iiwa7", k, s) for s in (21, 22) for k in KINDS] + [("ur10", k, 21) for k in KINDS]


@pytest.mark.parametrize("name,kinds,seed", CASES, ids=[f"{n}-{'+'.join(k)}-{s}" for n, k, s in CASES])
def test_hidden_effect_from_one_kind(robots, name, kinds, seed):
    robot = robots[name]
    joint, res, ratios = recovery_case(robot, name, kinds, seed)
    diag = res.diagnosis
    for k, r in ratios.items():
        assert r < NEAR_FLOOR, f"{k}: held-out {r:.3f} x the noise floor; {diag.decisions}"
    physical = {f["label"] for f in diag.findings if f["effect"] not in ("geometry", "joint_offset")}
    if name == "iiwa7":
        # the compliance of the hidden joint, and its mass part (the true link masses are +-15 %
        # off the URDF's) when the data prove it; nothing at another joint
        assert f"compliance@{joint}" in physical, (joint, physical)
        assert physical <= {f"compliance@{joint}", f"compliance@{joint}+mass"}, (joint, physical)
        return
    assert not physical, physical   # geometric only: no physical effect is named
    geometric = [f for f in diag.findings if f["effect"] in ("geometry", "joint_offset")]
    if kinds == ("planes",):
        # Planes see no length (tests/test_measure_identifiability.py): a 1.2 mm error of one link
        # is the same data as the other links shorter by the same share; the fit holds the
        # overall scale at the URDF's and the error shows on the other long link (joint 3 for the
        # link-2 error of seeds 21 and 23, joint 2 for the link-3 error of seed 22). Not named.
        return
    # geometric findings come ranked by largest_mm (manipcal.diagnosis.search): the link-length error first
    assert geometric[0]["effect"] == "geometry" and geometric[0]["joint"] == joint, (joint, geometric[:3])
