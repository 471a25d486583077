"""``manipcal`` (or ``python -m manipcal``): calibrate, predict, compensate, identifiability, simulate,
plan, inspect, base.

Thin: parse, call the library, print. Every user error (a bad argument, a bad input, refusing to
overwrite an input) prints one line naming the argument or file and what was expected and exits
2 (:mod:`manipcal.cli.common`); the library's warnings (:class:`manipcal.errors.CalibrationWarning`)
print as ``warning: ...`` lines.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from .cli import common as cli
from .core import progress


def _learned_in(out: Path) -> bool:
    """Whether ``OUT/calibration.json`` holds a learned residual model (``--effects ...,learned``)."""
    try:
        return "learned" in json.loads((Path(out) / "calibration.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False


def written_line(out: Path) -> str:
    """``wrote OUT/calibration.json, report.json, ...``: every file of the output folder ``out``
    (the run replaces the folder as a whole, so all of them are this run's), the main ones first,
    the evidence plots counted, a folder with its number of files."""
    out = Path(out)
    first = ["calibration.json", "report.json", "report.md", "report.html", "predictions.csv", "calibrated.urdf",
             "calibrated_kinematics.yaml"]
    from .io.files import OUTPUT_MARKER  # manipcal's own record of which files the run wrote: not an output

    names = sorted(p.name for p in out.iterdir() if p.name != OUTPUT_MARKER) if out.is_dir() else []
    evidence = [nm for nm in names if nm.startswith("evidence_")]
    shown = [nm for nm in first if nm in names] + [nm for nm in names if nm not in first and nm not in evidence]
    parts = []
    for nm in shown:
        if (out / nm).is_dir():
            nm = f"{nm}/ ({sum(1 for f in (out / nm).rglob('*') if f.is_file())} files)"
        parts.append(nm)
    n_png = sum(nm.endswith(".png") for nm in evidence)
    if evidence:
        parts.append(f"{n_png} evidence plots (evidence_*.png" + (", each with its .csv)" if len(evidence) > n_png
                                                                 else ")"))
    if not parts:
        return f"wrote {out}/"
    return f"wrote {out}/{parts[0]}" + "".join(f", {p}" for p in parts[1:])


def print_summary(report: dict, out: Path) -> None:
    """The table of models and the findings, for the terminal.

    The selected line names what ``OUT/calibration.json`` holds (``+ learned`` with a learned
    residual model on top of the selected physical model); the last line every file written."""
    def mm(v):
        return "-" if v is None else f"{v:.4f}"

    print(f"\n{'model':48s} {'params':>6s} {'CV mm':>9s} {'extrap mm':>9s} {'test mean':>10s} {'test max':>9s}")
    for m in report["models"]:
        print(f"{m['name'][:48]:48s} {m['n_params']:6d} {mm(m['cv_mean_mm']):>9s} "
              f"{mm(m.get('extrapolation_cv_mm')):>9s} {mm(m['test_mean_mm']):>10s} {mm(m['test_max_mm']):>9s}"
              + ("  worse than nominal" if m.get("worse_than_nominal") else ""))
    if report.get("holdout_note"):
        print(f"({report['holdout_note']})")
    if report.get("search_note"):
        print(f"({report['search_note']})")
    print(f"\nselected: {report['selected']}" + (" + learned" if _learned_in(out) else ""))
    if report.get("fleet"):   # calibrate --prior
        f = report["fleet"]
        print(f"fleet of {f['n_units']}: {f['directions']['n_left']} of {f['directions']['n_directions']} directions "
              "left to its prior; " + ("this unit is unusual in its fleet (" + ", ".join(f["unusual_blocks"] + [
                  f"{e}, which the fleet lacks" for e in f["own_effects"]]) + ")" if f["outlying"] else
                  "this unit lies within its fleet"))
    kept = [d["effect"] for d in report.get("decisions", []) if d["status"] == "kept unproven"]
    if kept:
        print(f"kept unproven (physical, plausible, costs nothing in CV; see report.md): {', '.join(kept)}")
    if report.get("outliers"):
        rows = report["outliers"]
        print(f"gross outliers, left out of the fits: {len(rows)} row(s): "
              + ", ".join(f"{o['row']} ({o['residual_mm']:.2f} mm)" for o in rows[:12]) + (" ..." if len(rows) > 12 else ""))
    from .report.markdown import worse_than_nominal
    for m in worse_than_nominal(report):
        print(f"warning: '{m['name']}' is {m['note']}")
    if report["findings"]:
        from .effects.effect import effect_trait
        from .report.markdown import physical_groups

        print("findings:")
        geometric = [f for f in report["findings"] if effect_trait(f["effect"], "geometric", False)]
        for f in geometric:
            j = "" if f["joint"] is None else f" joint {f['joint']}"
            gain = "" if f.get("gain_mm") is None else f", gain {f['gain_mm']:.4f} mm"
            print(f"  {f['effect']}{j}: {f['value']:.4g} {f['unit']}{gain}"
                  f"  ({f['evidence'].get('text', '')})")
        # a physical effect once, its parts (a compliance's stiffness and carried masses) beneath
        for g in physical_groups([f for f in report["findings"] if f not in geometric]):
            print(f"  {g['title']}: {g['headline']}, gain {g['gain_mm']:.4f} mm")
            for part in g["parts"] if len(g["parts"]) > 1 else ():
                print(f"    {part['name']}: {part['text']}")
    else:
        print("findings: none")
    if report.get("suggestions"):
        print("suggested, not applied (they pass the rule but worsen the extrapolation score):")
        for sug in report["suggestions"]:
            print(f"  {sug['candidate']}: CV {sug['cv_before_mm']:.4f} -> {sug['cv_mm']:.4f} mm "
                  f"({sug['n_params']} parameters, p = {sug['p_value']:.2g})")
        print(f"  to fit them: --effects {report['suggested_effects']}")
    print("\n" + written_line(out))


def _load_robot(args):
    """The robot of ``--urdf``, ``--tip`` and ``--kinematics`` (a UR kinematics file's joint origins)."""
    from .io.ur_kinematics import nominal_robot

    return nominal_robot(args.urdf, args.tip, args.kinematics)


def _side_path(out: Path) -> Path:
    """``OUT_STEM.outside.csv`` beside a predict / compensate output (:func:`_coverage_rows`)."""
    return out.with_name(out.stem + ".outside" + (out.suffix or ".csv"))


def _cmd_calibrate_session(args) -> int:
    """``calibrate`` on a mobile-manipulator session (a CSV with ``t`` and ``w1``)."""
    from .io.files import check_output_set
    from .mobile_arm.cli import calibrate_session_file

    check_output_set(args.out, force=args.force, inputs={"DATA": args.data})
    res = calibrate_session_file(args.data, args.urdf, args.out, tip=args.tip, seed=args.seed,
                                 plots=not args.no_plots, force=args.force)
    print(f"named: {', '.join(res['named']) or 'nothing'}; CV error on held-out stations {res['cv_mm']:.4f} mm; "
          + ", ".join(f"{k} {v:.3f} mm" for k, v in res["shares_mm"].items()) + f"; wrote {args.out}")
    return 0


def cmd_calibrate(args) -> int:
    from .io.files import check_output_set
    from .mobile_arm.session import is_session

    if is_session(args.data):
        if args.prior:   # the session's fit (platform and arm together) takes no fleet prior
            raise cli.usage_error("--prior", "a tracker CSV: a fleet prior applies to an arm's tracker "
                                             "calibration, not to a mobile-manipulator session; calibrate the "
                                             "session without --prior")
        return _cmd_calibrate_session(args)
    from .io.measurement_csv import is_measurement_csv
    from .pipeline.run import run_calibrate
    from .arm.robot import load_robot
    from .io.tracker import read_tracker_csv

    robot = _load_robot(args)
    # now, not after the fits: --out is replaced as a whole, so no input may sit in it, and a
    # folder that is not a manipcal output needs --force
    check_output_set(args.out, force=args.force, inputs={"DATA": args.data, "--urdf": robot.urdf_path})
    if args.prior and is_measurement_csv(args.data):
        # the measurement layer's final fit, u95 and learning curve hold the effects' diagonal priors
        # only (pipeline/measure.py): a fleet's mean and full covariance would be dropped there
        raise cli.usage_error("--prior", "a tracker CSV: a fleet prior is not applied to measurement files "
                                         "(markers, planes, sockets) yet, their final fit and u95 take the "
                                         "effects' own priors only; calibrate this unit without --prior, or "
                                         "from tracker points")
    if is_measurement_csv(args.data):   # several points, planes, sockets: the measurement layer
        return _calibrate_measurements(robot, args)
    for opt, val in (("--tool0", args.tool0), ("--socket-distance", args.socket_distance)):
        if val:   # contact options on a tracker file: not silently ignored
            raise cli.usage_error(opt, "a measurement file with plane or socket rows (this one has x, y, z "
                                       "tracker points only)")
    data = read_tracker_csv(args.data, robot.n_joints, robot.lower, robot.upper,
                            limit_tol=args.limit_tolerance, joint_types=robot.joint_types())
    fleet = None
    if args.prior:   # the fleet's prior (manipcal fleet prior)
        from .fleet.prior import load_fleet_prior
        fleet = load_fleet_prior(args.prior)
    res = run_calibrate(robot, data, args.out, effects=args.effects, seed=args.seed,
                        test_fraction=args.test_fraction, error_model=args.error_model,
                        plots=not args.no_plots, orientation=args.orientation,
                        copy_meshes=args.copy_meshes, force=args.force, prior=fleet)
    print_summary(res.report, Path(args.out))
    return 0


def _calibrate_measurements(robot, args) -> int:
    """``calibrate`` on x1..zK / plane / socket columns (manipcal.pipeline.measure)."""
    from .pipeline.measure import run_measure_calibrate

    # options that mean nothing on these files: an error with the reason, not silently ignored
    kind = f"{args.data} is a measurement CSV (x1..zK points, plane or socket contacts)"
    why = {"--orientation": f"a tracker CSV with rx, ry, rz columns (measured probe orientations); {kind}, which "
                            "has none (markers give the tip's orientation through their offsets)",
           "--no-orientation": f"a tracker CSV with rx, ry, rz columns (measured probe orientations); {kind}, "
                               "which has none to leave out",
           "--copy-meshes": f"a tracker CSV (its run writes calibrated.urdf); {kind}, whose run writes none"}
    for opt, given in (("--orientation", args.orientation is True), ("--no-orientation", args.orientation is False),
                       ("--copy-meshes", args.copy_meshes)):
        if given:
            raise cli.usage_error(opt, why[opt])
    tool0 = None if args.tool0 is None else np.array(args.tool0) * 1e-3   # mm -> m
    r = run_measure_calibrate(robot, args.data, args.out, seed=args.seed, test_fraction=args.test_fraction,
                              socket_distances=args.socket_distance or (), tool0=tool0,
                              limit_tol=args.limit_tolerance, force=args.force, effects=args.effects,
                              error_model=args.error_model, plots=not args.no_plots)
    print(f"\n{r['rows']} rows ({', '.join(r['kinds'])}), {r['identifiable']} identifiable parameters; "
          f"selected {r['selected']}"
          + (f"; not observable: {', '.join(r['unobservable_directions'])}" if r["unobservable_directions"] else ""))
    for k in r["kinds"]:
        h = r["held_out"].get(k)
        tr = r["train_mean_mm"].get(k)   # a kind may have all its rows held out
        print(f"  {k}: train " + ("-" if tr is None else f"{tr:.4f} mm") + (f", held out {h['mean_mm']:.4f} mm (max "
                                                               f"{h['max_mm']:.4f}, {h['n']})" if h else ""))
    print("named: " + (", ".join(r["named"]) or "none"))
    print(written_line(Path(args.out)))
    return 0


def _coverage_rows(cal, data, out: Path):
    """The poses outside the fitted coverage, and the text of ``<out stem>.outside.csv`` (one
    row per pose and driver; header only when every pose is inside, so that no stale detail
    survives a rerun), written with ``out`` as one set (:func:`_write_with_side`).

    Returns
    -------
    check : CoverageCheck or None
        None when the calibration does not know its coverage (no side file then).
    text : str or None
        The side file's content; None also when its name is the input file (never overwritten).
    """
    check = cal.coverage_report(data.q, data.temp_c)
    if check is None:
        return None, None
    side = _side_path(out)
    if side.exists() and side.resolve() == Path(data.source).resolve():
        return check, None   # an input is never overwritten
    lines = ["row,driver,unit,value,min,max,excess,effects\n"]
    for d in check.details(data.rows):
        lines.append(f"{d['row']},{d['driver']},{d['unit']},{d['value']!r},{d['min']!r},{d['max']!r},"
                     f"{d['excess']!r},{';'.join(d['effects'])}\n")
    return check, "".join(lines)


def _write_with_side(out: Path, write_out, side_text: str | None, command: str) -> None:
    """``out`` (``write_out(path)`` writes it) and its ``.outside.csv`` (when ``side_text`` is
    not None) as one set (:func:`manipcal.io.files.output_files`): a failure or a kill between
    the two never leaves new results beside an earlier run's list of poses outside the coverage."""
    from .io.files import output_files

    paths = [out] + ([_side_path(out)] if side_text is not None else [])
    with output_files(*paths, command=command) as tmps:
        write_out(tmps[0])
        if side_text is not None:
            with open(tmps[1], "w", encoding="utf-8") as fh:
                fh.write(side_text)


def _warn_coverage(check, data, out: Path) -> None:
    """A warning line per driver the poses leave (the detail per pose is in ``<out stem>.outside.csv``)."""
    from .arm.coverage import beyond_range

    if check is None:
        return
    side = _side_path(out)
    where = f"rows in {side}"
    if side.exists() and side.resolve() == Path(data.source).resolve():
        where = f"{side} is the input file: the rows are not written"   # an input is never overwritten
    summary = check.summary()
    if not summary:
        return
    print(f"warning: {int(check.mask.any(axis=1).sum())} of {len(data.q)} poses leave the ranges the "
          f"calibration was fitted on ({where}):")
    for d in summary:
        what = {"joint": f"joint {d['joint']}", "gravity_torque": f"joint {d['joint']} gravity torque",
                "temperature": "temperature"}[d["kind"]]
        lo, hi, worst, unit = d["min"], d["max"], d["worst"], d["unit"]
        if unit == "rad":
            lo, hi, worst, unit = np.degrees(lo), np.degrees(hi), np.degrees(worst), "deg"
        kinds = {}
        for label in d["effects"]:
            kinds.setdefault(beyond_range(label), []).append(label)
        effects = "; ".join(f"{', '.join(v)} {k}" for k, v in kinds.items()) or "no fitted effect depends on it"
        print(f"  {what}: {d['n_poses']} poses outside {lo:.4g}..{hi:.4g} {unit} (up to {worst:+.3g} {unit} "
              f"beyond); {effects}")


def _row_stations(cal, data, option: str | None = None, frame: str = "tracker"):
    """The tracker station of each row of a predict / compensate input, checked against the
    calibration's, and the thermal effect's temperatures.

    Parameters
    ----------
    cal : Calibration
    data : TrackerData
        The rows read (``station`` is "0" on every row of a file without a station column).
    option : str, optional
        ``--station``: one station for every row.
    frame : {"tracker", "base"}
        In the base frame no station is used.

    Returns
    -------
    None or str or ndarray of str, shape (N,)
        What ``Calibration.predict`` / ``compensate`` take as ``station`` (None: the first).

    Raises
    ------
    CalibrationError
        A station the calibration does not know, naming the file, row and column (or the option);
        no ``temp_c`` column for a calibration with a thermal effect.
    """
    from .errors import CalibrationError

    known = list(cal.model.stations)
    if data.temp_c is None and any("temp_c" in e.inputs for e in cal.model.effects):
        raise CalibrationError(f"{data.source}: no temp_c column; this calibration has a thermal effect: "
                               "expected the temperature [deg C] on every row")
    if frame == "base":
        return None
    if option is not None:
        if option not in known:
            raise CalibrationError(f"--station {option!r}: not a station of this calibration (it knows {known})")
        return option
    if np.all(data.station == "0") and "0" not in known:   # no station column: the first station
        return None
    bad = np.flatnonzero(~np.isin(data.station, known))
    if len(bad):
        k = bad[0]
        raise CalibrationError(f"{data.source}: row {data.rows[k]}, column 'station': {str(data.station[k])!r} is "
                               f"not a station of this calibration (it knows {known})"
                               + (f"; {len(bad)} rows in all" if len(bad) > 1 else ""))
    return data.station


def _check_kinematics(cal, args) -> None:
    """``--kinematics`` of predict / compensate: the UR kinematics file the calibration was fitted
    on (calibration.json holds its entries, which are the nominal); another one is an error."""
    from .errors import CalibrationError
    from .io.ur_kinematics import read_ur_kinematics

    if args.kinematics is None:
        return
    given = read_ur_kinematics(args.kinematics)
    had = cal.model.robot.kinematics
    if had is None:
        raise CalibrationError(f"--kinematics {args.kinematics}: {args.calibration} was fitted on the URDF's own "
                               "nominal, not on a UR kinematics file: its parameters do not apply to this one "
                               "(calibrate with --kinematics)")
    if not had.same_values(given):
        raise CalibrationError(f"--kinematics {args.kinematics} (hash {given.hash}): {args.calibration} was fitted "
                               f"on other kinematics ({had.source}, hash {had.hash}): its parameters do not apply")


def cmd_predict(args) -> int:
    from .arm.calibration import load_calibration
    from .mobile_arm.session import is_session

    if is_session(args.poses):   # a mobile manipulator's time series: the tool point at every row
        from .mobile_arm.cli import predict_session_file
        cli.check_overwrite("--out", [Path(args.out)], {"POSES": args.poses, "CALIBRATION": args.calibration},
                            force=args.force)
        n = predict_session_file(args.poses, args.calibration, args.out)
        print(f"wrote {n} rows to {args.out}")
        return 0
    from .io.tracker import read_joint_csv

    out = Path(args.out)
    cli.check_overwrite("--out", [out, _side_path(out)], {"POSES": args.poses, "CALIBRATION": args.calibration},
                        force=args.force)
    cal = load_calibration(args.calibration)
    _check_kinematics(cal, args)
    robot = cal.model.robot
    data = read_joint_csv(args.poses, robot.n_joints, robot.lower, robot.upper,
                          limit_tol=args.limit_tolerance, joint_types=robot.joint_types())
    station = _row_stations(cal, data, args.station, args.frame)
    markers = bool(cal.info.get("measure", {}).get("markers"))   # several points per pose
    u = None
    if markers:
        from .errors import CalibrationError
        from .pipeline.measure import predict_markers
        if args.frame != "tracker":
            raise CalibrationError("a marker calibration predicts its markers in the tracker frame "
                                   "(--frame tracker)")
        p = predict_markers(cal, data.q, station).reshape(len(data.q), -1)
        header = ",".join(f"{c}{k}" for k in range(1, p.shape[1] // 3 + 1) for c in "xyz")
        if args.uncertainty:   # the radius holding every marker with 95 % probability (the largest)
            from .pipeline.measure import marker_u95
            u = marker_u95(cal, data.q, station, temp_c=data.temp_c, direction=data.direction).max(axis=1)
    else:
        p = cal.predict(data.q, station=station, temp_c=data.temp_c, direction=data.direction, frame=args.frame)
        header = "x,y,z"
        if args.uncertainty:  # the radius holding the measured point with 95 % probability
            u = cal.u95(data.q, station=station, temp_c=data.temp_c, direction=data.direction, frame=args.frame)
    def write_predictions(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(header + (",u95_mm" if u is not None else "") + "\n")
            for k, row in enumerate(p * 1e3):
                cells = [repr(float(v)) for v in row] + ([] if u is None else [repr(float(u[k] * 1e3))])
                fh.write(",".join(cells) + "\n")

    check, side_text = _coverage_rows(cal, data, out)
    _write_with_side(out, write_predictions, side_text, "predict")
    print(f"wrote {len(p)} predictions ({args.frame} frame, mm) to {out}")
    _warn_coverage(check, data, out)
    return 0


def _fixed_joints(items, robot) -> dict[int, float]:
    """``--fix J=V`` options -> {joint (1-based): value [rad, or m for a prismatic joint]}, each
    value within the joint's URDF limits."""
    from .errors import CalibrationError

    n_joints, types = robot.n_joints, robot.joint_types()
    out = {}
    flat = [i for item in items or [] for i in ([item] if isinstance(item, str) else item)]
    for item in flat:
        try:
            a = cli.joint_value(item)        # a finite VALUE: nan / inf would reach the solvers
        except argparse.ArgumentTypeError:
            a = None
        if a is None or not 1 <= a.joint <= n_joints:
            raise CalibrationError(f"--fix {item!r}: expected JOINT=VALUE with JOINT in 1..{n_joints} and VALUE "
                                   "a finite number in rad (m for a prismatic joint), e.g. 3=0")
        lo, hi = robot.lower[a.joint - 1], robot.upper[a.joint - 1]
        if not lo <= a.value <= hi:          # simulate wrote poses that calibrate then refused
            unit = "m" if types[a.joint - 1] == "prismatic" else "rad"
            raise CalibrationError(f"--fix {item!r}: outside joint {a.joint}'s limits {lo:.4g}..{hi:.4g} {unit}")
        out[a.joint] = a.value
    return out


def _joint_change_line(dq: np.ndarray, joint_types) -> str:
    """The compensate summary of the joint changes, per joint kind in its own unit.

    Parameters
    ----------
    dq : ndarray, shape (N, n) [rad or m]
        Change from the given commands (m for a prismatic joint).
    joint_types : sequence of str, length n
        ``"revolute"`` or ``"prismatic"`` per joint.

    Returns
    -------
    str
        The median and max over targets of the largest change per target: revolute joints in
        deg, prismatic joints in mm (a max over both kinds would compare rad with m).
    """
    prismatic = np.array([t == "prismatic" for t in joint_types], dtype=bool)
    parts = []
    for mask, kind, scale, unit in ((~prismatic, "revolute", np.degrees(1.0), "deg"), (prismatic, "prismatic", 1e3, "mm")):
        if mask.any():
            moved = np.abs(dq[:, mask]).max(axis=1) * scale
            parts.append(f"{kind} joints median {np.median(moved):.4f} {unit}, max {moved.max():.4f} {unit}")
    return "change from the given commands (largest joint change per target): " + "; ".join(parts)


def cmd_compensate(args) -> int:
    from types import SimpleNamespace

    from .mobile_arm.cli import is_mobile_calibration
    if is_mobile_calibration(args.calibration):   # a mobile manipulator: world targets, the base's odometry
        from .mobile_arm.cli import compensate_session_targets
        return compensate_session_targets(args, fixed_joints=lambda robot: _fixed_joints(args.fix, robot))

    from .arm.calibration import load_calibration
    from .arm.compensate import cartesian_targets
    from .io.files import write_csv_atomic
    from .errors import CalibrationError
    from .io.tracker import euler_xyz_deg_from_rotation, read_targets_csv

    if args.tcp is not None and args.mode != "cartesian":
        # the joint commands put the calibrated tool point on the targets: a TCP has no say in them
        raise CalibrationError("--tcp X,Y,Z is the controller's TCP of --mode cartesian; in joint mode "
                               "(the default) it has no effect: add --mode cartesian or drop --tcp")
    cal = load_calibration(args.calibration)
    _check_kinematics(cal, args)
    robot = cal.model.robot
    n = robot.n_joints
    fixed = _fixed_joints(args.fix, robot)
    tcp = None if args.tcp is None else np.array(args.tcp) * 1e-3       # mm -> m
    out = Path(args.out)
    cli.check_overwrite("--out", [out, _side_path(out)], {"TARGETS": args.targets, "CALIBRATION": args.calibration},
                        force=args.force)
    data = read_targets_csv(args.targets, n, robot.lower, robot.upper, limit_tol=args.limit_tolerance,
                            joint_types=robot.joint_types())
    station = _row_stations(cal, data, args.station, args.frame)
    comp = cal.compensate(data.p, data.q, rotation=data.rot, station=station,
                          frame=args.frame, temp_c=data.temp_c, direction=data.direction, fixed=fixed,
                          tolerance_m=args.tolerance_mm * 1e-3)
    header, cols = [], []
    if args.mode == "cartesian":
        p_nom, R_nom = cartesian_targets(cal, comp.q, tcp)
        header += ["x", "y", "z", "rx", "ry", "rz"]
        cols += [p_nom * 1e3, euler_xyz_deg_from_rotation(R_nom)]
    header += [f"q{j}" for j in range(1, n + 1)] + [f"dq{j}" for j in range(1, n + 1)] + ["residual_mm"]
    dq = comp.dq if comp.dq is not None else np.full((data.n, n), np.nan)
    cols += [comp.q, dq, comp.residual_m[:, None] * 1e3]
    if comp.residual_rad is not None:
        header.append("residual_deg")
        cols.append(np.degrees(comp.residual_rad)[:, None])
    table = np.hstack(cols)
    limits = [";".join(str(j + 1) for j in np.flatnonzero(row)) for row in comp.at_limit]
    rows = [[("" if np.isnan(v) else repr(float(v))) for v in values] + [st, lim]
            for values, st, lim in zip(table, comp.status, limits)]
    reached = SimpleNamespace(q=comp.q, temp_c=data.temp_c, rows=data.rows, source=data.source)
    check, side_text = _coverage_rows(cal, reached, out)
    _write_with_side(out, lambda tmp: write_csv_atomic(tmp, header + ["status", "limit_joints"], rows), side_text,
                     "compensate")
    counts = {k: int(np.sum(comp.status == k)) for k in ("ok", "limit", "unreachable")}
    what = ("Cartesian targets for the controller's nominal model (robot base frame, mm / deg XYZ), "
            "with the joint commands") if args.mode == "cartesian" else "joint commands"
    print(f"wrote {data.n} {what} to {out}: {counts['ok']} ok, {counts['limit']} limit, "
          f"{counts['unreachable']} unreachable (tolerance {args.tolerance_mm:g} mm; the residual is the "
          f"calibrated model's prediction)")
    if comp.dq is not None:
        print(_joint_change_line(comp.dq, robot.joint_types()))
    bad = np.flatnonzero(~comp.ok)
    if len(bad):
        shown = ", ".join(f"row {data.rows[k]} ({comp.status[k]}, {comp.residual_m[k] * 1e3:.3f} mm)" for k in bad[:10])
        print(f"warning: {len(bad)} target(s) not reached: {shown}" + (" ..." if len(bad) > 10 else ""))
    _warn_coverage(check, reached, out)
    return 0


def cmd_identifiability(args) -> int:
    from .arm.model import ArmModel
    from .effects import ErrorFrames, PoseSet, error_frame_names
    from .core.identify import identifiability
    from .arm.robot import load_robot
    from .io.tracker import read_tracker_csv

    robot = load_robot(args.urdf, args.tip)
    n = robot.n_joints
    if args.data:
        q = read_tracker_csv(args.data, n, robot.lower, robot.upper, limit_tol=args.limit_tolerance,
                             joint_types=robot.joint_types()).q
    else:
        rng = np.random.default_rng(args.seed)
        q = rng.uniform(robot.lower, robot.upper, size=(200, n))
    poses = PoseSet(q=q, station=np.zeros(len(q), dtype=int))
    model = ArmModel(robot, (), (ErrorFrames(tuple(error_frame_names(n, args.error_model))),))
    _, J = model.evaluate(np.zeros(len(model.space())), poses, frame="base")
    sp = model.space()
    # error frames only: no base frame, no tool (eq. 15 of "Reduced Error Model for Learning-based
    # Calibration of Serial Manipulators")
    cols = np.arange(3, len(sp))
    ident = identifiability(J.reshape(-1, len(sp))[:, cols], sp.subset(np.isin(np.arange(len(sp)), cols)))
    res = {"identifiable": ident.n_identifiable, "eliminated": ident.eliminated_names(),
           "folds_into": ident.folds_into()}
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"{ident.n_identifiable} identifiable of {len(cols)} ({args.error_model}, position only, "
              "no base frame)")
        for name, into in res["folds_into"].items():
            print(f"  {name} -> " + (", ".join(f"{v:+.3g} {k}" for k, v in into.items()) or "no effect"))
    return 0


def cmd_simulate(args) -> int:
    from .arm.robot import load_robot

    if args.mobile:   # a mobile manipulator's session from a hidden truth
        from .mobile_arm.cli import parse_truth, simulate_session_file
        from .mobile_arm.model import load_mobile
        cli.check_overwrite("--out", [args.out], {}, force=args.force)
        truth = parse_truth(args.truth, load_mobile(args.urdf, args.tip))
        simulate_session_file(args.urdf, args.out, truth, stations=args.n_stations,
                              poses=max(1, args.poses // args.n_stations), seed=args.seed, tip=args.tip)
        print(f"wrote a simulated session of {args.urdf} to {args.out} (truth in {args.out}.truth.json)")
        return 0
    from .arm.simulate import SimSpec, simulate
    from .io.tracker import TrackerData, write_tracker_csv

    robot = _load_robot(args)
    cli.check_overwrite("--out", [args.out], {"--urdf": robot.urdf_path}, force=args.force)
    kw = {}
    for e in args.effect or []:
        cli.check_joint("--effect", e, robot.n_joints, str(args.urdf))
        kw.setdefault(e.name, {})[e.joint] = e.value
    q_fixed = _fixed_joints(args.fix, robot)
    if args.harmonics:
        kw["harmonics"] = args.harmonics
    spec = SimSpec(n_poses=args.poses, seed=args.seed, q_fixed=q_fixed, stations=args.stations,
                   temp_range_c=args.temp, **kw)
    cols, truth = simulate(robot, spec)
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=cols["temp_c"], rot=cols["rot"],
                       direction=cols["direction"], source="", rows=np.arange(1, len(cols["q"]) + 1))
    extra = {f"{c}_true": truth.p_true[:, k] * 1e3 for k, c in enumerate("xyz")}
    write_tracker_csv(args.out, data, extra=extra)
    print(f"wrote {args.poses} simulated poses of {args.urdf} to {args.out} "
          f"(noise-free positions in x_true, y_true, z_true)")
    return 0


def _check_srdf(path) -> None:
    """``--srdf``: an existing ``.srdf`` XML file with a ``<robot>`` root (Pinocchio raised a bare
    ValueError or RuntimeError on anything else)."""
    import xml.etree.ElementTree as ET

    from .errors import CalibrationError

    path = Path(path)
    if not path.is_file() or path.suffix.lower() != ".srdf":
        raise CalibrationError(f"--srdf {path}: expected an existing .srdf file (the robot's disabled collision "
                               f"pairs), {'found none' if not path.exists() else 'got another kind of file'}")
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise CalibrationError(f"--srdf {path}: not readable as XML ({exc})") from None
    if root.tag != "robot":
        raise CalibrationError(f"--srdf {path}: expected a <robot> root element, got <{root.tag}>")


def cmd_plan(args) -> int:
    from .arm.plan import make_plan, plan_summary_path, write_plan
    from .arm.robot import load_robot
    from .io.tracker import read_joint_csv

    robot = _load_robot(args)
    fixed = _fixed_joints(args.fix, robot)
    q_from = None
    if args.from_csv:
        q_from = read_joint_csv(args.from_csv, robot.n_joints, robot.lower, robot.upper,
                                limit_tol=args.limit_tolerance, joint_types=robot.joint_types()).q
    out = Path(args.out)
    cli.check_overwrite("--out", [out, plan_summary_path(out)],
                        {"--from": args.from_csv, "--srdf": args.srdf, "--urdf": robot.urdf_path, "--prior": args.prior},
                        force=args.force)
    if args.srdf is not None:
        _check_srdf(args.srdf)
    cli.check_output(f"--out {out}", out.parent)       # now, not after the planning
    fleet = None
    if args.prior:   # plan for what the fleet leaves uncertain (manipcal fleet prior)
        from .fleet.prior import load_fleet_prior
        fleet = load_fleet_prior(args.prior)
    plan = make_plan(robot, args.poses, effects=args.effects, fixed=fixed, q_from=q_from,
                     candidates=args.candidates, seed=args.seed, margin_deg=args.margin_deg,
                     criterion=args.criterion, noise_m=args.noise_mm * 1e-3, floor_z=args.floor_z,
                     srdf=args.srdf, prior=fleet)
    side = write_plan(plan, out, robot)
    s, pr = plan.summary, plan.summary["predicted"]
    print(f"wrote {len(plan.q)} poses to {out} (measuring order, joint path {s['path_length_rad']:.1f} rad) "
          f"and {side}")
    print(f"criterion {s['criterion']['key']}: {s['criterion']['value']:.4g} {s['criterion']['unit']}; "
          f"{s['n_parameters']} parameters ({', '.join(s['effects'])}, registration, tool)")
    print(f"predicted held-out RMS error: plan {pr['plan_heldout_rms_mm']:.4f} mm, {len(plan.q)} random poses "
          f"{pr['random_heldout_rms_mm']:.4f} mm (noise alone {pr['noise_floor_rms_mm']:.4f} mm)"
          + ("" if s["from_only_heldout_rms_mm"] is None
             else f"; the {s['n_from']} measured poses alone {s['from_only_heldout_rms_mm']:.4f} mm"))
    worst = sorted(s["std"], key=lambda r: -r["plan"] / r["prior"])[:5]
    print("least determined (std plan / random, prior): " + "; ".join(
        f"{r['name']} {r['plan']:.3g} / {r['random']:.3g} ({r['prior']:.3g}) {r['unit']}" for r in worst))
    return 0


def cmd_base(args) -> int:
    from .cli.base import run

    return run(args)


def cmd_inspect(args) -> int:
    if args.html:   # the page never replaces what it shows (DIR's calibration.json...), nor a file without --force
        d = Path(args.dir)
        shown = [("DIR", f) for f in sorted(d.iterdir()) if f.is_file() and f.suffix.lower() != ".html"] \
            if d.is_dir() else []
        cli.check_overwrite("--html", [args.html], shown, force=args.force)
    try:
        from .viz.arm import inspect_main
    except ImportError as exc:
        print(f"manipcal inspect: error: the viewer is not installed ({exc}); pip install meshcat", file=sys.stderr)
        return 2
    return inspect_main(args)


def _limit_tolerance(text: str):
    from .errors import CalibrationError
    from .io.tracker import parse_limit_tolerance

    try:
        return parse_limit_tolerance(text)
    except CalibrationError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--limit-tolerance: ")) from None


_LIMIT_TOLERANCE_HELP = ("accept joint readings past a URDF limit by up to this much, with a warning naming the "
                         "rows (beyond it: an error): VALUEdeg|rad for revolute joints and/or VALUEmm|m for "
                         "prismatic ones, comma-separated, e.g. 1deg,2mm; 0deg,0mm is strict "
                         "(default 0.5deg,1mm)")


_URDF_HELP = "URDF path or robot name (iiwa7, ur3, ur5, ur10, panda, kinova, xarm7, z1, tiago; default iiwa7)"
_TIP_HELP = "tip frame of the chain (default: the robot's flange / tool0)"
_ERROR_MODEL_HELP = ("error frame per joint: full (3 rotations + 3 translations) or rotxyz (3 rotations); "
                     "--model is the old spelling (default full)")
_CALIBRATION_HELP = "calibration.json written by manipcal calibrate"
_KINEMATICS_HELP = ("a Universal Robots kinematics YAML (ur_calibration's robot_calibration.yaml: kinematics: "
                    "shoulder ... wrist_3 {x, y, z, roll, pitch, yaw}, hash), or ur3, ur5, ur10 for the published "
                    "nominal: its six entries are the nominal joint origins (--urdf a UR robot: it gives the limits)")
_KINEMATICS_CHECK_HELP = ("the UR kinematics YAML the calibration was fitted on (calibration.json holds its entries); "
                          "another one is an error")
_FORCE_HELP = "write over existing output files (never over an input)"
_KEPT = "an existing file is kept unless --force"
_STATION_HELP = ("tracker station of every {rows} (default: the station column, else the first); a name of "
                 "the calibration's stations")
_FORCE_FOLDER_HELP = ("replace an output folder that is not a manipcal output, or holds files its run did not "
                      "write, with everything in it (it never holds an input)")


def build_parser() -> argparse.ArgumentParser:
    ap = cli.Parser(prog="manipcal", description="Calibrate robots from measured data: find what the nominal "
                    "model gets wrong, name the cause, measure the gain. `manipcal COMMAND --help` for a command.")
    ap.add_argument("--version", action="version", version=f"manipcal {cli.version()}",
                    help="print manipcal's version and exit")
    cli.add_verbosity(ap, command=False)
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    c = sub.add_parser("calibrate", help="diagnose and calibrate from a tracker or measurement CSV")
    c.add_argument("data", help="tracker CSV (q1..qN rad, x,y,z mm; optional station, temp_c, dir1..dirN), or a "
                   "measurement CSV (x1,y1,z1..xK,yK,zK points, plane or socket contacts: manipcal.measurements)")
    c.add_argument("--urdf", default="iiwa7", help=_URDF_HELP)
    c.add_argument("--tip", default=None, help=_TIP_HELP)
    c.add_argument("--kinematics", default=None, metavar="FILE.yaml", help=_KINEMATICS_HELP)
    c.add_argument("--effects", default=None,
                   help="comma-separated effects to fit, e.g. geometry,compliance@2 (default: run the diagnosis)")
    c.add_argument("--out", default="out",
                   help="output folder (default out): the run replaces it as a whole, so no file of an earlier "
                        "run stays beside the new ones; a non-empty folder that is not a manipcal output is "
                        "refused (see --force)")
    c.add_argument("--force", action="store_true", help=_FORCE_FOLDER_HELP)
    c.add_argument("--seed", type=cli.seed, default=0,
                   help="seed of the held-out split and the cross-validation folds (default 0)")
    c.add_argument("--test-fraction", type=cli.fraction, default=None,
                   help="share of poses held out for the report, in [0, 1) (default 0.25; none below 100 poses)")
    c.add_argument("--error-model", "--model", dest="error_model", choices=("full", "rotxyz"), default="full",
                   help=_ERROR_MODEL_HELP)
    c.add_argument("--orientation", dest="orientation", action="store_true", default=None,
                   help="fit the measured probe orientations (rx, ry, rz columns): the default when present")
    c.add_argument("--no-orientation", dest="orientation", action="store_false",
                   help="fit positions only, even when the file has orientations")
    c.add_argument("--no-plots", action="store_true", help="skip the PNG plots (faster; the reports are written)")
    c.add_argument("--copy-meshes", action="store_true",
                   help="copy meshes the URDF names by absolute path into OUT/meshes/ and reference them "
                        "relative to calibrated.urdf (package:// and relative references are kept as written)")
    c.add_argument("--limit-tolerance", type=_limit_tolerance, default="0.5deg,1mm", help=_LIMIT_TOLERANCE_HELP)
    c.add_argument("--socket-distance", action="append", metavar="A,B,MM",
                   help="known distance between sockets A and B [mm] (socket contacts; repeatable)")
    c.add_argument("--tool0", type=cli.number_triple, metavar="X,Y,Z", help="probe tip in the tip frame to start from [mm] (contacts)")
    c.add_argument("--prior", default=None, metavar="FLEET_PRIOR.json",
                   help="the MAP prior of a fleet of this robot model (manipcal fleet prior): fewer poses are then "
                        "enough, and the report says where this unit lies in its fleet")
    c.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("predict", help="predict measured points with a calibration")
    p.add_argument("calibration", help=_CALIBRATION_HELP)
    p.add_argument("poses", help="CSV with q1..qN columns (others ignored; station, temp_c, dir used)")
    p.add_argument("--kinematics", default=None, metavar="FILE.yaml", help=_KINEMATICS_CHECK_HELP)
    p.add_argument("--out", default="predicted.csv",
                   help="predictions CSV (x, y, z mm); beside it OUT_STEM.outside.csv lists the rows outside "
                        "the ranges the calibration was fitted on (row, driver, value, fitted range) "
                        f"(default predicted.csv in the current folder; {_KEPT})")
    p.add_argument("--force", action="store_true", help=_FORCE_HELP)
    p.add_argument("--frame", choices=("tracker", "base"), default="tracker",
                   help="frame of the predicted points: the tracker's (of each row's station) or the robot "
                        "base's (default tracker)")
    p.add_argument("--station", default=None, help=_STATION_HELP.format(rows="pose"))
    p.add_argument("--uncertainty", action="store_true",
                   help="add u95_mm: the radius [mm] that holds the measured point with 95 %% probability")
    p.add_argument("--limit-tolerance", type=_limit_tolerance, default="0.5deg,1mm", help=_LIMIT_TOLERANCE_HELP)
    p.set_defaults(func=cmd_predict)

    m = sub.add_parser("compensate", help="joint commands that put the tool on targets, with a calibration")
    m.add_argument("calibration", help=_CALIBRATION_HELP)
    m.add_argument("targets", help="CSV: x, y, z [mm]; optional rx, ry, rz [deg] (full-pose targets: the probe "
                                   "frame, or the tip frame of a calibration without orientations), q1..qN [rad; m prismatic] "
                                   "(the nominal command to stay near), station, temp_c, dir1..dirN")
    m.add_argument("--out", default="commands.csv",
                   help="commands CSV: q1..qN [rad; m for a prismatic joint], dq1..dqN (change from the given "
                        "command, same units), residual_mm "
                        "(the calibrated model's), status (ok, limit, unreachable), limit_joints "
                        f"(default commands.csv in the current folder; {_KEPT})")
    m.add_argument("--force", action="store_true", help=_FORCE_HELP)
    m.add_argument("--frame", choices=("tracker", "base"), default="tracker", help="frame of the targets")
    m.add_argument("--kinematics", default=None, metavar="FILE.yaml", help=_KINEMATICS_CHECK_HELP)
    cli.add_fix_option(m)
    m.add_argument("--station", default=None, help=_STATION_HELP.format(rows="target"))
    m.add_argument("--tolerance-mm", type=cli.positive_number, default=1e-3,
                   help="residual below which a target is ok [mm] (default 0.001)")
    m.add_argument("--mode", choices=("joint", "cartesian"), default="joint",
                   help="cartesian: also write x, y, z [mm], rx, ry, rz [deg] to send a controller that runs its "
                        "own nominal model (the nominal forward kinematics of the compensated joints, robot base "
                        "frame)")
    m.add_argument("--tcp", type=cli.number_triple, default=None, metavar="X,Y,Z",
                   help="with --mode cartesian only (an error otherwise): the controller's TCP in the tip "
                        "frame, X,Y,Z [mm] (default: the calibrated tool point)")
    m.add_argument("--limit-tolerance", type=_limit_tolerance, default="0.5deg,1mm", help=_LIMIT_TOLERANCE_HELP)
    m.add_argument("--wheels", default=None, metavar="LOG.csv",
                   help="with a mobile manipulator's calibration: the wheel log since the session's start (t, "
                        "w1..wW [rad]); the base is where its last row puts it (the calibrated odometry)")
    m.set_defaults(func=cmd_compensate)

    i = sub.add_parser("identifiability", help="identifiable error-frame parameters")
    i.add_argument("data", nargs="?", default=None, help="tracker CSV (default: 200 random configurations)")
    i.add_argument("--urdf", default="iiwa7", help=_URDF_HELP)
    i.add_argument("--tip", default=None, help=_TIP_HELP)
    i.add_argument("--error-model", "--model", dest="error_model", choices=("full", "rotxyz"), default="full",
                   help=_ERROR_MODEL_HELP)
    i.add_argument("--seed", type=cli.seed, default=0, help="seed of the random configurations (default 0)")
    i.add_argument("--json", action="store_true", help="print the result as JSON")
    i.add_argument("--limit-tolerance", type=_limit_tolerance, default="0.5deg,1mm",
                   help=_LIMIT_TOLERANCE_HELP + "; for DATA")
    i.set_defaults(func=cmd_identifiability)

    from .arm.simulate import PER_JOINT_EFFECTS

    s = sub.add_parser("simulate", help="simulated tracker CSV of a true robot")
    s.add_argument("--urdf", default="iiwa7", help=_URDF_HELP + "; the nominal model the truth is drawn around")
    s.add_argument("--tip", default=None, help=_TIP_HELP)
    s.add_argument("--kinematics", default=None, metavar="FILE.yaml", help=_KINEMATICS_HELP)
    s.add_argument("--poses", type=cli.positive_int, default=800, metavar="N", help="number of poses (default 800)")
    s.add_argument("--seed", type=cli.seed, default=0, help="seed of the true robot, the poses and the noise (default 0)")
    s.add_argument("--effect", action="append", type=cli.effect_assignment(PER_JOINT_EFFECTS),
                   metavar="NAME@JOINT=VALUE",
                   help="hidden effect NAME@JOINT=VALUE, repeatable, e.g. compliance@2=2e-5 (rad/(N m)), "
                        "transmission@3=3e-4 (rad), joint_offset@4=1e-3 (rad), link_length@2=1e-3 (m), "
                        "backlash@5=2e-4 (rad), thermal@3=1e-4 (1/K)")
    cli.add_fix_option(s)
    s.add_argument("--stations", type=cli.names, default=("0",), metavar="NAME,NAME,...",
                   help="comma-separated tracker station names; poses are split evenly (default 0)")
    s.add_argument("--temp", type=cli.number_pair, default=(20.0, 20.0), metavar="FROM,TO",
                   help="warm-up FROM,TO [deg C] over the pose order (default 20,20)")
    s.add_argument("--harmonics", type=cli.positive_ints, default=None, metavar="K,K,...",
                   help="harmonics of the transmission error, e.g. 12,16,20 (default 1,2,3)")
    s.add_argument("--mobile", action="store_true",
                   help="a mobile manipulator's session (--urdf tiago, iiwa7_omni, sweeper): t, w1..wW, q1..qN, x,y,z")
    s.add_argument("--truth", action="append", metavar="NAME=VALUE",
                   help="with --mobile: hidden effect, repeatable: wheel_diameter@1=0.001 (m), wheelbase=0.004 (m), "
                        "mount=X,Y,Z,RX,RY,RZ (m, rad), base_tilt=1e-4,1e-4 (rad/(N m)), compliance@3=6e-5, "
                        "slip@4=DX,DY,THETA (m, m, rad: the wheels slip on the way to station 4)")
    s.add_argument("--n-stations", type=cli.positive_int, default=8, metavar="K",
                   help="with --mobile: stations the base drives to (default 8; --poses are split among them)")
    s.add_argument("--out", default="simulated.csv",
                   help=f"tracker CSV to write (with x_true, y_true, z_true) (default simulated.csv in the current "
                        f"folder; {_KEPT})")
    s.add_argument("--force", action="store_true", help=_FORCE_HELP)
    s.set_defaults(func=cmd_simulate)

    pl = sub.add_parser("plan", help="plan the poses to measure (optimal, collision-free, ordered)")
    pl.add_argument("--urdf", default="iiwa7", help="URDF path or robot name, as for calibrate")
    pl.add_argument("--tip", default=None, help=_TIP_HELP)
    pl.add_argument("--kinematics", default=None, metavar="FILE.yaml", help=_KINEMATICS_HELP)
    pl.add_argument("--poses", type=cli.positive_int, required=True, metavar="N", help="number of poses to plan")
    pl.add_argument("--out", default="poses.csv",
                    help="poses CSV (q1..qN [rad or m]); OUT_STEM.json beside it (default poses.csv and "
                         f"poses.json in the current folder; {_KEPT})")
    pl.add_argument("--force", action="store_true", help=_FORCE_HELP)
    pl.add_argument("--effects", default=None,
                    help="effects to plan for, as calibrate --effects (default: geometry + compliance of every "
                         "joint that carries gravity)")
    cli.add_fix_option(pl)
    pl.add_argument("--from", dest="from_csv", default=None,
                    help="CSV of poses already measured (q1..qN): the plan adds to them")
    pl.add_argument("--limit-tolerance", type=_limit_tolerance, default="0.5deg,1mm",
                    help=_LIMIT_TOLERANCE_HELP + "; for the --from poses")
    pl.add_argument("--candidates", type=cli.positive_int, default=6000,
                    help="feasible random candidates to choose from (default 6000)")
    pl.add_argument("--seed", type=cli.seed, default=0, help="seed of the random candidates (default 0)")
    pl.add_argument("--margin-deg", type=cli.non_negative_number, default=5.0,
                    help="margin from revolute joints' limits [deg] (default 5)")
    pl.add_argument("--criterion", choices=("L", "I", "D"), default="L",
                    help="L: predicted held-out error with each pose left out in turn (default); I: predicted "
                         "held-out error; D: log det of the information")
    pl.add_argument("--noise-mm", type=cli.positive_number, default=0.01, help="tracker noise per axis [mm] (default 0.01)")
    pl.add_argument("--floor-z", type=cli.number, default=0.0,
                    help="the tip stays above this height [m] of the base (default 0)")
    pl.add_argument("--srdf", default=None, help="SRDF of disabled collision pairs (default: the robot's own)")
    pl.add_argument("--prior", default=None, metavar="FLEET_PRIOR.json",
                    help="plan for what a fleet of this robot model leaves uncertain (manipcal fleet prior)")
    pl.set_defaults(func=cmd_plan)

    v = sub.add_parser("inspect", help="3-D view of a calibration (meshcat)")
    v.add_argument("dir", help="output folder of manipcal calibrate, or one holding a manipcal base --json file")
    v.add_argument("--html", default=None, help="write a self-contained static page instead of serving")
    v.add_argument("--force", action="store_true", help=_FORCE_HELP + " (--html)")
    v.add_argument("--colour-by", choices=("error", "u95"), default="error",
                   help="u95: colour the calibrated errors and the measured points by u95_mm of predictions.csv")
    v.set_defaults(func=cmd_inspect)

    from .cli.base import __doc__ as base_doc
    from .cli.base import add_arguments as add_base_arguments

    b = sub.add_parser("base", help="calibrate a wheeled base on an OptiOdom session, validate on others",
                       description=base_doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_base_arguments(b)
    b.set_defaults(func=cmd_base)

    from .fleet.cli import __doc__ as fleet_doc
    from .fleet.cli import add_arguments as add_fleet_arguments

    add_fleet_arguments(sub.add_parser("fleet", help="fleets: the prior the units of one robot model share; "
                                       "calibrate every unit of a folder", description=fleet_doc,
                                       formatter_class=argparse.RawDescriptionHelpFormatter))
    for parser in sub.choices.values():   # -q and -v mean the same on every command
        cli.add_verbosity(parser)
    return ap


def main(argv=None) -> int:
    import warnings

    from .errors import CalibrationError, CalibrationWarning, MissingDependency, SelfCheckError

    args = build_parser().parse_args(argv)
    show = warnings.showwarning

    def show_manipcal(message, category, *rest, **kw):
        if issubclass(category, CalibrationWarning):  # one plain line, as the other warnings
            print(f"warning: {message}", flush=True)
        else:
            show(message, category, *rest, **kw)

    with warnings.catch_warnings(), progress.session(quiet=args.quiet, verbose=args.verbose):
        warnings.simplefilter("always", CalibrationWarning)
        warnings.showwarning = show_manipcal
        try:
            return args.func(args)
        except (CalibrationError, MissingDependency) as exc:
            print(f"manipcal {args.cmd}: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return cli.EXIT_USAGE
        except SelfCheckError as exc:    # a bug: two figures of one quantity differ; no report written
            print(f"manipcal {args.cmd}: internal error (a bug in manipcal; please report it with the input): "
                  f"{exc}", file=sys.stderr)
            return cli.EXIT_BUG
        except BrokenPipeError:          # e.g. `manipcal ... | head`: the reader left; not an error
            sys.stdout = open(os.devnull, "w")
            return 0
        except OSError as exc:           # a path the user gave: a folder for a file, no permission...
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"manipcal {args.cmd}: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return cli.EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
