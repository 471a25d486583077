"""Explore the IPA UR10 laser-tracker data set: what is in it, which conventions it uses, how far
the nominal UR10 model is from the measurements.

    python -m research.ipa_explore [--data DIR]

Prints the tables summarised in ``docs/ipa_notes.md``. Exploration code, not library: it reads
/work/shared/data/ipa-robot-accuracy (the default, relative to this file) and writes nothing.

Model of a measured probe pose (all rigid transforms, metres):

    probe_in_tracker = base_in_tracker * tool0_in_base(q) * probe_in_tool0

with ``tool0_in_base`` the nominal forward kinematics of example-robot-data ``ur10_robot.urdf``
(Pinocchio). ``base_in_tracker`` (6) and the probe position ``p_probe_in_tool0`` (3) are fitted
on positions by ``scipy.optimize.least_squares``; the probe rotation, when needed, in closed form.
"""
from __future__ import annotations

import argparse
import itertools
import site
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from manipcal.io.ipa import SERIES_FILES, read_ipa_measurements
from manipcal.core.so3 import closest_rotation

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parents[0] / ".." / "shared" / "data" / "ipa-robot-accuracy"


def ur10_urdf() -> Path:
    for root in site.getsitepackages():
        p = (Path(root) / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf"
             / "ur10_robot.urdf")
        if p.exists():
            return p
    sys.exit("ur10_robot.urdf of example-robot-data not found in site-packages")


class NominalUR10:
    def __init__(self):
        self.model = pin.buildModelFromUrdf(str(ur10_urdf()))
        self.data = self.model.createData()
        self.tool0 = self.model.getFrameId("tool0")

    def tool0_in_base(self, q: np.ndarray) -> np.ndarray:
        """(n, 6) rad -> (n, 4, 4) homogeneous, metres."""
        out = np.empty((len(q), 4, 4))
        for k, qk in enumerate(q):
            pin.framesForwardKinematics(self.model, self.data, qk)
            out[k] = self.data.oMf[self.tool0].homogeneous
        return out


def angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle of (n, 3, 3) matrices, degrees."""
    c = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0)))


def two_sided_fit(R_left: np.ndarray, R_meas: np.ndarray, n_sweeps: int = 50):
    """Constant A, B with R_meas_i ~= A R_left_i B (chordal least squares, alternating Procrustes
    from the 24 cube rotations as starts for B). Returns A, B, per-pose angle residual (deg)."""
    best = None
    for B in Rotation.create_group("O").as_matrix():
        for _ in range(n_sweeps):
            A = closest_rotation(np.einsum("nij,nkj->ik", R_meas, R_left @ B))
            B = closest_rotation(np.einsum("nji,njk->ik", A @ R_left, R_meas))
        res = angle_deg(np.swapaxes(A @ R_left @ B, 1, 2) @ R_meas)
        if best is None or np.mean(res**2) < np.mean(best[2] ** 2):
            best = (A, B, res)
    return best


def euler_candidates():
    """(name, scipy sequence, column order) for every Tait-Bryan reading of rx, ry, rz."""
    for perm in itertools.permutations("xyz"):
        order = ["xyz".index(a) for a in perm]
        for seq in ("".join(perm).upper(), "".join(perm)):
            kind = "intrinsic" if seq.isupper() else "extrinsic"
            yield f"{kind} {seq.upper()} (angles r{', r'.join(perm)})", seq, order


def check_conventions(meas, T_fk) -> None:
    R_fk = T_fk[:, :3, :3]
    print("  Goal roll/pitch/yaw against the FK of the joint angles (tool0_R_goal constant?):")
    for name, seq in (("ROS RPY = extrinsic xyz, Rz(y)Ry(p)Rx(r)", "xyz"),
                      ("intrinsic XYZ, Rx(r)Ry(p)Rz(y)", "XYZ")):
        R_goal = Rotation.from_euler(seq, meas.goal_rpy_in_base).as_matrix()
        _, _, res = two_sided_fit(R_fk, R_goal)
        print(f"    {name:44s} residual rms {np.sqrt(np.mean(res**2)):8.4f} deg, "
              f"max {res.max():8.4f} deg")
    R_goal = Rotation.from_euler("xyz", meas.goal_rpy_in_base).as_matrix()
    print("  measurement_rx/ry/rz: R_meas = A * R_goal(ROS RPY) * B with constant A, B:")
    rows = []
    for name, seq, order in euler_candidates():
        R_meas = Rotation.from_euler(seq, meas.probe_euler_in_tracker[:, order]).as_matrix()
        _, _, res = two_sided_fit(R_goal, R_meas)
        rows.append((np.sqrt(np.mean(res**2)), res.max(), name))
    for rms, mx, name in sorted(rows):
        print(f"    {name:44s} residual rms {rms:8.4f} deg, max {mx:8.4f} deg")


def fit_registration(T_fk: np.ndarray, p_meas: np.ndarray, p0_tool0=(0.0, 0.0, 0.109),
                     fit_probe: bool = True):
    """base_in_tracker (R, t) and p_probe_in_tool0 minimising the position residual.

    Parameters: T_fk (n, 4, 4) m, p_meas (n, 3) m; ``fit_probe=False`` holds the probe offset at
    ``p0_tool0``. Returns R (3, 3), t (3,) m, p (3,) m."""
    p0 = np.asarray(p0_tool0, dtype=float)
    # Start: Kabsch on the nominal probe points with the README's ~109 mm along tool0 z.
    a = T_fk[:, :3, :3] @ p0 + T_fk[:, :3, 3]
    ca, cb = a.mean(0), p_meas.mean(0)
    R0 = closest_rotation((p_meas - cb).T @ (a - ca))
    x0 = np.r_[Rotation.from_matrix(R0).as_rotvec(), cb - R0 @ ca, p0]

    n_x = 9 if fit_probe else 6

    def residual(x):
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        p = x[6:9] if fit_probe else p0
        pred = (T_fk[:, :3, :3] @ p + T_fk[:, :3, 3]) @ R.T + x[3:6]
        return (pred - p_meas).ravel()

    sol = least_squares(residual, x0[:n_x], x_scale=np.r_[np.ones(3), 0.1 * np.ones(n_x - 3)])
    p = sol.x[6:9] if fit_probe else p0
    return Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:6], p


def predict(T_fk, R, t, p):
    return (T_fk[:, :3, :3] @ p + T_fk[:, :3, 3]) @ R.T + t


def distance_stats_mm(pred, p_meas) -> str:
    d = np.linalg.norm(pred - p_meas, axis=1) * 1e3
    return (f"mean {d.mean():6.3f}  rms {np.sqrt(np.mean(d**2)):6.3f}  "
            f"p95 {np.percentile(d, 95):6.3f}  max {d.max():6.3f} mm")


def describe(letter, meas) -> None:
    n = len(meas)
    t = meas.temperature_c
    half = n // 2
    print(f"\n== Series {letter}: {meas.path.name}, {n} poses, "
          f"{'with' if meas.position_std is not None else 'without'} std columns")
    print(f"  temperature {t.min():.4f} .. {t.max():.4f} degC, first {t[0]:.4f}, last {t[-1]:.4f}, "
          f"{len(np.unique(t))} distinct values (steps {np.unique(np.round(np.diff(np.unique(t)), 4))}"
          f" degC); mean of first/second half {t[:half].mean():.3f} / {t[half:].mean():.3f}")
    # Temperature change points (row -> new value), to see the drift against the row order.
    change = np.flatnonzero(np.diff(t)) + 1
    print(f"  temperature changes at data rows {(meas.source_rows[change]).tolist()[:20]}"
          f"{' ...' if len(change) > 20 else ''} ({len(change)} changes)")
    stamps = set(meas.timestamp)
    if len(stamps) > 1:
        sec = _seconds(meas.timestamp)
        span = (sec.max() - sec.min()) / 3600
        print(f"  timestamps {min(meas.timestamp)} .. {max(meas.timestamp)} ({span:.1f} h), "
              f"{len(stamps)} distinct; file order goes back in time {np.sum(np.diff(sec) < 0)} "
              f"times; {len(sessions(meas))} sessions (breaks of more than 1 h)")
    else:
        print(f"  timestamps: a single truncated value {meas.timestamp[0]!r} for every row")
    qd = np.rad2deg(meas.q)
    print("  joint ranges deg  " + "  ".join(f"q{j + 1} [{qd[:, j].min():7.1f},{qd[:, j].max():7.1f}]"
                                            for j in range(6)))
    pm = meas.probe_position_in_tracker * 1e3
    print("  measured x/y/z mm " + "  ".join(f"[{pm[:, j].min():8.1f},{pm[:, j].max():8.1f}]"
                                            for j in range(3)))
    pg = meas.goal_position_in_base * 1e3
    print("  goal x/y/z mm     " + "  ".join(f"[{pg[:, j].min():8.1f},{pg[:, j].max():8.1f}]"
                                            for j in range(3)))
    if meas.position_std is not None:
        s = meas.position_std * 1e3
        r = np.rad2deg(meas.euler_std)
        print(f"  tracker std x/y/z mm median {np.round(np.median(s, 0), 4)} max {np.round(s.max(0), 4)};"
              f" rx/ry/rz deg median {np.round(np.median(r, 0), 4)} max {np.round(r.max(0), 4)}")
    dup = n - len(np.unique(np.round(meas.q, 4), axis=0))
    print(f"  repeated joint configurations (to 1e-4 rad): {dup}")


def sessions(meas, gap_s: float = 3600.0) -> list[np.ndarray]:
    """Row indices of each measuring session, in time order (breaks longer than ``gap_s``)."""
    sec = _seconds(meas.timestamp)
    order = np.argsort(sec, kind="stable")
    cut = np.flatnonzero(np.diff(sec[order]) > gap_s) + 1
    return np.split(order, cut)


def _seconds(stamps):
    from datetime import datetime

    return np.array([datetime.strptime(s, "%Y%m%d%H%M%S").timestamp() for s in stamps])


def read_handeye(path: Path):
    """calibration_handeye.csv -> flange_in_base (n, 4, 4) m, measured probe position (n, 3) m.
    Series D's rows end in a NUL byte, stripped here."""
    with open(path, encoding="utf-8") as f:
        lines = [ln.strip("\x00 \r\n").split(";") for ln in f if ln.strip("\x00 \r\n")]
    head, body = lines[0], np.array([[float(c.replace(",", ".")) for c in ln] for ln in lines[1:]])
    col = {c: body[:, k] for k, c in enumerate(head)}
    T = np.tile(np.eye(4), (len(body), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(
        np.c_[col["flange_qx"], col["flange_qy"], col["flange_qz"], col["flange_qw"]]).as_matrix()
    T[:, :3, 3] = np.c_[col["flange_x"], col["flange_y"], col["flange_z"]]
    p = np.c_[col["measurement_x"], col["measurement_y"], col["measurement_z"]] * 1e-3
    return T, p


def print_trafos(root: Path) -> None:
    print("\n== Trafo_TM_F_init*.txt")
    for f in sorted(root.glob("Series_*/Trafo_TM_F_init*.txt")):
        M = np.loadtxt(f)
        rv = np.rad2deg(Rotation.from_matrix(closest_rotation(M[:3, :3])).as_rotvec())
        print(f"  {f.parent.name}/{f.name}: translation {np.round(M[:3, 3], 5)} (mm), rotation "
              f"vector {np.round(rv, 3)} deg, orthogonality error "
              f"{np.abs(M[:3, :3] @ M[:3, :3].T - np.eye(3)).max():.1e}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    args = parser.parse_args(argv)
    root = args.data.resolve()
    if not root.is_dir():
        sys.exit(f"{root}: not found")
    robot = NominalUR10()
    meas = {k: read_ipa_measurements(root / v) for k, v in SERIES_FILES.items()}
    T_fk = {k: robot.tool0_in_base(m.q) for k, m in meas.items()}

    for k, m in meas.items():
        describe(k, m)
    print_trafos(root)

    print("\n== Commanded goal against the nominal FK (goal point in the tool0 frame, mm)")
    for k, m in meas.items():
        T = T_fk[k]
        d = np.einsum("nji,nj->ni", T[:, :3, :3], m.goal_position_in_base - T[:, :3, 3]) * 1e3
        print(f"  {k}: mean {np.round(d.mean(0), 4)}, std {np.round(d.std(0), 4)}")

    print("\n== Euler conventions (series C, then B)")
    for k in ("C", "B"):
        print(f" series {k}")
        check_conventions(meas[k], T_fk[k])

    print("\n== Registration base -> tracker + probe offset in tool0, nominal UR10 FK")
    fits = {}
    for k, m in meas.items():
        R, t, p = fit_registration(T_fk[k], m.probe_position_in_tracker)
        fits[k] = (R, t, p)
        rv = np.rad2deg(Rotation.from_matrix(R).as_rotvec())
        print(f"  {k}: p_probe_in_tool0 {np.round(p * 1e3, 3)} mm, base_in_tracker t "
              f"{np.round(t * 1e3, 2)} mm, rotvec {np.round(rv, 4)} deg")
        print(f"     own-fit residual: {distance_stats_mm(predict(T_fk[k], R, t, p), m.probe_position_in_tracker)}")
    print("  the same with the probe offset held at the README's (0, 0, 109) mm:")
    for k, m in meas.items():
        fixed = fit_registration(T_fk[k], m.probe_position_in_tracker, fit_probe=False)
        print(f"    {k}: {distance_stats_mm(predict(T_fk[k], *fixed), m.probe_position_in_tracker)}")
    print("  cross prediction (registration fitted on row series, applied to column series):")
    for a in meas:
        for b in meas:
            if a != b:
                pred = predict(T_fk[b], *fits[a])
                print(f"    fit {a} -> predict {b}: "
                      f"{distance_stats_mm(pred, meas[b].probe_position_in_tracker)}")
    Rc, tc, pc = fits["C"]
    Rb, tb, pb = fits["B"]
    d = (predict(T_fk["B"], Rc, tc, pc) - meas["B"].probe_position_in_tracker) * 1e3
    print(f"  fit C -> predict B: mean residual vector {np.round(d.mean(0), 3)} mm; without it "
          f"the mean distance is {np.linalg.norm(d - d.mean(0), axis=1).mean():.3f} mm")
    T_bc = np.r_[T_fk["B"], T_fk["C"]]
    p_bc = np.r_[meas["B"].probe_position_in_tracker, meas["C"].probe_position_in_tracker]
    joint = fit_registration(T_bc, p_bc)
    print(f"  one registration fitted on B and C together (probe {np.round(joint[2] * 1e3, 3)} mm):")
    for k in ("B", "C"):
        print(f"    {k}: {distance_stats_mm(predict(T_fk[k], *joint), meas[k].probe_position_in_tracker)}")
    dR = angle_deg((Rc.T @ Rb)[None])[0]
    print(f"  B vs C registrations: translation differs by {np.linalg.norm(tb - tc) * 1e3:.3f} mm, "
          f"rotation by {dR:.4f} deg, probe offset by {np.linalg.norm(pb - pc) * 1e3:.3f} mm")
    # Same first pose in B and C (the UR home pose): the direct measure of a station change.
    q0b, q0c = meas["B"].q[0], meas["C"].q[0]
    if np.allclose(q0b, q0c, atol=1e-4):
        d0 = (meas["B"].probe_position_in_tracker[0] - meas["C"].probe_position_in_tracker[0]) * 1e3
        print(f"  first pose identical in B and C; measured positions differ by {np.round(d0, 3)} mm "
              f"(|d| {np.linalg.norm(d0):.3f} mm)")

    print("\n== calibration_handeye.csv: flange poses (m, quaternion) with measured T-Mac positions")
    for k in ("B", "C", "D"):
        T_h, p_h = read_handeye(root / f"Series_{k}" / "calibration_handeye.csv")
        R, t, p = fit_registration(T_h, p_h, p0_tool0=(0.109, 0.0, 0.0))
        ref = fits["C" if k in "BC" else k]
        print(f"  {k}: {len(p_h)} poses; p_probe_in_flange {np.round(p * 1e3, 3)} mm; "
              f"{distance_stats_mm(predict(T_h, R, t, p), p_h)}")
        print(f"     base_in_tracker differs from the {'C' if k in 'BC' else k} registration by "
              f"{np.linalg.norm(t - ref[1]) * 1e3:.3f} mm, {angle_deg((ref[0].T @ R)[None])[0]:.4f} deg")
        if k == "D":  # D's flange frame is tool0 (probe along z): its registration applies as is
            print(f"     applied to the D measurements: "
                  f"{distance_stats_mm(predict(T_fk['D'], R, t, p), meas['D'].probe_position_in_tracker)}")

    print("\n== Series A: sessions in time order, temperature and own-registration error")
    a = meas["A"]
    d = np.linalg.norm(predict(T_fk["A"], *fits["A"]) - a.probe_position_in_tracker, axis=1) * 1e3
    for idx in sessions(a):
        print(f"  {a.timestamp[idx[0]]} .. {a.timestamp[idx[-1]]}: {len(idx):5d} poses, "
              f"{a.temperature_c[idx].min():.3f}..{a.temperature_c[idx].max():.3f} degC, "
              f"mean error {d[idx].mean():.3f} mm")

    print("\n== Series B: one goal reached in several joint configurations (IK branches)")
    b = meas["B"]
    key = np.round(np.c_[b.goal_position_in_base * 1e3, np.rad2deg(b.goal_rpy_in_base)], 1)
    _, group, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    group = group.ravel()
    spread = []
    for g in np.flatnonzero(count > 1):
        pts = b.probe_position_in_tracker[group == g]
        spread.append(max(np.linalg.norm(u - v) for u in pts for v in pts) * 1e3)
    spread = np.array(spread)
    print(f"  {len(count)} distinct goals, {np.sum(count > 1)} reached more than once "
          f"(up to {count.max()} times); max pairwise distance of the measured points per goal: "
          f"median {np.median(spread):.3f}, max {spread.max():.3f} mm")

    print("\n== Probe orientation with the C registration: R_meas = base_in_tracker R_fk R_probe")
    R_meas_c = Rotation.from_euler("XYZ", meas["C"].probe_euler_in_tracker).as_matrix()
    R_probe = closest_rotation(np.einsum("nji,njk->ik", Rc @ T_fk["C"][:, :3, :3], R_meas_c))
    print(f"  R_probe_in_tool0 (fitted on C) rotvec "
          f"{np.round(np.rad2deg(Rotation.from_matrix(R_probe).as_rotvec()), 3)} deg")
    for k in ("C", "B"):
        R_meas = Rotation.from_euler("XYZ", meas[k].probe_euler_in_tracker).as_matrix()
        res = angle_deg(np.swapaxes(Rc @ T_fk[k][:, :3, :3] @ R_probe, 1, 2) @ R_meas)
        print(f"  {k}: orientation error mean {res.mean():.4f}, max {res.max():.4f} deg")

    print("\n== Position error against temperature (C registration on B and C together)")
    for k in ("B", "C"):
        d = np.linalg.norm(predict(T_fk[k], Rc, tc, pc) - meas[k].probe_position_in_tracker, axis=1)
        temps = meas[k].temperature_c
        for T in np.unique(temps):
            sel = temps == T
            print(f"  {k} {T:8.4f} degC: {sel.sum():5d} poses, mean error {d[sel].mean() * 1e3:6.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
