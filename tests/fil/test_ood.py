"""Feature statistics (fil.ood), the scored model pass and the rules that read the scores."""

import json

import numpy as np
import pytest
import torch

from fil.dataset import ShardDataset, dataset_write
from fil.faults import fault_apply
from fil.fusion import FUSION_RULE_NAMES, SCORED_RULES, fusion_rule_get
from fil.fusion.context import FusionContext
from fil.fusion.error_weighted import fuse_error_weighted
from fil.fusion.label import fusion_label_batches, model_outputs, model_outputs_scored
from fil.fusion.ood_weighted import fuse_ood_error_weighted, fuse_ood_weighted, ood_weights, weighted_median_columns
from fil.fusion.report import fusion_audit
from fil.ood import (
    LAYERS,
    FeatureStats,
    FeatureStatsError,
    feature_stats_compute,
    feature_stats_fit,
    features_of,
    layer_width,
    outputs_and_features,
)
from fil.policy import policy_build
from fil.sensors import preprocess
from tests.fil.conftest import CLASSES, synthetic_arrays


@pytest.fixture(scope="module")
def rgb():
    return policy_build("rgb", seed=5).eval()


def _stats(width: int = 4, layer: str = "pooled") -> FeatureStats:
    return FeatureStats(layer, np.arange(width, dtype=float), np.ones(width), 2.0, 100)


# --- the statistics ------------------------------------------------------------------------------


@pytest.mark.parametrize("layer", list(LAYERS))
def test_features_come_from_the_same_pass_as_the_output(rgb, layer):
    x = preprocess("rgb", synthetic_arrays(6, size=64)["rgb"], 0)
    with torch.no_grad():
        y, f = outputs_and_features(rgb, x, layer)
        assert torch.allclose(y, rgb(x), atol=1e-6)
    assert f.shape == (6, layer_width(rgb, layer))


def test_the_threshold_is_the_held_out_median_of_the_distance():
    rng = np.random.default_rng(0)
    train, held = rng.normal(2.0, 3.0, (4000, 8)), rng.normal(2.0, 3.0, (1001, 8))
    st = feature_stats_fit(train, held, "pooled")
    assert np.allclose(st.mean, train.mean(0)) and np.allclose(st.var, train.var(0))
    assert np.median(st.score(held)) == pytest.approx(1.0)
    assert np.median(st.score(rng.normal(2.0, 3.0, (500, 8)))) == pytest.approx(1.0, abs=0.1)
    assert np.median(st.score(rng.normal(8.0, 3.0, (500, 8)))) > 4  # shifted features score far above


def test_a_unit_without_variance_does_not_blow_the_score_up():
    train = np.zeros((100, 3))
    train[:, 0] = np.random.default_rng(1).normal(size=100)  # units 1, 2 are dead ReLUs
    st = feature_stats_fit(train, train[:20], "pooled")
    assert np.isfinite(st.score(np.ones((2, 3)))).all()
    with pytest.raises(ValueError, match="constant"):
        feature_stats_fit(np.zeros((10, 3)), np.zeros((2, 3)), "pooled")


def test_statistics_from_a_robots_dataset_hold_out_whole_episodes(rgb, tmp_path):
    folder = dataset_write(tmp_path / "d", synthetic_arrays(80, size=64), CLASSES, shard_frames=30)
    ds = ShardDataset(folder, ["rgb"])
    st = feature_stats_compute(rgb, ds, "pooled", seed=3)
    train, val = ds.split(0.2, seed=3)
    feats = features_of(rgb, train.batches(32), "pooled")
    assert st.frames == len(train) == len(feats)
    assert np.allclose(st.mean, feats.mean(0))
    assert st.threshold == pytest.approx(np.median(st.distance(features_of(rgb, val.batches(32), "pooled"))))


def test_a_dataset_of_one_episode_holds_out_frames(rgb, tmp_path):
    arrays = synthetic_arrays(40, size=64, episode_len=40)  # one episode: no whole episode to hold out
    ds = ShardDataset(dataset_write(tmp_path / "one", arrays, CLASSES, shard_frames=20), ["rgb"])
    st = feature_stats_compute(rgb, ds, "pooled")
    assert st.frames == 32 and st.threshold > 0


@pytest.mark.slow  # collects frames in two families (sim_data): `make test` runs it, `make check` does not
def test_the_score_tells_another_family_from_home(sim_data):
    # even an untrained net's pooled features tell rural scenes from town ones (their colours and layout)
    model = policy_build("rgb", seed=0).eval()
    town = ShardDataset(sim_data["town"], ["rgb"])
    st = feature_stats_compute(model, town, "pooled", seed=0)
    _, held = town.split(0.2, seed=0)
    home = st.score(features_of(model, held.batches(256), "pooled"))
    rural = st.score(features_of(model, ShardDataset(sim_data["rural"], ["rgb"]).all().batches(256), "pooled"))
    assert np.median(rural) > 1.25 * np.median(home)  # 1.44 here; a trained robot's: fil-experiment ood


def test_statistics_travel_as_json_and_come_back_the_same(rgb):
    st = FeatureStats("pooled", np.linspace(0, 1, 64), np.linspace(0.5, 2, 64), 3.5, 4000)
    back = FeatureStats.from_json(json.loads(json.dumps(st.to_json())), rgb)
    assert back.layer == "pooled" and back.threshold == 3.5 and back.frames == 4000
    assert np.array_equal(back.mean, st.mean) and np.array_equal(back.var, st.var)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: [d], "must be a JSON object"),
        (lambda d: {**d, "extra": 1}, r"unknown keys \['extra'\]"),
        (lambda d: {k: v for k, v in d.items() if k != "var"}, r"no \['var'\]"),
        (lambda d: {**d, "format": "other/2"}, "format 'other/2'"),
        (lambda d: {**d, "layer": "conv1"}, "unknown feature layer 'conv1'"),
        (lambda d: {**d, "mean": d["mean"][:10]}, "mean has 10 values but var has 64"),
        (lambda d: {**d, "mean": d["mean"][:32], "var": d["var"][:32]}, "has 64 units; the statistics have 32"),
        (lambda d: {**d, "mean": [float("nan")] * 64}, "finite numbers only"),
        (lambda d: {**d, "mean": ["1"] * 64}, "finite numbers only"),
        (lambda d: {**d, "var": [-1.0] * 64}, "non-negative"),
        (lambda d: {**d, "threshold": 0}, "threshold must be a finite number above 0"),
        (lambda d: {**d, "threshold": True}, "threshold must be"),
        (lambda d: {**d, "frames": 1.5}, "frames must be an integer"),
        (lambda d: {**d, "mean": []}, "list of 1 to 1024 numbers"),
    ],
)
def test_malformed_statistics_are_refused_with_the_reason(rgb, change, message):
    good = FeatureStats("pooled", np.zeros(64), np.ones(64), 1.0, 10).to_json()
    with pytest.raises(FeatureStatsError, match=message):
        FeatureStats.from_json(change(good), rgb)


# --- the scored pass ----------------------------------------------------------------------------


def test_the_scored_pass_gives_the_same_outputs_and_each_models_own_scores():
    models = [policy_build("rgb", seed=1), policy_build("depth", seed=2), policy_build("rgb", seed=3)]
    scenes = {k: v for k, v in synthetic_arrays(20, size=64).items() if k in ("rgb", "depth")}
    st = [_stats(64), None, FeatureStats("penultimate", np.zeros(32), np.ones(32), 1.0, 10)]
    for threads in (1, 2):
        (plain,) = list(model_outputs(models, [scenes], threads=threads))
        ((outputs, scores),) = list(model_outputs_scored(models, [scenes], st, threads=threads))
        assert np.allclose(outputs, plain, atol=1e-6)
        assert np.isnan(scores[1]).all()
        for i in (0, 2):
            f = features_of(models[i], [scenes], st[i].layer)
            assert np.allclose(scores[i], st[i].score(f), rtol=1e-4)
    ((_, none),) = list(model_outputs_scored(models, [scenes], None))
    assert none is None
    with pytest.raises(ValueError, match="2 feature statistics for 3 models"):
        list(model_outputs_scored(models, [scenes], st[:2]))


def test_labelling_and_the_audit_pass_the_statistics_to_the_scored_rules():
    stranger = fault_apply(policy_build("rgb", seed=3), "constant")  # always +1: outside the others' range
    models = [policy_build("rgb", seed=1), policy_build("rgb", seed=2), stranger, stranger, stranger]
    scenes = {"rgb": synthetic_arrays(12, size=64)["rgb"], "steering": np.zeros(12)}
    own = [features_of(m, [scenes], "pooled") for m in models[:2]]  # these scenes are the first two's home
    st = [feature_stats_fit(f, f, "pooled") for f in own]
    st += [FeatureStats("pooled", np.full(64, 1e3), np.ones(64), 1.0, 10)] * 3  # ... and far from the others'
    (plain,) = list(fusion_label_batches(models, [scenes], "median", stats=st))
    assert np.allclose(plain.labels, plain.outputs[2])  # three strangers outvote the two that know
    (fb,) = list(fusion_label_batches(models, [scenes], "ood_weighted", stats=st))
    lo, hi = fb.outputs[:2].min(0), fb.outputs[:2].max(0)
    assert ((lo - 1e-9 <= fb.labels) & (fb.labels <= hi + 1e-9)).all()  # the two that know decide
    assert (fb.outputs[2] > hi + 0.5).all()
    audit = fusion_audit(models, [scenes], "ood_weighted", stats=st)
    assert audit["fused_mae"] == pytest.approx(float(np.abs(fb.labels).mean()), abs=1e-6)


# --- the rules on hand-made matrices ------------------------------------------------------------


def test_without_scores_the_scored_rules_are_the_median_and_error_weighted():
    m = np.random.default_rng(0).uniform(-1, 1, (5, 9))
    ctx = FusionContext.of(["rgb"] * 5, [0.02, 0.05, None, 0.1, 0.03])
    assert np.allclose(fuse_ood_weighted(m, ctx), np.median(m, axis=0))
    assert np.allclose(fuse_ood_weighted(m, ctx.with_scores(np.full((5, 9), np.nan))), np.median(m, axis=0))
    assert np.allclose(fuse_ood_error_weighted(m, ctx), fuse_error_weighted(m, ctx))
    assert set(FUSION_RULE_NAMES) >= SCORED_RULES


def test_the_models_that_know_a_scene_decide_it_even_as_a_minority():
    # six models, three scenes; two know scene 0 (score 1), the rest are far from home there (score 20)
    m = np.array(
        [[0.8, 0.0, 0.1], [0.7, 0.0, 0.1], [-0.2, 0.3, 0.2], [-0.2, 0.3, 0.2], [-0.3, 0.3, 0.2], [-0.3, 0.3, 0.2]]
    )
    s = np.ones((6, 3))
    s[2:, 0] = 20.0
    s[:2, 1] = 20.0  # on scene 1 the first two are the strangers
    fused = fuse_ood_weighted(m, FusionContext.of(["seg"] * 2 + ["rgb"] * 4).with_scores(s))
    assert 0.7 <= fused[0] <= 0.8  # the two that know it (the median cannot do this: it says -0.2)
    assert np.median(m[:, 0]) == pytest.approx(-0.2)
    assert fused[1] == pytest.approx(0.3) and fused[2] == pytest.approx(np.median(m[:, 2]))


def test_weights_follow_the_score_and_a_model_without_statistics_takes_the_median_weight():
    s = np.array([[0.5, 4.0], [2.0, 1.0], [np.nan, np.nan]])
    w = ood_weights(s, (3, 2), power=2.0)
    assert np.allclose(w.sum(axis=0), 1.0)
    raw0 = np.array([1.0, 0.25, np.median([1.0, 0.25])])  # min(1, 1/s)^2; NaN: the others' median
    assert np.allclose(w[:, 0], raw0 / raw0.sum())
    raw1 = np.array([1 / 16, 1.0, np.median([1 / 16, 1.0])])
    assert np.allclose(w[:, 1], raw1 / raw1.sum())
    with pytest.raises(ValueError, match="shape"):
        ood_weights(s, (2, 2))


def test_on_an_exact_half_the_weighted_median_skips_values_without_weight():
    m = np.array([[0.2], [0.9], [0.4]])  # sorted: 0.2, 0.4 (no weight), 0.9
    w = np.array([[0.5], [0.5], [0.0]])
    assert weighted_median_columns(m, w)[0] == pytest.approx(0.55)


def test_the_per_scene_weighted_median_with_equal_weights_is_the_median():
    m = np.random.default_rng(3).uniform(-1, 1, (4, 50))
    assert np.allclose(weighted_median_columns(m, np.full(m.shape, 0.25)), np.median(m, axis=0))
    w = np.tile(np.array([[0.7], [0.1], [0.1], [0.1]]), (1, 50))
    assert np.allclose(weighted_median_columns(m, w), m[0])  # a weight over half decides


def test_a_scored_rule_ignores_the_order_of_models():
    rng = np.random.default_rng(4)
    m, s = rng.uniform(-1, 1, (5, 30)), rng.uniform(0.2, 8.0, (5, 30))
    val = (0.02, 0.04, None, 0.08, 0.03)
    ctx = FusionContext.of(["rgb", "depth", "rgb", "segmentation", "depth"], val).with_scores(s)
    order = [3, 0, 4, 2, 1]
    shuffled = FusionContext.of([ctx.sensors[i] for i in order], [val[i] for i in order]).with_scores(s[order])
    for rule in SCORED_RULES:
        fn = fusion_rule_get(rule)
        assert np.allclose(fn(m, ctx), fn(m[order], shuffled)), rule


def test_a_context_whose_scores_do_not_fit_the_matrix_is_refused():
    with pytest.raises(ValueError, match="scores 2 models but the matrix has 3"):
        fuse_ood_weighted(np.zeros((3, 4)), FusionContext.of(["rgb"] * 3).with_scores(np.ones((2, 4))))
