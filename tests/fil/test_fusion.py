"""Fusion rules as pure functions over a (models × scenes) matrix, checked as properties."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fil.errors import UnknownNameError
from fil.fusion import FUSION_RULE_NAMES, fusion_rule_get
from fil.fusion.trimmed_mean import fuse_trimmed_mean

steer = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
matrices = st.tuples(st.integers(1, 7), st.integers(1, 20)).flatmap(lambda s: arrays(np.float64, s, elements=steer))
median, mean = fusion_rule_get("median"), fusion_rule_get("mean")


@given(matrices)
def test_median_is_numpys_median(m):
    assert np.allclose(median(m), np.median(m, axis=0))


@given(matrices, st.randoms(use_true_random=False))
def test_every_rule_ignores_the_order_of_models(m, rnd):
    order = list(range(m.shape[0]))
    rnd.shuffle(order)
    for name in FUSION_RULE_NAMES:
        rule = fusion_rule_get(name)
        assert np.allclose(rule(m), rule(m[order])), name


@given(steer, steer, st.floats(min_value=-1e6, max_value=1e6, allow_nan=False), st.integers(0, 2))
def test_one_arbitrarily_bad_model_cannot_move_the_median_beyond_the_good_ones(a, b, bad, where):
    rows = [a, b]
    rows.insert(where, bad)
    label = median(np.array(rows)[:, None])[0]
    assert min(a, b) <= label <= max(a, b)


@given(steer, steer, st.floats(min_value=2.0, max_value=1e6))
def test_the_same_bad_model_does_move_the_mean(a, b, distance):
    lo, hi = min(a, b), max(a, b)
    bad = hi + 3 * (hi - lo) + distance  # far enough that the mean must leave [lo, hi]
    m = np.array([[a], [bad], [b]])
    assert lo <= median(m)[0] <= hi
    assert mean(m)[0] > hi  # the mean follows the bad model out of the good models' range


@given(matrices)
def test_every_rule_stays_within_the_models_range(m):
    for name in FUSION_RULE_NAMES:
        fused = fusion_rule_get(name)(m)
        assert fused.shape == (m.shape[1],)
        assert (fused >= m.min(0) - 1e-12).all() and (fused <= m.max(0) + 1e-12).all()


@given(st.integers(1, 20).flatmap(lambda n: arrays(np.float64, (3, n), elements=steer)))
def test_trimmed_mean_of_three_dropping_one_each_end_is_the_median(m):
    assert np.allclose(fuse_trimmed_mean(m, 1 / 3), np.median(m, axis=0))


def test_trimmed_mean_drops_the_extremes():
    m = np.array([[0.0], [0.1], [0.2], [9.0]])  # four models: the default drops one at each end
    assert fuse_trimmed_mean(m)[0] == pytest.approx(0.15)
    assert fuse_trimmed_mean(m, 0.0)[0] == pytest.approx(9.3 / 4)


def test_bad_calls_are_refused():
    with pytest.raises(UnknownNameError, match="valid names are: median, mean, trimmed_mean"):
        fusion_rule_get("max")
    with pytest.raises(ValueError, match="NaN"):
        median(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="at least one model"):
        median(np.zeros((0, 3)))
