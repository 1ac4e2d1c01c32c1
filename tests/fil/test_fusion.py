"""Fusion rules as pure functions over a (models × scenes) matrix, checked as properties."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fil.errors import UnknownNameError
from fil.fusion import FUSION_RULE_NAMES, fusion_rule_get
from fil.fusion.context import FusionContext
from fil.fusion.error_weighted import error_weights, fuse_error_weighted, weighted_median
from fil.fusion.sensor_median import fuse_sensor_median
from fil.fusion.trimmed_mean import fuse_trimmed_mean

SENSORS = ("rgb", "depth", "segmentation")


def _ctx(models: int, errors: bool = True) -> FusionContext:
    """Sensors in turn; reported errors that differ by model (one model reported none)."""
    val = [0.02 + 0.03 * i if i != 1 else None for i in range(models)] if errors else None
    return FusionContext.of([SENSORS[i % 3] for i in range(models)], val)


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
    ctx = _ctx(m.shape[0])
    shuffled = FusionContext(tuple(ctx.sensors[i] for i in order), tuple(ctx.val_mae[i] for i in order))
    for name in FUSION_RULE_NAMES:
        rule = fusion_rule_get(name)
        assert np.allclose(rule(m, ctx), rule(m[order], shuffled)), name


@given(steer, steer, st.floats(min_value=-1e6, max_value=1e6, allow_nan=False), st.integers(0, 2))
def test_one_arbitrarily_bad_model_cannot_move_the_median_beyond_the_good_ones(a, b, bad, where):
    rows = [a, b]
    rows.insert(where, bad)
    label = median(np.array(rows)[:, None])[0]
    assert min(a, b) <= label <= max(a, b)


@given(
    st.integers(2, 9).flatmap(
        lambda honest: st.tuples(
            arrays(np.float64, (honest, 6), elements=steer),
            arrays(np.float64, (honest - 1, 6), elements=st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)),
            st.integers(0, honest - 1),
        )
    ),
    st.randoms(use_true_random=False),
)
def test_with_fewer_than_half_faulty_the_median_stays_within_the_honest_models_spread(case, rnd):
    """Planted outliers: any number fewer than the honest models, anywhere, with any values."""
    honest, faulty, n_faulty = case
    rows = [*honest, *faulty[:n_faulty]]
    rnd.shuffle(rows)
    label = median(np.array(rows))
    assert np.all(label >= honest.min(axis=0) - 1e-12) and np.all(label <= honest.max(axis=0) + 1e-12)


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
        fused = fusion_rule_get(name)(m, _ctx(m.shape[0]))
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
    with pytest.raises(UnknownNameError, match="valid names are: median, mean, trimmed_mean, sensor_median"):
        fusion_rule_get("max")
    with pytest.raises(ValueError, match="NaN"):
        median(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="at least one model"):
        median(np.zeros((0, 3)))


@given(matrices)
def test_the_competence_aware_rules_are_the_median_when_they_know_nothing_more(m):
    one_sensor_each = FusionContext.of([f"s{i}" for i in range(m.shape[0])])
    assert np.allclose(fuse_sensor_median(m, one_sensor_each), np.median(m, axis=0))
    assert np.allclose(fuse_error_weighted(m, FusionContext.of(["rgb"] * m.shape[0])), np.median(m, axis=0))
    assert np.allclose(fuse_error_weighted(m, _ctx(m.shape[0], errors=False)), np.median(m, axis=0))


def test_sensor_median_gives_each_sensor_one_vote():
    # four rgb models agree on a mistake (0.0); one depth and one segmentation model swerve (0.8, 0.9)
    m = np.array([[0.0], [0.0], [0.0], [0.0], [0.8], [0.9]])
    ctx = FusionContext.of(["rgb"] * 4 + ["depth", "segmentation"])
    assert np.median(m) == 0.0  # the paper's median follows the majority sensor
    assert fuse_sensor_median(m, ctx)[0] == pytest.approx(0.8)  # median of (0.0, 0.8, 0.9)


def test_error_weighted_median_follows_the_models_that_reported_small_errors():
    # two competent models (error 0.02) swerve, three that barely learned (0.15) keep straight
    m = np.array([[0.7, 0.1], [0.6, 0.1], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    ctx = FusionContext.of(["segmentation"] * 2 + ["depth"] * 3, [0.02, 0.02, 0.15, 0.15, 0.15])
    assert np.median(m, axis=0).tolist() == [0.0, 0.0]
    fused = fuse_error_weighted(m, ctx)
    # the two competent models hold 97% of the weight: the weighted median is the lower of their two outputs
    assert fused[0] == pytest.approx(0.6) and fused[1] == pytest.approx(0.1)


def test_error_weights_floor_and_fill():
    w = error_weights((0.001, 0.01, None, 0.1), 4)
    assert w.sum() == pytest.approx(1.0)
    assert w[0] == pytest.approx(w[1])  # the floor: a tiny reported error earns no more than 0.01
    assert w[1] == pytest.approx(100 * w[3])
    assert w[2] == pytest.approx(np.median([w[0], w[1], w[3]]))  # no report: the median weight
    assert np.allclose(error_weights((None, None), 2), [0.5, 0.5])
    assert np.allclose(error_weights((float("nan"), -1.0, 0.05), 3), [1 / 3, 1 / 3, 1 / 3])


def test_weighted_median_on_hand_made_columns():
    m = np.array([[0.0, 3.0], [1.0, 2.0], [2.0, 1.0]])
    assert weighted_median(m, np.array([0.6, 0.2, 0.2])).tolist() == [0.0, 3.0]
    assert weighted_median(m, np.array([0.2, 0.2, 0.6])).tolist() == [2.0, 1.0]
    assert weighted_median(m, np.array([0.5, 0.25, 0.25])).tolist() == [0.5, 2.5]


def test_the_context_must_describe_the_matrix():
    with pytest.raises(ValueError, match="describes 2 models but the matrix has 3"):
        fuse_sensor_median(np.zeros((3, 4)), FusionContext.of(["rgb", "depth"]))
    with pytest.raises(ValueError, match="needs each model's sensor"):
        fuse_sensor_median(np.zeros((3, 4)))
