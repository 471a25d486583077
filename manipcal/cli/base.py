"""``manipcal base``: calibrate a wheeled base on an OptiOdom session and validate on others.

    manipcal base SESSION_DIR --method trace|umbmark|straight|omni [--json out.json]
        [--validate DIR ...] [--spec optiodom_diff | X.toml] [--no-diagnosis] [--no-tuning]
        [--no-align] [--double-square [--square-side M]] [--plots DIR] [--force]

trace is the least-squares fit of the whole runs (manipcal.mobile.trace) with the diagnosis;
the others are the classic procedures (manipcal.mobile.papers.procedures). Every method names its
findings (effect, wheel, value, gain), in the text and in the JSON: umbmark (J. Borenstein and
L. Feng, "Measurement and correction of systematic odometry errors in mobile robots", IEEE
Trans. Robotics and Automation 12(6), 1996) gives E_b as a wheelbase and E_d as a
wheel_diameter mismatch; straight (the straight-line method of the differential-drive paper)
gives F_lat as a wheel_diameter mismatch and F_lon as a scale; trace gives the diagnosis'
accepted effects. For every session (the
calibration one and each --validate one) the radial end errors per run before / after and their
statistics are printed and written (eq. 18-22 of "Calibration of wheeled mobile robots with
differential drive mechanisms: an experimental approach"; Table 4 of "Localization of redundant
robotic systems with wheeled mobile base: Theory and experiment"), with a 95 % paired bootstrap
interval of the gain over runs. A validated session is compared with its own metadata and, when
those differ, also with the calibration session's nominal model (the baseline of the outside
reference figures, docs/base_results.md). --double-square (differential only) adds the unseen
double-square path of the differential-drive paper (its Fig. 8): a simulated base whose hidden
errors are the trace fit of SESSION_DIR is calibrated by umbmark, straight and trace on simulated
squares and drives 10 unseen double squares (manipcal.mobile.papers.double_square); their side is
--square-side M, else the session's square side L (its metadata), else an error.

Wheel order: wheel_diameters_m in the JSON is in the spec's wheel order (the encoder-column
order of the session, [right, left] for the OptiOdom differential drive), named by
wheel_names; files written before wheel_names existed hold [left, right] for a
differential drive and stay readable (manipcal.viz.base.calibrated_spec_from_json).
scripts/calibrate_base.py is this command.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .common import check_output, check_overwrite, positive_number
from ..errors import CalibrationError
from ..io.files import check_output_set, output_folder, write_text_atomic

_DIFF_PAPER = '"Calibration of wheeled mobile robots with differential drive mechanisms: an experimental approach"'
_OMNI_PAPER = '"Localization of redundant robotic systems with wheeled mobile base: Theory and experiment"'


def _jsonable(o):
    """Numpy scalars and arrays -> JSON types; non-finite floats -> None."""
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, (np.integer, np.bool_)):
        return o.item()
    return o


def _fmt(v, width: int = 7):
    return f"{v:{width}.2f}" if v is not None else f"{'n/a':>{width}s}"


def _print_stats(session: str, when: str, st: dict, indent: int = 2):
    print(f"{' ' * indent}{session:15s} {when:6s} {st['mean_mm']:6.2f} {st['std_mm']:6.2f} "
          f"{st['skewness']:6.2f} {st['kurtosis']:6.2f} {_fmt(st['skewness_z'])} "
          f"{_fmt(st['kurtosis_z'])}  {'yes' if st['normal_moments'] else 'no'}/"
          f"{'yes' if st['normal_z_scores'] else 'no'}")


def _check_spec_in_metres(spec, where) -> None:
    """A --spec written in millimetres (an 84 m wheel) is refused, with the bounds of the session
    metadata (:data:`manipcal.io.optiodom.MAX_METRES`)."""
    from ..io.optiodom import MAX_METRES

    for w in spec.wheels:
        for what, v, limit in (("diameter_m", w.diameter, MAX_METRES["Di"]), ("x_m", abs(w.x), MAX_METRES["Li"]),
                               ("y_m", abs(w.y), MAX_METRES["Li"])):
            if v > limit:
                raise CalibrationError(f"--spec {where}: wheel {w.name!r}: {what} {v:g} is more than {limit:g} m, "
                                       "larger than any wheeled base's: looks like millimetres; the spec wants metres")


def double_square_side(session, side_m: float | None) -> tuple[float, str]:
    """The side of the simulated double square and where it comes from.

    Parameters
    ----------
    session : Session
        The calibration session (its metadata ``L``, the side of its squares, when it has one).
    side_m : float or None [m]
        ``--square-side``.

    Returns
    -------
    side_m : float [m]
    source : str
        ``"--square-side"`` or ``"metadata L of ID"``.

    Raises
    ------
    CalibrationError
        Neither is given: the simulated squares would have an arbitrary size (the differential-drive
        paper's UMBmark squares are 4 m, the OptiOdom sessions' 0.75 m and 1.7 m).
    """
    if side_m is not None:
        return float(side_m), "--square-side"
    if session.side_m is not None:
        return float(session.side_m), f"metadata L of {session.id}"
    raise CalibrationError(f"--double-square: {session.path}: the metadata gives no square side L (a "
                           "circular session?); give the side of the simulated squares with --square-side M")


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``manipcal base`` on ``ap``."""
    from ..mobile import session as SS

    # nargs="?" only so that a SESSION swallowed by --validate gets its own message (session_argument)
    ap.add_argument("session", type=Path, nargs="?", default=None, metavar="SESSION",
                    help="OptiOdom session folder ID/ (ID_metadata.csv and ID_run-NN.csv) to calibrate on "
                         "(required; before --validate, which takes every folder after it)")
    ap.add_argument("--method", choices=SS.METHODS, default="trace",
                    help="trace: least-squares fit of the whole runs plus the diagnosis; umbmark, "
                         "straight (differential drives) and omni: the classic procedures (default trace)")
    ap.add_argument("--json", type=Path, default=None,
                    help="write the calibration, per-session validation and statistics to this JSON file")
    ap.add_argument("--validate", type=Path, nargs="*", default=[], metavar="DIR",
                    help="further session folders to validate the calibration on (end errors before/after)")
    ap.add_argument("--spec", default=None,
                    help="nominal base spec: a TOML file or a shipped spec name "
                         "(optiodom_diff, optiodom_omni3, ...; default: from the session metadata)")
    ap.add_argument("--no-diagnosis", action="store_true",
                    help="trace: fit the physical parameters only, skip the diagnosis of further effects")
    ap.add_argument("--no-tuning", action="store_true",
                    help="trace: use the module defaults instead of choosing the heading weight, the "
                         "end-point weight and the extra effects by CV on the calibration session")
    ap.add_argument("--no-align", action="store_true",
                    help="trace: do not move a run's ground truth onto the tick clock when their lag "
                         "(estimated from the heading) exceeds one sample")
    ap.add_argument("--double-square", action="store_true",
                    help="differential: validate every method on the simulated unseen double square")
    ap.add_argument("--square-side", type=positive_number, default=None, metavar="M",
                    help="--double-square: side of its simulated squares [m] (default: the session's square "
                         "side L from its metadata; required when the metadata has none, e.g. a circular "
                         "session; there is no fixed default: UMBmark's own squares are 4 m)")
    ap.add_argument("--plots", type=Path, default=None, metavar="DIR",
                    help="folder for base_paths.png and base_end_points.png (paths and UMBmark clusters), "
                         "an evidence plot + CSV per wheel finding (manipcal.report.evidence_base) and "
                         "report.html, one self-contained page with them and the 3-D scene of the paths; the "
                         "run replaces the folder as a whole (with the --json file when it is in it)")
    ap.add_argument("--force", action="store_true",
                    help="write over an existing --json file, and replace a --plots folder that is not a manipcal "
                         "output or holds files its run did not write (never over an input)")


def session_argument(args) -> Path:
    """The SESSION folder of ``manipcal base``, or an error saying where it went.

    ``--validate`` takes every folder after it, so ``base --validate A B SESSION`` leaves no
    SESSION (argparse said only "required: session").

    Returns
    -------
    Path
        ``args.session``.

    Raises
    ------
    CalibrationError
        No SESSION, naming the folders ``--validate`` took.
    """
    if args.session is not None:
        return args.session
    if args.validate:
        took = " ".join(str(d) for d in args.validate)
        raise CalibrationError(f"argument session: missing; --validate took every folder after it ({took}): put "
                               f"the session to calibrate on first: manipcal base SESSION --validate {took}")
    raise CalibrationError("argument session: missing; expected the OptiOdom session folder to calibrate on")


def calibrate(args) -> tuple[dict, object, object, object, list]:
    """The calibration and validations of ``manipcal base`` (no printing).

    Parameters
    ----------
    args : argparse.Namespace
        From :func:`add_arguments`.

    Returns
    -------
    res : dict
        What ``--json`` writes (before :func:`_jsonable`).
    session : Session
    nominal, cal : BaseSpec
        The nominal and calibrated specs.
    runs : list of RunData
        The calibration session's runs as the fit and the diagnosis saw them (trace: clocks
        aligned unless ``--no-align``); the evidence plots draw these.

    Raises
    ------
    CalibrationError
        A bad session folder, spec or method for the drive.
    """
    from ..diagnosis.plausibility import check_base_calibration, check_base_session
    from ..mobile import model as B
    from ..mobile import session as SS
    from ..mobile import trace as T
    from ..io.optiodom import read_session

    session_argument(args)
    trace_only = [opt for opt, on in (("--no-diagnosis", args.no_diagnosis), ("--no-tuning", args.no_tuning),
                                      ("--no-align", args.no_align)) if on]
    if trace_only and args.method != "trace":   # they switch off what only the trace fit does
        raise CalibrationError(f"{', '.join(trace_only)}: options of --method trace; --method {args.method} "
                               "has no diagnosis, tuning or clock alignment to switch off: drop "
                               + ("them" if len(trace_only) > 1 else "it"))
    session = read_session(args.session)
    if args.double_square:      # before the fits: a missing side fails fast
        side_m, side_from = double_square_side(session, args.square_side)
    elif args.square_side is not None:
        raise CalibrationError("--square-side is the side of the --double-square simulation; add --double-square "
                               "or drop --square-side")
    spec = B.load_spec(args.spec) if args.spec else None
    if spec is not None:
        _check_spec_in_metres(spec, args.spec)
    held = [read_session(d) for d in args.validate]       # before the fits: a bad folder fails fast
    for d, v in zip(args.validate, held):
        if v.kind != session.kind or len(v.wheel_diameters_m) != len(session.wheel_diameters_m):
            raise CalibrationError(f"--validate {d}: a session of type {v.kind!r} with {len(v.wheel_diameters_m)} wheels; "
                                   f"the calibration session {session.id} is of type {session.kind!r} with "
                                   f"{len(session.wheel_diameters_m)}: validate on sessions of the same base")
    # ground truth against the ticks, before the fits: mm or degrees in the run files are no robot
    check_base_session(session, spec or B.spec_from_session(session))
    for d, v in zip(args.validate, held):
        check_base_session(v, spec or B.spec_from_session(v), f"--validate {d}")
    res = SS.calibrate_session(session, args.method, spec, diagnose_effects=not args.no_diagnosis,
                               tune=not args.no_tuning, align=not args.no_align)
    cal, nominal = res.pop("spec"), res.pop("nominal")
    check_base_calibration(nominal, cal, f"{session.path}: --method {args.method}")
    runs = res.pop("runs", None) or T.runs_from_session(session, nominal)
    res["session_path"] = str(Path(args.session).resolve())
    res["calibration"] = SS.validate(cal, session, nominal if args.spec else None)
    res["validation"] = [SS.validate(cal, v, cal_nominal=nominal) for v in held]
    if args.double_square:
        from ..mobile.papers import double_square as DS
        truth = T.calibrate_trace(T.runs_from_session(session, nominal), nominal).calibrated
        res["double_square"] = DS.double_square_validation(nominal, truth, side_m=side_m).as_dict()
        res["double_square"]["truth"] = f"trace fit of {session.id}"
        res["double_square"]["side_m"] = side_m
        res["double_square"]["side_from"] = side_from
    ros = SS.ros_multipliers(cal, nominal)
    if ros:
        res["ros_diff_drive_controller"] = ros
    return res, session, nominal, cal, runs


def _inputs(args) -> dict:
    """The input folders and files of ``manipcal base`` (never overwritten), by what the help calls them."""
    out = {"SESSION_DIR": args.session} | {f"--validate {d}": d for d in args.validate}
    if args.spec and Path(args.spec).exists():
        out["--spec"] = args.spec
    return out


def _write_plots(args, res, session, nominal, cal, cal_runs, inputs, json_in_plots) -> None:
    """The ``--plots`` set (and the ``--json`` file when it is in that folder), replacing the folder."""
    from ..report.html import write_base_report_html
    from ..viz.arm import plot_base_paths, plot_end_points
    from ..mobile import trace as T

    lines = []
    with output_folder(args.plots, command="base", force=args.force, inputs=inputs, option="--plots") as tmp:
        plot_base_paths(session, nominal, cal, tmp / "base_paths.png")
        plot_end_points(session, nominal, cal, tmp / "base_end_points.png")
        lines.append(f"  plots: {args.plots / 'base_paths.png'}, {args.plots / 'base_end_points.png'}")
        res["plots"] = ["base_paths.png", "base_end_points.png"]
        if res["findings"]:
            from ..report.evidence_base import write_base_evidence
            from ..io.optiodom import read_session
            # the --validate sessions' runs, through the same nominal spec and findings: held out
            held = [r for d in args.validate for r in T.runs_from_session(read_session(d), nominal)]
            # the runs the findings were made on (clocks aligned); the held-out ones as recorded
            ev = write_base_evidence(tmp, cal_runs, nominal, res["findings"], held)
            res["plots"] += ev
            res["plot_data"] = {n: n[:-4] + ".csv" for n in ev}
            if ev:
                lines.append(f"  evidence plots (+ .csv): {', '.join(str(args.plots / n) for n in ev)}")
        page = write_base_report_html(tmp, _jsonable(res), res["plots"], session_dir=args.session)
        lines.append(f"  report (one self-contained page): {args.plots / page.name}")
        if json_in_plots:
            write_text_atomic(tmp / args.json.name, json.dumps(_jsonable(res), indent=2) + "\n")
    print("\n".join(lines))


def run(args) -> int:
    """``manipcal base``: calibrate, print, write the JSON and plots. Returns the exit status."""
    session_argument(args)
    inputs = _inputs(args)
    json_in_plots = _check_outputs(args, inputs)
    res, session, nominal, cal, cal_runs = calibrate(args)
    _print_fit(args.method, res, session)
    _print_findings(res)
    _print_sessions(res, session)
    _print_end_statistics(res)
    ros = res.get("ros_diff_drive_controller")
    if ros:
        print("  ros diff_drive_controller:")
        for k, v in ros.items():
            print(f"    {k}: {v:.6f}")
    if args.plots:
        _write_plots(args, res, session, nominal, cal, cal_runs, inputs, json_in_plots)
    if args.json and not json_in_plots:
        write_text_atomic(args.json, json.dumps(_jsonable(res), indent=2) + "\n")
    return 0


def _check_outputs(args, inputs: dict) -> bool:
    """Refuse ``--json`` and ``--plots`` before the fits when they would overwrite an input (or an
    existing file without ``--force``) or cannot be written.

    Returns
    -------
    bool
        ``--json`` is a file of the ``--plots`` folder (written with the plots, as one set).
    """
    json_in_plots = (args.json is not None and args.plots is not None
                     and args.json.parent.resolve() == args.plots.resolve())
    if args.json is not None and args.json.exists():
        where = {Path(d).resolve() for d in [args.session, *args.validate]}
        if args.json.is_dir() or args.json.resolve().parent in where:
            raise CalibrationError(f"argument --json: {args.json} is a folder or a file of an input "
                                   "session; manipcal never overwrites an input")
        if not json_in_plots:                  # in --plots: part of the set that replaces the folder
            check_overwrite("--json", [args.json], inputs, force=args.force)
    if args.json is not None:              # now, not after the fits
        check_output("argument --json", args.json.parent)
    if args.plots is not None:
        check_output_set(args.plots, force=args.force, inputs=inputs, option="--plots")
    return json_in_plots


def _print_fit(method: str, res: dict, session) -> None:
    """Print the calibrated geometry [m], the setup chosen, the parameters and factors, and the
    runs whose clocks were aligned or whose ground truth is misaligned with the ticks [ms]."""
    from ..mobile import trace as T

    print(f"{method} on {session.id} ({session.kind}, {len(session.runs)} runs)")
    print(f"  wheel_diameters_m: {np.round(res['wheel_diameters_m'], 6).tolist()}  "
          f"[{', '.join(res['wheel_names'])}]")
    print(f"  wheelbase_m: {res['wheelbase_m']:.6f}")
    if "setup" in res:
        st = res["setup"]
        print(f"  setup: {st['label']} (chosen on {st['chosen_on']}"
              + (f", {st['n_folds']}-fold CV end-point error {st['scores'][0]['cv_end_mm']:.2f} mm"
                 if "scores" in st else "") + ")")
    for name, p in res.get("parameters", {}).items():
        print(f"  {name:18s} {p['value']:+.6g} +- {p['std']:.2g} {p['unit']}")
    for k, v in res["factors"].items():
        print(f"  {k}: {v}")
    if res.get("clock_aligned_runs"):
        lag = res["clock_lags_ms"]
        print("  clocks aligned (lag from the heading > 1 sample): "
              + ", ".join(f"{n} ({lag[n]:+.0f} ms)" for n in res["clock_aligned_runs"]))
    if res.get("sync_misaligned_runs"):
        lag = res["sync_offsets_ms"]
        print(f"  ground truth vs ticks misaligned (> {T.SYNC_WARN_SAMPLES:g} sample) in "
              + ", ".join(f"{n} ({lag[n]:+.0f} ms)" for n in res["sync_misaligned_runs"])
              + " by the position-based offset at the calibrated geometry (path-shape errors "
              "look like lags there; the heading-based clock lags above do not)")


def _print_findings(res: dict) -> None:
    """Print each finding (effect, wheel, value, the paper's factors, gain [mm]) and each effect
    the method does not measure."""
    for f in res["findings"]:
        value = ", ".join(f"{v:+.4g}" for v in np.atleast_1d(f["value"]))
        factors = ", ".join(f"{k} {v:.6g}" for k, v in f["evidence"].items()
                            if k.startswith(("E_", "F_")))
        pct = f" ({f['gain_pct']:.1f} %)" if "gain_pct" in f else ""
        print(f"  finding: {f['effect']} wheel={f['wheel']} value={value} {f['unit']}"
              + (f" [{factors}]" if factors else "")
              + f" gain={f['gain_mm']:.2f} mm{pct} ({f.get('gain_metric', 'cross-validated path RMS')})")
    for f in res.get("not_measured", []):
        print(f"  not measured: {f['effect']} ({f['why']})")


def _print_sessions(res: dict, session) -> None:
    """Print, per session (the calibration one, then each validated one), the end errors before
    and after [mm], the gain [%] with its 95 % interval over runs and the path RMS [mm]; a
    validated session with other metadata also against the calibration session's nominal model."""
    print("  session          runs  end before  end after   gain  [95 % over runs]   path RMS "
          "before/after [mm]")
    for v in [res["calibration"]] + res["validation"]:
        ci = v["improvement_ci95_pct"]
        ci = f"[{ci[0]:5.1f}, {ci[1]:5.1f}]" if ci else " " * 14
        print(f"  {v['session']:15s} {v['n_runs']:4d} {v['end_before_mm']:10.1f} "
              f"{v['end_after_mm']:10.1f} {v['improvement_pct']:6.1f} % {ci}   "
              f"{v['path_rms_before_mm']:8.1f} / {v['path_rms_after_mm']:.1f}")
        if "end_before_cal_nominal_mm" in v and not np.isclose(v["end_before_cal_nominal_mm"],
                                                                 v["end_before_mm"]):
            c = v["improvement_vs_cal_nominal_ci95_pct"]
            c = f"[{c[0]:5.1f}, {c[1]:5.1f}]" if c else ""
            print(f"  {'':15s} {'':4s} {v['end_before_cal_nominal_mm']:10.1f} {'':10s} "
                  f"{v['improvement_vs_cal_nominal_pct']:6.1f} % {c}   before = nominal of "
                  f"{session.id} (this session's metadata differ)")


def _print_end_statistics(res: dict) -> None:
    """Print the radial end errors' statistics [mm] per session, before and after, and those of
    the simulated double square when it was run."""
    print(f"  radial end error statistics [mm] (eq. 18-22 of {_DIFF_PAPER}, Table 4 of {_OMNI_PAPER}):")
    print("  session          when    mean    std   skew   kurt  z_skew  z_kurt  normal m/z   (m: |skew|, |kurt| <= 2; z: |z_skew|, |z_kurt| <= 2)")
    for v in [res["calibration"]] + res["validation"]:
        for when in ("before", "after"):
            if v[f"stats_{when}"]:
                _print_stats(v["session"], when, v[f"stats_{when}"])
    if "double_square" in res:
        ds = res["double_square"]
        print(f"  simulated unseen double square (Fig. 8 of {_DIFF_PAPER}; truth = {ds['truth']}, "
              f"{ds['n_trials']} trials, side {ds['side_m']:g} m from {ds['side_from']}):")
        for m, v in list(ds["methods"].items()) + [("true spec", ds["true_parameters"])]:
            print(f"    {m:10s} improvement {v['improvement_pct']:6.1f} %")
            _print_stats("", "before", v["stats_before"], 4)
            _print_stats("", "after", v["stats_after"], 4)
