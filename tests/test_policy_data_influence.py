"""benchmarks/policy_data_influence.py's mean over several models' results."""

from __future__ import annotations

import math

import pytest

from benchmarks.policy_data_influence import mean_over_models


def entry(inside: float | None, outside: float) -> dict:
    return {
        "mean_ci_inside_view": math.nan if inside is None else inside,
        "mean_ci_outside_view": outside,
        "pairs": {"0->1": {"inside": inside, "outside": outside}, "1->0": {"inside": None, "outside": 2 * outside}},
    }


def test_the_mean_over_models_skips_what_a_model_never_saw():
    models = [{"estimators": {"mine": entry(0.4, 0.01)}}, {"estimators": {"mine": entry(None, 0.03)}}]
    mean = mean_over_models(models)["mine"]
    assert mean["mean_ci_inside_view"] == pytest.approx(0.4)  # only the model with states inside the view
    assert mean["mean_ci_outside_view"] == pytest.approx(0.02)
    assert mean["pairs"]["0->1"] == pytest.approx({"inside": 0.4, "outside": 0.02})
    assert mean["pairs"]["1->0"]["inside"] is None and mean["pairs"]["1->0"]["outside"] == pytest.approx(0.04)
