"""manipcal benchmarks: speed, memory, held-out accuracy, and FIGAROH side by side.

    python -m benchmarks.run [--quick] [--json benchmarks/results/run.json] [--only SECTION ...]

Sections (``benchmarks/README.md`` says what each number means):

* ``jacobian``   analytic identification Jacobian vs central finite differences (iiwa, 800 poses,
                 42 error-frame + 3 tool parameters);
* ``diagnosis``  full diagnosis wall time against the number of poses (simulated iiwa, hidden
                 compliance); target: 800 poses under 60 s;
* ``prediction`` ``Calibration.predict`` throughput against a Pinocchio FK loop; target: at least
                 half the FK-loop throughput;
* ``memory``     peak RSS of the diagnosis (800, 3000 poses), each in a fresh subprocess;
* ``series_a``   the default ``python -m manipcal calibrate`` on IPA series A (1500, 3000, 6000
                 poses and all 11911; quick: all only), wall time and peak RSS, each in a fresh
                 subprocess; target: all of it in <= 30 s and <= 600 MB;
* ``accuracy``   held-out error of nominal / geometry / selected models against the noise floor
                 (simulated iiwa scenarios, real UR10 series C when /work/shared is present);
* ``figaroh``    manipcal's geometric calibration and FIGAROH's on the same training poses;
* ``ur10_splits`` (only when asked) the UR10 comparison repeated on ``--splits`` random draws.

``--quick`` runs a reduced set (fewer poses, no 3000-pose runs, no FIGAROH full_params on the
real UR10) in under two minutes. Every BLAS/OpenMP pool runs on one thread (set through the
environment before numpy loads; the FIGAROH subprocess inherits it). The JSON is written
atomically; the machine, the command and the load averages are recorded in it.
"""
from __future__ import annotations

from benchmarks import bench_common as bc  # noqa: I001  (first: the thread limits)

import argparse
import sys
import time
from pathlib import Path

from benchmarks import bench_accuracy, bench_core, bench_figaroh

SECTIONS = ("jacobian", "diagnosis", "prediction", "memory", "series_a", "accuracy", "figaroh", "ur10_splits")
#: Sections run by default (``ur10_splits`` takes 2-3 minutes of FIGAROH per draw: ask for it).
DEFAULT_SECTIONS = SECTIONS[:-1]
RESULTS = Path(__file__).resolve().parent / "results"


def run_sections(sections, quick: bool, n_splits: int = 5) -> dict:
    """Run the chosen sections; a dict of their results (see each ``bench_*`` function)."""
    out = {}
    runners = {
        "jacobian": lambda: bench_core.bench_jacobian(800),
        "diagnosis": lambda: bench_core.bench_diagnosis((100, 400, 800) if quick else (100, 400, 800, 3000)),
        "prediction": lambda: bench_core.bench_prediction(),
        "memory": lambda: bench_core.bench_memory((800,) if quick else (800, 3000)),
        "series_a": lambda: bench_core.bench_series_a((None,) if quick else (1500, 3000, 6000, None)),
        "accuracy": lambda: bench_accuracy.bench_accuracy(*((400, 200) if quick else (800, 400))),
        "figaroh": lambda: bench_figaroh.bench_figaroh(quick),
        "ur10_splits": lambda: bench_figaroh.bench_ur10_splits(tuple(range(n_splits))),
    }
    for name in sections:
        print(f"[{time.strftime('%H:%M:%S')}] {name} (load {bc.load()})", flush=True)
        t0 = time.perf_counter()
        out[name] = runners[name]()
        out[name]["section_wall_s"] = time.perf_counter() - t0
        print(render(name, out[name]), flush=True)
    return out


def render(name: str, r: dict) -> str:
    """The printed table of one section."""
    if name == "jacobian":
        return bc.table([r], [("n_poses", "poses", "d"), ("n_params", "params", "d"),
                              ("analytic_s", "analytic s", ".4f"), ("finite_diff_s", "central FD s", ".3f"),
                              ("speedup", "FD/analytic", ".1f"), ("max_abs_diff", "max |diff| m/unit", ".2e")])
    if name == "diagnosis":
        return bc.table(r["rows"], [("n_poses", "poses", "d"), ("wall_s", "diagnosis s", ".2f"),
                                    ("selected", "selected model", ""), ("cv_mm", "CV mm", ".4f"),
                                    ("load", "load 1/5/15 min", "")])
    if name == "prediction":
        text = bc.table(r["rows"], [("model", "calibration", ""), ("case", "case", ""),
                                    ("fk_loop_per_s", "FK loop poses/s", ",.0f"),
                                    ("predict_per_s", "predict poses/s", ",.0f"), ("ratio", "predict/FK", ".3f")])
        lines = [text]
        for model, prof in r["profiles"].items():
            lines.append(f"cProfile of one batched predict, {model} (top by own time):")
            lines += [f"  {ln}" for ln in prof["batched"][:7]]
        return "\n".join(lines)
    if name == "memory":
        return bc.table(r["rows"], [("n_poses", "poses", "d"), ("peak_rss_mb", "peak RSS MB", ".0f"),
                                    ("before_diagnosis_mb", "before diagnosis MB", ".0f"),
                                    ("diagnosis_increase_mb", "diagnosis adds MB", ".0f"),
                                    ("wall_s", "diagnosis s", ".1f"), ("error", "error", "")])
    if name == "series_a":
        if r.get("skipped"):
            return r["skipped"]
        return bc.table(r["rows"], [("n_poses", "poses", "d"), ("wall_s", "run s", ".1f"),
                                    ("process_s", "process s", ".1f"), ("peak_rss_mb", "peak RSS MB", ".0f"),
                                    ("selected", "selected model", ""), ("load", "load 1/5/15 min", ""),
                                    ("error", "error", "")])
    if name == "accuracy":
        text = bc.table(r["rows"], [
            ("data", "data", ""), ("n_train", "train", "d"), ("n_test", "test", "d"),
            ("nominal_mean_mm", "nominal mm", ".4f"), ("geometry_mean_mm", "geometry mm", ".4f"),
            ("selected_mean_mm", "selected mm", ".4f"), ("selected_max_mm", "sel. max mm", ".4f"),
            ("noise_floor_mm", "noise floor mm", ".4f"), ("selected", "selected model", "")])
        return text + (f"\n{r['ur10_skipped']}" if "ur10_skipped" in r else "")
    if name == "figaroh":
        rows = [dict(x, label=f"{x['tool']}" + (f" ({x['estimation']})" if x.get("estimation") else ""))
                for x in r["rows"]]
        text = bc.table(rows, [
            ("data", "data", ""), ("mode", "mode", ""), ("label", "tool (selection)", ""),
            ("status", "status", ""), ("n_params", "params", "d"), ("train_rms_mm", "train RMS mm", ".4f"),
            ("test_mean_mm", "test mean mm", ".4f"), ("test_max_mm", "test max mm", ".4f"),
            ("noise_floor_mm", "noise floor mm", ".4f"), ("fit_wall_s", "fit s", ".2f")])
        lines = [text]
        for x in r["rows"]:
            if x["tool"] == "figaroh" and x.get("status") != "ok":
                lines.append(f"  FIGAROH {x['mode']} on {x['data']}: {x.get('status')}: {x.get('error')}")
            if x["tool"] == "figaroh" and x.get("note"):
                extra = [s for s in x["note"].split("; ") if "kept" in s or "overwrote" in s]
                for s in extra:
                    lines.append(f"  note ({x['mode']}, {x.get('estimation')}, {x['data']}): {s}")
        lines += [f"  {s}" for s in r["skipped"]]
        return "\n".join(lines)
    if name == "ur10_splits":
        text = bc.table(r["rows"], [
            ("seed", "draw seed", "d"), ("manipcal_test_mean_mm", "manipcal mm", ".4f"),
            ("figaroh_test_mean_mm", "FIGAROH mm", ".4f"), ("diff_um", "diff um", "+.2f"),
            ("manipcal_n_params", "manipcal p", "d"), ("figaroh_n_params", "FIGAROH p", "d"),
            ("manipcal_fit_s", "manipcal s", ".2f"), ("figaroh_fit_s", "FIGAROH s", ".1f")])
        if r.get("skipped"):
            return r["skipped"]
        return text + (f"\nmanipcal at least as accurate on {r['manipcal_as_accurate']} of {r['compared']} draws; "
                       f"mean difference {r['mean_diff_um']:+.2f} um")
    raise KeyError(name)


def summarize_targets(res: dict) -> list[dict]:
    """The targets of the briefs, met or not, with the numbers."""
    out = []
    if "diagnosis" in res:
        d = res["diagnosis"]
        row = next((x for x in d["rows"] if x["n_poses"] == 800), None)
        if row:
            out.append({"target": "diagnosis of 800 poses under 60 s", "met": d["met"],
                        "value": f"{row['wall_s']:.1f} s (load {row['load'][0]})"})
    if "series_a" in res and res["series_a"].get("met") is not None:
        a = res["series_a"]
        row = max(a["rows"], key=lambda x: x.get("n_poses", 0))
        out.append({"target": f"default calibrate on IPA series A in <= {a['target_s']:.0f} s and "
                              f"<= {a['target_mb']:.0f} MB", "met": a["met"],
                    "value": f"{row['process_s']:.1f} s, {row['peak_rss_mb']:.0f} MB (load {row['load'][0]})"})
    if "prediction" in res:
        p = res["prediction"]
        worst = min((x for x in p["rows"] if x["case"].startswith("batched")), key=lambda x: x["ratio"])
        one = min((x for x in p["rows"] if x["case"].startswith("one pose")), key=lambda x: x["ratio"])
        point = min((x for x in p["rows"] if x["case"].startswith("point_predictor")), key=lambda x: x["ratio"])
        out.append({"target": "batched calibrated prediction >= 0.5 x FK-loop throughput", "met": p["met_batched"],
                    "value": f"worst ratio {worst['ratio']:.3f} ({worst['model']}, {worst['case']})"})
        out.append({"target": "one-pose calibrated prediction >= 0.5 x FK-loop throughput", "met": p["met_one_pose"],
                    "value": f"worst ratio {one['ratio']:.4f} ({one['model']})"})
        out.append({"target": "same, with Calibration.point_predictor()", "met": p["met_point_predictor"],
                    "value": f"worst ratio {point['ratio']:.3f} ({point['model']})"})
    if "figaroh" in res:
        for t in res["figaroh"]["targets"]:
            label = f"{t['data']}, {t['mode']}"
            if not t["compared"]:
                out.append({"target": f"manipcal as accurate as FIGAROH and faster: {label}", "met": None,
                            "value": f"not compared: {t['why']}"})
                continue
            out.append({"target": f"manipcal as accurate as FIGAROH: {label}", "met": t["as_accurate"],
                        "value": f"{t['manipcal_test_mean_mm']:.4f} vs {t['figaroh_test_mean_mm']:.4f} mm "
                                 f"({t['accuracy_diff_um']:+.2f} um)"})
            out.append({"target": f"manipcal faster than FIGAROH: {label}", "met": t["faster"],
                        "value": f"{t['manipcal_fit_s']:.2f} vs {t['figaroh_fit_s']:.2f} s (x{t['speedup']:.1f})"})
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reduced set, under two minutes")
    parser.add_argument("--json", type=Path, help="output (default benchmarks/results/run.json, "
                                                  "quick.json with --quick)")
    parser.add_argument("--only", nargs="+", choices=SECTIONS,
                        help="run only these sections (default: all but ur10_splits)")
    parser.add_argument("--splits", type=int, default=5,
                        help="ur10_splits: number of random 300-pose training draws (seeds 0..K-1)")
    args = parser.parse_args(argv)
    out_path = args.json or RESULTS / ("quick.json" if args.quick else "run.json")
    sections = args.only or list(DEFAULT_SECTIONS)
    t0 = time.perf_counter()
    record = {"machine": bc.machine(), "quick": args.quick, "sections": sections}
    print(f"manipcal benchmarks ({'quick' if args.quick else 'full'}); BLAS threads: "
          f"{record['machine']['threads']}; nproc {record['machine']['nproc']}; load {bc.load()}")
    record["results"] = run_sections(sections, args.quick, args.splits)
    record["targets"] = summarize_targets(record["results"])
    record["machine"]["loadavg_end"] = bc.load()
    record["total_wall_s"] = time.perf_counter() - t0
    print("\ntargets:")
    print(bc.table([dict(t, met={True: "yes", False: "NO", None: "n/a"}[t["met"]]) for t in record["targets"]],
                   [("target", "target", ""), ("met", "met", ""), ("value", "measured", "")]))
    print(f"\ntotal {record['total_wall_s']:.0f} s; load at end {bc.load()}; written {out_path}")
    bc.write_json(out_path, record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
