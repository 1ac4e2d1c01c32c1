"""A robot of a preset of another input size (fine96): its frames are collected at that size into folders of
their own, and it trains on them (driving at its size: tests/experiments/test_imitation.py, sim.evaluate)."""

from __future__ import annotations

import json

from fil.dataset import ShardDataset
from robot_client.robot import Robot, RobotConfig


def test_a_fine96_robot_collects_trains_and_drives_at_96(tmp_path):
    cfg = RobotConfig(
        home=tmp_path / "r", sensor="rgb", family="town", seeds=(3,), frames=60, preset="fine96", epochs=1
    )
    robot = Robot(cfg)
    (folder,) = robot.data_folders()
    assert folder.name == "town-3-96px" and robot.frame_size == 96
    robot.collect(progress=False)
    assert json.loads((folder / "meta.json").read_text())["frame_sizes"] == {"rgb": 96}
    assert ShardDataset(folder, ["rgb"]).frame_size_of("rgb") == (96, 96)
    res = robot.train()
    assert res.history and robot.load("general").preset.name == "fine96"
    # a fast robot of the same home has its own 64x64 folders: never the 96x96 frames its net cannot take
    fast = Robot(RobotConfig(home=tmp_path / "r", sensor="rgb", family="town", seeds=(3,), frames=60))
    assert fast.data_folders()[0].name == "town-3" and fast.frame_size == 64
