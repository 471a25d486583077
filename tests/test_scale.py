"""Large data sets (issue 26, "Scale"): the search on a subset, plots on a subset, a progress line,
and the block-by-block computations that keep memory linear in the poses give the same numbers
as the whole-array ones they replace.

The large-N paths start at 20,000 poses (:mod:`manipcal.core.large_n`); here their thresholds are
lowered so that a few hundred simulated poses take them.
"""
import io
import json
import logging

import numpy as np
import pytest

from manipcal.core import large_n, progress
from manipcal.io.csvtable import read_table
from manipcal.effects import compliance as compliance_module
from manipcal.errors import CalibrationError
from manipcal.arm.fitting import jacobian_triangle, stacked
from manipcal.core.identify import r_factor
from manipcal.pipeline.run import run_calibrate
from manipcal.arm.robot import load_robot
from manipcal.arm.simulate import SimSpec, simulate
from manipcal.io.tracker import TrackerData
from helpers import offsets_and_sag_model


@pytest.fixture(scope="module")
def ur10():
    return load_robot("ur10", "tool0")


def test_search_subset_whole_blocks_seeded():
    train = np.flatnonzero(np.arange(1000) % 7 != 0)   # a held-out share taken out
    assert np.array_equal(large_n.search_subset(train, 0, max_poses=len(train)), train)
    sub = large_n.search_subset(train, 3, max_poses=200)
    assert len(sub) == 200 and np.all(np.diff(sub) > 0) and np.isin(sub, train).all()
    pos = np.flatnonzero(np.isin(train, sub))
    assert np.array_equal(np.unique(pos // 10), np.unique(pos // 10)[: 20]) and len(np.unique(pos // 10)) == 20
    assert np.array_equal(sub, large_n.search_subset(train, 3, max_poses=200))   # seeded
    assert not np.array_equal(sub, large_n.search_subset(train, 4, max_poses=200))


def test_calibrate_above_the_search_bound_says_so(tmp_path, monkeypatch, caplog):
    """Above SEARCH_MAX_POSES training poses the search runs on that many, the final fit on all;
    report.json, report.md and the terminal text say so; plots above PLOT_MAX_POSES draw a subset
    and say so on each plot (the learning curve uses every pose)."""
    robot = load_robot("iiwa7")
    cols, _ = simulate(robot, SimSpec(n_poses=400, seed=3, compliance={2: 2e-5}))
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                       direction=cols["direction"], source="big.csv", rows=np.arange(1, 401))
    monkeypatch.setattr(large_n, "SEARCH_MAX_POSES", 200)
    monkeypatch.setenv("MANIPCAL_PLOT_WORKERS", "0")   # every plot drawn here, where the notes are seen
    monkeypatch.setattr(large_n, "PLOT_MAX_POSES", 150)
    notes = []
    monkeypatch.setattr(large_n, "current_plot_note", lambda: (notes.append(large_n._PLOT_NOTES[-1:]),
                                                               large_n._PLOT_NOTES[-1] if large_n._PLOT_NOTES
                                                               else None)[1])
    caplog.set_level(logging.INFO, logger="manipcal")   # the run's step messages
    res = run_calibrate(robot, data, tmp_path / "out")
    said = [r.getMessage() for r in caplog.records if r.name == "manipcal.pipeline.run"]
    rep = res.report
    assert rep["n_search"] == 200 and res.calibration.info["n_train_report"] == 300
    assert "ran on 200 of the 300 training poses" in rep["search_note"]
    assert rep["search_note"][1:] in (tmp_path / "out" / "report.md").read_text()
    assert "the search on 200 of the training poses" in said[0]
    assert len(res.diagnosis.steps[-1].state.row_weight) == 200   # the search's state: its 200 poses
    assert rep["plot_subset"]["n_drawn"] == 150 and rep["plot_subset"]["n_poses"] == 400
    assert any(n == ["drawn: a random 150 of the 400 poses"] for n in notes)   # the scatter plots carry it
    lc = (tmp_path / "out" / "learning_curve.csv").read_text().splitlines()
    assert max(int(r.split(",")[3]) for r in lc[1:]) == 200   # the learning curve: the search's poses
    written = json.loads((tmp_path / "out" / "report.json").read_text())
    assert written["search_note"] == rep["search_note"]


def test_usual_sizes_unchanged(tmp_path):
    """Below the bounds nothing is subsampled and the report has no such note."""
    robot = load_robot("iiwa7")
    cols, _ = simulate(robot, SimSpec(n_poses=120, seed=4))
    data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                       direction=cols["direction"], source="small.csv", rows=np.arange(1, 121))
    rep = run_calibrate(robot, data, tmp_path / "out", plots=False).report
    assert rep["search_note"] is None and rep["n_search"] == 90 and "plot_subset" not in rep


def test_progress_line_tty_and_log(caplog):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    with progress.scope("final fit on 9 poses", stream=tty):
        progress.tick("Jacobian, 3 of 9 poses")
    text = tty.getvalue()
    assert text.startswith("\rfinal fit on 9 poses: Jacobian, 3 of 9 poses") and text.endswith("\n")
    assert text.count("\n") == 1   # one line, rewritten in place
    pipe = io.StringIO()
    with caplog.at_level(logging.INFO, logger="manipcal.core.progress"):
        with progress.scope("final fit on 9 poses", stream=pipe):
            progress.tick("Jacobian, 3 of 9 poses")
    assert pipe.getvalue() == ""   # not a terminal: log messages, nothing written to the stream
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs[0].startswith("final fit on 9 poses: Jacobian, 3 of 9 poses") and "done" in msgs[-1]
    progress.tick("outside a scope: nothing")   # no error, nothing shown
    # one progress mechanism: under -q (core.progress.session) a terminal shows no line either
    quiet_tty = Tty()
    with progress.session(quiet=True), progress.scope("final fit on 9 poses", stream=quiet_tty):
        progress.tick("Jacobian, 3 of 9 poses")
    assert quiet_tty.getvalue() == ""


def test_jacobian_triangle_is_the_stacked_jacobians(ur10):
    """Block by block (2048 poses), weighted, columns kept, residual appended: the Gram matrix of
    the whole stacked rows."""
    model, poses, x = offsets_and_sag_model(ur10, 5000)
    rng = np.random.default_rng(1)
    rot = np.array([np.eye(3)] * poses.n)
    w = rng.uniform(0.5, 1.0, poses.n)
    cols = np.arange(len(x)) % 3 != 1
    r = rng.normal(size=(poses.n, 6))
    R = jacobian_triangle(model, x, poses, rot_meas=rot, row_weight=w, cols=cols, residual=r)
    _, J = stacked(model, x, poses, np.zeros((poses.n, 3)), rot_meas=rot)
    A = np.column_stack([(J[:, :, cols] * w[:, None, None]).reshape(-1, cols.sum()), r.reshape(-1)])
    G, Gr = A.T @ A, R.T @ R
    # the same Gram matrix to round-off (entries span ~1e4: relative 1e-12)
    assert np.allclose(Gr, G, rtol=1e-10, atol=1e-10 * np.abs(G).max())


def test_points_rotations_one_pass(ur10):
    model, poses, x = offsets_and_sag_model(ur10, 3000)
    maps = model.maps(poses)
    p, R = model.evaluate_points_rotations(x, poses, maps)
    assert np.array_equal(p, model.evaluate(x, poses, maps, jacobian=False)[0])   # the same arrays
    assert np.array_equal(R, model.evaluate_orientation(x, poses, maps, jacobian=False)[0])


def test_r_factor_is_numpys(ur10):
    rng = np.random.default_rng(2)
    for shape in [(4500, 46), (30, 40), (1, 3)]:
        A = rng.normal(size=shape)
        A0 = A.copy()
        R = r_factor(A)
        assert np.array_equal(A, A0)   # the caller's array untouched
        # the same LAPACK factorisation: equal to round-off (bit-equal on this machine)
        assert np.allclose(R, np.linalg.qr(A, mode="r"), rtol=0, atol=1e-12 * np.abs(A).max())


def test_regressor_rows_without_the_whole_regressor(ur10, monkeypatch):
    """Above REGRESSOR_CACHE_BYTES a pose set's regressor is formed a row at a time: same rows."""
    _, poses, _ = offsets_and_sag_model(ur10, 50)
    small = compliance_module.gravity_regressor_rows(ur10, poses.q, 2)
    monkeypatch.setattr(compliance_module, "REGRESSOR_CACHE_BYTES", 0)
    big = compliance_module.gravity_regressor_rows(ur10, poses.q + 0.0, 2)
    assert np.array_equal(small, big)


def test_number_columns_fast_path_same_values_and_errors(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("a,b\n 1.5 ,2\n1e-3,-0\n3_000,4\n")
    t = read_table(f)
    assert t.numbers("a", "a number").tolist() == [1.5, 1e-3, 3000.0]
    f.write_text("a,b\n1,2\nnan,3\n")
    with pytest.raises(CalibrationError, match=r"row 2, column 'a': 'nan' is not a finite number"):
        read_table(f).numbers("a", "a number")
    f.write_text("a,b\n1,2\n,3\n")
    with pytest.raises(CalibrationError, match=r"row 2, column 'a': empty cell"):
        read_table(f).numbers("a", "a number")
