"""The cloud's scene database command: graded weather, many tracks, unseen families refused."""

import pytest
from django.core.management import CommandError, call_command

from cloud_server.federation.models import SceneCollection


@pytest.mark.django_db
def test_collect_scenes_builds_a_graded_weather_database_and_refuses_unseen_families(settings, tmp_path):
    settings.FIL_SCENE_DIR = tmp_path / "scenes"
    call_command(
        "collect_scenes",
        "--families",
        "industrial",
        "--frames",
        "60",
        "--tracks",
        "2",
        "--weather-share",
        "0.5",
        "--weathers",
        "fog,rain",
        "--severities",
        "0.3",
    )
    rows = list(SceneCollection.objects.order_by("name").values_list("name", "weather", "severity", "frames"))
    assert rows == [
        ("industrial-1000-fog-0.3", "fog", 0.3, 15),
        ("industrial-1000-normal", "normal", 0.0, 15),
        ("industrial-11000-normal", "normal", 0.0, 15),
        ("industrial-11000-rain-0.3", "rain", 0.3, 15),
    ]
    for bad, message in (
        (["--families", "neighborhood"], "held-out"),
        (["--families", "suburb"], "validation"),
        (["--weather-share", "1.5"], "weather_share"),
    ):
        with pytest.raises(CommandError, match=message):
            call_command("collect_scenes", "--frames", "10", *bad)


@pytest.mark.django_db
def test_collect_scenes_takes_cloud_draws_and_refuses_unseen_ranges(settings, tmp_path):
    """A world drawn from the prior is a family like any other; draws of the validation, test and reserve
    ranges are refused with the range named, and nothing of a refused call is stored."""
    settings.FIL_SCENE_DIR = tmp_path / "scenes"
    call_command("collect_scenes", "--families", "draw:20001", "--frames", "20")
    (row,) = SceneCollection.objects.values_list("name", "family", "frames")
    assert row == ("draw-20001-1000-normal", "draw:20001", 20)
    for bad, message in (
        ("draw:30001", "validation range"),
        ("draw:40001", "test range"),
        ("draw:1000001", "reserve range"),
        ("draw:x", "draw:<seed>"),
    ):
        with pytest.raises(CommandError, match=message):
            call_command("collect_scenes", "--frames", "10", "--families", f"draw:20002,{bad}")
    assert SceneCollection.objects.count() == 1
    assert sorted(p.name for p in (tmp_path / "scenes").iterdir()) == ["draw-20001-1000-normal"]
