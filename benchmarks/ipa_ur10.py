"""The real UR10 of the IPA laser-tracker set, end to end: train on 300 poses of series C, predict
the rest of C, series B (same tracker station) and series D (a new station).

    python -m benchmarks.ipa_ur10 [--seeds K] [--json benchmarks/results/ipa_ur10.json]

Protocol (docs/ur10_findings.md explains every figure):

* training: 300 poses of series C drawn at random (``numpy.random.default_rng(0)``, sorted);
* held out: the other 2,473 poses of C, all 1,495 poses of B (station C, one registration);
* D: a new tracker station: the calibration's registration alone is refitted
  (``Calibration.with_station``) on a random half of D (316 poses, ``default_rng(1)``) and the
  other 316 are predicted;
* models: nominal (registration + tool), ``geometry`` (complete kinematic error model),
  the diagnosis' selection (``manipcal.diagnosis.search``, positions only), ``geometry + compliance@2``
  (one parameter, the URDF gravity torque) fitted on positions, the same fitted on positions and
  measured probe orientations, that model + the ripple tables of joints 1-3 fitted on its
  residual with everything else held, and (the final model) all of them fitted together; ``ur10_common.JointTable``, 4 deg knots over
  the central 98 % of the training range, detrended to degree 1, zero outside);
* ``--seeds K`` repeats the draw with seeds 0..K-1 for every model but the diagnosis.

Prints a markdown table, writes the JSON atomically. About 1.5 min with 5 seeds on 2 cores.
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from manipcal.arm.calibration import Calibration
from manipcal.diagnosis.search import diagnose

from benchmarks import ur10_common as uc

RESULTS = Path(__file__).resolve().parent / "results"
SECOND_STAGE = "... + ripple tables j1-3 fitted afterwards (rest held)"
FINAL = "final: geometry + compliance@2 + ripple tables j1-3, one fit, orientations"
CLI_FINAL = "--effects geometry,compliance@2,ripple@1,ripple@2,ripple@3 (library defaults), orientations"
RIPPLE_JOINTS, RIPPLE_STEP_DEG, RIPPLE_DETREND, RIPPLE_TRIM = (uc.RIPPLE_JOINTS, uc.RIPPLE_STEP_DEG, uc.RIPPLE_DETREND,
                                                            uc.RIPPLE_TRIM)


def d_split(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Random half of D for its registration, the other half held out (both sorted)."""
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[: n // 2]), np.sort(perm[n // 2:])


def model_ladder(robot, train: uc.Series, with_diagnosis: bool) -> dict[str, Calibration]:
    """Every model of the table fitted on ``train`` (name -> Calibration)."""
    rot = train.data.rot
    cals = {}
    cals["nominal"] = uc.fit_labels(robot, train.poses, train.p, train.stations, "")
    cals["geometry"] = uc.fit_labels(robot, train.poses, train.p, train.stations, "geometry")
    if with_diagnosis:
        diag = diagnose(robot, train.poses, train.p, train.stations)
        sel = diag.selected
        cals[f"diagnosis: {sel.name}"] = Calibration(sel.model, sel.x)
        cals["_diagnosis"] = diag
    cals["geometry + compliance@2"] = uc.fit_labels(robot, train.poses, train.p, train.stations,
                                                    "geometry,compliance@2")
    best = uc.fit_labels(robot, train.poses, train.p, train.stations, "geometry,compliance@2", rot_meas=rot)
    cals["geometry + compliance@2, orientations fitted"] = best
    cals[SECOND_STAGE] = uc.add_ripple_tables(best, train.poses, train.p)
    tables = tuple(uc.JointTable(j, float(np.deg2rad(RIPPLE_STEP_DEG)), RIPPLE_DETREND, trim=RIPPLE_TRIM,
                                 min_support=uc.MIN_SUPPORT)
                   for j in RIPPLE_JOINTS)
    cals[FINAL] = uc.fit_labels(
        robot, train.poses, train.p, train.stations, "geometry,compliance@2", tables, rot_meas=rot)
    # the same model from the command line's effect list, the library's ripple defaults
    cals[CLI_FINAL] = uc.fit_labels(robot, train.poses, train.p, train.stations,
                                    "geometry,compliance@2,ripple@1,ripple@2,ripple@3", rot_meas=rot)
    return cals


def score(cal: Calibration, held_c: uc.Series, b: uc.Series, d: uc.Series, d_fit, d_test) -> dict:
    return {"C": uc.summary(uc.errors_mm(cal, held_c)), "B": uc.summary(uc.errors_mm(cal, b)),
            "D": uc.summary(uc.new_station_errors_mm(cal, d, d_fit, d_test))}


def named_causes(cal: Calibration, diag, held_c: uc.Series) -> dict:
    """What the final model says about the robot: compliance, ripple sizes, diagnosis findings."""
    robot = cal.model.robot
    out = {"diagnosis_findings": [], "compliance": None, "ripple": []}
    for f in diag.findings:
        out["diagnosis_findings"].append({"effect": f["effect"], "joint": f["joint"], "value": f["value"],
                                          "unit": f["unit"], "gain_mm": f["gain_mm"],
                                          "text": f["evidence"].get("text", "")})
    maps = cal.model.maps(held_c.poses)
    _, J = cal.model.evaluate(cal.x, held_c.poses, maps)
    for e, sl in zip(cal.model.effects, cal.model.effect_slices()):
        if e.name == "compliance":
            desc = e.describe(cal.x[sl], robot, held_c.poses)
            out["compliance"] = {"joint": e.joint, "rad_per_Nm": desc["value"], "text": desc["text"]}
        elif e.name == "ripple":
            vals = e.values_at_knots(cal.x[sl])
            at_probe = np.linalg.norm(J[:, :, sl] @ cal.x[sl], axis=1) * 1e3
            out["ripple"].append({"joint": e.joint, "range_deg": [float(np.rad2deg(e.knots[0])),
                                                                  float(np.rad2deg(e.knots[-1]))],
                                  "knots": len(e.knots), "rms_mrad": float(np.sqrt(np.mean(vals ** 2)) * 1e3),
                                  "peak_mrad": float(np.max(np.abs(vals)) * 1e3),
                                  "probe_mean_mm": float(at_probe.mean())})
    return out


def run(n_seeds: int, say=print) -> dict:
    robot = uc.ur10()
    C, B, D = uc.load_series("C"), uc.load_series("B"), uc.load_series("D")
    d_fit, d_test = d_split(D.data.n)
    per_seed = {}
    for seed in range(n_seeds):
        t0 = time.perf_counter()
        tr, te = uc.train_split(C.data.n, uc.N_TRAIN, seed)
        cals = model_ladder(robot, C.subset(tr), with_diagnosis=seed == 0)
        diag = cals.pop("_diagnosis", None)
        per_seed[seed] = {name: score(cal, C.subset(te), B, D, d_fit, d_test) for name, cal in cals.items()}
        if seed == 0:
            final = cals[FINAL]
            causes = named_causes(final, diag, C.subset(te))
            rejected = [{k: r.get(k) for k in ("candidate", "reason", "cv_mm", "p_value")} for r in diag.rejected]
            steps = [{"name": s.name, "cv_mm": s.cv_m * 1e3, "n_free": int(s.free.sum())} for s in diag.steps]
        say(f"seed {seed}: {time.perf_counter() - t0:.1f} s")
    names = list(per_seed[0])
    repeated = {}
    for name in names:
        rows = [per_seed[s][name] for s in per_seed if name in per_seed[s]]
        repeated[name] = {f"{k}_mean_mm": {"mean": float(np.mean([r[k]["mean_mm"] for r in rows])),
                                           "min": float(np.min([r[k]["mean_mm"] for r in rows])),
                                           "max": float(np.max([r[k]["mean_mm"] for r in rows]))}
                          for k in ("C", "B", "D")}
        repeated[name]["n_seeds"] = len(rows)
    return {"protocol": {"n_train_C": uc.N_TRAIN, "train_seed": 0, "n_heldout_C": int(C.data.n - uc.N_TRAIN),
                         "n_B": int(B.data.n), "D_registration_poses": len(d_fit), "D_test_poses": len(d_test),
                         "D_split": "numpy default_rng(1) permutation of D's 632 rows: first half registers, "
                                    "second half is predicted",
                         "ripple": {"joints": RIPPLE_JOINTS, "step_deg": RIPPLE_STEP_DEG, "detrend": RIPPLE_DETREND,
                                    "trim": RIPPLE_TRIM}},
            "seed0": per_seed[0], "repeated": repeated, "named_causes": causes,
            "diagnosis": {"steps": steps, "rejected": rejected}}


def render(res: dict) -> str:
    lines = ["| model (trained on 300 C poses, seed 0) | C held-out mean / max | B mean / max | "
             "D mean / max (new station) | C / B / D mean over seeds [min-max] |",
             "|---|---|---|---|---|"]
    for name, r in res["seed0"].items():
        rep = res["repeated"].get(name, {})
        if rep.get("n_seeds", 0) > 1:
            seeds = " / ".join(f"{rep[f'{k}_mean_mm']['mean']:.3f} [{rep[f'{k}_mean_mm']['min']:.2f}-"
                               f"{rep[f'{k}_mean_mm']['max']:.2f}]" for k in ("C", "B", "D"))
            seeds += f" ({rep['n_seeds']} seeds)"
        else:
            seeds = "seed 0 only"
        cells = [f"{r[k]['mean_mm']:.3f} / {r[k]['max_mm']:.2f}" for k in ("C", "B", "D")]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {seeds} |")
    c = res["named_causes"]
    lines.append("")
    if c["compliance"]:
        lines.append(f"- compliance of joint {c['compliance']['joint']}: {c['compliance']['text']}")
    for t in c["ripple"]:
        lines.append(f"- ripple of joint {t['joint']} over {t['range_deg'][0]:.0f}..{t['range_deg'][1]:.0f} deg: "
                     f"rms {t['rms_mrad']:.3f} mrad, peak {t['peak_mrad']:.3f} mrad, moves the probe "
                     f"{t['probe_mean_mm']:.3f} mm on average")
    for f in c["diagnosis_findings"]:
        j = "" if f["joint"] is None else f" joint {f['joint']}"
        lines.append(f"- diagnosis finding: {f['effect']}{j}, gain {f['gain_mm']:.4f} mm ({f['text']})")
    lines.append("- diagnosis ladder: " + "; ".join(f"{s['name']} CV {s['cv_mm']:.4f} mm ({s['n_free']} free)"
                                                 for s in res["diagnosis"]["steps"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="training draws 0..K-1 (seed 0 is the protocol)")
    ap.add_argument("--json", type=Path, default=RESULTS / "ipa_ur10.json")
    args = ap.parse_args(argv)
    if not (uc.DATA_DIR / uc.SERIES_FILES["C"]).exists():
        print(f"IPA data not found under {uc.DATA_DIR.resolve()}", file=sys.stderr)
        return 2
    info = bc.machine()
    t0 = time.perf_counter()
    res = run(args.seeds)
    res["wall_s"] = time.perf_counter() - t0
    res["machine"] = info
    print(render(res))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    bc.write_json(args.json, res)
    print(f"\nwrote {args.json} ({res['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
