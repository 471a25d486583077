"""The real-data table of docs/base_results.md: calibrate on one session, validate on the others.

    python scripts/base_results.py [--data ../shared/data/optiodom]

For each data set (differential square, differential circular, omni3) one calibration session;
every method that applies runs on it (manipcal.mobile.session.calibrate_session, no diagnosis) and
is validated on every other session of that data set and of the other path type
(session.validate: mean radial end error with each session's own nominal metadata before, the
calibrated geometry after). A method that cannot run says why. Prints Markdown.

Then the comparison with the outside reference (a trace-based least-squares fit on diff/square
230620202317: 77 / 85 / 87 % on 230620202042 / 144 / 258), in its baseline: the calibration
session's nominal model for every session (``--reference`` prints only this part):

* every differential method, and the trace fit with position residuals only (the cost of the
  OptiOdom authors' method), with the 95 % paired bootstrap interval of each gain over runs;
* the ceiling of any wheel geometry: the best worst-case margin over the reference of the
  three physical parameters (both diameters, wheelbase), searched on the validation sessions
  themselves (an oracle, not a method), near the trace fit and anywhere.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from manipcal.errors import CalibrationError
from manipcal.mobile import model as B
from manipcal.mobile import session as SS
from manipcal.mobile import trace as T
from manipcal.io.optiodom import read_session

#: (label, calibration session folder, validation folders: same path type, other path type)
PLAN = [("differential, square", "diff/square/230620202317", "diff/square", "diff/circular"),
        ("differential, circular", "diff/circular/250620202251", "diff/circular", "diff/square"),
        ("omni3, square", "omni3/square/221220201934", "omni3/square", "omni3/circular"),
        ("omni3, circular", "omni3/circular/221220201701", "omni3/circular", "omni3/square")]


def _sessions(folder: Path):
    return [read_session(d) for d in sorted(folder.iterdir()) if d.is_dir()]


#: The outside reference: calibration session, validated sessions and their gains [%].
REFERENCE_CAL = "diff/square/230620202317"
REFERENCE = {"230620202042": 77.0, "230620202144": 85.0, "230620202258": 87.0}


def _fmt_gain(v: dict) -> str:
    lo, hi = v["improvement_vs_cal_nominal_ci95_pct"]
    return f"{v['improvement_vs_cal_nominal_pct']:.1f} % [{lo:.0f}, {hi:.0f}]"


#: Search boxes of :func:`geometry_ceiling` around the trace fit [um]: (D_R - D_L, mean D,
#: wheelbase). "near": what the calibration session's own paths allow (its fit's std is ~20 um on
#: a diameter, ~40 um on the wheelbase: the box is 10-25 sigma); "anywhere": a robot up to 6 %
#: larger or smaller.
CEILING_BOXES = {"near the fit (+-20 um, +-200 um, +-1 mm)": ((-20, 20), (-200, 200), (-1000, 1000)),
                 "anywhere (+-40 um, +-5 mm, +-12 mm)": ((-40, 40), (-5000, 5000), (-12000, 12000))}


def geometry_ceiling(cal_spec: B.BaseSpec, nominal: B.BaseSpec, sessions, reference: dict,
                     bounds_um, seed: int = 0):
    """Best worst-case margin over ``reference`` of any (D_right, D_left, wheelbase) in a box.

    The box is centred on ``cal_spec``: ``bounds_um`` bounds D_right - D_left, their mean and
    the wheelbase [um]. A point is scored by the smallest ``gain - reference`` over
    ``sessions`` (gain against ``nominal``, eq. 19), maximised by differential evolution
    (seeded, then polished).

    Returns
    -------
    margin : float [percentage points]
    gains : dict, session id -> gain [%] at the best point
    offsets_um : tuple (d_diff, d_mean, d_base) of the best point
    spec : BaseSpec
        The best point's geometry.
    """
    from scipy.optimize import differential_evolution

    zero = np.zeros(len(B.param_space(nominal)))
    runs = {s.id: T.runs_from_session(s, nominal) for s in sessions}
    before = {sid: np.mean([e["end_m"] for e in T.run_errors(nominal, zero, r)])
              for sid, r in runs.items()}
    d0, b0 = cal_spec.diameters - nominal.diameters, cal_spec.wheelbase - nominal.wheelbase
    space = B.param_space(nominal)
    iR, iL, ib = (space.names.index(n) for n in ("wheel_diameter1", "wheel_diameter2", "wheelbase"))

    def point(z_um):
        dd, dm, db = np.asarray(z_um) * 1e-6
        x = zero.copy()
        x[iR], x[iL], x[ib] = d0[0] + dm + dd / 2, d0[1] + dm - dd / 2, b0 + db
        return x

    def score(z_um):
        x = point(z_um)
        gains = {sid: 100 * (1 - np.mean([e["end_m"] for e in T.run_errors(nominal, x, r)])
                             / before[sid]) for sid, r in runs.items()}
        return min(gains[sid] - g for sid, g in reference.items()), gains

    res = differential_evolution(lambda z: -score(z)[0], bounds_um, seed=seed, maxiter=60,
                                 popsize=20, tol=1e-6, polish=True)
    margin, gains = score(res.x)
    return margin, gains, tuple(float(v) for v in res.x), B.apply(nominal, point(res.x))


def reference_table(data: Path) -> None:
    """Print the comparison with the outside reference (see the module docstring)."""
    cal = read_session(data / REFERENCE_CAL)
    sessions = [read_session(data / "diff" / "square" / sid) for sid in REFERENCE]
    nominal = B.spec_from_session(cal)
    print(f"\n### Against the outside reference: calibrated on {cal.id}, before = its nominal "
          f"model (D {1e3 * nominal.diameters[0]:g} mm, wheelbase {1e3 * nominal.wheelbase:g} mm) "
          f"for every session\n")
    print("| method | " + " | ".join(REFERENCE) + " | worst margin over the reference [points] |")
    print("|---" * (len(REFERENCE) + 2) + "|")
    print("| reference (outside this project) | " + " | ".join(f"{g:.0f} %" for g in REFERENCE.values())
          + " | 0 |")
    rows = [(m, SS.calibrate_session(cal, m, diagnose_effects=False)["spec"])
            for m in ("trace", "umbmark", "straight")]
    runs = T.runs_from_session(cal, nominal)
    rows.insert(1, ("trace, position residuals only (heading weight 0)",
                    T.calibrate_trace(runs, nominal, heading_weight=0.0).calibrated))
    for label, spec in rows:
        vs = [SS.validate(spec, s, cal_nominal=nominal) for s in sessions]
        margin = min(v["improvement_vs_cal_nominal_pct"] - REFERENCE[v["session"]] for v in vs)
        print(f"| {label} | " + " | ".join(_fmt_gain(v) for v in vs) + f" | {margin:+.2f} |")
    own_rms = SS.validate(rows[0][1], cal)["path_rms_after_mm"]
    for box, bounds in CEILING_BOXES.items():
        margin, gains, off, spec = geometry_ceiling(rows[0][1], nominal, sessions, REFERENCE, bounds)
        rms = SS.validate(spec, cal)["path_rms_after_mm"]
        print(f"| ceiling, {box}: the best wheel geometry chosen on these sessions (D_R - D_L "
              f"{off[0]:+.1f} um, mean D {off[1]:+.0f} um, wheelbase {off[2]:+.0f} um from the "
              f"trace fit; path RMS on {cal.id} {rms:.1f} mm, the fit's {own_rms:.1f}) | "
              + " | ".join(f"{gains[sid]:.2f} %" for sid in REFERENCE) + f" | {margin:+.2f} |")
    print("\nBrackets: 95 % paired bootstrap interval of the gain over the session's 6 runs.")


#: The two months of differential squares: calibration session -> validated sessions (the
#: December ones were never used to choose anything; the June ones were, by the first session).
MONTHS = {"June": ("230620202317", ("230620202042", "230620202144", "230620202258")),
          "December": ("231220200029", ("231220200040", "231220200045", "231220200048"))}


def _path_only(cal):
    """The trace fit chosen by the same CV among the path-only candidates (end weight 1, the
    candidate set before the end-point weight joined), on the clock-aligned runs."""
    from manipcal.mobile import clocks as C
    from manipcal.mobile import tuning as TU

    nominal = B.spec_from_session(cal)
    runs = C.align_clocks(T.runs_from_session(cal, nominal))[0]
    sel = TU.select_setup(runs, nominal, setups=[s for s in TU.candidate_setups(nominal)
                                                 if s.end_weight == 1])
    fit = T.calibrate_trace(runs, nominal, sel.setup.mask(nominal), **sel.setup.fit_kwargs())
    return fit.calibrated, sel.setup.label


def months_table(data: Path) -> None:
    """Print the gains of every differential method on both months' squares (own metadata as
    the baseline), the trace fit's setup and what it was chosen on, and the geometry ceiling."""
    folder = data / "diff" / "square"
    for month, (cal_id, val_ids) in MONTHS.items():
        cal = read_session(folder / cal_id)
        vals = [read_session(folder / v) for v in val_ids]
        print(f"\n### {month}: calibrated on {cal_id} ({len(cal.runs)} runs), validated on "
              f"{' / '.join(val_ids)}\n")
        print("| method | chosen on | own runs before -> after [mm] | " + " | ".join(val_ids)
              + " | mean |")
        print("|---" * (len(val_ids) + 4) + "|")
        rows = [("trace", {}), ("trace, clocks not aligned", {"align": False}),
                ("trace, path residuals only (end weight 1)", None),
                ("trace, module defaults", {"tune": False, "align": False}),
                ("umbmark", {}), ("straight", {})]
        lags = None
        for method, kw in rows:
            if kw is None:
                spec, label = _path_only(cal)
                where = f"{label} (CV on {cal_id}, clocks aligned)"
            else:
                res = SS.calibrate_session(cal, method.split(",")[0], diagnose_effects=False, **kw)
                spec = res["spec"]
                if method == "trace":
                    lags = res["clock_lags_ms"], res["clock_aligned_runs"]
                where = (res["setup"]["label"] + f" (CV on {res['setup']['chosen_on']}"
                         + (", clocks aligned)" if kw.get("align", True) else ")")
                         if "scores" in res.get("setup", {}) else
                         "defaults picked on the June validation sessions" if kw else
                         "no hyper-parameter" if method == "umbmark" else
                         "principle (STRAIGHT_DEVIATION), checked on the calibration session")
            own = SS.validate(spec, cal)
            g = [SS.validate(spec, v)["improvement_pct"] for v in vals]
            print(f"| {method} | {where} | {own['end_before_mm']:.1f} -> {own['end_after_mm']:.1f} | "
                  + " | ".join(f"{x:.1f} %" for x in g) + f" | {np.mean(g):.1f} % |")
        for label, objective in (("the best worst session", np.min), ("the best mean", np.mean)):
            gains = geometry_oracle(cal, vals, objective)
            print(f"| ceiling: wheel geometry with {label}, chosen on the validated sessions (an "
                  f"oracle) | validated sessions | | " + " | ".join(f"{x:.1f} %" for x in gains)
                  + f" | {np.mean(gains):.1f} % |")
        ms, moved = lags
        print(f"\nClock lags of {cal_id} from the heading (clocks.clock_lags) [ms]: "
              + ", ".join(f"{n} {v:+.0f}" for n, v in ms.items() if v is not None)
              + f"; aligned (beyond one sample, clocks.MIN_LAG): {', '.join(moved) or 'none'}")


def geometry_oracle(cal, vals, objective, *, seed: int = 0) -> list:
    """Gains [%] on ``vals`` of the wheel geometry (D_R, D_L, wheelbase) that maximises
    ``objective`` of those gains, searched by differential evolution within +-0.4 mm / +-0.4 mm
    / +-6 mm of the trace fit's defaults on ``cal`` (an oracle: it reads the validated
    sessions; own metadata as the baseline)."""
    from scipy.optimize import differential_evolution

    nominal = B.spec_from_session(cal)
    P = len(B.param_space(nominal))
    data = []
    for v in vals:
        vn = B.spec_from_session(v)
        runs = T.runs_from_session(v, vn)
        data.append((runs, np.mean([e["end_m"] for e in T.run_errors(vn, np.zeros(P), runs)])))
    z0 = T.calibrate_trace(T.runs_from_session(cal, nominal), nominal).x_full[:3]

    def gains(z):
        x = np.zeros(P)
        x[:3] = z
        spec = B.apply(nominal, x)
        return [100 * (1 - np.mean([e["end_m"] for e in T.run_errors(spec, np.zeros(P), r)]) / e0)
                for r, e0 in data]

    box = [(z0[0] - 4e-4, z0[0] + 4e-4), (z0[1] - 4e-4, z0[1] + 4e-4), (z0[2] - 6e-3, z0[2] + 6e-3)]
    res = differential_evolution(lambda z: -objective(gains(z)), bounds=box, seed=seed,
                                 maxiter=40, popsize=12, tol=1e-6, polish=False)
    return gains(res.x)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT / ".." / "shared" / "data" / "optiodom")
    ap.add_argument("--reference", action="store_true",
                    help="only the comparison with the outside reference")
    ap.add_argument("--months", action="store_true",
                    help="only the June and December squares, every differential method")
    a = ap.parse_args(argv)
    if a.reference:
        reference_table(a.data)
        return 0
    if a.months:
        months_table(a.data)
        return 0
    for label, cal_dir, same, other in PLAN:
        cal = read_session(a.data / cal_dir)
        groups = {"same": [s for s in _sessions(a.data / same) if s.id != cal.id],
                  "other": _sessions(a.data / other)}
        print(f"\n### {label}: calibrated on {cal.id} ({len(cal.runs)} runs)\n")
        print("| method | own runs before -> after [mm] | " + " | ".join(
            s.id for s in groups["same"]) + " | mean gain, same path | mean gain, other path |")
        print("|---" * (len(groups["same"]) + 4) + "|")
        for method in SS.METHODS:
            try:
                res = SS.calibrate_session(cal, method, diagnose_effects=False)
            except CalibrationError as exc:
                print(f"| {method} | cannot run: {str(exc).replace(str(cal.path) + ': ', '')} |" + " |" * (len(groups["same"]) + 2))
                continue
            own = SS.validate(res["spec"], cal)
            cells = [f"{own['end_before_mm']:.1f} -> {own['end_after_mm']:.1f}"]
            gains = {}
            for key, sess in groups.items():
                vs = [SS.validate(res["spec"], s) for s in sess]
                gains[key] = np.mean([v["improvement_pct"] for v in vs])
                if key == "same":
                    cells += [f"{v['end_before_mm']:.1f} -> {v['end_after_mm']:.1f} "
                              f"({v['improvement_pct']:.1f} %)" for v in vs]
            cells += [f"{gains['same']:.1f} %", f"{gains['other']:.1f} % ({len(groups['other'])} sessions)"]
            print(f"| {method} | " + " | ".join(cells) + " |")
            ros = SS.ros_multipliers(res["spec"], res["nominal"])
            if ros:
                print("|  ros: " + ", ".join(f"{k} {v:.6f}" for k, v in ros.items())
                      + " |" * (len(groups["same"]) + 3))
    reference_table(a.data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
