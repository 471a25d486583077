"""The learning curve (issue 19): every ladder model refitted on random shares of the training
poses, its data in ``learning_curve.csv`` beside ``learning_curve.png`` (manipcal.report.markdown).

A compliance is hidden in a simulated iiwa (the conftest's ``hidden_compliance_run``: 300
training + 100 held-out poses, 0.01 mm tracker noise per axis, the noise-free points given), the
default pipeline runs, and the CSV is read back.
"""
import csv

import numpy as np
import pytest

from manipcal.pipeline.evaluation import LC_REPEATS, LC_SHARES


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("seed", [21, 22])
def test_learning_curve_csv_has_every_ladder_model_and_the_selected_error_falls(hidden_compliance_run, seed):
    _, res, tmp_path = hidden_compliance_run(seed)
    n = res.report["n_poses"]
    assert "learning_curve.png" in res.report["plots"] and (tmp_path / "learning_curve.png").is_file()
    assert "](learning_curve.csv)" in (tmp_path / "report.md").read_text()
    rows = read_rows(tmp_path / "learning_curve.csv")
    floor_rows = [r for r in rows if r["model"] == "noise floor"]
    rows = [r for r in rows if r["model"] != "noise floor"]
    steps = [st.name for st in res.diagnosis.steps]
    assert sorted({r["model"] for r in rows}) == sorted(steps)
    assert {r["model"] for r in rows if r["selected"] == "1"} == {res.diagnosis.selected.name}
    n_train = int(round(0.75 * n))   # the default split holds a quarter out
    for name in steps:
        mine = [r for r in rows if r["model"] == name]
        # the smallest share (75 poses) is above P / 3 + 5 for every model here (P <= 59: 25 poses)
        assert sorted({float(r["share"]) for r in mine}) == list(LC_SHARES), name
        for share in LC_SHARES:   # repeated subsets below 100 %, the whole training set once
            reps = [r for r in mine if float(r["share"]) == share]
            assert len(reps) == (1 if share == 1.0 else LC_REPEATS), (name, share)
            assert {int(r["train_poses"]) for r in reps} == {int(round(share * n_train))}
    sel = [r for r in rows if r["selected"] == "1"]
    mean = np.array([np.mean([float(r["heldout_mean_mm"]) for r in sel if float(r["share"]) == s])
                     for s in LC_SHARES])
    # A least-squares fit of P parameters on m equations predicts new poses with an error about
    # sigma * sqrt(1 + P / m): for P = 40-59 (these seeds' selected models) that is 1.08-1.12
    # sigma at 75 poses (225 equations) and 1.02-1.03 sigma at 300, so the error falls by 5-9 %
    # from the smallest share to the whole set (seen: 7 % for both seeds); the three repeats'
    # mean scatters by ~1 % (the held-out set is fixed). Falling overall, and never growing by
    # more than 2 % from one share to the next (seen: at most +0.1 %).
    assert mean[-1] < mean[0], mean
    assert np.all(np.diff(mean) < 0.02 * mean[:-1]), mean
    # the selected model's last point is the full training set: the report's held-out mean within 10 %
    # (the pipeline's fit may weight poses and use a prior, the curve's refits do not)
    test_mean = next(m["test_mean_mm"] for m in res.report["models"] if m["name"] == res.diagnosis.selected.name)
    assert abs(mean[-1] - test_mean) < 0.1 * test_mean, (mean[-1], test_mean)
    # the noise floor (the noise-free points are given): one row per training size, the true
    # robot's held-out error, 2 sqrt(2 / pi) x 0.01 mm = 0.0160 mm for 0.01 mm per axis (the
    # distance's sd is 0.67 x 0.01 mm: +-4.2 % on the mean of 100 poses, +-13 % at 3 sd). The
    # selected model cannot beat it, and its prediction error is 1.02-1.03x it at 300 poses
    # (above) plus the +-15 % mass scatter the model leaves (seen 1.04x): below 1.2x.
    floor = res.report["noise_floor_mm"]
    assert {float(r["heldout_mean_mm"]) for r in floor_rows} == {floor}
    assert sorted(float(r["share"]) for r in floor_rows) == list(LC_SHARES)
    assert 0.0139 < floor < 0.0181 and floor < mean[-1] < 1.2 * floor, (floor, mean[-1])
