"""Report tables: a missing or non-finite score is a dash, the same in report.md and report.html."""
from __future__ import annotations

import math

import pytest

from manipcal.report.markdown import format_mm
from manipcal.report.html import _models_table


@pytest.mark.parametrize("v", [None, math.nan, math.inf, -math.inf])
def test_missing_or_non_finite_length_is_a_dash(v):
    assert format_mm(v) == "-"


def test_finite_length_keeps_its_digits():
    assert format_mm(0.123456) == "0.1235" and format_mm(0.123456, 2) == "0.12"


def test_html_models_table_renders_nan_as_in_the_markdown():
    """A model scored without held-out poses or extrapolation CV (NaN in report.json): the html table
    wrote "nan" where report.md writes "-"."""
    report = {"selected": "geometry",
              "models": [{"name": "geometry", "n_params": 42, "cv_mean_mm": 0.0183,
                          "extrapolation_cv_mm": math.nan, "test_mean_mm": None, "test_max_mm": math.nan}]}
    html = _models_table(report)
    assert "nan" not in html.lower() and "0.0183" in html
    assert html.count(">-<") == 3, html                  # the three absent scores
