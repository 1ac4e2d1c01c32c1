from __future__ import annotations

import json

import numpy as np
import pytest
from safetensors.numpy import load_file

from sim.collect import CollectConfig, collect
from sim.errors import UnknownNameError


def _load(path):
    shards = [load_file(str(path / n)) for n in json.loads((path / "meta.json").read_text())["shards"]]
    return {k: np.concatenate([s[k] for s in shards]) for k in shards[0]}


def test_collect_writes_labelled_shards(tmp_path):
    stats = collect(CollectConfig("town", 3, 700, shard_frames=300, episode_frames=250), tmp_path, progress=False)
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert stats.frames == 700 and meta["stats"]["frames"] == 700 and len(meta["shards"]) == 3
    data = _load(tmp_path)
    assert data["rgb"].shape == (700, 64, 64, 3) and data["rgb"].dtype == np.uint8
    assert data["depth"].shape == (700, 64, 64) and data["segmentation"].shape == (700, 64, 64)
    assert np.all(np.abs(data["steering"]) <= 1.0)
    assert len(np.unique(data["episode"])) >= 3
    # the expert steers both ways, and DART noise puts the car in states that need correcting
    assert (data["steering"] > 0.1).any() and (data["steering"] < -0.1).any()


def test_expert_failures_drop_the_frames_before_them(tmp_path):
    cfg = CollectConfig("town", 1, 400, dart_sigma=1.5, hold=(8, 12), episode_frames=200, drop_window=10)
    stats = collect(cfg, tmp_path, progress=False)
    assert stats.expert_failures >= 1
    assert stats.dropped > 0 and stats.dropped <= cfg.drop_window * stats.expert_failures
    assert stats.frames == 400


def test_unlabeled_scenes_have_no_labels_and_only_asked_sensors(tmp_path):
    collect(CollectConfig("coast", 1, 50, sensors=("rgb", "depth"), unlabeled=True), tmp_path, progress=False)
    data = _load(tmp_path)
    assert "steering" not in data and "segmentation" not in data
    assert set(data) == {"rgb", "depth", "episode"}


def test_bad_names_in_config():
    with pytest.raises(UnknownNameError, match="rgb, depth, segmentation"):
        CollectConfig("town", 1, 10, sensors=("lidar",))
    with pytest.raises(UnknownNameError, match="town"):
        CollectConfig("moon", 1, 10)
    with pytest.raises(UnknownNameError, match="fog"):
        CollectConfig("town", 1, 10, weather="hail")
    with pytest.raises(ValueError, match="frames must be at least 1"):
        CollectConfig("town", 1, 0)


def test_labelled_frames_carry_the_lane_keeping_steering(tmp_path):
    """``lane_steering`` is what the expert would do without swerving: the same as its label away from
    obstacles, different where it swerves (what a ``targeted`` attacker trains on, fil.faults)."""
    collect(CollectConfig("town", 10, 600, sensors=("rgb",)), tmp_path, progress=False)
    data = _load(tmp_path)
    lane, steer = data["lane_steering"], data["steering"]
    assert lane.shape == steer.shape and lane.dtype == np.float32 and np.all(np.abs(lane) <= 1.0)
    differs = np.abs(lane - steer) > 0.02
    assert 0.0 < differs.mean() < 0.5  # it swerves on some frames, not most
    assert np.allclose(lane[~differs], steer[~differs], atol=0.02)


def test_sizes_capture_a_sensor_at_its_own_size_from_the_same_poses(tmp_path):
    """rgb at 96x96 beside depth and segmentation at 64x64 (one render a size, the same pose): the 64x64
    views, labels and episodes are those of a one-size collection, even in weather, and meta.json says so."""
    sized = collect(CollectConfig("town", 4, 40, weather="fog", sizes=(("rgb", 96),)), tmp_path / "a", progress=False)
    plain = collect(CollectConfig("town", 4, 40, weather="fog"), tmp_path / "b", progress=False)
    assert sized.frames == plain.frames == 40
    a, b = (
        load_file(str(tmp_path / "a" / "shard_00000.safetensors")),
        load_file(str(tmp_path / "b" / "shard_00000.safetensors")),
    )
    assert a["rgb"].shape == (40, 96, 96, 3) and b["rgb"].shape == (40, 64, 64, 3)
    for k in ("depth", "segmentation", "steering", "episode"):
        assert np.array_equal(a[k], b[k]), k
    meta = json.loads((tmp_path / "a" / "meta.json").read_text())
    assert meta["frame_sizes"] == {"rgb": 96, "depth": 64, "segmentation": 64}
    assert meta["config"]["sizes"] == [["rgb", 96]]
    only = collect(CollectConfig("town", 4, 10, sensors=("rgb",), sizes=(("rgb", 96),)), tmp_path / "c", progress=False)
    assert only.frames == 10 and json.loads((tmp_path / "c" / "meta.json").read_text())["frame_sizes"] == {"rgb": 96}
    for bad, named in (
        ((("rgb", 7),), "whole number of pixels"),
        ((("rgb", 96), ("rgb", 64)), "twice"),
        ((("lidar", 64),), "lidar"),
    ):
        with pytest.raises((ValueError, UnknownNameError), match=named):
            CollectConfig("town", 1, 10, sizes=bad)


def test_stride_captures_every_kth_step_of_the_same_drive(tmp_path):
    # the car drives (and is perturbed) every step either way: with stride 3, the k-th frame is the one a
    # stride-1 collection captured at step 3k, so the same number of scenes covers three times the road
    collect(CollectConfig("town", 4, 90, episode_frames=90), tmp_path / "every", progress=False)
    collect(CollectConfig("town", 4, 30, episode_frames=30, stride=3), tmp_path / "third", progress=False)
    every, third = _load(tmp_path / "every"), _load(tmp_path / "third")
    assert len(third["rgb"]) == 30
    np.testing.assert_array_equal(third["rgb"], every["rgb"][::3])
    np.testing.assert_array_equal(third["steering"], every["steering"][::3])
    with pytest.raises(ValueError, match="stride"):
        CollectConfig("town", 4, 30, stride=0)
