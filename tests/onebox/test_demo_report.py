"""The demo's gap-closure figure on made-up evaluations: its point, its interval, no headroom, mismatches."""

from __future__ import annotations

import pytest

from onebox.demo_report import closure_lines, gap_closure


def _eval(fails: list[bool], policy: str = "general") -> dict:
    outcomes = [
        {"track_seed": 101, "route": i // 10, "index": i % 10, "kind": "turn", "detail": "left", "passed": not f}
        for i, f in enumerate(fails)
    ]
    return {"policy": policy, "weather": "normal", "outcomes": outcomes}


def test_gap_closure_is_the_share_of_the_gap_closed_paired_on_the_same_challenges():
    local = _eval([True] * 20 + [False] * 20)  # 50% failed
    arm = _eval([True] * 8 + [False] * 32)  # 20%
    oracle = _eval([True] * 4 + [False] * 36)  # 10%: the arm closes (50 - 20) / (50 - 10) = 75%
    c = gap_closure(local, arm, oracle)
    assert (c["local_pct"], c["arm_pct"], c["oracle_pct"], c["challenges"]) == (50.0, 20.0, 10.0, 40)
    assert c["closure"] == pytest.approx(0.75)
    lo, hi = c["bootstrap_ci"]
    assert lo < 0.75 < hi and hi - lo < 1.0
    assert gap_closure(local, arm, oracle) == c  # seeded: the same figures every time
    same = gap_closure(local, local, oracle)
    assert same["closure"] == 0.0 and same["bootstrap_ci"] == [0.0, 0.0]


def test_no_headroom_gives_no_ratio_and_other_challenges_are_refused():
    local = _eval([True] * 4 + [False] * 36)
    oracle = _eval([True] * 10 + [False] * 30)  # the label oracle fails more than local
    c = gap_closure(local, _eval([False] * 40), oracle)
    assert c["closure"] is None and c["bootstrap_ci"] is None and c["gap_pp"] == -15.0
    robots = [{"name": "depth-1", "sensor": "depth"}]
    (line,) = closure_lines(robots, {"depth-1": {"guide": c, "transferred": c}})
    assert "no gap to close" in line and "local fails 10.0%" in line
    with pytest.raises(ValueError, match="same challenges"):
        gap_closure(local, _eval([False] * 39), oracle)
