"""The Sweeper's experiments (M. Habibnejad Korayem and A. Nakhaei, "Design and performance tests of
a mobile mechanical manipulator", Sec. 6) on a simulated Sweeper with hidden errors.

Usage::

    python scripts/sweeper_sim.py [--out docs/sweeper] [--seed 1] [--mc 0] [--no-diagnosis]

The TRUE robot has a right wheel 0.4 % larger than nominal and a wheelbase 0.5 % short (see
``HIDDEN``). The script plans every experiment from the nominal spec, simulates it
(:mod:`manipcal.mobile.simulate`), analyses it (:mod:`manipcal.mobile.papers.sweeper`), writes the
circle and square trial tables in the format of ``mobile/trials/sweeper_circle.csv``
(``sim_circle.csv``, ``sim_square.csv``), the Sweeper paper's statistics of both
(:func:`manipcal.mobile.papers.sweeper_stats.analyse_trials`), ``summary.json``, ``results.md`` and
the plots ``circle_errors.png``, ``circle_scatter.png``, ``square_errors.png``. It then runs the
base diagnosis (:func:`manipcal.mobile.diagnose.diagnose`) on tracked squares and circles.
``--mc N`` repeats the circle experiment N times to estimate how often the Sweeper paper's conclusions
(line accepted, slope significant) hold.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from manipcal.io.files import save_png, write_text_atomic
from manipcal.mobile import simulate as SB
from manipcal.mobile.papers import sweeper as S
from manipcal.mobile.model import load_spec
from manipcal.mobile.diagnose import diagnose
from manipcal.viz.scene import import_pyplot

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "mobile" / "robots" / "sweeper.toml"
MM = 1e3
#: Hidden errors: relative error of the right wheel's diameter, of the wheelbase.
HIDDEN = {"right_diameter": 0.004, "wheelbase": -0.005}
NOISE = SB.NoiseModel(slip=0.002, placement_m=0.006)


def robots():
    """Nominal spec (seed pulse mapping) and the TRUE spec with the hidden errors."""
    nominal = S.pulse_spec(load_spec(SPEC))
    right = int(np.argmin(nominal.positions[:, 1]))
    dD = np.zeros(2)
    dD[right] = HIDDEN["right_diameter"] * nominal.diameters[right]
    return nominal, SB.true_spec(nominal, dD, HIDDEN["wheelbase"] * nominal.wheelbase)


def circle_programs(nominal, n=6):
    return [S.plan_circle(nominal, a) for a in S.PAPER_CIRCLE_ALPHAS for _ in range(n)]


def square_programs(nominal, n=6):
    return [S.plan_square(nominal, S.PAPER_SQUARE_UNIT_M * a, 1, alpha=a)
            for a in S.PAPER_SQUARE_ALPHAS for _ in range(n)]


def _axis_summary(axis, slope):
    d = axis.as_dict(scale=MM)
    d.update(P_se=slope.se * MM, P_t=slope.t, P_p=slope.p_value, P_significant=slope.significant)
    return {k: v for k, v in d.items() if k != "decisions"} | {"decisions": d["decisions"]}


def _fit_summary(fit):
    return {"d_right_mm": fit.d_right_m * MM, "d_left_mm": fit.d_left_m * MM,
            "wheelbase_mm": fit.wheelbase_m * MM, "std_mm": (fit.std_m * MM).tolist()}


def plot_series(res, path, title, xlabel, exact=None):
    """Mean error +- one sample std against alpha with the fitted line, x and y panels.

    ``exact``: optional (alpha (k,), errors (k, 2) [m]) noise-free kinematics to draw dashed.
    """
    plt = import_pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, name, axis, slope, vals in ((axes[0], "x", res.analysis.x, res.slope_x, res.trials.x),
                                        (axes[1], "y", res.analysis.y, res.slope_y, res.trials.y)):
        ax.plot(res.trials.alpha, vals * MM, ".", color="0.6", label="trials")
        sd = axis.stds * np.sqrt(axis.counts / np.maximum(axis.counts - 1, 1))
        ax.errorbar(axis.levels, axis.means * MM, yerr=sd * MM, fmt="o", capsize=3,
                    label="mean +- std")
        a = np.linspace(axis.levels.min(), axis.levels.max(), 50)
        f = axis.lack_of_fit
        ax.plot(a, axis.model(a) * MM, "-",
                label=f"Q + P a: P = {axis.model.P * MM:.2f} +- {slope.se * MM:.2f} mm/alpha\n"
                      f"F* = {f.statistic:.2f} (crit {f.critical:.2f})")
        if exact is not None:
            ax.plot(exact[0], exact[1][:, 0 if name == "x" else 1] * MM, "k--", lw=1,
                    label="kinematics of the hidden errors")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"{name} error [mm]")
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def plot_scatter(res, path, title):
    """End points of every trial, coloured by alpha (the Sweeper paper, Fig. 18)."""
    plt = import_pyplot()

    fig, ax = plt.subplots(figsize=(5.5, 5))
    for a in np.unique(res.trials.alpha):
        m = res.trials.alpha == a
        ax.plot(res.trials.x[m] * MM, res.trials.y[m] * MM, "o", ms=4, label=f"alpha = {a:g}")
    ax.plot(0, 0, "k+", ms=12)
    ax.set_xlabel("x error [mm] (start heading)")
    ax.set_ylabel("y error [mm] (left)")
    ax.set_aspect("equal", "datalim")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def monte_carlo(nominal, truth, n, seed):
    """Fraction of repeated circle experiments with the Sweeper paper's conclusions."""
    lin = sig = both = 0
    for k in range(n):
        runs = SB.simulate_runs(circle_programs(nominal), truth, seed + 1000 + k, noise=NOISE)
        tr = S.trials_from_runs(runs)
        ok = S.analyse_trials(tr).x.lack_of_fit.linear_ok
        st = S.slope_test(tr.alpha, tr.x)
        neg = st.significant and st.P < 0
        lin, sig, both = lin + ok, sig + neg, both + (ok and neg)
    return {"n": n, "line_accepted": lin / n, "slope_negative_significant": sig / n,
            "both": both / n}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "sweeper")
    parser.add_argument("--seed", type=int, default=1,
                        help="simulation seed (1: see docs/sweeper/README.md for 0 and the rate)")
    parser.add_argument("--mc", type=int, default=0, help="Monte Carlo repetitions of the circles")
    parser.add_argument("--no-diagnosis", action="store_true")
    args = parser.parse_args(argv)
    out = args.out
    nominal, truth = robots()
    rng_seed = args.seed
    sim = lambda progs, k: SB.simulate_runs(progs, truth, rng_seed * 100 + k, noise=NOISE)
    summary = {"hidden": HIDDEN, "noise": NOISE.__dict__, "seed": rng_seed,
               "nominal": {"d_mm": (nominal.diameters * MM).tolist(),
                           "wheelbase_mm": nominal.wheelbase * MM,
                           "ticks_per_rad": nominal.ticks_per_rad},
               "true": {"d_mm": (truth.diameters * MM).tolist(),
                        "wheelbase_mm": truth.wheelbase * MM}}
    lines = []

    # 6-1 straight line, before and after the pre-rotation
    st = S.straight_test(sim([S.plan_straight(nominal)] * 20, 1), nominal)
    st2 = S.straight_test(sim([S.plan_straight(nominal, correction=st.correction)] * 20, 2), nominal)
    summary["straight"] = {"pulses": int(S.plan_straight(nominal).moves[0].pulses[0]),
                           "mean_error_mm": (st.mean_error_m * MM).tolist(),
                           "lambda_deg": float(np.degrees(st.lambda_rad)),
                           "pre_rotation_deg": float(np.degrees(st.pre_rotation_rad)),
                           "pre_rotation_pulses": st.pre_rotation_pulses,
                           "ratio_DR_DL": st.line.ratio,
                           "after_mean_error_mm": (st2.mean_error_m * MM).tolist()}
    lines.append(f"straight 1300 mm ({summary['straight']['pulses']} pulses): mean end error "
                 f"x {st.mean_error_m[0] * MM:.1f}, y {st.mean_error_m[1] * MM:.1f} mm; lambda "
                 f"{np.degrees(st.lambda_rad):.2f} deg -> pre-rotation "
                 f"{np.degrees(st.pre_rotation_rad):.2f} deg ({st.pre_rotation_pulses} pulses); "
                 f"after: y {st2.mean_error_m[1] * MM:.1f} mm; D_R/D_L = {st.line.ratio:.5f}")

    # 6-2 turn, before and after the pulse correction
    tt = S.turn_test(sim([S.plan_turn(nominal)] * 20, 3), nominal)
    tt2 = S.turn_test(sim([S.plan_turn(nominal, extra_pulses=tt.extra_pulses)] * 20, 4), nominal)
    summary["turn"] = {"pulses": tt.pulses, "mean_error_deg": float(np.degrees(tt.mean_error_rad)),
                       "extra_pulses": tt.extra_pulses, "wheelbase_mm": tt.wheelbase_m * MM,
                       "after_mean_error_deg": float(np.degrees(tt2.mean_error_rad))}
    lines.append(f"turn 360 deg ({tt.pulses} pulses/wheel): mean error "
                 f"{np.degrees(tt.mean_error_rad):+.2f} deg -> {tt.extra_pulses:+d} pulses; after: "
                 f"{np.degrees(tt2.mean_error_rad):+.3f} deg; effective wheelbase "
                 f"{tt.wheelbase_m * MM:.2f} mm")

    # 6-3 square 1300 mm CW/CCW, UMBmark, then the Sweeper paper's corrections
    squares = [S.plan_square(nominal, 1.3, d) for d in (1, -1) for _ in range(20)]
    sq_runs = sim(squares, 5)
    umb = S.square_test(sq_runs, nominal)
    corr = S.Correction(st.correction.lambda_rad, tt.turn_gain)
    fixed = sim([S.plan_square(nominal, 1.3, d, corr) for d in (1, -1) for _ in range(20)], 6)
    before = np.hypot(*S.seed_errors(sq_runs)[:, :2].T)
    after = np.hypot(*S.seed_errors(fixed)[:, :2].T)
    summary["square_1300"] = {"E_b": umb.E_b, "E_d": umb.E_d, "d_right_mm": umb.d_right_m * MM,
                              "d_left_mm": umb.d_left_m * MM, "wheelbase_mm": umb.wheelbase_m * MM,
                              "mean_end_error_mm": float(before.mean() * MM),
                              "corrected_mean_end_error_mm": float(after.mean() * MM)}
    lines.append(f"square 1300 mm CW/CCW: UMBmark E_b = {umb.E_b:.5f}, E_d = {umb.E_d:.5f} "
                 f"(D_R {umb.d_right_m * MM:.3f}, D_L {umb.d_left_m * MM:.3f}, b "
                 f"{umb.wheelbase_m * MM:.2f} mm); mean end error {before.mean() * MM:.1f} mm, with "
                 f"the pre-rotation and turn corrections {after.mean() * MM:.1f} mm")

    # 6-4 circles and 6-5 squares: trial tables, statistics, plots
    for key, progs, test, label in (("circle", circle_programs(nominal), S.circle_test, "alpha"),
                                    ("square", square_programs(nominal), S.square_series_test,
                                     "alpha (side = 300 alpha mm)")):
        runs = sim(progs, 7 if key == "circle" else 8)
        res = test(runs, nominal)
        extra = {"side_mm": res.trials.alpha * S.PAPER_SQUARE_UNIT_M * MM} if key == "square" else None
        S.write_trials_csv(out / f"sim_{key}.csv", res.trials,
                           f"source: scripts/sweeper_sim.py (seed {rng_seed}), simulated Sweeper "
                           f"with hidden errors {HIDDEN}; end error after one {key}, x along the "
                           f"start heading, y to its left, mm", extra)
        summary[key] = {"x": _axis_summary(res.analysis.x, res.slope_x),
                        "y": _axis_summary(res.analysis.y, res.slope_y),
                        "fit": _fit_summary(res.fit)}
        if key == "circle":
            summary[key]["exact_means_mm"] = (S.circle_end_error(res.analysis.x.levels, nominal,
                                                                  truth)[:, :2] * MM).tolist()
            a = np.linspace(2, 7, 51)
            plot_series(res, out / "circle_errors.png",
                        "Simulated Sweeper, circles (the Sweeper paper, Sec. 6-4, Fig. 15-17)", label,
                        exact=(a, S.circle_end_error(a, nominal, truth)))
            plot_scatter(res, out / "circle_scatter.png", "Circle end points (cf. the Sweeper paper, Fig. 18)")
        else:
            plot_series(res, out / "square_errors.png",
                        "Simulated Sweeper, squares of 300 alpha mm (Sec. 6-5, Fig. 20-22)", label)
        for name, axis, slope in (("x", res.analysis.x, res.slope_x), ("y", res.analysis.y, res.slope_y)):
            f = axis.lack_of_fit
            lines.append(f"{key} {name}: means {np.round(axis.means * MM, 2).tolist()} mm; "
                         f"t* = {axis.t_test.statistic:.3f}; P = {axis.model.P * MM:.3f} +- "
                         f"{slope.se * MM:.3f} mm/alpha (t = {slope.t:.2f}), Q = "
                         f"{axis.model.Q * MM:.2f} mm; F* = {f.statistic:.3f} vs "
                         f"F_crit = {f.critical:.3f} -> line {'accepted' if f.linear_ok else 'rejected'}")
        lines.append(f"{key} end-point fit: D_R {res.fit.d_right_m * MM:.3f}, D_L "
                     f"{res.fit.d_left_m * MM:.3f}, b {res.fit.wheelbase_m * MM:.2f} mm")

    if args.mc:
        summary["circle_monte_carlo"] = monte_carlo(nominal, truth, args.mc, rng_seed)
        lines.append(f"circle Monte Carlo: {summary['circle_monte_carlo']}")

    if not args.no_diagnosis:
        tracked = sim([S.plan_square(nominal, 1.3, d) for d in (1, -1, 1, -1)]
                      + [S.plan_circle(nominal, a) for a in S.PAPER_CIRCLE_ALPHAS], 9)
        d = diagnose(tracked, nominal, n_folds=5)
        summary["diagnosis"] = [{"effect": f["effect"], "wheel": f["wheel"], "value": f["value"],
                                 "unit": f["unit"], "gain_mm": f["gain_mm"]} for f in d.findings]
        lines.append("diagnosis: " + "; ".join(
            f"{f['effect']}" + ("" if f["wheel"] is None else f" (wheel {f['wheel']})")
            + f" = {f['value'] * MM:+.3f} mm" for f in d.findings))

    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    write_text_atomic(out / "results.md", "# Simulated Sweeper: results of `scripts/sweeper_sim.py`"
                      f" (seed {rng_seed})\n\n" + "\n".join(f"- {s}" for s in lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
