"""One seed of the paper's pipeline with rgb on 96x96 frames (``fine96``, as the full size has it) beside
depth and segmentation on 64x64: the robots' data and the cloud's scenes capture each sensor at its size,
and every rgb policy (local, FedAvg, oracle, guide, transferred) takes and drives with 96x96 frames."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.config import config_for
from experiments.pipeline import run_seed
from fil.dataset import ShardDataset
from fil.runtime import SteeringPolicy, policy_load
from sim.evaluate import evaluate_policy


@pytest.mark.slow
def test_a_seed_with_rgb_at_96_trains_every_policy_at_its_sensors_size(tmp_path: Path) -> None:
    cfg = config_for(
        "smoke",
        seeds=(1,),
        sensor_presets=(("rgb", "fine96"),),
        rules=("median",),
        transfers=("median", "median-all"),
        own_family=False,
        keep_data=True,
        # what is checked is every policy's input size, not its skill: the smallest data that trains each
        # (rgb's stride-1 stem at 96x96 is the slowest net of the project)
        frames=250,
        robot_tracks=1,
        scene_frames=40,
        audit_frames=20,
        epochs=1,
        oracle_epochs=1,
        guide_epochs=1,
        transfer_epochs=1,
    )
    assert cfg.frame_sizes() == (("rgb", 96),)
    manifest = run_seed(cfg, tmp_path, 1)
    root = tmp_path / "seed-1"
    for data in sorted((root / "robots").glob("*/data/*")):  # every robot's frames: the oracle pools them
        assert json.loads((data / "meta.json").read_text())["frame_sizes"] == {
            "rgb": 96,
            "depth": 64,
            "segmentation": 64,
        }
    scenes = sorted(p for p in (root / "scenes").iterdir() if (p / "meta.json").exists())
    assert scenes and all(
        ShardDataset(p, ["rgb"], require_labels=False).frame_size_of("rgb") == (96, 96) for p in scenes
    )
    assert ShardDataset(scenes[0], ["depth"], require_labels=False).frame_size_of("depth") == (64, 64)
    by_method: dict[str, set[str]] = {}
    for p in manifest["policies"]:
        model = policy_load(p["path"])
        assert model.preset.image_size == (96 if p["sensor"] == "rgb" else 64), p["id"]
        if p["sensor"] == "rgb":
            by_method.setdefault(p["method"], set()).add(model.preset.name)
    every = {"local", "fedavg", "oracle", "guide-median", "fil-median", "fil-median-all"}
    assert set(by_method) == every and all(presets == {"fine96"} for presets in by_method.values()), by_method
    rgb = next(p for p in manifest["policies"] if p["sensor"] == "rgb" and p["method"] == "local")
    res = evaluate_policy(SteeringPolicy(policy_load(rgb["path"])), "town", [101], starts=1, track_length=150.0)
    assert res.frames > 0 and res.routes == 1  # drove with a camera of its own size (a 64x64 one would fail)
