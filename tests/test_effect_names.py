"""No module outside manipcal/effects/ matches on an effect's name: what a module needs of an
effect it reads from the effect (its traits: ``geometric``, ``kind``, ``driver``, ``inputs``,
``range_driver``, ``beyond_range``, ``shaped``, ``parts``, ``on_link``, ``scenario_joints``,
``refinement``, ``hidden``; a wheel's ``driver``, ``quantities``, ``folded``, ``tied_on_fixed``)
or from the registry.

A match is a registered effect name in quotes next to ``==``, ``!=`` or ``in``, or as a dict key.
Any module with one fails.
"""
from __future__ import annotations

import re
from pathlib import Path

import manipcal.effects  # noqa: F401  (registers the arm's and the wheels' effects)
import manipcal.effects.platform  # noqa: F401  (registers the platform's)
from manipcal.effects.effect import registered_effects

REPO = Path(__file__).resolve().parents[1]

#: Module -> the matches it may still hold (issue 27: none left; a module that matches on an
#: effect's name again fails the test below).
DEBT: dict[str, int] = {}


def _pattern() -> re.Pattern:
    names = sorted(registered_effects(), key=len, reverse=True)
    q = r"[\"'](?:" + "|".join(map(re.escape, names)) + r")[\"']"
    return re.compile("|".join([rf"(?:==|!=)\s*{q}", rf"{q}\s*(?:==|!=)", rf"\bin\s*[\(\[\{{]\s*{q}",
                                rf"\bin\s*{q}", rf"{q}\s*:"]))


def matches() -> dict[str, list[str]]:
    rx, out = _pattern(), {}
    for path in sorted((REPO / "manipcal").rglob("*.py")):
        rel = path.relative_to(REPO).as_posix()
        if rel.startswith("manipcal/effects/"):
            continue
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if rx.search(line.split("#")[0]):
                out.setdefault(rel, []).append(f"{k}: {line.strip()}")
    return out


def test_the_pattern_finds_a_match():
    # the check can fail: the forms it must catch
    rx = _pattern()
    for text in ('if e.name == "compliance":', 'f["effect"] in ("geometry", "joint_offset")',
                 '{"thermal": 1}', '"wheelbase" != name'):
        assert rx.search(text), text
    assert not rx.search('title = "geometry at joint 2"')   # a word in a text is not a match


def test_no_module_matches_on_an_effect_name_beyond_its_known_debt():
    found = matches()
    new = {f: m for f, m in found.items() if f not in DEBT}
    assert not new, f"effect names matched outside manipcal/effects/ (read the effect's traits): {new}"
    grown = {f: m for f, m in found.items() if f in DEBT and len(m) > DEBT[f]}
    assert not grown, f"more effect-name matches than before: {grown}"
