"""The measurement layer's composed Jacobians against central finite differences.

Every model's rows are differentiated in z = [arm parameters, nuisance parameters] at a point
away from zero (error frames, a compliance, marker offsets, planes tilted in their chart), so
the chain through the arm's point and local-rotation Jacobians and each model's own
parametrisation (the plane normal on its manifold chart, the socket distance rows) is checked.
"""
import numpy as np
import pytest

from manipcal.arm.model import ArmModel
from manipcal.effects import Compliance, ErrorFrames, JointOffset, PoseSet, error_frame_names
from manipcal.measurements import MarkerModel, PlaneModel, PointModel, Problem, SocketModel

#: Central differences of step h: truncation ~h^2 x (third derivative, O(1) in these units),
#: round-off ~eps / h ~1e-10; h = 1e-6 leaves both below 1e-8 relative to the largest entry.
STEP = 1e-6
TOL = 1e-6


def _problem(robot, seed=0, N=12):
    rng = np.random.default_rng(seed)
    n = robot.n_joints
    q = rng.uniform(robot.lower, robot.upper, size=(N, n)) * 0.8
    poses = PoseSet(q=q, station=np.zeros(N, dtype=int))
    effects = [JointOffset(2), ErrorFrames(tuple(error_frame_names(n))), Compliance(3, "all").prepare(robot, poses)]
    arm = ArmModel(robot, ("0",), tuple(effects), orientation=True)
    K = 4
    markers = rng.normal(0, 1.0, (N, K, 3))
    markers[rng.random((N, K)) < 0.25] = np.nan
    models = (
        PointModel(poses, rng.normal(0, 1.0, (N, 3))),
        MarkerModel(poses, markers),
        PlaneModel(poses, np.arange(N) % 3, ("A", "B", "C"), n0=np.linalg.qr(rng.normal(size=(3, 3)))[0]),
        SocketModel(poses, np.arange(N) % 2, ("s", "t"), distances=((0, 1, 0.3),), distance_weight=2.0),
    )
    prob = Problem(arm, models)
    z = rng.normal(0.0, 1e-3, len(prob.space()))
    z[: 6] = rng.normal(0.0, 0.5, 6)            # registration: a real rotation
    for sl in prob.slices():
        z[sl] = rng.normal(0.0, 0.1, sl.stop - sl.start)   # offsets of cm, planes tilted 0.1 rad
    return prob, z


@pytest.mark.parametrize("kind", ["point", "markers", "plane", "socket"])
def test_model_jacobian_matches_central_differences(iiwa, kind):
    prob, z = _problem(iiwa)
    m = [m for m in prob.measurements if m.kind == kind]
    sub = Problem(prob.arm, tuple(m))
    zs = np.concatenate([z[: len(prob.arm.space())]] + [z[sl] for mm, sl in zip(prob.measurements, prob.slices())
                                                         if mm.kind == kind])
    _, J = sub.evaluate(zs)
    Jfd = np.empty_like(J)
    for i in range(len(zs)):
        dz = np.zeros_like(zs)
        dz[i] = STEP
        Jfd[:, i] = (sub.evaluate(zs + dz, False)[0] - sub.evaluate(zs - dz, False)[0]) / (2 * STEP)
    err = np.abs(J - Jfd).max()
    assert err < TOL * max(1.0, np.abs(Jfd).max()), (kind, err)


def test_mixed_problem_stacks_the_models(iiwa):
    prob, z = _problem(iiwa)
    r, J = prob.evaluate(z)
    parts = [Problem(prob.arm, (m,)).evaluate(np.concatenate([z[: len(prob.arm.space())], z[sl]]))[0]
             for m, sl in zip(prob.measurements, prob.slices())]
    np.testing.assert_array_equal(r, np.concatenate(parts))
    assert J.shape == (len(r), len(prob.space()))


def test_marker_rows_skip_hidden_markers(iiwa):
    prob, z = _problem(iiwa)
    m = next(m for m in prob.measurements if m.kind == "markers")
    sub = Problem(prob.arm, (m,))
    r, _ = sub.evaluate(np.concatenate([z[: len(prob.arm.space())], z[prob.slices()[1]]]))
    assert len(r) == 3 * int(m.seen.sum())


def test_cv_groups_and_the_diagnosis_seam(iiwa):
    """Problem.cv_groups gives every row its pose (markers: 3 rows per seen marker; a plane
    contact 1; a socket contact 3; a known distance -1), and the diagnosis's data seam
    (manipcal.measurements.diagnosis.MeasureData) lays the same rows out per pose, padded with zero
    rows, in the order [arm set-up, nuisance, arm effects] (DiagnosisModel)."""
    from manipcal.measurements.diagnosis import DiagnosisModel, MeasureData
    from manipcal.core.problem import Problem as Contract, group_norms
    prob, z = _problem(iiwa)
    assert isinstance(prob, Contract)   # the problem contract of manipcal.core.problem
    g, o = prob.cv_groups(), prob.observations()
    r, J = prob.evaluate(z)
    # the distance row (group -1) is in no group's norm
    d = group_norms(prob, z)
    assert d.shape == (4 * prob.measurements[0].poses.n,)
    np.testing.assert_allclose(d, [np.linalg.norm(r[g == k]) for k in range(len(d))], rtol=1e-12)   # summation order only
    assert g.shape == o.shape == r.shape
    mk = prob.measurements[1]
    N = mk.poses.n
    assert np.array_equal(np.bincount(g[g >= 0]),
                          np.concatenate([np.full(N, 3), 3 * mk.seen.sum(axis=1), np.ones(N), np.full(N, 3)]))
    assert np.count_nonzero(g < 0) == 1 and g[-1] == -1     # the socket distance
    assert o.max() + 1 == sum(len(e) for e in prob.errors(z))
    model = DiagnosisModel(prob)
    x = model.from_z(z)
    assert np.array_equal(model.to_z(x), z)
    sp = model.space()
    assert [p.name for p in sp.params[model.arm.head_size: model.head_size]] == \
        [p.name for m in prob.measurements for p in m.space().params]   # nuisance in the set-up
    assert [sp.params[s.start].effect for s in model.effect_slices()] == [e.name for e in model.effects]
    data = MeasureData(Problem(prob.arm.with_effects(()), prob.measurements))
    rp, Jp, obs, (A, b) = data.linear(model, x)
    assert rp.shape[:2] == Jp.shape[:2] == obs.shape == (4 * N, data.K)
    # the same rows, every fixed column zero (the probe rotation: markers carry their own)
    ok = obs >= 0
    assert np.isclose(np.sum(rp[ok] ** 2) + b[-1] ** 2, np.sum(r ** 2), rtol=1e-12)
    assert np.all(rp[~ok] == 0) and np.all(Jp[~ok] == 0)
    fixed = model.fixed
    assert fixed.any() and np.all(Jp[:, :, fixed] == 0)
    free = ~fixed
    assert np.allclose(np.sort(np.abs(Jp[ok][:, free]).sum(axis=0)),
                       np.sort(np.abs(J[g >= 0][:, model.z_of_x[free]]).sum(axis=0)), rtol=1e-12)


def test_fit_plane_needs_three_points_off_a_line():
    from manipcal.errors import CalibrationError
    from manipcal.measurements.plane import fit_plane
    line = np.outer(np.linspace(0, 1, 5), [1.0, 2.0, 3.0])
    with pytest.raises(CalibrationError, match="not on one line"):
        fit_plane(line)
    with pytest.raises(CalibrationError, match="at least 3 points"):
        fit_plane(np.eye(3)[:2])
    n, d = fit_plane(np.vstack([line, [0.0, 0.0, 1.0]]))   # one point off the line: a plane
    assert np.isclose(np.linalg.norm(n), 1.0) and np.allclose(np.vstack([line, [0, 0, 1]]) @ n, d, atol=1e-12)
    # 0.85 um off the line along each of y and z: 1.2 um RMS from it, above COLLINEAR_M (1 um), so
    # a plane; one singular value alone (0.85 um) under-reads the distance by sqrt(2) and refused it
    a = 0.85e-6
    s1, s2 = np.array([1, -1, 1, -1, -1, 1, -1, 1.0]), np.array([1, 1, -1, -1, -1, -1, 1, 1.0])
    pts = np.column_stack([np.linspace(0, 1, 8), a * s1, a * s2])
    assert abs(np.sqrt(np.mean(pts[:, 1] ** 2 + pts[:, 2] ** 2)) - a * np.sqrt(2)) < 1e-12   # 1.2 um from the x axis
    fit_plane(pts)


def test_the_final_fit_widens_transmission_ranges_to_every_row(iiwa):
    """calibrate on a measurement CSV fits calibration.json on all rows, as on tracker data
    (manipcal.pipeline.run.run_calibrate): a transmission effect prepared on the training rows has its
    range (clamped beyond) widened to every row's, or the held-out rows beyond it are fitted with
    a constant continuation of the harmonics."""
    from manipcal.effects import Transmission
    from manipcal.pipeline.measure import _on_all_rows
    prob, _ = _problem(iiwa, N=16)
    train = np.arange(8)
    eff = Transmission(1).prepare(iiwa, prob.measurements[0].poses.subset(train))
    fitted = Problem(prob.arm.with_effects((eff,)), tuple(m.subset(train) for m in prob.measurements))
    q1 = prob.measurements[0].poses.q[:, 0]
    assert eff.q_range[0] > q1.min() or eff.q_range[1] < q1.max()     # the training range is narrower
    everything = _on_all_rows(fitted, prob.measurements, iiwa)
    assert everything.poses().n == 4 * 16
    (t,) = [e for e in everything.arm.effects if e.name == "transmission"]
    assert t.q_range == (float(q1.min()), float(q1.max()))
