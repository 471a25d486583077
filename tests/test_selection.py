"""The selection pieces arms and bases share (manipcal.core.selection) and the declared Effect
capabilities (manipcal.effects.effect.Effect)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from manipcal.diagnosis import search as arm_diagnose
from manipcal.effects.effect import Effect
from manipcal.mobile import diagnose as base_diagnose
from manipcal.core.selection import ARM_RULE, BASE_RULE, Rule, block_folds, climb, f_test, fold_pairs, group_folds


def test_f_test_is_the_nested_model_test():
    rss0, rss1, p0, p1, m = 12.0, 9.0, 3, 5, 40
    F, p = f_test(rss0, rss1, p0, p1, m)
    assert F == pytest.approx((3.0 / 2) / (9.0 / 35))
    assert p == pytest.approx(scipy.stats.f.sf(F, 2, 35))
    assert f_test(rss0, rss1, 5, 5, m) == (0.0, 1.0)          # nothing added
    assert f_test(rss0, 0.0, 3, 5, m) == (0.0, 1.0)           # perfect fit: undefined


def test_one_rule_for_arms_and_bases():
    # the arm's rule is the shared rule with the arm's thresholds, and its old form
    assert arm_diagnose.RULE is ARM_RULE and base_diagnose.RULE is BASE_RULE
    assert (arm_diagnose.ALPHA, arm_diagnose.MIN_REL_GAIN) == (1e-3, 0.02)
    for cv_new, cv_old, p in [(0.97, 1.0, 1e-4), (0.99, 1.0, 1e-4), (0.9, 1.0, 0.01)]:
        assert arm_diagnose.passes_rule(cv_new, cv_old, p) == (cv_new < cv_old * 0.98 and p < 1e-3)
    # the base adds an absolute gain and a jackknife z, each with its reason
    assert BASE_RULE.alpha == ARM_RULE.alpha and BASE_RULE.why
    assert BASE_RULE.passes(0.0050, 0.0060, 1e-5, z=5.0)
    why = BASE_RULE.reasons(0.00595, 0.0060, 1e-5, z=2.0, unit="mm", scale=1e3)
    assert [w.split()[0] for w in why] == ["CV", "CV", "|value|"], why
    assert "0.050 mm < 0.1 mm" in why[1]
    assert Rule(1e-3, 0.02).reasons(0.5, 1.0, 0.5) == ["F-test p = 0.5 >= 0.001"]


def test_group_folds_deal_whole_groups():
    f = group_folds(10, 3, seed=1)
    assert sorted(np.bincount(f)) == [3, 3, 4]                 # round robin: sizes within one
    np.testing.assert_array_equal(f, group_folds(10, 3, seed=1))
    assert sorted(group_folds(4, 5)) == [0, 1, 2, 3]           # fewer groups than folds: one each
    # in recorded order (a base's runs): CW runs 1-5 then CCW 6-10 give each fold one of each
    np.testing.assert_array_equal(group_folds(10, 5, seed=None), np.arange(10) % 5)
    # blocks of consecutive items stay together, and the arm's cv_folds is this
    b = block_folds(95, 5, block=10, seed=2)
    assert all(len(set(b[i:i + 10])) == 1 for i in range(0, 95, 10))
    np.testing.assert_array_equal(arm_diagnose.cv_folds(95, 5, 10, 2), b)
    pairs = fold_pairs(group_folds(6, 3, seed=0))
    assert len(pairs) == 3 and all(len(tr) + len(te) == 6 and not set(tr) & set(te) for tr, te in pairs)


def test_effect_capabilities_are_declared_not_probed():
    from manipcal.effects.compliance import Compliance
    from manipcal.effects.error_frames import ErrorFrames, JointOffset

    assert ErrorFrames.constant_frame and not ErrorFrames.gravity_sag
    assert Compliance.gravity_sag and not Compliance.constant_frame
    assert not JointOffset.constant_frame and not JointOffset.gravity_sag
    with pytest.raises(TypeError, match="constant_frame = True but constant_frame_map is not implemented"):
        type("Bad", (Effect,), {"kind": "frame", "constant_frame": True})
    with pytest.raises(TypeError, match="gravity_sag = False but sag_parameters is implemented"):
        type("Sneaky", (Effect,), {"kind": "joint", "sag_parameters": lambda self, v: (1, v)})
    with pytest.raises(TypeError, match="kind must be"):
        type("Odd", (Effect,), {"kind": "wheel"})


def test_no_capability_probing_left():
    """Every Effect has constant_frame_map and sag_parameters (raising unless declared), so a
    hasattr probe would be true for all of them: callers must read the declared flags."""
    from pathlib import Path

    pkg = Path(__file__).resolve().parents[1] / "manipcal"
    bad = [f"{f.relative_to(pkg)}:{i}" for f in pkg.rglob("*.py")
           for i, line in enumerate(f.read_text().splitlines(), 1)
           if "hasattr(" in line and ("constant_frame_map" in line or "sag_parameters" in line)]
    assert bad == []


def test_the_best_passing_candidate_is_chosen_not_the_best_scoring():
    """A candidate that scores best but fails the rule (here: 2 jackknife sigmas) must not block
    one that passes (the base diagnosis stopped there and named nothing on a session where the
    wheelbase passed); the arm's ladder always chose among the passing ones."""
    cands = [{"name": "offset", "cv": 0.80, "p": 1e-9, "z": 2.0},
             {"name": "wheelbase", "cv": 0.85, "p": 1e-9, "z": 9.0},
             {"name": "scale", "cv": 0.90, "p": 1e-9, "z": 9.0}]
    assert BASE_RULE.best_passing(cands, 1.0)["name"] == "wheelbase"
    assert BASE_RULE.best_passing(cands[:1], 1.0) is None
    # the arm's rule has no z condition: the best scoring passes
    assert ARM_RULE.best_passing(cands, 1.0)["name"] == "offset"


def test_the_ladder_climbs_until_no_candidate_passes():
    """The shared ladder (both diagnoses' greedy selection): each round the best passing
    candidate joins, a candidate that cannot be scored never does, and the last round's
    candidates are rejected with the rule's reasons. Scores: each accepted cause removes its
    share of a CV error of 1.0; 'noise' never gains, 'twin' is the copy of 'a' once 'a' is in."""
    gain = {"a": 0.5, "b": 0.2, "noise": 0.0, "twin": 0.5}
    accepted = []

    def score(c, cv):
        if c == "twin" and "a" in accepted:
            return {"reason": "not identifiable together with the accepted effects"}
        return {"cv": cv - gain[c] * (1.0 if c != "b" else cv), "p": 1e-9 if gain[c] else 0.5}

    lad = climb(["noise", "b", "a", "twin"], score, lambda e, cv: accepted.append(e["cand"]), ARM_RULE, 1.0)
    assert accepted == ["a", "b"]                     # a first (the best), then b on top of it
    assert lad.cv == pytest.approx(0.5 - 0.2 * 0.5)
    assert len(lad.rounds) == 3 and "reason" not in lad.rounds[-1][0]   # rounds as scored
    why = {e["cand"]: e["reason"] for e in lad.rejected}
    assert set(why) == {"noise", "twin"} and "F-test" in why["noise"] and "identifiable" in why["twin"]
    assert climb([], score, None, ARM_RULE, 1.0).rejected == []
