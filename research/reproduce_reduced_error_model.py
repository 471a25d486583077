"""Reproduce the experiments (Tables 2-3, Figs. 2-3) of "Reduced Error Model for Learning-based
Calibration of Serial Manipulators" on a simulated compliant iiwa 7.

    python -m research.reproduce_reduced_error_model [--out docs/reduced_error_model] [--quick]

Writes table2.md/.csv, table3.md/.csv, fig2.png, fig3.png and README.md into --out. Progress
goes to stderr, one line per step.
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from manipcal.io.files import save_png, write_text_atomic  # noqa: E402
from manipcal.arm.robot import load_robot  # noqa: E402
from manipcal.arm.simulate import SimSpec, simulate  # noqa: E402
from research.learned_study import compare_on_split, training_size_study  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: The hidden truth: random geometry (simulator default, 0.2 mm / 0.2 mrad per component),
#: gravity compliance of joints 2 and 4, cyclic transmission errors of joints 1 and 2, q3 = 0.
SPEC = SimSpec(n_poses=800, seed=4, compliance={2: 2e-5, 4: 1.5e-5}, transmission={1: 2e-5, 2: 2e-5},
               q_fixed={3: 0.0})
PAPER_TABLE2 = {  # the reduced-error-model paper, Table 2, mm: (degree 2, 3, 4) x (mean, std, max)
    "full": ((0.1658, 0.0972, 0.8147), (0.1583, 0.0889, 0.5612), (0.1570, 0.0878, 0.5242)),
    "rotxyz": ((0.1759, 0.1134, 0.8953), (0.1648, 0.0975, 0.6241), (0.1563, 0.0885, 0.5102)),
}
PAPER_TABLE3 = {25: (0.2979, 0.2965, 8.5011), 35: (0.2469, 0.2047, 6.5084), 45: (0.2316, 0.2047, 4.4081),
               55: (0.2163, 0.1634, 4.8526), 65: (0.2039, 0.1553, 5.2877), 75: (0.2013, 0.1456, 5.3608),
               85: (0.1933, 0.1579, 3.4861), 95: (0.1911, 0.1279, 3.7388), 105: (0.1879, 0.1265, 3.8411),
               115: (0.1841, 0.1162, 3.5205), 125: (0.1799, 0.1044, 2.4463)}
NAMES = {"full": "RotXYZTransXYZ", "rotxyz": "RotXYZ", "-": "-"}


def say(msg: str) -> None:
    print(f"[reduced-error-model] {msg}", file=sys.stderr, flush=True)


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: f"{v:.4f}" if isinstance(v, float) else v for k, v in r.items()})
    return buf.getvalue()


def table2_markdown(rows: list[dict], degrees) -> str:
    head = "| fitted on | error model | method | functions | " + " | ".join(
        f"deg {d} mean | deg {d} std | deg {d} max" for d in degrees) + " |"
    lines = [head, "|" + "---|" * (4 + 3 * len(degrees))]
    refs = [r for r in rows if r["error_model"] == "-"]
    for r in refs:
        lines.append(f"| {r['base']} (no learning) | - | - | - | " + " | ".join(
            f"{r['mean_mm']:.4f} | {r['std_mm']:.4f} | {r['max_mm']:.4f}" for _ in degrees) + " |")
    keys = sorted({(r["base"], r["error_model"], r["method"]) for r in rows if r["error_model"] != "-"},
                  key=lambda k: (k[0] != "nominal", k[2] != "per_pose", k[1] != "full"))
    for base, em, method in keys:
        cells = []
        nf = 0
        for d in degrees:
            r = next(r for r in rows if (r["base"], r["error_model"], r["method"], r["degree"]) == (base, em, method, d))
            nf = r["n_functions"]
            cells.append(f"{r['mean_mm']:.4f} | {r['std_mm']:.4f} | {r['max_mm']:.4f}")
        lines.append(f"| {base} | {NAMES[em]} | {method} | {nf} | " + " | ".join(cells) + " |")
    for em, vals in PAPER_TABLE2.items():
        lines.append(f"| the reduced-error-model paper, Table 2 (real iiwa) | {NAMES[em]} | per_pose | {12 if em == 'rotxyz' else 25} | "
                     + " | ".join(" | ".join(f"{v:.4f}" for v in vals[k]) for k in range(len(degrees))
                                  if k < 3) + " |")
    return "\n".join(lines) + "\n"


def figure2(distances, path: Path) -> None:
    nominal = distances[("nominal", "-", "-", 0)] * 1e3
    geometry = distances[("geometry", "-", "-", 0)] * 1e3
    learned = distances[("nominal", "rotxyz", "per_pose", 3)] * 1e3
    on_geo = distances.get(("geometry", "rotxyz", "per_pose", 3))
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(0, max(nominal.max(), learned.max()), 40)
    ax.hist(nominal, bins, color="tab:red", alpha=0.6, label=f"nominal (mean {nominal.mean():.3f} mm)")
    ax.hist(learned, bins, color="tab:blue", alpha=0.6, label=f"RotXYZ degree 3 (mean {learned.mean():.3f} mm)")
    ax.hist(geometry, bins, histtype="step", color="k", lw=1.5, label=f"geometry only (mean {geometry.mean():.3f} mm)")
    if on_geo is not None:
        ax.hist(on_geo * 1e3, bins, histtype="step", color="tab:green", lw=1.5,
                label=f"geometry + RotXYZ deg 3 (mean {1e3 * on_geo.mean():.3f} mm)")
    ax.set_xlabel("distance error on held-out poses [mm]")
    ax.set_ylabel("poses")
    ax.set_title("Fig. 2 (the reduced-error-model paper) on the simulated compliant iiwa")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def figure3(study, path: Path) -> None:
    sizes = sorted(study)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.boxplot([study[s] * 1e3 for s in sizes], tick_labels=[str(s) for s in sizes], showfliers=True,
               flierprops={"markersize": 2})
    ax.set_xlabel("training points")
    ax.set_ylabel("held-out distance error [mm]")
    ax.set_yscale("log")
    ax.set_title("Fig. 3 (the reduced-error-model paper): RotXYZ, degree 3, on the simulated compliant iiwa")
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "reduced_error_model")
    ap.add_argument("--quick", action="store_true", help="fewer repeats and sizes (a smoke run)")
    args = ap.parse_args(argv)
    t0 = time.time()
    degrees = (2, 3) if args.quick else (2, 3, 4)
    sizes = (25, 75, 125) if args.quick else tuple(range(25, 126, 10))
    repeats = 2 if args.quick else 25

    robot = load_robot("iiwa7")
    say(f"simulating {SPEC.n_poses} poses of the iiwa 7 (compliance {SPEC.compliance}, "
        f"transmission {SPEC.transmission}, q3 = 0)")
    cols, truth = simulate(robot, SPEC)
    q, p = cols["q"], cols["p"]
    order = np.random.default_rng(SPEC.seed).permutation(len(q))
    train, test = order[:100], order[100:700]
    noise = np.linalg.norm(p[test] - truth.p_true[test], axis=1)
    with threadpool_limits(1):  # small matrices: threads only add overhead on 2 cores
        rows, distances = compare_on_split(robot, q, p, train, test, degrees=degrees, progress=say)
        say(f"Table 2 done ({time.time() - t0:.0f} s)")
        study = training_size_study(robot, q, p, sizes, repeats=repeats, progress=say)
    say(f"Table 3 done ({time.time() - t0:.0f} s)")

    out = args.out
    write_text_atomic(out / "table2.csv", csv_text(rows))
    t2 = table2_markdown(rows, degrees)
    write_text_atomic(out / "table2.md", t2)
    rows3 = [{"training_points": s, "mean_mm": 1e3 * d.mean(), "std_mm": 1e3 * d.std(), "max_mm": 1e3 * d.max(),
              "paper_mean_mm": PAPER_TABLE3[s][0], "paper_std_mm": PAPER_TABLE3[s][1], "paper_max_mm": PAPER_TABLE3[s][2]}
             for s, d in sorted(study.items())]
    write_text_atomic(out / "table3.csv", csv_text(rows3))
    t3 = ["| training points | mean, mm | std, mm | max, mm | paper mean | paper std | paper max |", "|---|---|---|---|---|---|---|"]
    t3 += [f"| {r['training_points']} | {r['mean_mm']:.4f} | {r['std_mm']:.4f} | {r['max_mm']:.4f} | "
           f"{r['paper_mean_mm']:.4f} | {r['paper_std_mm']:.4f} | {r['paper_max_mm']:.4f} |" for r in rows3]
    write_text_atomic(out / "table3.md", "\n".join(t3) + "\n")
    figure2(distances, out / "fig2.png")
    figure3(study, out / "fig3.png")
    readme = [
        "# The reduced-error-model paper reproduced on a simulated compliant iiwa 7",
        "",
        f"Generated by `python -m research.reproduce_reduced_error_model{' --quick' if args.quick else ''}` "
        f"in {time.time() - t0:.0f} s.",
        "",
        f"Data: `{SPEC}`.",
        f"Split as in the reduced-error-model paper: 100 training and 600 test poses of 800. Tracker noise floor on the test "
        f"poses: mean {1e3 * noise.mean():.4f} mm.",
        "Registration + tool are fitted on the training poses with the nominal model, then each learned "
        "model is fitted on the base-frame residual (rows `nominal`) or on the residual a geometric "
        "calibration leaves (rows `geometry`). Distance errors on held-out poses, mm.",
        "",
        "## Table 2",
        "",
        t2,
        "## Table 3 (RotXYZ, degree 3, per-pose; "
        f"{repeats} repeats of 5-fold CV, each pose tested once per repeat)",
        "",
        "\n".join(t3),
        "",
        "![Fig. 2](fig2.png)",
        "",
        "![Fig. 3](fig3.png)",
        "",
    ]
    write_text_atomic(out / "README.md", "\n".join(readme))
    print(t2)
    print("\n".join(t3))
    say(f"wrote {out} in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
