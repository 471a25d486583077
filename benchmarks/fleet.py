"""Issue 30: fleet priors, measured on a simulated fleet of iiwa units.

The fleet (:mod:`manipcal.fleet.simulate`, fleet seed 0): every unit shares joint offsets at
joints 2 and 4 (+1.0 and -1.3 mrad) and the compliance of joints 2 and 4 (each sag ~0.3 mm,
``compliant_scenario``); the unit-to-unit spread is 1/4 of the shared part (offsets and
compliances scatter by 25 % of their shared value, every placement's random geometry by
0.04 mm / 0.04 mrad per component, masses by 5 %). Each unit is measured at 100 random poses
(positions only, 0.01 mm tracker noise).

Sections (``--only a,b``; results merged into ``results/fleet.json``):

* ``build``: 30 units written as tracker CSVs, ``manipcal fleet calibrate DIR --jobs 1`` and
  ``--jobs 2`` (library call; wall time of each, the load beside it); the ``--jobs 2`` run's
  ``fleet_prior.json`` is the K = 30 prior. Target: jobs 2 <= 0.6x jobs 1.
* ``leftout``: 10 units of the same fleet that are not in it (units 30-39), each calibrated
  (``run_calibrate``, the diagnosis) from N = 10, 15, 20 poses, planned (``make_plan(prior=)``
  under the K = 30 prior) and random (the unit's first N random poses), with the fleet prior and
  with the generic prior at the same poses, scored on 600 new random poses of the unit: mean
  distance error / noise floor (the noise-free points' own error on the same measurements),
  and the share of the 600 points within their u95 (``Calibration.u95``; ~95 % when it is honest).
  Targets: fleet prior <= 1.3x at 15 planned poses, <= 1.5x at 10, every left-out unit.
* ``K``: the same at 15 planned poses (planned under each K's prior) and 20 random poses with
  priors from K = 3, 5, 10, 30 units (the first K of the fleet); target: K = 3 no worse than the
  generic prior (compared at 20 random poses, where the generic prior runs).
* ``fault``: a unit with a fault its fleet lacks, 5 seeds, calibrated under the K = 30 prior from
  20 and 30 random poses: a transmission error at joint 6 (0.3 mm at the reflector), named as an
  effect? joint 2 at half the fleet's stiffness, its compliance@2 block beyond the 99th percentile
  of the fleet? And the unit flagged as unusual? Target: 5 of 5.
* ``ur10``: the IPA UR10 (series C, 300 random poses, default calibrate) as a fleet of one:
  ``manipcal fleet prior`` refuses it (exit 2) and says why.

``python -m benchmarks.fleet [--only build,leftout,K,fault,ur10] [--units 10] [--workdir DIR]`` (from the
checkout root)
(``--units``: left-out units of ``leftout`` and ``K``; the smallest honest run is ``--units 3``).
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import json
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from manipcal.arm.calibration import load_calibration
from manipcal.arm.plan import make_plan
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import simulate
from manipcal.errors import CalibrationError
from manipcal.fleet.batch import calibrate_fleet
from manipcal.fleet.prior import estimate_fleet, load_fleet_prior
from manipcal.fleet.simulate import SPREAD, transmission_fault, unit_spec, write_fleet
from manipcal.io.tracker import TrackerData
from manipcal.pipeline.run import run_calibrate

RESULTS = bc.REPO / "benchmarks" / "results" / "fleet.json"
SECTIONS = ("build", "leftout", "K", "fault", "ur10")
K_FLEET, N_FLEET, N_TEST = 30, 100, 600
POSES = (10, 15, 20)
KS = (3, 5, 10, 30)
FIRST_LEFT_OUT = 30
FAULT_SEEDS = (0, 1, 2, 3, 4)
#: The faults a unit has and its fleet lacks: a transmission error at joint 6 (0.3 mm at the
#: reflector) and joint 2 at half the fleet's stiffness (twice its compliance).
FAULTS = ("transmission@6", "half stiffness@2")
HALF_STIFFNESS_2 = {"compliance_factor": {2: 2.0}}
CANDIDATES = 3000

log = logging.getLogger("bench.fleet")


def _say(sec, row):
    print(f"[{sec}] " + json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}),
          flush=True)


def _data(cols, idx, source="unit") -> TrackerData:
    idx = np.asarray(idx)
    return TrackerData(q=cols["q"][idx], p=cols["p"][idx], station=cols["station"][idx], temp_c=None, rot=None,
                       direction=cols["direction"][idx], source=source, rows=np.arange(1, len(idx) + 1))


def _ratio(cal, cols, truth, te) -> float:
    p = cal.predict(cols["q"][te], station=cols["station"][te])
    err = np.linalg.norm(p - cols["p"][te], axis=1).mean()
    return float(err / np.linalg.norm(truth.p_true[te] - cols["p"][te], axis=1).mean())


def _u95(cal, cols, te) -> dict:
    """u95 on the test poses: the share of their errors within it, its median and the errors' [mm]."""
    p = cal.predict(cols["q"][te], station=cols["station"][te])
    err = np.linalg.norm(p - cols["p"][te], axis=1)
    r = cal.u95(cols["q"][te], station=cols["station"][te])
    return {"u95_covered": float(np.mean(err <= r)), "u95_median_mm": float(np.median(r) * 1e3),
            "error_median_mm": float(np.median(err) * 1e3)}


def _calibrate(robot, cols, truth, tr, te, out, prior):
    """(ratio, u95 coverage, selected, named, directions left to the prior, outlying) or the refusal."""
    try:
        res = run_calibrate(robot, _data(cols, tr), out, plots=False, force=True, prior=prior, test_fraction=0)
    except CalibrationError as exc:
        return {"refused": " ".join(str(exc).split())[-120:]}
    rep = res.report
    row = {"ratio": _ratio(res.calibration, cols, truth, te), **_u95(res.calibration, cols, te),
           "selected": rep["selected"], "named": [d["effect"] for d in rep["decisions"] if d["status"] == "named"]}
    if "fleet" in rep:
        f = rep["fleet"]
        row.update(left_to_prior=f["directions"]["n_left"], of=f["directions"]["n_directions"],
                   outlying=f["outlying"], outlying_blocks=f["outlying_blocks"], own_effects=f["own_effects"])
    return row


class Bench:
    def __init__(self, workdir: Path, n_units: int, spread: float = SPREAD):
        self.work = workdir
        self.spread = spread
        self.robot = load_robot("iiwa7")
        self.n_units = n_units
        self.plans: dict = {}

    # -- build -------------------------------------------------------------------------------
    def prior_path(self) -> Path:
        return self.work / "fleet_jobs2" / "fleet_prior.json"

    def build(self) -> dict:
        folder = self.work / "units"
        t0 = time.perf_counter()
        write_fleet(self.robot, folder, K_FLEET, N_FLEET, spread=self.spread)
        t_sim = time.perf_counter() - t0
        out = {"n_units": K_FLEET, "n_poses": N_FLEET, "simulate_s": t_sim, "spread": self.spread}
        for jobs in (1, 2):
            load0 = bc.load()
            t0 = time.perf_counter()
            res = calibrate_fleet(folder, self.work / f"fleet_jobs{jobs}", jobs=jobs, force=True)
            out[f"jobs{jobs}_s"] = time.perf_counter() - t0
            out[f"jobs{jobs}_units_s"] = res["wall_s"]
            out[f"jobs{jobs}_load"] = [load0, bc.load()]
            _say("build", {"jobs": jobs, "wall_s": out[f"jobs{jobs}_s"], "load": out[f"jobs{jobs}_load"]})
            if jobs == 1:   # the units' CPU times, for the projection on two free cores
                cpu = [u["cpu_s"] for u in res["units"] if u["ok"]]
                out["jobs1_serial_s"] = out["jobs1_s"] - res["wall_s"]
        fp = load_fleet_prior(self.prior_path())
        out["ratio_jobs2_to_jobs1"] = out["jobs2_s"] / out["jobs1_s"]
        # this session's processes share one autogroup's CPU share (Linux sched_autogroup): under
        # other agents' load two workers get no more CPU than one; the projection on two free cores
        # deals the units' CPU times to two workers in file order, as the pool does
        ends = [0.0, 0.0]
        for c in cpu:
            ends[int(np.argmin(ends))] += c
        serial = out["jobs1_serial_s"]
        out["units_cpu_s"] = float(np.sum(cpu))
        out["projected_jobs1_s"] = serial + float(np.sum(cpu))
        out["projected_jobs2_s"] = serial + max(ends)
        out["projected_ratio"] = out["projected_jobs2_s"] / out["projected_jobs1_s"]
        out["findings"] = [f["text"] for f in fp.findings()]
        out["shrinkage"], out["inflation"], out["n_parameters"] = fp.shrinkage, fp.inflation, len(fp.names)
        out["outlying_units"] = [u["name"] for u in fp.units if u["outlying"]]
        mu = dict(zip(fp.names, fp.mean))
        out["recovered"] = {nm: mu.get(nm) for nm in ("offset2", "offset4", "compliance2", "compliance4")}
        out["hidden"] = {"offset2": 1.0e-3, "offset4": -1.3e-3,
                         **{f"compliance{j}": c for j, c in unit_spec(self.robot, 0, N_FLEET, spread=0.0)
                            .compliance.items()}}
        _say("build", {"ratio": out["ratio_jobs2_to_jobs1"], "shrinkage": fp.shrinkage})
        return out

    def prior_of(self, K: int):
        """The prior of the first K units of the fleet (K = 30: the build's)."""
        if K == K_FLEET:
            return load_fleet_prior(self.prior_path())
        units = sorted((self.work / "fleet_jobs2" / "units").iterdir())[:K]
        fp = estimate_fleet([load_calibration(u / "calibration.json") for u in units], [u.name for u in units])
        path = self.work / f"fleet_prior_K{K}.json"
        fp.save(path)
        return load_fleet_prior(path)

    def plan(self, K: int, n: int, fp):
        if (K, n) not in self.plans:
            t0 = time.perf_counter()
            plan = make_plan(self.robot, n, prior=fp, seed=0, candidates=CANDIDATES)
            self.plans[K, n] = (plan.q, time.perf_counter() - t0, plan.summary["predicted"])
        return self.plans[K, n]

    def unit(self, u: int, n: int, fault=None, q=None):
        """A unit's n training poses (its random ones, or ``q``) and the 600 random test poses."""
        spec = unit_spec(self.robot, u, n + N_TEST, fault=fault, spread=self.spread)
        cols, truth = simulate(self.robot, spec)
        if q is not None:
            cols, truth = simulate(self.robot, spec, q=np.vstack([q, cols["q"][n:]]))
        return cols, truth, np.arange(n), np.arange(n, n + N_TEST)

    # -- left-out units ----------------------------------------------------------------------
    def leftout(self, Ks=(K_FLEET,), poses=POSES, designs=("planned", "random"), section="leftout") -> dict:
        rows = []
        for K in Ks:
            fp = self.prior_of(K)
            for n in poses:
                for design in designs:
                    q = self.plan(K, n, fp)[0] if design == "planned" else None
                    for u in range(FIRST_LEFT_OUT, FIRST_LEFT_OUT + self.n_units):
                        cols, truth, tr, te = self.unit(u, n, q=q)
                        for which, prior in (("fleet", fp), ("generic", None)):
                            if which == "generic" and section == "K" and K != KS[0]:
                                continue   # the generic prior does not depend on K: once
                            t0 = time.perf_counter()
                            row = {"K": K, "n": n, "design": design, "unit": u, "prior": which,
                                   **_calibrate(self.robot, cols, truth, tr, te, self.work / "cal", prior),
                                   "wall_s": time.perf_counter() - t0}
                            rows.append(row)
                            _say(section, row)
        return {"rows": rows, "plans": {f"K{K}_n{n}": {"wall_s": v[1], "predicted": v[2]}
                                         for (K, n), v in self.plans.items()}, "summary": summarise(rows)}

    def ks(self) -> dict:
        out = self.leftout(Ks=KS, poses=(15,), designs=("planned",), section="K")
        out2 = self.leftout(Ks=KS, poses=(20,), designs=("random",), section="K")
        rows = out["rows"] + out2["rows"]
        return {"rows": rows, "plans": {**out["plans"], **out2["plans"]}, "summary": summarise(rows)}

    # -- a fault the fleet lacks ---------------------------------------------------------------
    def fault(self) -> dict:
        fp = self.prior_of(K_FLEET)
        mean = dict(zip(fp.names, fp.mean))
        spread = dict(zip(fp.names, np.sqrt(np.diag(fp.population))))
        rows = []
        for kind in FAULTS:
            for seed in FAULT_SEEDS:
                fault = transmission_fault(self.robot, 6, seed=seed) if kind == "transmission@6" else HALF_STIFFNESS_2
                for n in (20, 30):
                    cols, truth, tr, te = self.unit(200 + seed, n, fault=fault)
                    out = self.work / "cal"
                    row = {"fault": kind, "seed": seed, "n": n, **_calibrate(self.robot, cols, truth, tr, te, out, fp)}
                    if kind == "transmission@6":   # an effect the fleet's model lacks: named by the diagnosis
                        row["named_fault"] = "transmission@6" in row.get("named", [])
                    else:   # the fleet's own compliance@2, off the fleet: its block beyond the 99th percentile
                        row["named_fault"] = "compliance@2" in row.get("outlying_blocks", [])
                        if "ratio" in row:
                            cal = load_calibration(out / "calibration.json")
                            c2 = float(cal.x[cal.model.space().index("compliance2")])
                            row.update(compliance2=c2, fleet_compliance2=mean["compliance2"],
                                       spreads_off=(c2 - mean["compliance2"]) / spread["compliance2"])
                    rows.append(row)
                    _say("fault", row)
        summ = {f"{kind} n{n}": {"named": sum(r["named_fault"] for r in rows if r["n"] == n and r["fault"] == kind),
                                 "flagged": sum(bool(r.get("outlying")) for r in rows
                                                if r["n"] == n and r["fault"] == kind), "of": len(FAULT_SEEDS)}
                for kind in FAULTS for n in (20, 30)}
        return {"rows": rows, "summary": summ}

    # -- the UR10 as a fleet of one ------------------------------------------------------------
    def ur10(self) -> dict:
        from manipcal.__main__ import main
        from manipcal.io.ipa import import_ipa
        from manipcal.io.tracker import read_tracker_csv, write_tracker_csv

        if not bc.IPA_SERIES_C.is_file():
            return {"skipped": f"{bc.IPA_SERIES_C} not found"}
        robot = load_robot("ur10")
        csv = self.work / "series_C.csv"
        import_ipa(bc.IPA_SERIES_C, csv, station="C")
        data = read_tracker_csv(csv, robot.n_joints, robot.lower, robot.upper)
        pick = np.sort(np.random.default_rng(0).permutation(data.n)[:300])
        sub = TrackerData(q=data.q[pick], p=data.p[pick], station=data.station[pick], temp_c=None,
                          rot=None if data.rot is None else data.rot[pick], direction=None, source=str(csv),
                          rows=np.arange(1, 301))
        write_tracker_csv(self.work / "ur10_300.csv", sub)
        sub = read_tracker_csv(self.work / "ur10_300.csv", robot.n_joints, robot.lower, robot.upper)
        t0 = time.perf_counter()
        run_calibrate(robot, sub, self.work / "ur10", plots=False, force=True)
        t_cal = time.perf_counter() - t0
        cal = self.work / "ur10" / "calibration.json"
        import contextlib
        import io
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["fleet", "prior", str(cal), "--out", str(self.work / "ur10_prior.json"), "--force"])
        row = {"exit": code, "message": err.getvalue().strip(), "calibrate_s": t_cal,
               "prior_written": (self.work / "ur10_prior.json").exists()}
        _say("ur10", row)
        return row


def summarise(rows: list[dict]) -> dict:
    """Per (K, n, design, prior): the ratios' max, median, the units within the targets, refusals;
    the u95 coverage of the units' test poses (min, median, max, and pooled over the units)."""
    out = {}
    for r in rows:
        key = f"K{r['K']} n{r['n']} {r['design']} {r['prior']}"
        d = out.setdefault(key, {"ratios": [], "covered": [], "refused": 0})
        if "refused" in r:
            d["refused"] += 1
        else:
            d["ratios"].append(r["ratio"])
            if "u95_covered" in r:
                d["covered"].append(r["u95_covered"])
    for d in out.values():
        v, c = d.pop("ratios"), d.pop("covered")
        if v:
            d.update(n=len(v), max=float(np.max(v)), median=float(np.median(v)), min=float(np.min(v)),
                     within_1_3=int(np.sum(np.array(v) <= 1.3)), within_1_5=int(np.sum(np.array(v) <= 1.5)))
        if c:   # every unit has N_TEST test poses: the pooled share is the mean
            d["u95_covered"] = {"min": float(np.min(c)), "median": float(np.median(c)), "max": float(np.max(c)),
                                "pooled": float(np.mean(c))}
    return out


def targets(sections: dict) -> list[dict]:
    out = []
    b = sections.get("build")
    if b:
        out.append({"target": "fleet calibrate --jobs 2 <= 0.6x --jobs 1 (measured, loaded machine)",
                    "value": b["ratio_jobs2_to_jobs1"], "met": b["ratio_jobs2_to_jobs1"] <= 0.6})
        if "projected_ratio" in b:
            out.append({"target": "fleet calibrate --jobs 2 <= 0.6x --jobs 1 (projected on 2 free cores from CPU times)",
                        "value": b["projected_ratio"], "met": b["projected_ratio"] <= 0.6})
    lo = (sections.get("leftout") or {}).get("summary", {})
    for n, lim in ((15, 1.3), (10, 1.5)):
        s = lo.get(f"K30 n{n} planned fleet")
        if s and "max" in s:
            out.append({"target": f"fleet prior, {n} planned poses: every left-out unit <= {lim}x", "value": s["max"],
                        "met": s["max"] <= lim})
    ks = (sections.get("K") or {}).get("summary", {})
    a, g = ks.get("K3 n20 random fleet"), ks.get("K3 n20 random generic")
    if a and g and "max" in a and "max" in g:
        out.append({"target": "K = 3: no worse than the generic prior (20 random poses, median)",
                    "value": [a["median"], g["median"]], "met": a["median"] <= g["median"]})
    f = (sections.get("fault") or {}).get("summary")
    if f:
        for key, s in f.items():
            kind, _, n = key.rpartition(" n") if " n" in key else ("transmission@6", "", key)
            what = ("transmission error at joint 6 named" if kind == "transmission@6" else
                    "half stiffness at joint 2: compliance@2 flagged off the fleet")
            out.append({"target": f"{what} and the unit unusual, {n} poses, 5 of 5",
                        "value": [s["named"], s["flagged"]], "met": s["named"] == s["of"] and s["flagged"] == s["of"]})
    u = sections.get("ur10")
    if u and "exit" in u:
        out.append({"target": "UR10 as a fleet of one: refused", "value": u["exit"], "met": u["exit"] == 2
                    and not u["prior_written"]})
    return out


def main(argv=None) -> int:
    ap = bc.section_parser(__doc__, SECTIONS, "unused", RESULTS)
    ap.add_argument("--units", type=int, default=10, help="left-out units of leftout and K (default 10)")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--spread", type=float, default=SPREAD,
                    help=f"unit-to-unit spread over the shared part (default {SPREAD}; a sensitivity run: another "
                         "--workdir and --json)")
    ap.add_argument("--poses", type=int, nargs="+", default=list(POSES), help="leftout: training poses per unit")
    a = ap.parse_args(argv)
    work = a.workdir or Path(tempfile.gettempdir()) / "manipcal-bench-fleet"
    work.mkdir(parents=True, exist_ok=True)
    b = Bench(work, a.units, a.spread)
    runners = {"build": b.build, "leftout": lambda: b.leftout(poses=tuple(a.poses)), "K": b.ks, "fault": b.fault, "ur10": b.ur10}
    doc = bc.run_sections(ap, a.only, SECTIONS, runners, a.json, targets)
    for t in doc["targets"]:
        print(("MET  " if t["met"] else "MISS ") + f"{t['target']}: {t['value']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
