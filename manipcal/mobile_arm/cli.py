"""``manipcal calibrate``, ``predict`` and ``simulate --mobile`` on mobile-manipulator sessions.

Outputs of a calibration (folder ``--out``): ``report.md`` (what was named, the error share per
part of the robot: base odometry, mount, tilt, arm), ``calibration.json`` (the robot, the
effects and their values; what :func:`load_mobile_calibration` reads back) and ``base.toml``
(the wheels with the odometry folded in, a spec :func:`manipcal.mobile.model.load_spec` reads).
"""
from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..io.files import output_folder, write_text_atomic
from .diagnosis import MOBILE_EFFECTS, diagnose_session
from ..effects.platform import BaseTilt, Mount, PlatformEffect, Slip, platform_from_json, robot_part
from .model import load_mobile
from .problem import MobileArmModel
from .session import find_stations, observations_from_log, read_session_csv, write_session_csv

__all__ = ["calibrate_session_file", "predict_session_file", "simulate_session_file", "error_shares",
           "load_mobile_calibration", "is_mobile_calibration", "compensate_session_targets", "SLIP_M"]

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

#: A station whose points disagree with the calibrated odometry by more than this (mean distance)
#: is flagged (the wheels slipped on the way there) and left out of the final fit [m]: the issue's
#: 20 mm, far beyond the 0.01-0.1 mm a calibrated model leaves.
SLIP_M = 20e-3

#: The parts of the robot the report shares the error among (:func:`manipcal.effects.platform.robot_part`;
#: ``slip`` only where one was named).
PARTS = ("base odometry", "mount", "tilt", "arm")


def error_shares(model: MobileArmModel, x: np.ndarray, obs) -> dict:
    """How far each part of the robot moves the measured points: the mean distance [m] between
    the calibrated prediction and the one with that part's parameters at nominal (zero)."""
    p, _ = model.evaluate(x, obs, jacobian=False)
    parts = [robot_part(e) for e in model.effects]
    out = {}
    for part in (*PARTS, *sorted(set(parts) - set(PARTS))):
        x0 = np.array(x, dtype=float)
        hit = False
        for e_part, sl in zip(parts, model.effect_slices()):
            if e_part == part:
                x0[sl] = 0.0
                hit = True
        out[part] = float(np.mean(np.linalg.norm(model.evaluate(x0, obs, jacobian=False)[0] - p, axis=1))) if hit else 0.0
    return out


def _effect_json(e) -> dict:
    if isinstance(e, PlatformEffect):
        return {"type": "platform", **e.to_json()}
    fields = {f.name: getattr(e, f.name) for f in dataclasses.fields(e)}
    return {"type": type(e).__name__, "fields": json.loads(json.dumps(fields, default=list))}


def _earlier_odometry(d: dict) -> dict:
    from ..effects import wheels
    cls = getattr(wheels, str(d.get("effect")), None)
    if not (isinstance(cls, type) and issubclass(cls, wheels.WheelEffect)):
        raise CalibrationError(f"unknown wheel effect type {d.get('effect')!r} of an odometry block")
    return {"effect": "odometry", "wheel_effect": cls.name, "wheel": d.get("wheel")}


#: The effect types of a calibration.json written before the platform effects' own JSON form
#: (``{"type": "OdometryBlock", "effect": "WheelDiameter", "wheel": 1}``, ``{"type": "Mount"}``,
#: ``{"type": "BaseTilt"}``), as that form: such files still load.
_EARLIER_PLATFORM_TYPES = {"OdometryBlock": _earlier_odometry,
                           "Mount": lambda d: {"effect": Mount.name},
                           "BaseTilt": lambda d: {"effect": BaseTilt.name}}


def _effect_from_json(d: dict, where: str):
    from .. import effects as E
    t = d.get("type")
    if t == "platform":
        return platform_from_json(d)
    if t in _EARLIER_PLATFORM_TYPES:   # written before the platform effects had a JSON form of their own
        return platform_from_json(_EARLIER_PLATFORM_TYPES[t](d))
    cls = getattr(E, t, None)
    if cls is None:
        raise CalibrationError(f"{where}: unknown effect type {t!r}")

    def tup(v):
        return tuple(tup(a) for a in v) if isinstance(v, list) else v
    return cls(**{k: tup(v) for k, v in d.get("fields", {}).items()})


def load_mobile_calibration(path) -> tuple[MobileArmModel, np.ndarray]:
    """The model and parameters of a ``calibration.json`` written by :func:`calibrate_session_file`."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CalibrationError(f"{path}: cannot read the calibration ({exc})") from None
    if doc.get("kind") != "mobile_manipulator":
        raise CalibrationError(f"{path}: not a mobile-manipulator calibration (kind {doc.get('kind')!r})")
    mm = load_mobile(doc["robot"])
    model = MobileArmModel(mm, tuple(_effect_from_json(e, str(path)) for e in doc["effects"]))
    missing = [n for n in model.space().names if n not in doc.get("parameters", {})]
    if missing:
        raise CalibrationError(f"{path}: parameter(s) {', '.join(missing[:5])} missing; expected a value for every "
                               "parameter of its effects (a calibration.json written by manipcal calibrate)")
    x = np.array([doc["parameters"][n] for n in model.space().names], dtype=float)
    return model, x


def is_mobile_calibration(path) -> bool:
    """Whether ``path`` is a ``calibration.json`` of a mobile manipulator (its ``kind``)."""
    try:
        with open(path, encoding="utf-8") as f:
            head = f.read(200)
    except (OSError, UnicodeDecodeError):
        return False
    return '"kind": "mobile_manipulator"' in head


def _station_logs(doc_path, model, stations_wanted) -> dict:
    """The wheel log (dphi, (T, W) [rad]) up to the start of each wanted station's rest in the
    calibration's own session (``calibration.json``'s ``session``): where the calibrated model
    puts the base at that station."""
    doc = json.loads(Path(doc_path).read_text())
    session = read_session_csv(doc["session"], model.mm.n_wheels, model.mm.n_joints)
    spans = find_stations(session).spans
    out = {}
    for k in stations_wanted:
        if not 1 <= k <= len(spans):
            raise CalibrationError(f"station {k}: the calibration's session {doc['session']} has stations 1.."
                                   f"{len(spans)} (in driving order)")
        out[k] = session.dphi[: spans[k - 1][0] + 1]
    return out


def _target_stations(args, data) -> np.ndarray | None:
    """The station (1-based, of the calibration's session) of each target: ``--station`` for
    all, else the targets' ``station`` column, else None (the base of ``--wheels``)."""
    given = args.station if args.station is not None else (None if np.all(data.station == "0") else data.station)
    if given is None:
        return None
    vals = np.broadcast_to(np.asarray(given, dtype=object), (data.n,))
    out = np.empty(data.n, dtype=int)
    for k, v in enumerate(vals):
        try:
            out[k] = int(str(v))
        except ValueError:
            where = "--station" if args.station is not None else f"{data.source}: row {data.rows[k]}, column 'station'"
            raise CalibrationError(f"{where}: {str(v)!r}, expected the number of a station of the calibration's "
                                   "session (1, 2, ... in driving order): the base stands there") from None
    return out


def compensate_session_targets(args, fixed_joints=None) -> int:
    """``manipcal compensate CALIBRATION TARGETS --out OUT`` for a mobile manipulator, as on an
    arm (:mod:`manipcal.arm.compensate`): the targets' ``x, y, z`` [mm] (optional ``rx, ry, rz``
    [deg] of the tip frame, ``q1..qN`` the commands to stay near, default the middle of the
    joint ranges) in the tracker frame, or with ``--frame base`` in the robot's base frame (the
    URDF root, on the platform); the base where the calibrated odometry of ``--wheels LOG``
    puts it, or at ``--station K`` (or a ``station`` column): station K of the calibration's
    session; ``--fix`` holds joints (``fixed_joints(robot)`` parses it); ``--mode cartesian``
    adds the nominal pose of the TCP (``--tcp``) for a controller's own model
    (:func:`manipcal.mobile_arm.compensate.compensate_mobile`). Writes ``[x..rz,] q1..qN,
    dq1..dqN, residual_mm, [residual_deg,] status, limit_joints`` per target."""
    from ..cli.common import check_overwrite
    from ..io.tracker import read_targets_csv
    from .compensate import arm_calibration, compensate_mobile
    from .session import read_wheel_log

    if args.kinematics is not None:
        raise CalibrationError("--kinematics is not available for a mobile manipulator (no controller file to check)")
    if args.tcp is not None and args.mode != "cartesian":
        raise CalibrationError("--tcp X,Y,Z is the controller's TCP of --mode cartesian; in joint mode "
                               "(the default) it has no effect: add --mode cartesian or drop --tcp")
    model, x = load_mobile_calibration(args.calibration)
    mm = model.mm
    fixed = fixed_joints(mm.robot) if fixed_joints is not None else {}
    out = Path(args.out)
    inputs = {"TARGETS": args.targets, "CALIBRATION": args.calibration}
    if args.wheels is not None:
        inputs["--wheels"] = args.wheels
    check_overwrite("--out", [out], inputs, force=args.force)
    data = read_targets_csv(args.targets, mm.n_joints, mm.robot.lower, mm.robot.upper,
                            limit_tol=args.limit_tolerance, joint_types=mm.robot.joint_types())
    st = None if args.frame == "base" else _target_stations(args, data)
    if args.frame != "base" and st is None and args.wheels is None:
        raise CalibrationError(f"{args.calibration} is a mobile manipulator's calibration: give --wheels LOG.csv, "
                               "the wheel log since the session's start (t, w1..wW [rad]), or --station K (the base "
                               "at station K of the calibration's session), or targets in --frame base")
    groups = {None: np.arange(data.n)} if st is None else {k: np.flatnonzero(st == k) for k in np.unique(st)}
    if st is not None:
        logs = _station_logs(args.calibration, model, list(groups))
    elif args.frame == "base":
        logs = {None: None}
    else:
        _, w = read_wheel_log(args.wheels, mm.n_wheels)
        logs = {None: np.vstack([np.zeros((1, mm.n_wheels)), np.diff(w, axis=0)])}
    q_near = data.q if data.q is not None else np.tile((mm.robot.lower + mm.robot.upper) / 2, (data.n, 1))
    n = mm.n_joints
    q, res_m, res_rad = np.empty((data.n, n)), np.empty(data.n), np.full(data.n, np.nan)
    status, at_limit, poses = np.empty(data.n, dtype=object), np.zeros((data.n, n), bool), {}
    for key, idx in groups.items():
        comp = compensate_mobile(model, x, data.p[idx], logs[key], q_near[idx], tolerance_m=args.tolerance_mm * 1e-3,
                                 fixed=fixed, rotation=None if data.rot is None else data.rot[idx], frame=args.frame)
        q[idx], res_m[idx], status[idx], at_limit[idx] = comp.q, comp.residual_m, comp.status, comp.at_limit
        if comp.residual_rad is not None:
            res_rad[idx] = comp.residual_rad
        poses[key] = comp.base_pose
    _write_commands(out, args, arm_calibration(model, x), data, q, q_near, res_m, res_rad, status, at_limit)
    ok = int(np.sum(status == "ok"))
    where = ("targets in the robot's base frame" if args.frame == "base" else
             "; ".join(f"base at x {v[0]:.4f} m, y {v[1]:.4f} m, heading {v[2]:.5f} rad"
                       + (f" (station {k})" if k is not None else "") for k, v in poses.items())
             + " by the calibrated odometry")
    print(f"wrote {data.n} joint commands to {out}: {ok} ok, {data.n - ok} not reached (tolerance "
          f"{args.tolerance_mm:g} mm; {where})")
    return 0


def _write_commands(out, args, cal, data, q, q_near, res_m, res_rad, status, at_limit) -> None:
    """The commands file of :func:`compensate_session_targets`, the arm's columns."""
    from ..arm.compensate import cartesian_targets
    from ..io.files import write_csv_atomic
    from ..io.tracker import euler_xyz_deg_from_rotation

    n = q.shape[1]
    header, cols = [], []
    if args.mode == "cartesian":
        p_nom, R_nom = cartesian_targets(cal, q, None if args.tcp is None else np.array(args.tcp) * 1e-3)
        header += ["x", "y", "z", "rx", "ry", "rz"]
        cols += [p_nom * 1e3, euler_xyz_deg_from_rotation(R_nom)]
    header += [f"q{j}" for j in range(1, n + 1)] + [f"dq{j}" for j in range(1, n + 1)] + ["residual_mm"]
    cols += [q, q - q_near, res_m[:, None] * 1e3]
    if data.rot is not None:
        header.append("residual_deg")
        cols.append(np.degrees(res_rad)[:, None])
    table = np.hstack(cols)
    limits = [";".join(str(j + 1) for j in np.flatnonzero(row)) for row in at_limit]
    rows = [[repr(float(v)) for v in values] + [str(s), lim] for values, s, lim in zip(table, status, limits)]
    write_csv_atomic(out, header + ["status", "limit_joints"], rows)


def _spec_toml(spec) -> str:
    lines = [f'name = "{spec.name}_calibrated"', f'drive = "{spec.drive}"',
             '# wheels with the calibrated odometry folded in (manipcal calibrate on a session)']
    for w in spec.wheels:
        lines += ["", "[[wheels]]", f'name = "{w.name}"', f"x_m = {w.x:.9f}", f"y_m = {w.y:.9f}",
                  f"yaw_rad = {w.yaw:.12f}", f"diameter_m = {w.diameter:.9f}", f'kind = "{w.kind}"']
    return "\n".join(lines) + "\n"


def _slip_and_diagnosis(mm, obs, stations, effects, seed: int):
    """The diagnosis, and the slip of the wheels if the stations show one
    (:func:`manipcal.mobile_arm.diagnosis.find_slip`: on the diagnosed model first, then on the
    nominal, whose stations a slip alone leaves in two steady groups where the diagnosis has
    spread it over the odometry, when the diagnosed model leaves a station off by more than
    :data:`~manipcal.mobile_arm.diagnosis.SLIP_JUMP_M`); with a candidate, the diagnosis again with it tried."""
    from .diagnosis import SLIP_JUMP_M, find_slip, fit_mobile, initial_registration
    res = diagnose_session(MobileArmModel(mm), obs, effects=effects, seed=seed)
    slip, jumps = find_slip(res.model, res.x, obs, stations.spans)
    # the nominal's stations only when the diagnosed odometry leaves some station off by more than
    # a slip worth finding (else no slip of that size hides in what it named)
    if slip is None and any(j["jump_mm"] > SLIP_JUMP_M * 1e3 for j in jumps):
        m0 = MobileArmModel(mm)
        x0 = fit_mobile(m0, obs, initial_registration(m0, np.zeros(len(m0.space())), obs))
        slip, jumps = find_slip(m0, x0, obs, stations.spans)
    if slip is not None:
        log.info("stations %d.. jump by %.2f mm from the earlier ones: slip@%d tried", slip.segment,
                 max(j["jump_mm"] for j in jumps if j["segment"] == slip.segment), slip.segment)
        res = diagnose_session(MobileArmModel(mm), obs, effects=effects, seed=seed, slips=[slip])
    return res, ([slip] if slip is not None else [])


def _flag_stations(res, obs, stations, session) -> list[dict]:
    """Stations whose points disagree by more than :data:`SLIP_M` with the odometry of the model
    fitted on the other stations (a fit on all of them spreads one station's error over all)."""
    from .diagnosis import fit_mobile
    flagged = []
    free = res.diagnosis.selected.free
    for k in range(stations.n):
        m = obs.station == k
        if not m.any() or m.all():
            continue
        xk = fit_mobile(res.model, obs, res.x, free, row_weight=(~m).astype(float))
        p, _ = res.model.evaluate(xk, obs, jacobian=False)
        d = np.linalg.norm(p - obs.p_meas, axis=1)[m].mean()
        if d > SLIP_M:
            a, b = stations.spans[k]
            flagged.append({"station": k + 1, "rows": [int(session.rows[a]), int(session.rows[b])],
                            "mean_error_mm": float(d * 1e3),
                            "reason": f"the tracker points disagree with the odometry by {d * 1e3:.1f} mm "
                                      f"(more than {SLIP_M * 1e3:.0f} mm): the wheels slipped on the way there"})
    return flagged


def _without_stations(obs, stations_1based):
    """``obs`` without the given stations, the others renumbered 0 .. K'-1 in order."""
    from .problem import Observations
    o = obs.subset(~np.isin(obs.station, [s - 1 for s in stations_1based]))
    _, st = np.unique(o.station, return_inverse=True)
    return Observations(o.q, o.sample, o.dphi, o.moment, st, o.p_meas)


def calibrate_session_file(data, robot: str, out, *, tip=None, seed: int = 0, effects=MOBILE_EFFECTS,
                           plots: bool = True, force: bool = False) -> dict:
    """Diagnose and calibrate a session file; write the outputs (module docstring).

    ``plots``: the evidence plot of every named cause with a driver
    (:func:`manipcal.mobile_arm.evidence.write_mobile_evidence`).

    Returns
    -------
    dict
        ``named``, ``shares_mm``, ``flagged`` (stations left out), ``slips`` (the slips named:
        segment and values), ``cv_mm``, ``evidence``.
    """
    mm = load_mobile(robot, tip)
    session = read_session_csv(data, mm.n_wheels, mm.n_joints)
    if session.n_points > 1:
        raise CalibrationError(f"{data}: {session.n_points} measured points per row; this calibration reads one "
                               "(x, y, z)")
    stations = find_stations(session)
    if stations.n < 2:
        raise CalibrationError(f"{data}: {stations.n} station(s) found (base at rest while the tracker measures); "
                               "expected at least 2")
    obs = observations_from_log(mm, session, stations)
    res, slips = _slip_and_diagnosis(mm, obs, stations, effects, seed)
    flagged = _flag_stations(res, obs, stations, session)
    if flagged:
        obs = _without_stations(obs, [f["station"] for f in flagged])
        res = diagnose_session(MobileArmModel(mm), obs, effects=effects, seed=seed, slips=slips)
    shares = error_shares(res.model, res.x, obs)
    named_slips = [_slip_finding(e, res.x[sl]) for e, sl in zip(res.model.effects, res.model.effect_slices())
                   if e.label in res.named and isinstance(e, Slip)]
    # the whole set or none of it, replacing an earlier run's (io.files.output_folder)
    with output_folder(Path(out), command="calibrate", force=force, inputs={"DATA": data}) as tmp:
        evidence = []
        if plots:
            from .evidence import write_mobile_evidence
            evidence = write_mobile_evidence(tmp, res.model, res.x, obs, res.named, session.rows[obs.sample])
        from .diagnosis import what_the_data_determine
        ident = what_the_data_determine(mm, obs, res.x)
        names = res.model.space().names
        doc = {"kind": "mobile_manipulator", "robot": robot, "session": str(data),
               "effects": [_effect_json(e) for e in res.model.effects],
               "parameters": {n: float(v) for n, v in zip(names, res.x)},
               "named": res.named, "flagged_stations": flagged, "slips": named_slips,
               "moving_rows": [int(r) for r in session.rows[stations.moving]],
               "error_share_mm": {k: v * 1e3 for k, v in shares.items()}, "evidence": evidence,
               "identifiability": {"determined": ident["determined"], "not_determined": ident["not_determined"],
                                   "acts_as": ident["acts_as"]}}
        write_text_atomic(tmp / "base.toml", _spec_toml(res.model.odometry_spec(res.x)))
        doc["calibrated_urdf"] = _write_urdf(res, tmp)
        write_text_atomic(tmp / "calibration.json", json.dumps(doc, indent=1) + "\n")
        lines = _report_lines(robot, data, stations, obs, res, shares, doc, ident, session)
        write_text_atomic(tmp / "report.md", "\n".join(lines) + "\n")
    return {"named": res.named, "shares_mm": {k: v * 1e3 for k, v in shares.items()}, "flagged": flagged,
            "slips": named_slips, "cv_mm": res.diagnosis.selected.cv_m * 1e3, "evidence": evidence}


def _slip_finding(e, values) -> dict:
    """A named slip as ``calibration.json`` and the report list it."""
    return {"label": e.label, "segment": [e.segment - 1, e.segment], "after_sample": e.start,
            "dx_mm": float(values[0] * 1e3), "dy_mm": float(values[1] * 1e3), "dtheta_mrad": float(values[2] * 1e3),
            "text": e.describe(values)["text"]}


def _write_urdf(res, tmp) -> dict:
    from .export import write_mobile_urdf
    try:
        urdf = write_mobile_urdf(res.model, res.x, tmp / "calibrated.urdf")
        return {"file": "calibrated.urdf", "folded": urdf["folded"], "left_out": urdf["left_out"]}
    except CalibrationError as exc:          # the arm's writer cannot fold the last error frame
        return {"file": None, "why_not": str(exc)}


def _report_lines(robot, data, stations, obs, res, shares, doc, ident, session) -> list[str]:
    """``report.md`` of :func:`calibrate_session_file`: a view of what it computed."""
    diag, evidence, flagged = res.diagnosis, doc["evidence"], doc["flagged_stations"]
    total = sum(shares.values()) or 1.0
    lines = [f"# Mobile manipulator calibration: {robot}", "", f"Session `{data}`: {stations.n} stations, "
             f"{obs.n} measured rows; CV: {diag.folds}.", "", "## Where the error comes from", "",
             "| part | moves the points by [mm] | share |", "|---|---|---|"]
    lines += [f"| {k} | {v * 1e3:.4f} | {100 * v / total:.0f} % |" for k, v in shares.items()]
    if doc["slips"]:
        lines += ["", "## Slip", ""]
        lines += [f"- `{s['label']}`, between station {s['segment'][0]} and station {s['segment'][1]}: {s['text']}; "
                  "modelled as that rigid motion of the later stations" for s in doc["slips"]]
    cu = doc["calibrated_urdf"]
    lines += ["", "## Outputs", "", "- `calibration.json`: the effects and their values (what `predict` reads);",
              "- `base.toml`: the wheels with the calibrated odometry folded in;",
              f"- `calibrated.urdf`: {', '.join(cu['folded'])} folded into the joint origins (the measured point as "
              f"the `reflector` link); left out (no URDF form): {', '.join(cu['left_out']) or 'nothing'}"
              if cu["file"] else f"- no calibrated URDF: {cu['why_not']}"]
    lines += ["", "## Decisions", "", "| effect | status | why |", "|---|---|---|"]
    lines += [f"| {d_['effect']} | {d_['status']} | {d_['why']} |" for d_ in diag.decisions]
    if evidence:
        lines += ["", "## Evidence", "", "What the model without each named cause leaves, against what drives it "
                  "(the points should lie on the fitted line):", ""]
        lines += [f"- `{ev['effect']}` against the {ev['driver']}: [{ev['plot']}]({ev['plot']}) (data: {ev['csv']}; "
                  "correlation " + ", ".join("n/a" if c is None or c != c else f"{c:.3f}" for c in ev["correlation"])
                  + ")" for ev in evidence]
    n_all = len(ident["determined"]) + len(ident["not_determined"])
    lines += ["", "## What the data determine", "",
              f"Of the {n_all} parameters of every block the diagnosis may try (registration, tool, mount, odometry, the "
              f"arm's error frames, base tilt, compliances), this session determines {len(ident['determined'])} (pivoted "
              "QR of their Jacobian). Not determined, with what each acts as on this data:", ""]
    lines += [f"- `{n}`" + (f": as {', '.join(f'`{a}`' for a in ident['acts_as'][n])}" if ident["acts_as"][n] else "")
              for n in ident["not_determined"]]
    lines += ["", "## Models", "", "| model | CV error on held-out stations [mm] |", "|---|---|"]
    lines += [f"| {s.name} | {s.cv_m * 1e3:.4f} |" for s in diag.steps]
    if flagged or stations.moving.size:
        lines += ["", "## Flagged", ""]
        lines += [f"- station {f['station']} (rows {f['rows'][0]}-{f['rows'][1]}): {f['reason']}; left out of the "
                  "final fit" for f in flagged]
        if stations.moving.size:
            lines.append(f"- {stations.moving.size} measurement(s) taken while the base moved (rows "
                         + ", ".join(str(r) for r in session.rows[stations.moving][:20]) + "): left out")
    return lines


def predict_session_file(data, calibration, out) -> int:
    """Write the tool point at every row of a session, ``t, x, y, z`` [s, mm tracker frame];
    returns the number of rows."""
    model, x = load_mobile_calibration(calibration)
    mm = model.mm
    session = read_session_csv(data, mm.n_wheels, mm.n_joints)
    from .problem import Observations
    T = len(session.t)
    obs = Observations(session.q, np.arange(T), session.dphi, mm.gravity_moment(session.q), np.zeros(T, int),
                       np.zeros((T, 3)))
    p, _ = model.evaluate(x, obs, jacobian=False)
    from ..io.files import write_csv_atomic
    write_csv_atomic(out, ["t", "x", "y", "z"], [[f"{session.t[k]:.4f}", *(f"{v:.5f}" for v in p[k] * 1e3)]
                                               for k in range(T)])
    return T


def simulate_session_file(robot: str, out, truth, *, stations: int = 8, poses: int = 30, seed: int = 0,
                          tip=None) -> dict:
    """Simulate a session (:func:`manipcal.mobile_arm.simulate.simulate_session`) and write it;
    returns the truth as a dict (also written beside it as ``<out>.truth.json``)."""
    from .simulate import simulate_session
    mm = load_mobile(robot, tip)
    sim = simulate_session(mm, truth, stations=stations, poses_per_station=poses, seed=seed)
    write_session_csv(out, sim.t, sim.w, sim.q, sim.p_meas)
    doc = {"robot": robot, "seed": seed, **truth.as_dict(),
           "parameters": {n: float(v) for n, v in zip(sim.model.space().names, sim.x)}}
    write_text_atomic(str(out) + ".truth.json", json.dumps(doc, indent=1) + "\n")
    return doc


def parse_truth(items, mm) -> "MobileTruth":
    """``--truth`` items, one per hidden effect of :class:`~manipcal.mobile_arm.simulate.MobileTruth`
    (its fields, each with the number of values it takes and whether it names a wheel, joint or
    station after ``@``): ``wheel_diameter@I=M``, ``wheelbase=M``, ``mount=X,Y,Z,RX,RY,RZ``,
    ``base_tilt=ROLL,PITCH`` [rad/(N m)], ``compliance@J=C`` [rad/(N m)], ``slip@S=DX,DY,THETA``
    [m, m, rad]."""
    from .simulate import MobileTruth, TRUTH_FIELDS
    forms = ", ".join(f.form for f in TRUTH_FIELDS.values())
    kw = {}
    for item in items or []:
        if "=" not in item:
            raise CalibrationError(f"--truth {item!r}: expected NAME=VALUE")
        name, val = item.split("=", 1)
        base, at, j = name.partition("@")
        try:
            vals = [float(v) for v in val.split(",")]
        except ValueError:
            raise CalibrationError(f"--truth {item!r}: expected numbers after '='") from None
        f = TRUTH_FIELDS.get(base)
        if f is None or len(vals) != f.n_values or (f.indexed and at and not j.isdigit()) or (at and not f.indexed):
            raise CalibrationError(f"--truth {item!r}: expected {forms}")
        v = vals[0] if f.n_values == 1 else tuple(vals)
        if f.indexed:
            kw.setdefault(base, {})[int(j or 1)] = v
        else:
            kw[base] = v
    return MobileTruth(**kw)
