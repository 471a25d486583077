"""The classic procedures on the real OptiOdom sessions, on the committed slices.

The slices (tests/data/README.md) keep a few whole runs of seven sessions, so these tests run
without /work/shared; the figures quoted were measured on the slices (the full sessions': in
docs/base_results.md). Differential: UMBmark on every ``diff/square`` slice, checked on the
other square slices and on the ``diff/circular`` one (a path never used to calibrate, the role
of the unseen path, Fig. 8 of "Calibration of wheeled mobile robots with differential drive
mechanisms: an experimental approach"); the straight-line method on the square legs. Omni: the
``omni3/square`` runs hold k12 legs (wheels 1 and 2 driven, wheel 3 held still) and k123 legs
(sideways, all three driven) joined by ~90-degree on-the-spot turns -- no k13 or k23 path -- so
the procedure of "Localization of redundant robotic systems with wheeled mobile base: Theory
and experiment" runs on those legs and turns.
"""
import numpy as np
import pytest

from manipcal.mobile import metrics as M
from manipcal.mobile.papers import procedures as P
from manipcal.mobile.model import spec_from_session
from manipcal.io.optiodom import read_session


@pytest.fixture(scope="module")
def sessions(optiodom_slices):
    def read(kind, path):
        return [read_session(d) for d in sorted((optiodom_slices / kind / path).iterdir())
                if d.is_dir()]
    return read


@pytest.fixture(scope="module")
def diff_square(sessions):
    return sessions("diff", "square")


@pytest.fixture(scope="module")
def umbmark_results(diff_square):
    return {s.id: P.umbmark(s.runs, spec_from_session(s), s.side_m) for s in diff_square}


def held_out(sessions_, corrected):
    """Validation of a corrected spec on other sessions (each with its own nominal spec)."""
    t, before, after = [], [], []
    for s in sessions_:
        ti, bi = P.end_points(s.runs, spec_from_session(s))
        t.append(ti)
        before.append(bi)
        after.append(P.end_points(s.runs, corrected)[1])
    return M.validate(np.vstack(t), np.vstack(before), np.vstack(after))


def test_umbmark_every_square_session(diff_square, umbmark_results):
    ratios = []
    for s in diff_square:
        r = umbmark_results[s.id]
        # CW and CCW recognised from the data: runs 1..N/2 are CW in every session here
        n = len(s.runs)
        np.testing.assert_array_equal(r.directions, [-1] * (n // 2) + [1] * (n // 2))
        v = held_out([s], r.spec)
        # measured 79-86 % on the calibration runs themselves (full sessions 76-95 %)
        assert v.improvement_pct > 70, s.id
        # right wheel slightly smaller in every session (E_d 0.9986-0.9992; full 0.9988-0.9995)
        assert 0.998 < r.E_d < 1.0, s.id
        ratios.append(r.wheelbase_m / (0.5 * (r.d_right_m + r.d_left_m)))
    # A square fixes the turn ratio wheelbase / mean diameter, not the two separately (the mean
    # diameter is kept at its nominal). The sessions state Li = 0.2 or 0.205 m and Di = 0.084 or
    # 0.085 m, yet the ratio found agrees across all eight within 0.5 % (measured 2.395-2.404;
    # on the four slices 2.397-2.401): the same robot, whatever its metadata says.
    ratios = np.array(ratios)
    assert ratios.max() / ratios.min() - 1 < 0.005
    assert 2.37 < ratios.mean() < 2.43        # nominal 0.2 / 0.084 = 2.381


def test_umbmark_transfers_to_other_sessions_and_to_circles(diff_square, umbmark_results, sessions):
    circles = sessions("diff", "circular")
    for sid in ("230620202317", "231220200029"):        # the two L = 0.75 and 1.7 m references
        others = [s for s in diff_square if s.id != sid]
        v_sq = held_out(others, umbmark_results[sid].spec)
        v_ci = held_out(circles, umbmark_results[sid].spec)
        # measured on the slices 72.7 / 74.9 % on the other squares and 58 / 73 % on the circle
        # slice (full sessions: 70 / 75 % and 42 / 61 % on the 13 circular sessions)
        assert v_sq.improvement_pct > 60, sid
        assert v_ci.improvement_pct > 35, sid
        assert v_ci.after.mean_m < v_ci.before.mean_m


def test_straight_line_on_the_square_legs(diff_square, umbmark_results):
    s = next(x for x in diff_square if x.id == "230620202317")
    spec = spec_from_session(s)
    legs = [g for run in s.runs for g in P.split_run(run, spec) if g.kind == "straight"]
    assert len(legs) >= 4 * len(s.runs)              # every leg found (some cut in two)
    umb = umbmark_results[s.id].E_d
    heading = P.straight_line(legs, spec, deviation="heading")
    chord = P.straight_line(legs, spec, deviation="chord")
    # The heading change of the legs gives UMBmark's diameter ratio: within 8e-4, three times
    # the spread (std 2.5e-4) of UMBmark's E_d over the eight full sessions; measured 5.6e-4 on
    # the four-run slice (3e-4 on the full session).
    assert abs(heading.ratio - umb) < 8e-4
    # The seed's chord angle does not: the robot steers on its odometry (legs are not arcs)
    # and every chord is biased alike (lambda = +5e-3 rad on CW and CCW legs); measured 8.3e-3
    # (full session 7e-3).
    assert abs(chord.ratio - umb) > 3e-3
    # The legs also see the mean diameter (F_lon ~ 1.005: ~0.4 % smaller than 84 mm), which a
    # square cannot; the wheelbase stays nominal.
    assert 0.0830 < 0.5 * (heading.d_right_m + heading.d_left_m) < 0.0840
    assert heading.wheelbase_m == spec.wheelbase


@pytest.fixture(scope="module")
def omni_results(sessions):
    out = {}
    for s in sessions("omni3", "square"):
        spec = spec_from_session(s)
        segs = [g for run in s.runs for g in P.split_run(run, spec)]
        out[s.id] = P.omni_calibration([g for g in segs if g.kind == "straight"], spec,
                                       [g for g in segs if g.kind == "rotation"])
    return out


def test_omni_square_sessions_hold_k12_and_k123_only(omni_results):
    for sid, r in omni_results.items():
        assert set(r.straight) == {"k12", "k123"}, sid
        assert r.undetermined == []                 # k123 pins wheel 3 that k12 leaves idle
        assert r.rotation.n_runs >= 8              # measured 15 / 8 turns (four / two runs)
        # k12 moves along x, k123 sideways: opposite deviations (measured +-8e-3..1.1e-2 rad)
        assert r.straight["k12"].lambda_rad > 0 > r.straight["k123"].lambda_rad
        # both find wheels ~3.5 % smaller than the nominal 102 mm (F_lon 1.034-1.039)
        for f in r.straight.values():
            assert 1.02 < f.F_lon < 1.05


def test_omni_parameters_agree_between_sessions_and_transfer(omni_results, sessions):
    a, b = omni_results.values()
    # the two square sessions give the same robot: diameters within 1 mm (measured <= 0.46 mm
    # on the slices, <= 0.4 mm on the full sessions, standard errors 0.1-0.15 mm) and centre
    # distance within 2 mm (measured 0.6 mm; full 0.7 mm)
    np.testing.assert_allclose(a.diameters_m, b.diameters_m, atol=1e-3)
    assert abs(a.centre_distance_m - b.centre_distance_m) < 2e-3
    assert np.all(a.diameters_m < 0.102) and a.centre_distance_m < 0.195
    sa, sb = sessions("omni3", "square")
    for r, other in ((a, sb), (b, sa)):
        v = held_out([other], r.spec)
        # measured 39.5 / 29.4 % on the other square slice (on the full omni3 circles: 22-27 %):
        # the end points of legs and turns do not see the tracked-point offset that dominates
        # this robot (docs/base_results.md), so the gain stays far below UMBmark's on the
        # differential robot
        assert v.improvement_pct > 15
