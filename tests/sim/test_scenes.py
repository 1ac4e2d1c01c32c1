"""The cloud's scene database plan: many tracks per family, a graded share of bad weather."""

import pytest

from sim.scenes import BAD_WEATHERS, plan_summary, scene_plan

FAMILIES = ("industrial", "coast", "town", "rural", "highway")


def test_one_track_in_normal_weather_is_the_database_of_old():
    plan = scene_plan(FAMILIES, 800)
    assert [(s.family, s.seed, s.weather, s.frames) for s in plan] == [
        (f, 1000 + i, "normal", 800) for i, f in enumerate(FAMILIES)
    ]
    assert plan[0].name == "industrial-1000-normal"


def test_scenes_spread_over_tracks_and_a_share_in_every_bad_weather():
    plan = scene_plan(FAMILIES, 1000, tracks=4, weather_share=0.4)
    s = plan_summary(plan)
    assert s["scenes"] == 5000 and s["tracks"] == 20
    assert s["by_family"] == dict.fromkeys(FAMILIES, 1000)
    assert s["by_weather"]["normal"] == 3000
    assert set(s["by_weather"]) == {"normal", *BAD_WEATHERS}
    assert sum(v for k, v in s["by_weather"].items() if k != "normal") == 2000
    # weathers and severities take turns: 20 weather collections over 4 weathers x 3 severities
    assert len(s["by_weather_severity"]) == 12
    assert all(
        len({(x.weather, x.severity) for x in plan if x.family == f and x.weather != "normal"}) == 4 for f in FAMILIES
    )
    # track seeds never repeat, and track 0 keeps the one-track seed
    assert len({(x.family, x.seed) for x in plan}) == 20
    assert {x.seed for x in plan if x.family == "coast"} == {1001, 11001, 21001, 31001}
    assert plan[1].name == "industrial-1000-rain-0.3"


def test_uneven_frames_are_spread_without_loss():
    plan = scene_plan(("town",), 1003, tracks=4, weather_share=0.25)
    assert sum(s.frames for s in plan) == 1003


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frames": 0}, "at least 1"),
        ({"frames": 3, "tracks": 4}, "cannot be spread"),
        ({"weather_share": 1.0}, r"weather_share must lie in \[0, 1\)"),
        ({"weather_share": 0.3, "weathers": ("normal",)}, "weather"),
        ({"weather_share": 0.3, "severities": (0.0,)}, "severities"),
    ],
)
def test_bad_plans_are_refused(kwargs, message):
    args = {"families": FAMILIES, "frames": 100, **kwargs}
    with pytest.raises(ValueError, match=message):
        scene_plan(**args)
