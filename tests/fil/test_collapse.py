"""The collapse check of a round's fused labels, on hand-made figures."""

from __future__ import annotations

import math

import numpy as np

from fil.fusion.collapse import LABEL_STD_MIN, MODEL_STD_MIN, label_collapse


def test_a_healthy_round_is_not_degraded():
    # the full experiment's rounds: fused labels vary by 0.12 to 0.16, every model by about as much
    assert label_collapse(0.12, [0.15, 0.11, 0.2, 0.09, 0.13, 0.14]) is None


def test_labels_that_barely_vary_are_degraded_with_the_figure():
    reason = label_collapse(0.008, [0.1, 0.1, 0.1])  # the quick demo's round
    assert reason is not None and "0.0080" in reason and f"{LABEL_STD_MIN:g}" in reason


def test_most_models_near_constant_is_degraded_even_when_the_labels_vary():
    reason = label_collapse(0.1, [0.001, 0.002, 0.3])
    assert reason is not None and "2 of the 3 private models are near-constant" in reason
    assert "fused labels vary" not in reason


def test_half_the_models_near_constant_is_not_most():
    assert label_collapse(0.1, [0.001, 0.002, 0.3, 0.2]) is None


def test_both_reasons_are_given_and_nan_counts_as_collapsed():
    reason = label_collapse(math.nan, [math.nan, 0.001])
    assert reason is not None and "fused labels vary" in reason and "2 of the 2" in reason


def test_the_thresholds_are_the_callers():
    assert label_collapse(0.05, [0.05], label_std_min=0.1) is not None
    assert label_collapse(0.05, [0.05], label_std_min=0.01, model_std_min=0.01) is None
    assert label_collapse(0.0, [], label_std_min=0.0, model_std_min=0.0) is None  # a check turned off


def test_the_median_of_untrained_models_collapses():
    """Fresh policies barely depend on their input: their median is degenerate by the default figures."""
    rng = np.random.default_rng(0)
    outputs = 0.01 * rng.standard_normal((3, 1)) + 1e-4 * rng.standard_normal((3, 500))
    labels = np.median(outputs, axis=0)
    assert label_collapse(float(labels.std()), outputs.std(axis=1).tolist()) is not None
    assert float(outputs.std(axis=1).max()) < MODEL_STD_MIN
