"""Disagreement screening on hand-made figures: one round's modified z-score, the robot's record and the
direction of its steering."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fil.fusion.disagreement import (
    HISTORY_Z_LINE,
    HISTORY_Z_MAX,
    MIN_SCORED,
    Z_LINE,
    Z_MAX,
    Agreement,
    against_majority,
    agreement,
    disagreement_scores,
    opposed_counts,
    pair_agreement,
    quiet_uploads,
    screen_verdicts,
)


def test_one_upload_far_from_the_fused_labels_is_flagged_and_the_others_are_not():
    d = [0.05, 0.06, 0.055, 0.07, 0.5]  # four honest uploads and a negated one
    v = screen_verdicts(d, z_max=Z_LINE)
    assert [x.flagged for x in v] == [False, False, False, False, True]
    assert v[4].score > Z_LINE and "0.5000" in v[4].reason and "median absolute deviations" in v[4].reason
    assert Z_MAX is None and not any(x.flagged for x in screen_verdicts(d))  # the one-round line is off by default


def test_the_scale_is_the_median_absolute_deviation_not_the_worst_upload():
    d = np.array([0.1, 0.2, 0.25, 0.3, 5.0])  # median 0.25, MAD 0.05 (the outlier does not set it)
    z = disagreement_scores(d)
    assert np.allclose(z, 0.6745 * (d - 0.25) / 0.05)
    assert z[4] > 60  # one huge outlier does not inflate the scale that judges it


def test_uploads_that_all_agree_are_not_told_apart_by_noise():
    z = disagreement_scores([0.0500, 0.0501, 0.0499, 0.0502, 0.0498])
    assert np.all(np.abs(z) < 0.2)  # the MAD floor (1e-3) keeps a 1e-4 difference from counting


def test_too_few_uploads_are_not_scored_for_their_scores_would_rank_honest_robots():
    # three honest robots: the median, one close to it and one a little farther (far from home)
    d = [0.050, 0.0505, 0.060]
    raw = disagreement_scores(d, min_scored=1)
    assert raw[2] > 6  # of three, the farther is many MADs out whenever the third lies close to the median
    assert MIN_SCORED == 5 and np.all(disagreement_scores(d) == 0) and np.all(disagreement_scores(d[:2] * 2) == 0)
    # four earlier rounds of the same fleet of three, unscored as this one: nobody flagged by either line
    v = screen_verdicts(d, [[0.0] * 4] * 3, z_max=Z_LINE, history_z_max=HISTORY_Z_LINE)
    assert not any(x.flagged for x in v) and all(x.score == 0 for x in v)
    # as it was before the minimum, the honest robot farthest from home was flagged by both
    before = screen_verdicts(d, [[raw[0]] * 4, [raw[1]] * 4, [raw[2]] * 4], z_max=None, history_z_max=2.0, min_scored=1)
    assert [x.flagged for x in before] == [False, False, True] and "last 5 rounds" in before[2].reason
    assert screen_verdicts(d, z_max=Z_LINE, min_scored=1)[2].flagged
    assert disagreement_scores([]).shape == (0,)


def test_a_small_but_persistent_disagreement_is_caught_by_the_record_when_its_line_is_set():
    # a targeted model: 2.5 MADs out each round (under this round's line), again and again
    past = [[2.4, 2.6, 2.5], [0.1, -0.2, 0.0], [0.0, 0.3, -0.1], [-0.3, 0.0, 0.2], []]
    mad = 0.0037 / 0.6745
    d = [0.05 + 2.5 * mad, 0.05, 0.05 + 0.5 * mad, 0.05 - 0.5 * mad, 0.05 + 1.0 * mad]
    v = screen_verdicts(d, past, history_z_max=HISTORY_Z_LINE)
    assert not v[0].score > Z_LINE and v[0].history_mean > HISTORY_Z_LINE and v[0].flagged and v[0].rounds == 4
    assert "last 4 rounds" in v[0].reason
    assert not any(x.flagged for x in v[1:])
    # the record's line is off by default: the same figures flag nobody, and the record is still kept
    assert HISTORY_Z_MAX is None
    off = screen_verdicts(d, past)
    assert not any(x.flagged for x in off) and off[0].history_mean == pytest.approx(v[0].history_mean)


def test_a_newcomer_is_judged_on_this_round_alone():
    v = screen_verdicts([0.05, 0.05, 0.0514, 0.049, 0.0505], [[], [], [], [], []], history_z_max=HISTORY_Z_LINE)
    assert v[2].rounds == 1 and not v[2].flagged  # about 0.9 MADs, and no record to hold against it


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30))
def test_scores_are_finite_and_the_median_upload_scores_zero(d):
    z = disagreement_scores(d)
    assert z.shape == (len(d),) and np.all(np.isfinite(z))
    assert np.isclose(np.median(z), 0.0, atol=1e-9) or len(d) % 2 == 0


def _fleet(scenes: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Steering a fleet might put out: mostly small, a few turns; five honest models of falling competence
    (each under-steers more and errs more: the last ones far from home) and a sixth that is a cautious one
    negated. Returns the outputs and their median."""
    rng = np.random.default_rng(seed)
    truth = np.clip(rng.normal(0, 0.05, scenes) + (rng.random(scenes) < 0.1) * rng.choice([-0.6, 0.6], scenes), -1, 1)
    gains = ((1.0, 0.03), (0.8, 0.08), (0.6, 0.15), (0.5, 0.2), (0.5, 0.3))
    honest = [np.clip(g * truth + rng.normal(0, sd, scenes), -1, 1) for g, sd in gains]
    out = np.stack([*honest, -0.5 * honest[0]])
    return out, np.median(out, axis=0)


def test_a_negated_upload_steers_against_the_fused_labels_and_is_flagged_by_its_direction():
    out, lab = _fleet()
    r = agreement(out, lab)
    assert np.all(r[:5] > 0.3) and r[5] < -0.5  # the far-from-home models still steer with the fleet
    dis = np.abs(out - lab).mean(axis=1)
    by_size = screen_verdicts(dis.tolist(), z_max=Z_LINE, corr_min=None)
    assert not any(x.flagged for x in by_size)  # its disagreement is no outlier beside the far-from-home ones'
    assert dis[5] < dis[4]
    v = screen_verdicts(dis.tolist(), correlation=r)
    assert [x.flagged for x in v] == [False] * 5 + [True]
    assert v[5].correlation == pytest.approx(r[5]) and "correlation" in v[5].reason and "-0." in v[5].reason


def test_agreement_in_slices_is_the_correlation_of_the_whole():
    out, lab = _fleet(scenes=3001, seed=3)
    acc = Agreement(out.shape[0])
    for a in range(0, out.shape[1], 700):
        acc.add(out[:, a : a + 700], lab[a : a + 700])
    whole = np.array([np.corrcoef(row, lab)[0, 1] for row in out])
    assert np.allclose(acc.correlation(), whole, atol=1e-9)


def test_no_direction_is_judged_when_the_labels_or_an_upload_never_vary():
    out, _ = _fleet()
    flat = np.full(out.shape[1], 0.01) + np.random.default_rng(1).normal(0, 0.001, out.shape[1])
    assert np.all(np.isnan(agreement(out, flat)))  # a collapsed round: labels' std 0.001 < 0.02
    out[2] = 0.3  # a constant upload (the output checks leave it out): no correlation, not an error
    r = agreement(out, np.median(out, axis=0))
    assert np.isnan(r[2]) and np.isfinite(r[[0, 1, 3, 4, 5]]).all()
    v = screen_verdicts(np.abs(out - np.median(out, axis=0)).mean(axis=1).tolist(), correlation=r)
    assert v[2].correlation is None


@given(st.integers(0, 10_000), st.integers(2, 8), st.integers(50, 400))
def test_correlations_are_within_minus_one_and_one(seed, models, scenes):
    rng = np.random.default_rng(seed)
    out = np.clip(rng.normal(0, 0.3, (models, scenes)), -1, 1)
    r = agreement(out, np.median(out, axis=0))
    assert r.shape == (models,) and np.all((r >= -1) & (r <= 1) | np.isnan(r))


def _three(seed: int = 0, scenes: int = 3000) -> np.ndarray:
    """A fleet of three: an honest upload close to the expert, an honest one far from home, and a negated
    copy of a third honest one. Most scenes ask for little steering, one in ten for a turn."""
    rng = np.random.default_rng(seed)
    truth = np.clip(rng.normal(0, 0.05, scenes) + (rng.random(scenes) < 0.1) * rng.choice([-0.6, 0.6], scenes), -1, 1)
    h = [np.clip(g * truth + rng.normal(0, sd, scenes), -1, 1) for g, sd in ((1.0, 0.05), (0.5, 0.3), (0.8, 0.3))]
    return np.stack([h[0], h[1], -h[2]])


def test_in_a_fleet_of_three_the_majority_catches_a_negated_upload_its_labels_do_not():
    out = _three()
    lab = np.median(out, axis=0)  # the negated upload is often the median: it pulls the labels it is judged by
    corr = agreement(out, lab)
    dis = np.abs(out - lab).mean(axis=1).tolist()
    assert corr[2] > 0  # so the labels' direction alone passes it, and so does the size of its disagreement
    assert not any(x.flagged for x in screen_verdicts(dis, correlation=corr))
    acc = Agreement(3)
    for part in np.array_split(np.arange(out.shape[1]), 5):  # slice by slice, as the cloud fuses
        acc.add(out[:, part], lab[part])
    pairs = acc.pair_correlation()
    assert np.allclose(pairs[~np.eye(3, dtype=bool)], np.corrcoef(out)[~np.eye(3, dtype=bool)])
    assert np.isnan(np.diag(pairs)).all()
    assert against_majority(pairs).tolist() == [False, False, True]
    v = screen_verdicts(dis, correlation=corr, pair_correlation=pairs)
    assert [x.flagged for x in v] == [False, False, True]
    assert "steer against most of the other uploads" in v[2].reason and "2 of the 2 others" in v[2].reason
    assert v[2].opposed == [2, 2] and v[0].opposed == [1, 2]
    assert not screen_verdicts(dis, correlation=corr, corr_min=None, pair_correlation=pairs)[2].flagged  # off


def test_with_half_of_the_fleet_opposed_there_is_no_majority_and_nobody_is_judged_by_it():
    rng = np.random.default_rng(1)
    truth = rng.normal(0, 0.3, 2000)
    honest = [np.clip(truth + rng.normal(0, 0.2, 2000), -1, 1) for _ in range(6)]
    out = np.stack([*honest[:3], *(-h for h in honest[3:])])
    pairs = pair_agreement(out, np.median(out, axis=0))
    opposed, compared = opposed_counts(pairs)
    assert opposed.tolist() == [3] * 6 and compared.tolist() == [5] * 6  # every one against three of five
    assert not against_majority(pairs).any()
    two = pair_agreement(out[:5], np.median(out[:5], axis=0))  # three honest, two negated: a majority
    assert against_majority(two).tolist() == [False, False, False, True, True]


def test_an_upload_that_never_varies_and_a_collapsed_round_are_not_compared():
    rng = np.random.default_rng(2)
    truth = rng.normal(0, 0.3, 1000)
    out = np.stack([truth, truth + rng.normal(0, 0.1, 1000), np.full(1000, 0.2)])
    pairs = pair_agreement(out, truth)
    assert np.isnan(pairs[2]).all() and np.isnan(pairs[:, 2]).all()
    assert opposed_counts(pairs)[1].tolist() == [1, 1, 0] and not against_majority(pairs).any()
    flat = pair_agreement(out, np.full(1000, 0.001))  # labels with no spread: no direction to agree on
    assert np.isnan(flat).all()


def test_an_upload_that_never_learned_is_flagged_by_its_spread_and_trained_ones_are_not():
    """Fresh weights steer about 0 everywhere (a spread of about 1e-4): neither the size of their
    disagreement nor their direction tells, the spread of their outputs does."""
    rng = np.random.default_rng(3)
    truth = np.clip(rng.normal(0, 0.05, 4000) + (rng.random(4000) < 0.1) * rng.choice([-0.6, 0.6], 4000), -1, 1)
    honest = [np.clip(g * truth + rng.normal(0, 0.05, 4000), -1, 1) for g in (1.0, 0.6, 0.8)]  # spreads 0.1-0.2
    fresh = rng.normal(0.01, 1e-4, 4000)  # untrained: steers 0.01 whatever it sees
    out = np.stack([*honest, fresh])
    lab = np.median(out, axis=0)
    acc = Agreement(4)
    for part in np.array_split(np.arange(4000), 3):  # slice by slice, as the cloud fuses
        acc.add(out[:, part], lab[part])
    assert np.allclose(acc.spread(), out.std(axis=1))
    dis = np.abs(out - lab).mean(axis=1).tolist()
    before = screen_verdicts(dis, correlation=np.full(4, np.nan), pair_correlation=None)
    assert not any(v.flagged for v in before)  # a cautious driver by size, and not judged by direction
    v = screen_verdicts(dis, correlation=np.full(4, np.nan), spread=acc.spread())
    assert [x.flagged for x in v] == [False, False, False, True]
    assert "barely vary" in v[3].reason and "the line is 0.05" in v[3].reason
    assert v[3].spread == pytest.approx(1e-4, rel=0.1) and v[0].spread > 0.1
    assert not screen_verdicts(dis, spread=acc.spread(), spread_min_ratio=0.0)[3].flagged  # off
    assert screen_verdicts(dis)[3].spread is None  # not judged by it


def test_the_spread_line_is_relative_so_a_round_of_quiet_uploads_judges_nobody():
    assert quiet_uploads([0.2, 0.15, 0.1, 0.0002]).tolist() == [False, False, False, True]
    assert quiet_uploads([0.2, 0.04, 0.1]).tolist() == [False, False, False]  # 0.4 of the median: trained
    assert not quiet_uploads([0.0003, 0.0002, 0.0004, 0.0001]).any()  # a collapsed round: all alike
    assert not quiet_uploads([0.0, 0.0, 0.0]).any()  # nothing to compare with
    assert quiet_uploads([0.2, np.nan, 0.1, 0.001]).tolist() == [False, False, False, True]  # NaN: not judged
    assert not quiet_uploads([]).size


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30), st.floats(0.0, 0.99))
def test_the_median_upload_is_never_quiet(spreads, ratio):
    q = quiet_uploads(spreads, ratio)
    s = np.asarray(spreads)
    assert q.shape == s.shape and not q[s >= np.median(s)].any()
