#!/usr/bin/env python3
"""Held-out accuracy of the diagnosis on every hidden-effect scenario (issue 4's closing table).

    python -m benchmarks.hidden_effects [--seeds 21 22 23] [--json benchmarks/results/hidden_effects.json]

For each effect type, an iiwa with realistic geometry errors + that effect at a joint drawn by the
seed (`manipcal.arm.simulate.hidden_effect_scenario`), 400 poses, a quarter held out: held-out mean
error of the nominal, geometry-only and selected models against the noise floor (the true
robot's error on the same measurements), and the findings.
"""
import argparse
import json
import time

import numpy as np

from manipcal.diagnosis.search import diagnose
from manipcal.effects import PoseSet
from manipcal.pipeline.run import split_blocks
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import IIWA_HIDDEN_JOINTS, SimSpec, hidden_effect_scenario, simulate


def run_case(robot, effect, seed):
    if effect == "none":
        joint, spec = None, SimSpec(n_poses=400, seed=seed)
    else:
        joint, spec = hidden_effect_scenario(robot, effect, seed, joints=IIWA_HIDDEN_JOINTS[effect])
    cols, truth = simulate(robot, spec)
    N = spec.n_poses
    poses = PoseSet(q=cols["q"], station=np.zeros(N, dtype=int), temp_c=cols["temp_c"], direction=cols["direction"])
    train, test = split_blocks(N, 0.25, seed)
    t0 = time.perf_counter()
    diag = diagnose(robot, poses.subset(train), cols["p"][train], ("0",), seed=seed)
    wall = time.perf_counter() - t0
    held = {}
    for st in diag.steps:
        p, _ = st.model.evaluate(st.x, poses.subset(test), jacobian=False)
        held[st.name] = float(np.linalg.norm(p - cols["p"][test], axis=1).mean() * 1e3)
    floor = float(np.linalg.norm(truth.p_true[test] - cols["p"][test], axis=1).mean() * 1e3)
    names = list(held)
    physical = [f for f in diag.findings if f["effect"] not in ("geometry", "joint_offset")]
    named = [f for f in diag.findings if f["effect"] == effect]
    return {"effect": effect, "joint": joint, "seed": seed, "nominal_mm": held[names[0]],
            "geometry_mm": held.get("geometry"), "selected": names[-1], "selected_mm": held[names[-1]],
            "floor_mm": floor, "ratio_to_floor": held[names[-1]] / floor, "diagnosis_s": wall,
            "top_named": None if not named else [named[0]["effect"], named[0]["joint"]],
            "physical_findings": [[f["effect"], f["joint"], f["value"], f["unit"], f["gain_mm"]] for f in physical]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[21])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    robot = load_robot("iiwa7")
    rows = []
    print("| effect | joint | seed | nominal mm | geometry mm | selected | selected mm | floor mm | ratio | named |")
    print("|---|---:|---:|---:|---:|---|---:|---:|---:|---|")
    for seed in args.seeds:
        for effect in list(IIWA_HIDDEN_JOINTS) + ["none"]:
            r = run_case(robot, effect, seed)
            rows.append(r)
            geo = "-" if r["geometry_mm"] is None else f"{r['geometry_mm']:.4f}"
            named = ", ".join(f"{e}@{j}" for e, j, *_ in r["physical_findings"]) or (
                f"{r['top_named'][0]}@{r['top_named'][1]}" if r["top_named"] else "none")
            print(f"| {effect} | {r['joint'] or '-'} | {seed} | {r['nominal_mm']:.4f} | {geo} | {r['selected']} | "
                  f"{r['selected_mm']:.4f} | {r['floor_mm']:.4f} | {r['ratio_to_floor']:.3f} | {named} |", flush=True)
    if args.json:
        from manipcal.io.files import write_text_atomic
        write_text_atomic(args.json, json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
