from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim.classes import CLASS_ID
from sim.evaluate import evaluate_policy
from sim.families import FAMILY_NAMES, OBSTACLE_KINDS
from sim.policies import builtin_policy


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_expert_completes_a_short_track(family):
    res = evaluate_policy("expert", family, [7], starts=2, track_length=350.0)
    d = res.to_dict()
    assert d["challenges"]["total"] >= 4
    assert d["challenges"]["failed"] == 0, d
    assert d["route_completion"] == 1.0
    assert d["collisions_per_km"] == 0.0 and d["lane_departures_per_km"] == 0.0


def test_always_left_fails_turns_and_straights():
    res = evaluate_policy(builtin_policy("always-left"), "town", [1, 2])
    assert res.counts["turn"].total >= 10 and res.counts["straight"].total >= 5
    assert res.missed_turns_pct >= 90.0
    assert res.straight_mistakes_pct >= 90.0
    assert res.to_dict()["lane_departures_per_km"] > 10


def test_straight_policy_misses_turns_but_counts_are_reported():
    res = evaluate_policy(builtin_policy("straight"), "rural", [1]).to_dict()
    assert res["missed_turns_pct"] > 50.0
    for kind in ("obstacle", "turn", "straight"):
        assert res["counts"][kind]["total"] > 0


class RoadFollower:
    """A crude image policy: steer toward the middle of the road pixels in the lower image."""

    sensor = "segmentation"
    name = "road-follower"

    def __call__(self, seg: np.ndarray) -> float:
        rows = seg[40:]
        cols = np.nonzero(np.isin(rows, [CLASS_ID["road"], CLASS_ID["lane_marking"]]))[1]
        if len(cols) == 0:
            return 0.0
        return float(np.clip((31.5 - cols.mean()) / 10.0, -1, 1))


def test_image_policy_evaluation_is_deterministic_under_weather():
    a = evaluate_policy(RoadFollower(), "highway", [2], weather="rain", severity=0.5, starts=2, track_length=400.0)
    b = evaluate_policy(RoadFollower(), "highway", [2], weather="rain", severity=0.5, starts=2, track_length=400.0)
    assert a.to_dict() == b.to_dict()
    assert a.frames > 100
    assert 0.0 <= a.route_completion <= 1.0


def test_a_policy_that_returns_nan_is_refused_with_its_name():
    class Broken:
        sensor = "depth"
        name = "broken"

        def __call__(self, obs):
            return float("nan")

    with pytest.raises(ValueError, match="'broken' returned a non-finite steering"):
        evaluate_policy(Broken(), "town", [1], starts=1, track_length=200.0)


def test_every_challenge_kind_is_recorded_with_its_outcome_on_a_real_track():
    res = evaluate_policy(builtin_policy("straight"), "neighborhood", [3], starts=2, track_length=400.0)
    d = res.to_dict()
    outs = d["outcomes"]
    assert len(outs) == d["challenges"]["total"]
    for kind in ("obstacle", "turn", "straight"):  # the counts are the outcomes, kind by kind
        mine = [o for o in outs if o["kind"] == kind]
        assert mine, kind
        assert len(mine) == d["counts"][kind]["total"]
        assert sum(not o["passed"] for o in mine) == d["counts"][kind]["failed"]
    assert {o["detail"] for o in outs if o["kind"] == "obstacle"} <= set(OBSTACLE_KINDS)
    assert {o["detail"] for o in outs if o["kind"] == "turn"} <= {"left", "right"}
    assert {o["detail"] for o in outs if o["kind"] == "straight"} == {""}
    assert {o["track_seed"] for o in outs} == {3} and {o["route"] for o in outs} == {0, 1}
    for r in (0, 1):  # ordered along each route, distances from the route's start
        route = [o for o in outs if o["route"] == r]
        assert [o["index"] for o in route] == list(range(len(route)))
        assert all(a["s"] <= b["s"] for a, b in itertools.pairwise(route))
        assert route[0]["s"] >= -15.0
    assert any(not o["passed"] for o in outs if o["kind"] == "turn")  # never steering misses turns


def test_two_policies_on_the_same_tracks_drive_the_same_challenges():
    a = evaluate_policy("expert", "suburb", [4], starts=2, track_length=300.0)
    b = evaluate_policy(builtin_policy("always-left"), "suburb", [4], starts=2, track_length=300.0)
    assert [o.key for o in a.outcomes] == [o.key for o in b.outcomes]
    assert all(o.passed for o in a.outcomes) and not all(o.passed for o in b.outcomes)


def test_many_worlds_make_one_result_keyed_by_each_worlds_track():
    from sim.evaluate import evaluate_worlds  # noqa: PLC0415

    worlds = [("draw:30010", 30010), ("draw:30011", 30011), ("town", 5)]
    res = evaluate_worlds("expert", worlds, starts=1, track_length=150.0)
    one = [evaluate_worlds("expert", [w], starts=1, track_length=150.0) for w in worlds]
    assert res.challenges.total == sum(r.challenges.total for r in one)
    assert [o.track_seed for o in res.outcomes] == [o.track_seed for r in one for o in r.outcomes]
    assert res.family == "draw:30010,draw:30011,town"
    with pytest.raises(ValueError, match="track seeds must differ"):
        evaluate_worlds("expert", [("draw:30010", 1), ("town", 1)])
