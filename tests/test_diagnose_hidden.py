"""The diagnosis finds a hidden effect, names it and its joint, and gains from it.

Each case simulates an iiwa with realistic geometry errors (0.2 mm, 0.2 mrad per placement
component, from `SimSpec`), true link masses scattered +-15 % from the URDF's, one hidden effect
at a joint drawn by the test's seed, 2 urad joint jitter and 0.01 mm tracker noise; 400 poses,
a quarter held out. Sizes are set so the effect moves the reflector by ~0.3 mm at its typical
lever arm, well above the noise (0.017 mm mean distance) and of the order of real robots'
(a 1.5e-5 rad/(N m) joint under 50 N m, a gear error of some 1e-4 rad).

Joints that cannot show an effect are not drawn, for physical reasons: joint 1's axis is vertical
(no gravity torque), its offset is a registration yaw; joint 7's offset and the tip link's growth
are a reflector offset; links of zero length (after joints 2, 4, 6) do not grow or lengthen, and
a length error of link 1 (along joint 1's axis) is a registration height.

Geometric findings are ranked by ``largest_mm`` (see manipcal.diagnose): the test takes the first.
"""
import numpy as np
import pinocchio as pin
import pytest

from manipcal.diagnose import diagnose
from manipcal.effects import PoseSet
from manipcal.pipeline import split_blocks
from manipcal.simulate import SimSpec, simulate

DISPLACEMENT = 3e-4  # [m] size of the hidden effect at its lever arm
NEAR_FLOOR = 1.25    # held-out error within 25 % of the noise floor (issue 4)


def lever_and_torque(robot, joint, rng):
    """Mean distance from joint's axis to a point 5 cm past the flange, RMS gravity torque."""
    model, data = robot.model, robot.model.createData()
    lev, tau = [], []
    for _ in range(200):
        q = rng.uniform(robot.lower, robot.upper)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        p = data.oMf[robot.tip_id].act(np.array([0.0, 0.0, 0.05]))
        o, z = data.oMi[joint].translation, data.oMi[joint].rotation[:, 2]
        lev.append(np.linalg.norm(np.cross(p - o, z)))
        tau.append(pin.computeGeneralizedGravity(model, data, q)[joint - 1])
    return float(np.mean(lev)), float(np.sqrt(np.mean(np.square(tau))))


CASES = {
    "compliance": [2, 3, 4, 5, 6],
    "transmission": [1, 2, 3, 4, 5, 6],
    "joint_offset": [2, 3, 4, 5, 6],
    "geometry": [3, 5],
    "thermal": [1, 3, 5],
    "backlash": [1, 2, 3, 4, 5, 6],
}


def hidden_spec(robot, effect, seed):
    rng = np.random.default_rng(1000 + seed)
    joint = int(rng.choice(CASES[effect]))
    lever, tau = lever_and_torque(robot, joint, rng)
    kw = {}
    if effect == "compliance":
        kw["compliance"] = {joint: DISPLACEMENT / (tau * lever)}
    elif effect == "transmission":
        kw["transmission"] = {joint: DISPLACEMENT / lever}
    elif effect == "joint_offset":
        kw["joint_offset"] = {joint: 3 * DISPLACEMENT / lever}  # well above the random 0.2 mrad ones
    elif effect == "backlash":
        kw["backlash"] = {joint: DISPLACEMENT / lever}
    elif effect == "geometry":
        kw["link_length"] = {joint: 4 * DISPLACEMENT}            # 1.2 mm, above the 0.2 mm random errors
    elif effect == "thermal":
        L = np.linalg.norm(robot.model.jointPlacements[joint + 1].translation)
        kw["thermal"] = {joint: DISPLACEMENT / (15.0 * L)}       # over a 15 K warm-up
        kw["temp_range_c"] = (20.0, 35.0)
    return joint, SimSpec(n_poses=400, seed=seed, **kw)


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


@pytest.mark.parametrize("effect", list(CASES))
def test_hidden_effect_is_named_and_gained(iiwa, effect):
    joint, spec = hidden_spec(iiwa, effect, seed=21)
    diag, err, floor = run(iiwa, spec)
    named = [f for f in diag.findings if f["effect"] == effect]
    assert named, f"{effect}@{joint} not found; findings {[(f['effect'], f['joint']) for f in diag.findings]}"
    top = named[0] if effect in GEOMETRIC else max(named, key=lambda f: f["gain_mm"])
    assert top["joint"] == joint, (effect, joint, [(f["joint"], round(f["gain_mm"], 4)) for f in named])
    if effect not in GEOMETRIC:
        others = [(f["effect"], f["joint"]) for f in diag.findings
                  if f["effect"] not in GEOMETRIC and (f["effect"], f["joint"]) != (effect, joint)]
        assert not others, f"spurious findings {others}"
    assert err < NEAR_FLOOR * floor, f"held-out {err * 1e3:.4f} mm vs floor {floor * 1e3:.4f} mm"


@pytest.mark.parametrize("seed", [31, 32, 33])
def test_geometric_only_data_has_no_physical_finding(iiwa, seed):
    diag, err, floor = run(iiwa, SimSpec(n_poses=400, seed=seed))
    physical = [(f["effect"], f["joint"]) for f in diag.findings if f["effect"] not in GEOMETRIC]
    assert not physical
    assert err < NEAR_FLOOR * floor
