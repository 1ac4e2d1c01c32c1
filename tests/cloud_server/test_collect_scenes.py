"""The cloud's scene database command: graded weather, many tracks, unseen families refused."""

import json

import numpy as np
import pytest
from django.core.management import CommandError, call_command

from cloud_server.federation.models import SceneCollection
from fil.dataset import ShardDataset
from fil.runtime import policy_load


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


@pytest.mark.django_db
def test_the_label_oracle_trains_on_expert_labels_only_where_the_database_has_them(settings, tmp_path):
    """``collect_scenes --expert-labels --stride`` keeps the expert's steering with every scene; the label
    oracle trains one policy a sensor on it, the way a round's guides train, and writes it with its record.
    A database captured without labels is refused with the collections named, and nothing is written."""
    settings.FIL_SCENE_DIR = tmp_path / "scenes"
    settings.FIL_GUIDE_EPOCHS = 1
    call_command("collect_scenes", "--families", "draw:20003", "--frames", "40", "--stride", "3", "--expert-labels")
    (folder,) = SceneCollection.objects.values_list("folder", flat=True)
    assert json.loads((tmp_path / "scenes" / "draw-20003-1000-normal" / "meta.json").read_text())["labelled"]
    labels = ShardDataset([folder], ["depth"]).all().labels()
    assert labels.shape == (40,) and np.abs(labels).max() > 0.0
    out = tmp_path / "oracle"
    call_command("label_oracle", "--out", str(out), "--sensors", "depth")
    record = json.loads((out / "label-oracle-depth.json").read_text())
    assert record["scenes"] == 40 and record["epochs"] == 1 and record["round"] is None
    assert "val_mae_to_expert" in record["metrics"] and [h["epoch"] for h in record["history"]["history"]] == [0, 1]
    assert record["metrics"]["sampling"]["scenes"] == 40  # the obstacle scenes repeated, as a round's guides
    assert policy_load(out / "label-oracle-depth.safetensors").sensor == "depth"

    with pytest.raises(CommandError, match="stride"):
        call_command("collect_scenes", "--families", "draw:20004", "--frames", "10", "--stride", "0")
    call_command("collect_scenes", "--families", "draw:20004", "--frames", "10")  # without the labels
    refused = tmp_path / "refused"
    with pytest.raises(CommandError, match=r"1 of 2 scene collections have no expert labels \(draw-20004-1000-normal"):
        call_command("label_oracle", "--out", str(refused), "--sensors", "depth")
    assert not refused.exists()
    with pytest.raises(CommandError, match="unknown sensor 'lidar'"):
        call_command("label_oracle", "--out", str(refused), "--sensors", "lidar")
    with pytest.raises(CommandError, match="no fusion round 7"):
        call_command("label_oracle", "--out", str(refused), "--round", "7")
