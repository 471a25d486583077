"""Classic base procedures (UMBmark, the straight-line method and the omni procedure) on simulated runs.

UMBmark: J. Borenstein and L. Feng, "Measurement and correction of systematic odometry errors
in mobile robots", 1996; straight line: "Calibration of wheeled mobile robots with differential
drive mechanisms: an experimental approach"; omni: "Localization of redundant robotic systems
with wheeled mobile base: Theory and experiment".

The simulator below is the test's own and shares no odometry code with the calibrator: a robot
whose controller believes the nominal spec commands each segment of a plan through the nominal
rolling constraints, written out here (open loop, constant wheel rates), while the base
actually moves as the *true* rolling constraints say, written out here as well (no slip along
``u_i`` and, for a fixed wheel, none across it: the twist is their least-squares solution, not
the calibrator's Pinocchio contact-frame route ``base.odometry_matrix``), and the pose is
advanced by ``pin.integrate`` on a planar joint of the test's own (the exact SE(2) exponential of
a constant twist, not the calibrator's midpoint ``integrate``). Encoder ticks are the true wheel rotations
quantised per 20 Hz cycle, the ground truth is sampled at the same cycle (optionally with
noise). Hidden diameter, wheelbase and centre-distance errors must come back out of the
procedures.
"""

from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile.model import BaseSpec, Wheel, constraint_matrices, load_spec, param_space
from manipcal.mobile import metrics
from manipcal.mobile.papers import procedures as P

TPR = 43.7 * 64 / (2 * np.pi)      # OptiOdom differential: ticks per wheel radian
DT = 0.05                          # 20 Hz cycle


def diff_spec(d_right=0.084, d_left=0.084, b=0.2, tpr=TPR):
    return BaseSpec("diff", "diff", (Wheel("right", 0.0, -b / 2, 0.0, d_right, "fixed"),
                                     Wheel("left", 0.0, b / 2, 0.0, d_left, "fixed")), tpr)


def omni_spec(d=(0.102, 0.102, 0.102), L=0.195, tpr=12 * 1024 / (2 * np.pi)):
    angles = np.deg2rad([-60.0, 60.0, 180.0])   # the OptiOdom layout (base.spec_from_session)
    return BaseSpec("omni3", "omni3", tuple(
        Wheel(f"wheel{i + 1}", L * np.cos(a), L * np.sin(a), a - np.pi / 2, d[i], "omni")
        for i, a in enumerate(angles)), tpr)


def nominal_wheel_angles(spec, xi):
    """Nominal inverse kinematics, written out: wheel i turns by u_i . (v + omega z x p_i) / r_i
    for a body displacement ``xi = (dx, dy, dtheta)``."""
    out = []
    for w in spec.wheels:
        u = np.array([np.cos(w.yaw), np.sin(w.yaw)])
        out.append(u @ (np.asarray(xi[:2]) + xi[2] * np.array([-w.y, w.x])) / (w.diameter / 2))
    return np.array(out)


@lru_cache(maxsize=None)
def _true_robot(spec):
    """A bare planar joint (for ``pin.integrate``) and the true wheel-angle -> body-displacement
    matrix from the rolling constraints written out: ``u_i . (v + omega z x p_i) = r_i phi_i``
    for every wheel, ``n_i . (v + omega z x p_i) = 0`` for a fixed one."""
    model = pin.Model()
    model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "root_joint")
    rows, rhs = [], []
    for i, w in enumerate(spec.wheels):
        for k, (cx, cy) in enumerate([(np.cos(w.yaw), np.sin(w.yaw)), (-np.sin(w.yaw), np.cos(w.yaw))]):
            if k == 1 and w.kind != "fixed":
                continue
            rows.append([cx, cy, -cx * w.y + cy * w.x])
            rhs.append(np.eye(spec.n_wheels)[i] * (w.diameter / 2 if k == 0 else 0.0))
    return model, np.linalg.pinv(np.array(rows)) @ np.array(rhs)


def true_twist(spec, dphi):
    """Body displacement (dx, dy, dtheta) of the true robot for wheel angles ``dphi`` [rad]."""
    return _true_robot(spec)[1] @ dphi


def true_step(spec, pose, dphi):
    """Advance ``pose`` (x, y, theta) by wheel angles ``dphi`` turned at constant rates: the
    test's planar joint integrated by ``pin.integrate``."""
    model, M = _true_robot(spec)
    q = np.array([pose[0], pose[1], np.cos(pose[2]), np.sin(pose[2])])
    v = M @ dphi                                  # the planar joint's (vx, vy, omega)
    q = pin.integrate(model, q, v)
    return np.array([q[0], q[1], pose[2] + v[2]])


def simulate(true_spec, nominal_spec, plan, rng=None, *, start=(0.0, 0.0, 0.0), speed=0.3,
             omega=0.8, slip=0.0, gt_noise=0.0, pause=5):
    """Execute ``plan`` (body displacements (dx, dy, dtheta) per segment) open loop.

    Returns ``(pose (T, 3), ticks (T, n))``; ``slip`` is the relative std of a random
    per-cycle, per-wheel rolling error (non-systematic), ``gt_noise`` the ground-truth std [m],
    ``pause`` the still cycles after each segment.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    n = nominal_spec.n_wheels
    pose = np.array(start, dtype=float)
    poses, ticks = [pose.copy()], [np.zeros(n)]
    phi = np.zeros(n)
    counted = np.zeros(n)
    for seg in plan:
        xi = np.asarray(seg, dtype=float)
        phi_total = nominal_wheel_angles(nominal_spec, xi)
        duration = max(np.hypot(xi[0], xi[1]) / speed, abs(xi[2]) / omega)
        cycles = max(int(np.ceil(duration / DT)), 1)
        for _ in range(cycles):
            step = phi_total / cycles * (1 + slip * rng.standard_normal(n))
            pose = true_step(true_spec, pose, step)
            phi += phi_total / cycles               # the encoders count the commanded rotation
            tk = np.floor(phi * true_spec.ticks_per_rad) - counted
            counted += tk
            poses.append(pose + np.r_[gt_noise * rng.standard_normal(2), 0.0])
            ticks.append(tk)
        for _ in range(pause):
            poses.append(pose + np.r_[gt_noise * rng.standard_normal(2), 0.0])
            ticks.append(np.zeros(n))
    return np.array(poses), np.array(ticks)


def test_simulator_is_the_true_rigid_motion():
    """The simulator's own check: a constant-rate step of a differential drive is an arc of
    radius R = (b / 2) (s_R + s_L) / (s_R - s_L) (wheel travels s), written out here."""
    spec = diff_spec(0.0843, 0.0835, 0.21)
    dphi = np.array([3.0, 2.0])
    s_R, s_L = dphi * spec.diameters / 2
    dth = (s_R - s_L) / 0.21
    R = 0.21 / 2 * (s_R + s_L) / (s_R - s_L)
    end = true_step(spec, np.zeros(3), dphi)
    # the arc's chord, exact; Pinocchio's exp and the written-out arc agree to round-off
    np.testing.assert_allclose(end, [R * np.sin(dth), R * (1 - np.cos(dth)), dth], atol=1e-12)


def square(L, direction):
    return [(L, 0, 0), (0, 0, direction * np.pi / 2)] * 4


# ------------------------------------------------------------------------------------ UMBmark

TRUE_RATIO = 1.004                 # hidden D_R / D_L
TRUE_B = 0.2 * 1.015               # hidden wheelbase (nominal 0.2 m)


def true_diff():
    D_a = 0.084
    return diff_spec(2 * D_a / (1 + 1 / TRUE_RATIO), 2 * D_a / (1 + TRUE_RATIO), TRUE_B)


def umbmark_runs(side=1.0, n=5, slip=0.0, gt_noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    true, nom = true_diff(), diff_spec()
    runs = []
    for k in range(n):
        for direction in (-1, 1):
            start = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi))
            runs.append(simulate(true, nom, square(side, direction), rng, start=start,
                                 slip=slip, gt_noise=gt_noise))
    return runs


def test_umbmark_recovers_hidden_ratio_and_wheelbase_noise_free():
    res = P.umbmark(umbmark_runs(n=1), diff_spec(), 1.0)
    # Eq. (6)-(9) are first order in alpha and beta. alpha ~ 0.023 rad and beta ~ 0.02 rad
    # here, so the neglected terms are a few per cent of the small quantities E - 1; 3 % of
    # E_d - 1 and of E_b - 1 bounds them (the quantisation of 0.1 mm per tick is far below).
    assert res.E_d - 1 == pytest.approx(TRUE_RATIO - 1, rel=0.03)
    assert res.E_b - 1 == pytest.approx(TRUE_B / 0.2 - 1, rel=0.03)
    assert res.d_right_m / res.d_left_m == pytest.approx(res.E_d)
    assert res.d_right_m + res.d_left_m == pytest.approx(2 * 0.084)    # mean diameter kept
    assert res.wheelbase_m == pytest.approx(0.2 * res.E_b)
    # The x and y sides of eq. (6)-(7) differ only by the neglected second-order terms, which
    # have opposite signs on the two sides (hence their mean is good to 3 %): the third leg
    # alone leaves along 3 (pi/2 + alpha), a (3 alpha)^2 / 2 ~ 2e-3 m term against 2 L alpha
    # ~ 0.05 m. The disagreement must stay within 20 %.
    assert abs(res.alpha_disagreement_rad) < 0.2 * abs(res.alpha_rad)
    assert abs(res.beta_disagreement_rad) < 0.2 * abs(res.beta_rad)


def test_umbmark_with_noise_tolerance_from_the_scatter():
    side, n = 1.0, 5
    runs = umbmark_runs(side=side, n=n, slip=0.05, gt_noise=0.001)
    res = P.umbmark(runs, diff_spec(), side)
    # The per-run scatter of the end errors gives the standard error of the direction means,
    # then of alpha, beta (eq. 6-7: /4L), then E_d ~ 1 + b beta / L and E_b ~ 1 + 2 alpha / pi.
    scatter = max(res.errors_m[res.directions < 0].std(axis=0, ddof=1).max(),
                  res.errors_m[res.directions > 0].std(axis=0, ddof=1).max())
    se_angle = scatter * np.sqrt(2 / n) / (4 * side) / np.sqrt(2)   # mean of the x and y sides
    tol_d = 4 * 0.2 * se_angle / side + 0.03 * (TRUE_RATIO - 1)     # 4 sigma + model (above)
    tol_b = 4 * 2 / np.pi * se_angle + 0.03 * (TRUE_B / 0.2 - 1)
    assert scatter > 0.0005                                          # the noise is really there
    assert abs(res.E_d - TRUE_RATIO) < tol_d
    assert abs(res.E_b - TRUE_B / 0.2) < tol_b


def test_differential_drive_paper_eq9_as_printed_is_wrong_and_borenstein_is_right():
    """"Calibration of wheeled mobile robots with differential drive mechanisms: an experimental
    approach", eq. (9) adds D L (an area) to l sin(beta/2) (a length)."""
    res = P.umbmark(umbmark_runs(n=1), diff_spec(), 1.0)
    D, L, l = 0.084, 1.0, 0.2
    sb = np.sin(res.beta_rad / 2)

    def printed(D, L, l):
        return (D * L + l * sb) / (D * L - l * sb)

    # Borenstein's E_d recovers the hidden ratio (previous test); the printed formula misses
    # it by more than a factor 5 in E_d - 1 with these metre-sized numbers...
    assert abs(printed(D, L, l) - 1) > 5 * (TRUE_RATIO - 1)
    # ...and its value depends on the length unit (here millimetres), the original's does not.
    borenstein = (L + l * res.E_b * sb) / (L - l * res.E_b * sb)
    borenstein_mm = (1e3 * L + 1e3 * l * res.E_b * sb) / (1e3 * L - 1e3 * l * res.E_b * sb)
    assert borenstein == pytest.approx(res.E_d) and borenstein_mm == pytest.approx(borenstein)
    assert abs(printed(1e3 * D, 1e3 * L, 1e3 * l) - printed(D, L, l)) > 10 * (TRUE_RATIO - 1)


def test_umbmark_reads_direction_from_data_not_order():
    runs = umbmark_runs(n=2)
    a = P.umbmark(runs, diff_spec(), 1.0)
    b = P.umbmark(runs[::-1], diff_spec(), 1.0)
    assert a.E_d == pytest.approx(b.E_d, abs=1e-12) and a.E_b == pytest.approx(b.E_b, abs=1e-12)
    np.testing.assert_array_equal(a.directions, [-1, 1, -1, 1])
    with pytest.raises(CalibrationError, match=r"both CW and CCW runs, got 2 CW and 0 CCW"):
        P.umbmark(runs[0::2], diff_spec(), 1.0)
    straight = simulate(true_diff(), diff_spec(), [(1.0, 0, 0)])
    with pytest.raises(CalibrationError, match=r"run 1 turns by"):
        P.umbmark([straight] + runs, diff_spec(), 1.0)
    with pytest.raises(CalibrationError, match=r"differential drive"):
        P.umbmark(runs, omni_spec(), 1.0)


def test_umbmark_correction_on_the_unseen_double_square():
    """The differential-drive paper, Fig. 8: lines 1-8, a CCW square then a CW one, back to O; 10 trials."""
    res = P.umbmark(umbmark_runs(n=3, slip=0.02), diff_spec(), 1.0)
    rng = np.random.default_rng(7)
    plan = square(1.0, 1) + square(1.0, -1)
    runs = [simulate(true_diff(), diff_spec(), plan, rng, slip=0.02, gt_noise=0.0005)
            for _ in range(10)]
    t, before = P.end_points(runs, diff_spec())
    _, after = P.end_points(runs, res.spec)
    _, ideal = P.end_points(runs, true_diff())
    v = metrics.validate(t, before, after)
    floor = metrics.validate(t, before, ideal)        # the true parameters: only slip is left
    # the differential-drive paper reports 73 % on its real robot; here, with only the two modelled
    # errors hidden, the UMBmark correction must come within 5 points of what the true parameters
    # achieve (within 10 points: E_d and E_b from 6 noisy squares carry their own scatter)
    assert v.improvement_pct > 55
    assert v.improvement_pct > floor.improvement_pct - 10


def test_umbmark_names_its_findings():
    """E_b is a wheelbase finding, E_d a diameter mismatch naming the smaller wheel."""
    nom = diff_spec()
    res = P.umbmark(umbmark_runs(n=1), nom, 1.0)
    fb, fd = res.findings(nom)
    assert (fb["effect"], fb["wheel"], fb["unit"]) == ("wheelbase", None, "m")
    # first order in alpha, as E_b above: 3 % of the 3 mm hidden wheelbase error
    assert fb["value"] == pytest.approx(TRUE_B - 0.2, rel=0.03)
    # D_R / D_L = 1.004: the left wheel (spec wheel 2) is the smaller one
    assert (fd["effect"], fd["wheel"], fd["unit"]) == ("wheel_diameter", 2, "m")
    true = true_diff()
    # first order in beta, as E_d above: 3 % of the 0.34 mm mismatch
    assert fd["value"] == pytest.approx(true.diameters[1] - true.diameters[0], rel=0.03)
    assert fd["evidence"]["E_d"] == res.E_d and fb["evidence"]["E_b"] == res.E_b
    # the findings' corrections add up to the whole correction
    np.testing.assert_allclose(fb["x"] + fd["x"], res.x, atol=1e-15)


# ---------------------------------------------------------------------------- straight line

def straight_runs(true, n=3, seed=3):
    rng = np.random.default_rng(seed)
    return [simulate(true, diff_spec(), [(3.0, 0, 0)], rng,
                     start=(0, 0, rng.uniform(-np.pi, np.pi))) for _ in range(n)]


def test_straight_line_recovers_diameters():
    D_R, D_L = 0.0843, 0.0835              # ratio 1.0096, mean 0.4 % small
    runs = straight_runs(diff_spec(D_R, D_L, 0.2))
    res = P.straight_line(runs, diff_spec())
    # Exact arc equations; the encoders floor the count, up to one tick in ~32000 over 3 m,
    # i.e. 3e-5 relative or 2.6e-6 m of diameter
    assert res.d_right_m == pytest.approx(D_R, abs=3e-6)
    assert res.d_left_m == pytest.approx(D_L, abs=3e-6)
    # eq. (12) is the first-order effective ratio D_R / D_L: it divides by the nominal D_R and
    # the measured theta_L, so the 0.4 % mean-diameter error enters F_lat - 1 (2 % bound);
    # eq. (14) measures the chord, shorter than the arc by sin(lambda) / lambda, so F_lon is the
    # nominal over the true mean diameter times lambda / sin(lambda) (to the ticks, 3e-5)
    assert res.F_lat - 1 == pytest.approx(D_R / D_L - 1, rel=0.02)
    lam = res.lambda_rad
    assert res.F_lon == pytest.approx(0.084 / ((D_R + D_L) / 2) * lam / np.sin(lam), rel=1e-4)
    assert res.lambda_rad > 0                           # right wheel larger: drifts left (CCW)
    # heading-based deviation gives the same answer on arcs
    res_h = P.straight_line(runs, diff_spec(), deviation="heading")
    assert res_h.d_right_m == pytest.approx(D_R, abs=3e-6)
    with pytest.raises(CalibrationError, match=r"should not turn"):
        P.straight_line(umbmark_runs(n=1)[:1], diff_spec())
    # findings: F_lat a mismatch naming the smaller (left, spec wheel 2) wheel, F_lon a scale;
    # the exact arc equations, to the tick bound above (2 x 2.6e-6 m, 3e-5 relative)
    fd, fs = res.findings(diff_spec())
    assert (fd["effect"], fd["wheel"]) == ("wheel_diameter", 2)
    assert fd["value"] == pytest.approx((D_L - D_R) * 0.084 / ((D_R + D_L) / 2), abs=6e-6)
    assert (fs["effect"], fs["wheel"], fs["unit"]) == ("scale", None, "1")
    assert fs["value"] == pytest.approx((D_R + D_L) / 2 / 0.084 - 1, abs=3e-5)
    assert "wheelbase" not in [f["effect"] for f in (fd, fs)]       # a line does not turn


def test_straight_line_cannot_see_the_wheelbase():
    """A wheelbase error leaves the wheelbase nominal and leaks into the diameter difference."""
    D_R, D_L = 0.0843, 0.0835
    res = P.straight_line(straight_runs(diff_spec(D_R, D_L, 0.21)), diff_spec())
    assert res.wheelbase_m == 0.2
    # eq. (10) converts the heading change with the nominal l: D_R - D_L comes out l0 / l_true
    # times the truth, the sum stays right (one tick on each wheel as above: 2 x 2.6e-6 m)
    assert res.d_right_m - res.d_left_m == pytest.approx((D_R - D_L) * 0.2 / 0.21, abs=6e-6)
    assert res.d_right_m + res.d_left_m == pytest.approx(D_R + D_L, abs=6e-6)


def test_jacobian_eq16_is_the_corrected_inverse_kinematics():
    res = P.umbmark(umbmark_runs(n=1), diff_spec(), 1.0)
    theta = 0.7
    J16 = P.jacobian_umbmark(res.E_d, res.E_b, 0.084, 0.2, theta)
    # eq. (A1) with the corrected parameters: theta_dot_i = (A xi)_i / r_i, xi in the body frame
    A, _ = constraint_matrices(res.spec, np.zeros(len(param_space(res.spec))))
    c, s = np.cos(theta), np.sin(theta)
    world_to_body = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    ik = (A[:2] @ world_to_body) / (res.spec.diameters / 2)[:, None]   # rows right, left
    np.testing.assert_allclose(J16, ik[::-1], rtol=1e-12)             # eq. 16 rows: left, right


def test_jacobian_eq17_drives_the_true_robot_straight():
    D_R, D_L = 0.0843, 0.0835
    true = diff_spec(D_R, D_L, 0.2)
    runs = [simulate(true, diff_spec(), [(3.0, 0, 0)])]
    res = P.straight_line(runs, diff_spec())
    J17 = P.jacobian_straight_line(res.F_lat, res.F_lon, 0.084, 0.084, 0.2, 0.0)
    rates = J17 @ np.array([1.0, 0.0, 0.0])                 # (left, right) for 1 m/s ahead
    v = true_twist(true, rates[::-1])                      # true twist (spec order right, left)
    nominal = true_twist(true, 2 / 0.084 * np.ones(2))
    # F_lat cancels the curvature to first order (O((F_lat - 1)^2) ~ 1e-4 of the nominal one)
    assert abs(v[2]) < 0.02 * abs(nominal[2])
    # eq. (A7) puts F_lat on the left wheel only, which also changes the mean speed by about
    # (F_lat - 1) / 2: the seed's F_lon no longer lands exactly on the end point
    assert v[0] == pytest.approx(1.0, abs=0.6 * (res.F_lat - 1) + 1e-4)


# ------------------------------------------------------------------------------------- omni

def omni_direction(spec, idle):
    """Unit body direction that leaves wheel ``idle`` (0-based) still: across its rolling axis."""
    yaw = spec.wheels[idle].yaw
    return np.array([-np.sin(yaw), np.cos(yaw)])


TRUE_OMNI_D = np.array([1.01, 0.99, 1.005]) * 0.102
TRUE_OMNI_L = 0.195 * 1.02


def omni_runs(paths=("k12", "k13", "k23"), n=2, length=1.5, rotations=4, seed=5, slip=0.0,
              true_L=TRUE_OMNI_L):
    rng = np.random.default_rng(seed)
    nom, true = omni_spec(), omni_spec(TRUE_OMNI_D, true_L)
    straight, rot = [], []
    for path in paths:
        if path == "k123":
            d = np.array([0.0, 1.0])           # lateral: all three wheels drive
        else:
            idle = ({1, 2, 3} - {int(c) for c in path[1:]}).pop() - 1
            d = omni_direction(nom, idle)
        for k in range(n):
            sgn = 1 if k % 2 == 0 else -1
            straight.append(simulate(true, nom, [(*(sgn * length * d), 0.0)], rng,
                                     start=(0, 0, rng.uniform(-np.pi, np.pi)), slip=slip))
    for k in range(rotations):
        rot.append(simulate(true, nom, [(0, 0, (-1) ** k * np.pi / 2)], rng, slip=slip))
    return straight, rot


def test_omni_path_classes():
    straight, _ = omni_runs(paths=("k12", "k13", "k23", "k123"), n=1)
    assert [P.omni_path_class(r, omni_spec()) for r in straight] == ["k12", "k13", "k23", "k123"]


def test_omni_recovers_diameters_and_centre_distance():
    straight, rot = omni_runs()
    res = P.omni_calibration(straight, omni_spec(), rot)
    assert res.undetermined == []
    # Noise-free apart from ticks (1956 per rad, 0.03 mm of rim) and the calibrator's midpoint
    # integration against the simulator's exact arcs: the fit is exact to ~1e-6 m on 1.5 m paths
    np.testing.assert_allclose(res.diameters_m, TRUE_OMNI_D, atol=2e-6)
    assert res.centre_distance_m == pytest.approx(TRUE_OMNI_L, abs=2e-5)
    assert set(res.straight) == {"k12", "k13", "k23"}
    k12 = res.straight["k12"]
    # F_lon = L / L' is the nominal over the true mean diameter of the driven pair, to first
    # order in lambda (~1e-2 here)
    assert k12.F_lon == pytest.approx(0.102 / TRUE_OMNI_D[:2].mean(), rel=2e-4)
    assert res.rotation.n_runs == 4
    # the eq. (9) wheel corrections undo the rotation test's end error with the nominal model
    body = true_twist(omni_spec(), res.rotation.wheel_correction_rad)     # the nominal robot
    assert abs(body[2] + res.rotation.theta_c_rad) < 1e-12


def test_omni_k12_alone_leaves_the_idle_wheel_undetermined():
    # true centre distance nominal: without rotation runs it cannot be corrected, and a wrong
    # one would scale D1 - D2 (the heading a diameter difference makes depends on it)
    straight, _ = omni_runs(paths=("k12",), n=3, true_L=0.195)
    res = P.omni_calibration(straight, omni_spec())
    assert res.undetermined == ["wheel_diameter3"]
    assert res.diameters_m[2] == 0.102 and res.diameters_std_m[2] == 0.0
    np.testing.assert_allclose(res.diameters_m[:2], TRUE_OMNI_D[:2], atol=2e-6)
    assert res.rotation is None and res.centre_distance_m == pytest.approx(0.195)


def test_omni_with_slip_noise():
    straight, rot = omni_runs(n=4, slip=0.05, rotations=6)
    res = P.omni_calibration(straight, omni_spec(), rot)
    # 5 % per-cycle slip averages over ~100 cycles per run; the fit's own standard errors
    # describe that scatter, 4 of them bound the deviation
    assert np.all(np.abs(res.diameters_m - TRUE_OMNI_D) < 4 * res.diameters_std_m + 1e-6)
    assert np.all(res.diameters_std_m > 0)


# ------------------------------------------------------------------------------ segmentation

def test_split_run_finds_the_legs_and_corners_of_a_square():
    run = simulate(true_diff(), diff_spec(), square(1.0, -1))
    segs = P.split_run(run, diff_spec())
    assert [g.kind for g in segs] == ["straight", "rotation"] * 4
    t, o = P.end_points(segs, diff_spec())
    legs = np.array([g.kind == "straight" for g in segs])
    # odometric leg length 1 m and corner -90 deg, to one tick (0.1 mm, 1e-3 rad)
    np.testing.assert_allclose(np.hypot(o[legs, 0], o[legs, 1]), 1.0, atol=1e-3)
    np.testing.assert_allclose(o[~legs, 2], -np.pi / 2, atol=2e-3)
    # the legs alone give the straight-line method's diameter ratio of the same robot
    res = P.straight_line([g for g in segs if g.kind == "straight"], diff_spec())
    assert res.ratio == pytest.approx(TRUE_RATIO, abs=2e-4)


def test_run_input_validation():
    with pytest.raises(CalibrationError, match=r"expected pose of shape"):
        P.end_points([(np.zeros((5, 2)), np.zeros((5, 2)))], diff_spec())
    with pytest.raises(CalibrationError, match=r"run 1 has 3 tick columns"):
        P.end_points([(np.zeros((5, 3)), np.zeros((5, 3)))], diff_spec())
    with pytest.raises(CalibrationError, match=r"\.pose and \.ticks"):
        P.end_points([42], diff_spec())


# ------------------------------------------------------------------------------ robot specs

ROBOTS = Path(__file__).resolve().parents[1] / "mobile" / "robots"
# the differential-drive paper, Table I: wheel radius [cm], wheelbase [cm], encoder [pulse/rev]
TABLE_I = {1: (5.0, 10.5, 48), 2: (3.5, 6.1, 48), 3: (5.5, 8.6, 60), 4: (1.3, 9.0, 36),
           5: (2.5, 3.2, 60), 6: (3.5, 13.5, 36)}


@pytest.mark.parametrize("robot", sorted(TABLE_I))
def test_differential_drive_paper_robot_specs(robot):
    (path,) = ROBOTS.glob(f"diffpaper_robot{robot}_*.toml")
    spec = load_spec(path)
    r_cm, b_cm, enc = TABLE_I[robot]
    np.testing.assert_allclose(spec.diameters, 2 * r_cm / 100)
    assert spec.wheelbase == pytest.approx(b_cm / 100)
    assert spec.ticks_per_rad == pytest.approx(enc / (2 * np.pi))      # eq. (20), no gearbox
    right, left, _ = P.diff_wheels(spec, "spec")
    assert spec.wheels[right].name == "right" and spec.wheels[left].name == "left"


def test_omni_base_paper_spec_follows_eq8():
    spec = load_spec(ROBOTS / "omnipaper_omni3.toml")
    l, r = 0.16, 0.07
    A, W = constraint_matrices(spec, np.zeros(len(param_space(spec))))
    a = np.deg2rad([0.0, 120.0, 240.0])
    rng = np.random.default_rng(2)
    for xi in rng.standard_normal((5, 3)):
        # eq. (8) at theta = 0: r phi_dot_i = l psi_dot - cos(a_i) x_dot - sin(a_i) y_dot
        phi_dot = (l * xi[2] - np.cos(a) * xi[0] - np.sin(a) * xi[1]) / r
        np.testing.assert_allclose(A @ xi, W @ phi_dot, atol=1e-9)   # positions to 1e-9 m in the file
    assert spec.ticks_per_rad == pytest.approx(36 / (2 * np.pi))
