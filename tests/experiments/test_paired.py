"""Paired comparisons on hand-made per-challenge outcomes with known answers (unit tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from experiments.analysis import informative_weathers, relative_reduction, seed_timings
from experiments.config import config_for
from experiments.outcomes import ChallengeMismatchError, compact, expand
from experiments.paired import (
    bootstrap_ci,
    bootstrap_unpaired_ci,
    compare,
    mcnemar_p,
    mdd,
    paired_t_ci,
    paired_units,
    seeds_needed,
    verdict,
)

KINDS = ("obstacle", "turn", "straight")


def _outcomes(fails: list[bool], tracks: tuple[int, ...] = (100, 101)) -> list[dict]:
    per = len(fails) // len(tracks)
    return [
        {
            "track_seed": tracks[i // per],
            "route": 0,
            "index": i % per,
            "kind": KINDS[i % 3],
            "detail": "",
            "s": float(i),
            "passed": not f,
        }
        for i, f in enumerate(fails)
    ]


def _row(seed: int, method: str, robot: str | None, fails: list[bool], weather: str = "normal", sensor: str = "rgb"):
    o = _outcomes(fails)
    failed = sum(fails)
    return {
        "seed": seed,
        "policy_id": f"{method}/{robot or sensor}",
        "method": method,
        "sensor": sensor,
        "robot": robot,
        "weather": weather,
        "outcomes": o,
        "challenges": {"failed": failed, "total": len(fails)},
        "error_rate_pct": 100.0 * failed / len(fails),
    }


def _fails(rng: np.random.Generator, p: np.ndarray) -> list[bool]:
    return list(rng.random(len(p)) < p)


def _correlated_rows(seeds: int = 8, shift: float = -0.15, n: int = 40, seed: int = 0) -> list[dict]:
    """Two arms that share each challenge's difficulty (strong pairing), the arm easier by ``shift``."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(1, seeds + 1):
        skill = rng.normal(0, 0.2)  # a seed's training run is good or bad for both arms
        for r in ("rgb-1", "rgb-2"):
            difficulty = np.clip(rng.uniform(0.1, 0.9, n) + skill, 0, 1)
            u = rng.random(n)  # one draw per challenge for both arms: the pairing
            base = list(u < difficulty)
            arm = list(u < np.clip(difficulty + shift, 0, 1))
            rows += [_row(s, "local", r, base), _row(s, "fil-median", r, arm)]
    return rows


def test_difference_and_intervals_on_a_known_answer():
    # every seed: the arm fails 2 of 8 challenges per robot, the baseline 6 of 8: exactly -50 points
    rows = []
    for s in (1, 2, 3):
        for r in ("rgb-1", "rgb-2"):
            rows.append(_row(s, "local", r, [True] * 6 + [False] * 2))
            rows.append(_row(s, "fil-median", r, [True] * 2 + [False] * 6))
    u = paired_units(rows, "fil-median", "local", "rgb", ("normal",))
    assert u.fa.shape == (3, 2, 2)  # seeds, robots, tracks
    assert u.diff_pp == pytest.approx(-50.0)
    assert u.arm_pct == pytest.approx(25.0) and u.baseline_pct == pytest.approx(75.0)
    lo, hi = bootstrap_ci(u, samples=2000)
    assert lo < -20 and hi < 0  # every resample is negative
    assert paired_t_ci(u) == pytest.approx((-50.0, -50.0))  # no spread between seeds
    assert u.discordant == (0, 24)  # the arm never fails where the baseline passes
    c = compare(rows, "fil-median", "local", "rgb", ("normal",), "x")
    assert c["verdict"] == "helps" and c["mdd80_pp"] == 0.0


def test_paired_interval_is_narrower_than_unpaired_on_correlated_arms():
    u = paired_units(_correlated_rows(), "fil-median", "local", "rgb", ("normal",))
    p_lo, p_hi = bootstrap_ci(u, samples=4000)
    u_lo, u_hi = bootstrap_unpaired_ci(u, samples=4000)
    assert p_hi - p_lo < 0.6 * (u_hi - u_lo)
    assert p_lo < u.diff_pp < p_hi


def test_bootstrap_covers_the_true_difference_of_a_null_effect():
    rows = _correlated_rows(shift=0.0, seed=3)
    c = compare(rows, "fil-median", "local", "rgb", ("normal",), "null")
    assert c["bootstrap_ci"][0] <= 0 <= c["bootstrap_ci"][1]
    assert c["verdict"] in ("within noise", "unclear (the intervals disagree)")


def test_paired_t_interval_is_students_t_over_per_seed_differences():
    rows = _correlated_rows(seeds=5, seed=7)
    u = paired_units(rows, "fil-median", "local", "rgb", ("normal",))
    d = u.per_seed_diff()
    res = stats.ttest_1samp(d, 0.0)
    lo, hi = res.confidence_interval(0.95)
    assert paired_t_ci(u) == pytest.approx((lo, hi))


def test_mcnemar_is_the_exact_binomial_on_discordant_challenges():
    rows = [_row(1, "local", "rgb-1", [True] * 8 + [False] * 2), _row(1, "fil-median", "rgb-1", [False] * 10)]
    u = paired_units(rows, "fil-median", "local", "rgb", ("normal",))
    assert u.discordant == (0, 8)
    assert mcnemar_p(u) == pytest.approx(2 * 0.5**8)


def test_sensor_level_arm_pairs_with_every_robot_and_kind_filter_counts_only_that_kind():
    fails = [True, False, False] * 4  # obstacles (every third challenge) fail
    rows = [_row(s, "local", r, fails) for s in (1, 2) for r in ("rgb-1", "rgb-2")]
    rows += [_row(s, "guide-median", None, [False] * 12) for s in (1, 2)]
    u = paired_units(rows, "guide-median", "local", "rgb", ("normal",), kind="obstacle")
    assert u.fa.shape == (2, 2, 2) and u.n.sum() == 16
    assert u.baseline_pct == pytest.approx(100.0) and u.arm_pct == 0.0
    turns = paired_units(rows, "guide-median", "local", "rgb", ("normal",), kind="turn")
    assert turns.diff_pp == 0.0


def test_mdd_matches_the_normal_approximation_for_many_seeds_and_grows_with_few():
    sd, n = 10.0, 200
    approx = (stats.norm.ppf(0.975) + stats.norm.ppf(0.8)) * sd / math.sqrt(n)
    assert mdd(sd, n) == pytest.approx(approx, rel=0.02)
    assert mdd(sd, 3) > mdd(sd, 8) > mdd(sd, 30)
    assert mdd(sd, 1) is None
    n8 = seeds_needed(sd, mdd(sd, 8))
    assert n8 in (8, 9)  # the MDD at 8 seeds needs about 8 seeds


def test_verdict_needs_both_intervals_on_the_same_side():
    assert verdict((-5, -1), (-6, -0.5)) == "helps"
    assert verdict((1, 5), (0.5, 6)) == "hurts"
    assert verdict((-5, 1), (-6, 2)) == "within noise"
    assert verdict((-5, -1), (-6, 0.5)) == "unclear (the intervals disagree)"
    assert verdict((-5, -1), None) == "n/a (one seed)"


def test_compact_keeps_outcomes_and_refuses_evaluations_of_other_challenges():
    rows = [_row(1, "local", "rgb-1", [True, False] * 3), _row(1, "fil-median", "rgb-1", [False, True] * 3)]
    table, small = compact(rows)
    assert small[0]["passed"] == "010101" and "outcomes" not in small[0]
    assert expand(table, small[1]) == rows[1]["outcomes"]
    other = _row(1, "oracle", None, [False] * 6)
    other["outcomes"][0]["kind"] = "turn" if other["outcomes"][0]["kind"] != "turn" else "straight"
    with pytest.raises(ChallengeMismatchError, match="not be paired"):
        compact([*rows, other])
    with pytest.raises(ChallengeMismatchError):
        paired_units([rows[0], other], "oracle", "local", "rgb", ("normal",))


def test_informative_weathers_and_relative_reduction_only_where_defined():
    # the floor rule alone (no weather check): a cell counts where the arms beat never steering
    cfg = config_for("smoke", robots=(("rgb", "town"),), weathers=("normal", "fog"), weather_check=())
    rows = []
    for s in (1, 2):
        for w, loc, tr in (("normal", 6, 3), ("fog", 12, 12)):
            rows += [
                _row(s, "local", "rgb-1", [True] * loc + [False] * (12 - loc), w),
                _row(s, "fil-median", "rgb-1", [True] * tr + [False] * (12 - tr), w),
                _row(s, "straight", None, [True] * 11 + [False], w, sensor="all"),
            ]
    info = informative_weathers(cfg, rows)
    assert info["rgb"]["normal"]["informative"] and not info["rgb"]["fog"]["informative"]
    red = relative_reduction(cfg, rows)
    assert red["cells"]["rgb/normal"] == pytest.approx(0.5)
    assert red["cells"]["rgb/fog"] == pytest.approx(0.0)
    assert red["defined"] == 2


def test_with_a_weather_check_a_cell_counts_only_if_a_policy_trained_on_its_weather_cleared_it():
    cfg = config_for(
        "smoke",
        robots=(("rgb", "town"), ("depth", "rural")),
        weathers=("normal", "fog", "rain"),
        weather_check=(("rgb", "fog", 12.0), ("rgb", "rain", 25.0), ("depth", "fog", 40.0)),
    )
    rows = []
    for sensor in ("rgb", "depth"):
        for w in cfg.weathers:  # arms far below the floor everywhere: the floor rule would count every cell
            rows += [
                _row(1, "local", f"{sensor}-1", [True] * 2 + [False] * 10, w, sensor=sensor),
                _row(1, "fil-median", f"{sensor}-1", [True] * 2 + [False] * 10, w, sensor=sensor),
                _row(1, "straight", None, [True] * 12, w, sensor="all"),
            ]
    info = informative_weathers(cfg, rows)
    assert {s: [w for w, v in ws.items() if v["informative"]] for s, ws in info.items()} == {
        "rgb": ["normal", "fog", "rain"],  # 25% is at the threshold: it counts
        "depth": ["normal"],  # fog failed 40% when trained on fog; rain was never checked
    }
    assert info["depth"]["fog"]["check_pct"] == 40.0 and info["depth"]["rain"]["check_pct"] is None
    assert config_for("paper-2026-12").weather_check == ()  # the 8-seed run keeps the floor rule


def test_power_matches_simulation_even_with_two_seeds():
    from experiments.paired import _power  # noqa: PLC0415

    rng = np.random.default_rng(0)
    for delta, sd, n in ((14.2, 2.6, 2), (5.0, 8.0, 8)):
        x = rng.normal(delta, sd, (40_000, n))
        t = x.mean(1) / (x.std(1, ddof=1) / math.sqrt(n))
        simulated = float((np.abs(t) > stats.t.ppf(0.975, n - 1)).mean())
        assert _power(delta, sd, n) == pytest.approx(simulated, abs=0.01)
    assert _power(mdd(2.6, 2), 2.6, 2) == pytest.approx(0.8, abs=1e-6)


def test_a_seed_finished_in_an_earlier_part_keeps_that_parts_time():
    manifests = [{"seed": 1, "timings": {"train_total_s": 100.0}}, {"seed": 2, "timings": {"a_s": 5.0, "b_s": 6.0}}]
    parts = [
        {"seed_done_s": {"1": 9038.0}},  # stopped before seed 2 finished
        {"seed_done_s": {"1": 1.0, "2": 517.0}},  # seed 1 was found done, seed 2 finished here
    ]
    t = seed_timings(manifests, parts)
    assert t["1"] == {"train_s": 100.0, "finished_in_part_s": 9038.0}
    assert t["2"] == {"train_s": 11.0, "finished_in_part_s": 517.0}
