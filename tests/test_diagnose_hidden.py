"""The diagnosis finds a hidden effect, names it and its joint, and gains from it.

Each case (`manipcal.arm.simulate.hidden_effect_scenario`) simulates an iiwa with realistic geometry
errors (0.2 mm, 0.2 mrad per placement component), true link masses scattered +-15 % from the
URDF's, one hidden effect at a joint drawn by the case's seed, 2 urad joint jitter and 0.01 mm
tracker noise; 400 poses, a quarter held out. Sizes are drawn per case so the effect moves the
reflector by 0.2 to 0.5 mm at its typical lever arm, well above the noise (0.017 mm mean
distance) and of the order of real robots' (a 1.5e-5 rad/(N m) joint under 50 N m, a gear error
of some 1e-4 rad). Which joints can show which effect is in `IIWA_HIDDEN_JOINTS`, with the
physical reasons.

Each effect runs on four seeds of its own (``10 k + 1 .. 10 k + 4`` for the k-th effect), so the
joints drawn differ between effects as well as between seeds (one seed for all put four of six
effects on joint 2); the joint and size of each case are in its test id.

Geometric findings are ranked by ``largest_mm`` (see manipcal.diagnosis.search): the test takes the first.
"""
import numpy as np
import pytest

from manipcal.diagnosis.search import diagnose
from manipcal.effects import PoseSet
from manipcal.pipeline.run import split_blocks
from manipcal.arm.simulate import IIWA_HIDDEN_JOINTS, SimSpec, hidden_effect_scenario, simulate

NEAR_FLOOR = 1.25  # held-out error within 25 % of the noise floor (issue 4)
CASES = IIWA_HIDDEN_JOINTS


#: Reflector displacement drawn per case [m]: 2/3 to 5/3 of the scenario's 0.3 mm default. The
#: lower end is ~12x the 0.017 mm mean noise distance; all 24 cases pass with the held-out error
#: 1.01-1.06 x the noise floor (measured), so NEAR_FLOOR keeps its margin over the whole range.
SIZE_RANGE_M = (2e-4, 5e-4)
SEEDS_PER_EFFECT = 4


def case_seeds(effect):
    k = list(CASES).index(effect)
    return [10 * k + s for s in range(1, SEEDS_PER_EFFECT + 1)]


def hidden_spec(robot, effect, seed):
    """(joint, spec) of one case: the joint drawn by the scenario, the size by ``seed``."""
    size = float(np.random.default_rng([seed, 7]).uniform(*SIZE_RANGE_M))
    return hidden_effect_scenario(robot, effect, seed, joints=CASES[effect], displacement=size)


def _cases():
    from manipcal.arm.robot import load_robot
    iiwa = load_robot("iiwa7")
    out = []
    for effect in CASES:
        for seed in case_seeds(effect):
            joint, spec = hidden_spec(iiwa, effect, seed)
            out.append(pytest.param(effect, seed, id=f"{effect}@{joint}-seed{seed}"))
    return out


def run(robot, spec):
    cols, truth = simulate(robot, spec)
    N = spec.n_poses
    poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int), temp_c=cols["temp_c"],
                    direction=cols["direction"])
    train, test = split_blocks(N, 0.25, spec.seed)
    diag = diagnose(robot, poses.subset(train), cols["p"][train], ("0",), seed=spec.seed)
    sel = diag.selected
    p, _ = sel.model.evaluate(sel.x, poses.subset(test), jacobian=False)
    err = np.linalg.norm(p - cols["p"][test], axis=1).mean()
    floor = np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean()
    return diag, err, floor


GEOMETRIC = {"geometry", "joint_offset"}


def test_cases_cover_several_joints(iiwa):
    """The draw is not degenerate: every effect with more than one candidate joint meets at
    least two of them, and no joint takes most of the cases."""
    joints = {e: [hidden_spec(iiwa, e, s)[0] for s in case_seeds(e)] for e in CASES}
    for e, js in joints.items():
        assert len(set(js)) >= min(2, len(CASES[e])), (e, js)
    flat = [j for js in joints.values() for j in js]
    assert max(flat.count(j) for j in set(flat)) <= len(flat) // 2, joints


@pytest.mark.parametrize("effect, seed", _cases())
def test_hidden_effect_is_named_and_gained(iiwa, effect, seed):
    joint, spec = hidden_spec(iiwa, effect, seed)
    diag, err, floor = run(iiwa, spec)
    named = [f for f in diag.findings if f["effect"] == effect]
    assert named, f"{effect}@{joint} not found; findings {[(f['effect'], f['joint']) for f in diag.findings]}"
    top = named[0] if effect in GEOMETRIC else max(named, key=lambda f: f["gain_mm"])
    assert top["joint"] == joint, (effect, joint, [(f["joint"], round(f["gain_mm"], 4)) for f in named])
    if effect not in GEOMETRIC:
        others = [(f["effect"], f["joint"]) for f in diag.findings
                  if f["effect"] not in GEOMETRIC and (f["effect"], f["joint"]) != (effect, joint)]
        assert not others, f"spurious findings {others}"
    assert not diag.suggestions, diag.suggestions   # no ripple table is suggested for a modelled effect
    assert err < NEAR_FLOOR * floor, f"held-out {err * 1e3:.4f} mm vs floor {floor * 1e3:.4f} mm"


@pytest.mark.parametrize("seed", [31, 32, 33])
def test_geometric_only_data_has_no_physical_finding(iiwa, seed):
    diag, err, floor = run(iiwa, SimSpec(n_poses=400, seed=seed))
    physical = [(f["effect"], f["joint"]) for f in diag.findings if f["effect"] not in GEOMETRIC]
    assert not physical
    assert not diag.suggestions, diag.suggestions
    assert err < NEAR_FLOOR * floor
