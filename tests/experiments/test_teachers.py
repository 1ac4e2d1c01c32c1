"""The teachers study's pieces: per-scene weights from discriminator logits, and the discriminators."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from experiments.studies.teachers.study import (
    KINDS,
    TeachersConfig,
    disc_build,
    disc_fit,
    errors_by_kind,
    head_build,
    logits_of,
    rule_labels,
    softmax_weights,
    standardised,
)


def test_softmax_weights_sum_to_one_per_scene_and_follow_the_logits():
    logits = np.array([[0.0, 5.0, -1.0], [0.0, 0.0, 2.0], [0.0, -5.0, 0.0]])
    w = softmax_weights(logits, 1.0)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    np.testing.assert_allclose(w[:, 0], 1 / 3)  # equal logits: equal say
    assert w[0, 1] > 0.99 and w[1, 2] == w[:, 2].max()
    # a larger power sharpens, a power of 0 is the plain mean's weights
    assert softmax_weights(logits, 2.0)[1, 2] > w[1, 2]
    np.testing.assert_allclose(softmax_weights(logits, 0.0), 1 / 3)


def test_softmax_weights_do_not_overflow_on_large_logits():
    w = softmax_weights(np.array([[800.0, -800.0], [790.0, -790.0]]), 1.0)
    assert np.isfinite(w).all()
    np.testing.assert_allclose(w[:, 0], [1 / (1 + np.exp(-10)), np.exp(-10) / (1 + np.exp(-10))])


def test_errors_by_kind_scores_each_mask_and_its_intersection():
    expert = np.array([0.0, 0.5, -0.5, 0.0])
    labels = np.array([0.1, 0.5, 0.0, 0.0])
    masks = {k: np.zeros(4, bool) for k in KINDS}
    masks["all"][:] = True
    masks["obstacle"][[1, 2]] = True
    out = errors_by_kind(labels, expert, masks)
    assert out["all"] == {"scenes": 4, "mae": (0.1 + 0.5) / 4}
    assert out["obstacle"] == {"scenes": 2, "mae": 0.25}
    assert out["turn"] == {"scenes": 0, "mae": None}
    among = np.array([True, False, True, False])
    assert errors_by_kind(labels, expert, masks, among)["obstacle"] == {"scenes": 1, "mae": 0.5}


def test_the_cnn_discriminator_tells_home_frames_from_the_reference():
    g = torch.Generator().manual_seed(0)
    home = torch.rand(200, 1, 32, 32, generator=g) * 0.2  # dark frames
    ref = torch.rand(200, 1, 32, 32, generator=g) * 0.2 + torch.cat(
        [torch.zeros(100, 1, 32, 32), torch.ones(100, 1, 32, 32) * 0.7]
    )  # half like home, half bright
    net = disc_fit(disc_build(1, 0), home, ref, 8, 1e-3, 0)
    lg = logits_of(net, ref)
    assert np.median(lg[100:]) < np.median(lg[:100]) - 2  # the bright half is far less home-like


def test_the_feature_head_learns_a_density_ratio_direction():
    g = torch.Generator().manual_seed(1)
    own = torch.randn(500, 4, generator=g) + torch.tensor([2.0, 0, 0, 0])
    ref = torch.randn(500, 4, generator=g)
    both = torch.cat([own, ref])
    net = disc_fit(head_build(both.mean(0), both.std(0), 0), own, ref, 80, 1e-2, 0)
    lg = logits_of(net, torch.tensor([[4.0, 0, 0, 0], [-2.0, 0, 0, 0]]))
    # the true log ratio of N(2,1) to N(0,1) at x is 2x - 2: +6 at 4, -6 at -2
    assert lg[0] > 4 and lg[1] < -4


def test_standardised_logits_compare_robots_whose_discriminators_found_different_scales():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(2, 1000))
    logits = np.stack([base[0] * 3 - 30, base[1]])  # one discriminator far more confident than the other
    z = standardised(logits)
    np.testing.assert_allclose(np.median(z, axis=1), 0, atol=1e-9)
    q75, q25 = np.percentile(z, [75, 25], axis=1)
    np.testing.assert_allclose(q75 - q25, 1.349, rtol=1e-9)
    # the order of scenes within each robot is kept
    assert (np.argsort(z[0]) == np.argsort(logits[0])).all()
    # raw, the confident robot's -30 takes every scene away from it; standardised, each robot wins its own
    assert softmax_weights(logits, 1.0)[0].max() < 0.01
    w = softmax_weights(z, 1.0)
    assert w[0, np.argmax(base[0] - base[1])] > 0.5 and w[1, np.argmax(base[1] - base[0])] > 0.5


def test_rule_labels_score_a_fleet_twice_as_large_beside_the_seeds_own():
    rng = np.random.default_rng(2)
    sensors = ["rgb", "rgb", "depth", "depth", "segmentation", "segmentation"]
    outputs, extra = rng.uniform(-1, 1, (6, 40)), rng.uniform(-1, 1, (6, 40))
    sd = SimpleNamespace(
        models=[SimpleNamespace(sensor=s) for s in sensors],
        robots=[{"val_mae": 0.05} for _ in sensors],
        expert=rng.uniform(-1, 1, 40),
    )
    logits = {"disc": rng.normal(size=(6, 40)), "disc-head": rng.normal(size=(6, 40))}
    rules = rule_labels(TeachersConfig(powers=(1.0,)), sd, outputs, np.ones((6, 40)), logits, {2: extra})
    np.testing.assert_allclose(rules["median+fleets"], np.median(np.concatenate([outputs, extra]), axis=0))
    np.testing.assert_allclose(rules["median"], np.median(outputs, axis=0))
    assert {"trimmed_mean+fleets", "disc-z-mean:p1", "disc-head-median:p1"} <= set(rules)
    # the bound picks, per scene, the teacher nearest the expert
    best = rules["best-teacher (bound)"]
    assert (np.abs(best - sd.expert) <= np.abs(outputs - sd.expert).min(axis=0) + 1e-12).all()
