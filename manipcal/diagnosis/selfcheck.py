"""The report's self-check: one figure per quantity, wherever the report prints it.

A calibration report prints some quantities in more than one place: a decision quotes the CV
error and the extrapolation score of the two models it compares, which the models table
prints too; the models table's held-out column is what the selected calibration predicts on
those poses; the learning curve's 100 % point is that held-out figure again. They come from one
computation, so they agree to round-off. :func:`check_report` compares them and raises
:class:`~manipcal.errors.SelfCheckError` (a bug in manipcal, never a finding) when two differ
by more than :data:`RTOL`; ``calibrate`` then writes no report at all.
"""
from __future__ import annotations

from ..errors import SelfCheckError

__all__ = ["RTOL", "check_report", "check_learning_curve", "check_base_findings"]

#: Relative tolerance of the self-check. Two copies of one figure differ by round-off (1e-12);
#: the CV a decision and the table quote are one number. 1 % is far above round-off and half
#: the smallest difference a decision turns on (the rule's 2 % CV gain).
RTOL = 0.01

_PAIRS = (("model_before", "cv_before_mm", "cv_mean_mm"), ("model_after", "cv_after_mm", "cv_mean_mm"),
          ("model_before", "extrapolation_before_mm", "extrapolation_cv_mm"),
          ("model_after", "extrapolation_after_mm", "extrapolation_cv_mm"))


def _differ(a: float, b: float) -> bool:
    return abs(a - b) > RTOL * max(abs(a), abs(b), 1e-12)


def check_report(report: dict, predicted_mean_mm: float | None = None) -> dict:
    """Compare the report's copies of each figure; raise on a contradiction.

    Parameters
    ----------
    report : dict
        With ``models`` (rows ``name``, ``cv_mean_mm``, ``extrapolation_cv_mm``,
        ``test_mean_mm``), ``decisions`` (with the figures of
        :attr:`manipcal.diagnosis.search.Diagnosis.decisions`) and ``selected``.
    predicted_mean_mm : float, optional
        Mean distance [mm] between the held-out points and what the selected calibration
        (fitted on the training poses) predicts there, computed by its own ``predict``.

    Returns
    -------
    dict
        ``{"ok": True, "compared": n}``: how many pairs of figures were compared.

    Raises
    ------
    SelfCheckError
        Naming every pair that differs by more than :data:`RTOL`.
    """
    rows = {m["name"]: m for m in report["models"]}
    problems, n = [], 0
    for d in report.get("decisions") or []:
        if d.get("figures") != "full fit":
            continue
        if d["status"] != "left out" and d.get("model_after") not in rows:
            problems.append(f"decision on {d['effect']} ({d['status']}): its model '{d.get('model_after')}' is not in "
                            "the models table")
        for side, key, col in _PAIRS:
            row = rows.get(d.get(side))
            if row is None or d.get(key) is None or row.get(col) is None:
                continue
            n += 1
            if _differ(d[key], row[col]):
                problems.append(f"decision on {d['effect']}: {key} {d[key]:.6g} mm, the models table's "
                                f"'{row['name']}' {col} {row[col]:.6g} mm")
    sel = rows.get(report.get("selected"))
    if predicted_mean_mm is not None and sel is not None and sel.get("test_mean_mm") is not None:
        n += 1
        if _differ(predicted_mean_mm, sel["test_mean_mm"]):
            problems.append(f"held-out error of '{sel['name']}': models table {sel['test_mean_mm']:.6g} mm, its "
                            f"calibration's predict {predicted_mean_mm:.6g} mm")
    if problems:
        raise SelfCheckError("the report would contradict itself: " + "; ".join(problems))
    return {"ok": True, "compared": n}


def check_learning_curve(report: dict, rows: list[dict]) -> int:
    """The learning curve's 100 % point of each model against the models table's held-out
    column; returns the number compared (raises :class:`SelfCheckError` on a difference)."""
    table = {m["name"]: m for m in report["models"]}
    problems, n = [], 0
    for r in rows:
        m = table.get(r["model"])
        if r["share"] != 1.0 or m is None or m.get("test_mean_mm") is None:
            continue
        n += 1
        if _differ(r["heldout_mean_mm"], m["test_mean_mm"]):
            problems.append(f"'{r['model']}': learning curve at 100 % {r['heldout_mean_mm']:.6g} mm, models table "
                            f"{m['test_mean_mm']:.6g} mm")
    if problems:
        raise SelfCheckError("the report would contradict itself: " + "; ".join(problems))
    return n


def check_base_findings(findings: list[dict], cv_path_mm: dict) -> dict:
    """The wheeled base's diagnosis, checked as the arm's report is: each accepted effect's CV
    error before it is the one after the effect before it (the first: the nominal's), the last
    one's after is the final CV error the report prints, and each gain is the difference of the
    two (figures in mm, :func:`manipcal.mobile.diagnose.diagnose`).

    Returns ``{"ok": True, "compared": n}``; raises :class:`SelfCheckError` on a difference over
    :data:`RTOL`.
    """
    problems, n, before = [], 0, cv_path_mm["nominal"]
    for f in findings:
        ev = f["evidence"]
        for what, a, b in (("its CV error before", ev["cv_before_mm"], before),
                           ("its gain", f["gain_mm"], ev["cv_before_mm"] - ev["cv_after_mm"])):
            n += 1
            if _differ(a, b):
                problems.append(f"{f['effect']}: {what} {a:.6g} mm, the chain's {b:.6g} mm")
        before = ev["cv_after_mm"]
    n += 1
    if _differ(before, cv_path_mm["final"]):
        problems.append(f"final CV error {cv_path_mm['final']:.6g} mm, the last accepted effect's {before:.6g} mm")
    if problems:
        raise SelfCheckError("the base report would contradict itself: " + "; ".join(problems))
    return {"ok": True, "compared": n}
