"""The round's procedure as one pure function (fil.fusion.strategy): the output checks, the fusion, the
screening and the second fusion, on hand-made output matrices."""

from __future__ import annotations

import numpy as np
import pytest

from fil.fusion.strategy import NoUsableRows, ScreenLines, fuse_rows, round_fuse

SENSORS = ["rgb", "rgb", "depth", "depth", "segmentation", "segmentation"]


def _fleet(scenes: int = 3000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    truth = np.clip(rng.normal(0, 0.1, scenes) + (rng.random(scenes) < 0.1) * rng.choice([-0.6, 0.6], scenes), -1, 1)
    rows = [np.clip(g * truth + rng.normal(0, sd, scenes), -1, 1) for g, sd in ((1, 0.03), (0.9, 0.05), (0.8, 0.08))]
    rows += [np.clip(g * truth + rng.normal(0, sd, scenes), -1, 1) for g, sd in ((1, 0.04), (0.7, 0.1), (0.9, 0.06))]
    return np.stack(rows), truth


def test_broken_rows_are_left_out_and_the_rest_fused_by_the_rule():
    out, _ = _fleet()
    out[1, 10] = np.nan  # a model whose outputs overflow
    out[3] = 0.25  # one that steers the same whatever it sees
    res = round_fuse(out, SENSORS, "median", ScreenLines(mode="off"))
    assert res.left_out == {1: "checks", 3: "checks"} and res.rows == [0, 2, 4, 5]
    assert "finite" in res.checks[1].reason or "NaN" in res.checks[1].reason
    np.testing.assert_allclose(res.labels, np.median(out[[0, 2, 4, 5]], axis=0))
    assert res.screen is None and res.fused is res.first


def test_the_screen_excludes_a_negated_upload_and_fuses_again_without_it():
    out, truth = _fleet()
    out[5] = -out[5]  # steers against the fleet
    flagged = round_fuse(out, SENSORS, "median", ScreenLines(mode="flag"))
    assert [v.flagged for v in flagged.screen] == [False] * 5 + [True]
    assert flagged.rows == list(range(6)) and flagged.fused is flagged.first  # flag only records
    excluded = round_fuse(out, SENSORS, "median", ScreenLines(mode="exclude"))
    assert excluded.left_out == {5: "screen"} and excluded.rows == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(excluded.labels, np.median(out[:5], axis=0))
    assert np.abs(excluded.labels - truth).mean() < np.abs(flagged.labels - truth).mean()
    assert excluded.screened == list(range(6)) and len(excluded.first.disagreement) == 6


def test_fusing_in_slices_gives_what_one_pass_gives():
    out, _ = _fleet(scenes=1001)
    whole, sliced = (
        fuse_rows(out, range(6), "trimmed_mean", SENSORS),
        fuse_rows(out, range(6), "trimmed_mean", SENSORS, chunk=97),
    )
    np.testing.assert_allclose(sliced.labels, whole.labels)
    np.testing.assert_allclose(sliced.disagreement, whole.disagreement)
    np.testing.assert_allclose(sliced.agreement.correlation(), whole.agreement.correlation())
    assert all((sliced.out_hist[s] == whole.out_hist[s]).all() for s in whole.out_hist)
    assert sum(int(h.sum()) for h in whole.out_hist.values()) == out.size


def test_a_round_with_nothing_usable_says_so_and_unchecked_rows_reach_the_rule():
    out = np.full((3, 50), 0.5)
    with pytest.raises(NoUsableRows):
        round_fuse(out, ["rgb"] * 3, "median", ScreenLines())
    out[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"finite|NaN"):  # the rule itself refuses what the checks would stop
        round_fuse(out, ["rgb"] * 3, "median", ScreenLines(mode="off"), check_outputs=False)


def test_a_bad_screen_mode_is_refused():
    with pytest.raises(ValueError, match="off, flag, exclude"):
        ScreenLines(mode="sometimes")
