"""The result of a calibration, as the Python API returns it.

:func:`manipcal.calibrate` returns a :class:`Result`: the calibration (the model to predict and
compensate with), the diagnosis, and typed views of the report's parts (the models table, the
findings, the decisions, the outliers). ``report.json`` is :meth:`Result.to_json` written as it
is, and ``report.md``, ``report.html`` and the plots are drawn from the same figures by
:meth:`Result.write`: one computation, one figure per quantity.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

__all__ = ["Decision", "Finding", "ModelRow", "Outlier", "Result"]


def _typed(cls, d: dict):
    """``cls`` from the keys of report entry ``d`` it declares; the others in ``extra``."""
    names = {f.name for f in fields(cls)} - {"extra"}
    return cls(**{k: d.get(k) for k in names}, extra={k: v for k, v in d.items() if k not in names})


@dataclass(frozen=True)
class ModelRow:
    """One row of the models table: a model of the diagnosis's ladder and its figures [mm].

    ``cv_mean_mm`` is the CV error on the training poses, ``extrapolation_cv_mm`` the
    leave-region-out score, ``test_mean_mm`` / ``test_max_mm`` the error on the held-out poses
    (None without held-out poses), the figures the decisions compare.
    """

    name: str
    effects: list
    n_params: int
    cv_mean_mm: float | None
    extrapolation_cv_mm: float | None
    test_mean_mm: float | None
    test_max_mm: float | None
    worse_than_nominal: bool | None
    extra: dict = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Finding:
    """A cause the data prove: an effect (at a joint) with its fitted size and its CV gain [mm].

    ``value`` is in ``unit`` (the effect's largest parameter); ``evidence`` holds the F-test, the
    CV errors without and with it and the fitted values in words (``evidence["text"]``).
    """

    effect: str
    joint: int | None
    value: float
    unit: str
    gain_mm: float
    evidence: dict
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def label(self) -> str:
        """``compliance@2`` (the mass part: ``compliance@2+mass``)."""
        return self.extra.get("label") or (self.effect if self.joint is None else f"{self.effect}@{self.joint}")


@dataclass(frozen=True)
class Decision:
    """What the diagnosis decided about one candidate, with the figures it decided on [mm].

    ``status`` is ``named`` (a finding), ``kept unproven`` (in the model, not proven) or ``left
    out``; ``why`` says it in words. ``cv_before_mm`` / ``cv_after_mm`` are the CV errors of the
    model without and with the candidate as the models table prints them (``figures``: ``full
    fit``; ``screen`` for a candidate judged on the linearisation), ``tie`` whether their
    difference is within the CV estimate's standard error ``cv_se_mm``.
    """

    effect: str
    status: str
    why: str
    model_before: str | None
    model_after: str | None
    figures: str | None
    f_test_p: float | None
    cv_before_mm: float | None
    cv_after_mm: float | None
    extrapolation_before_mm: float | None
    extrapolation_after_mm: float | None
    cv_se_mm: float | None
    tie: bool | None
    extra: dict = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Outlier:
    """An input row whose residual is gross [mm], left out of the fits; ``split`` says whether it
    was a training or a held-out pose."""

    row: int
    residual_mm: float
    split: str
    extra: dict = field(default_factory=dict, repr=False)


@dataclass
class Result:
    """A calibration run: what it fitted, what it found, how it decided.

    Attributes
    ----------
    calibration : manipcal.arm.calibration.Calibration
        The selected model fitted on every pose: ``predict`` [m], ``compensate``, ``save``.
    diagnosis : manipcal.diagnosis.search.Diagnosis
        The search's steps, findings and decisions.
    report : dict
        ``report.json``'s content (:meth:`to_json`); :meth:`write` adds the plots' keys.
    """

    report: dict
    calibration: Any
    diagnosis: Any
    _writer: Any = field(default=None, repr=False)

    @property
    def selected(self) -> str:
        """The selected model's name, e.g. ``"geometry + compliance@2"``."""
        return self.report["selected"]

    @property
    def models(self) -> list[ModelRow]:
        """The models table, the nominal first."""
        return [_typed(ModelRow, m) for m in self.report["models"]]

    @property
    def findings(self) -> list[Finding]:
        """The causes the data prove (the rule's findings)."""
        return [_typed(Finding, f) for f in self.report["findings"]]

    @property
    def decisions(self) -> list[Decision]:
        """Every candidate's decision, in the order the search took them."""
        return [_typed(Decision, d) for d in self.report["decisions"]]

    @property
    def outliers(self) -> list[Outlier]:
        """The rows flagged as gross outliers."""
        return [_typed(Outlier, o) for o in self.report.get("outliers") or []]

    def to_json(self) -> dict:
        """``report.json``'s content (a copy: plain JSON types)."""
        return copy.deepcopy(self.report)

    def write(self, out: str | Path, *, plots: bool = True, copy_meshes: bool = False, force: bool = False) -> "Result":
        """Write the outputs to folder ``out``: ``calibration.json``, ``report.json``, ``report.md``,
        ``report.html`` and the plots (``plots``), ``calibrated.urdf``, ``predictions.csv``.

        The folder's set is replaced as a whole (:func:`manipcal.io.files.output_folder`): a
        folder that holds an input is refused, and so is one that is not empty and not a
        manipcal output unless ``force``. ``report`` then holds the plots' keys too.

        Returns
        -------
        Result
            ``self``.
        """
        if self._writer is None:
            raise ValueError("this result has no data to write its plots from (it was read back, not computed)")
        self.report = self._writer(Path(out), plots=plots, copy_meshes=copy_meshes, force=force)
        return self
