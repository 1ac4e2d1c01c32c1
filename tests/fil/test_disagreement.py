"""Disagreement screening on hand-made figures: one round's modified z-score and the robot's record."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fil.fusion.disagreement import HISTORY_Z_MAX, Z_MAX, disagreement_scores, screen_verdicts


def test_one_upload_far_from_the_fused_labels_is_flagged_and_the_others_are_not():
    d = [0.05, 0.06, 0.055, 0.07, 0.5]  # four honest uploads and a negated one
    v = screen_verdicts(d)
    assert [x.flagged for x in v] == [False, False, False, False, True]
    assert v[4].score > Z_MAX and "0.5000" in v[4].reason and "median absolute deviations" in v[4].reason


def test_the_scale_is_the_median_absolute_deviation_not_the_worst_upload():
    z = disagreement_scores([0.1, 0.2, 0.3, 5.0])  # median 0.25, MAD 0.1 (the outlier does not set it)
    assert np.allclose(z, 0.6745 * (np.array([0.1, 0.2, 0.3, 5.0]) - 0.25) / 0.1)
    assert z[3] > 30  # one huge outlier does not inflate the scale that judges it


def test_uploads_that_all_agree_are_not_told_apart_by_noise():
    z = disagreement_scores([0.0500, 0.0501, 0.0499])
    assert np.all(np.abs(z) < 0.1)  # the MAD floor (1e-3) keeps a 1e-4 difference from counting


def test_a_small_but_persistent_disagreement_is_caught_by_the_record():
    # a targeted model: 2.5 MADs out each round (under this round's line), again and again
    past = [[2.4, 2.6, 2.5], [0.1, -0.2, 0.0], [0.0, 0.3, -0.1]]
    d = [0.05 + 0.0037 * 2.5 / 0.6745, 0.05, 0.05 + 0.0037 * 0.5 / 0.6745, 0.05 - 0.0037 * 0.5 / 0.6745]
    v = screen_verdicts(d, [*past, []])
    assert not v[0].score > Z_MAX and v[0].history_mean > HISTORY_Z_MAX and v[0].flagged and v[0].rounds == 4
    assert "last 4 rounds" in v[0].reason
    assert not any(x.flagged for x in v[1:])


def test_a_newcomer_is_judged_on_this_round_alone():
    v = screen_verdicts([0.05, 0.05, 0.0514, 0.049], [[], [], [], []])
    assert v[2].rounds == 1 and not v[2].flagged  # about 0.9 MADs, and no record to hold against it


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30))
def test_scores_are_finite_and_the_median_upload_scores_zero(d):
    z = disagreement_scores(d)
    assert z.shape == (len(d),) and np.all(np.isfinite(z))
    assert np.isclose(np.median(z), 0.0, atol=1e-9) or len(d) % 2 == 0
