"""The robot keeps its policy's feature statistics beside the model and its upload carries them (real HTTP
to a scripted cloud): summaries of its features, never a frame."""

from __future__ import annotations

import json

import numpy as np

from fil.dataset import ShardDataset
from fil.ood import FeatureStats, feature_stats_compute
from fil.policy import policy_build
from fil.runtime import policy_load, policy_save
from robot_client.robot import Robot, RobotConfig
from sim.collect import CollectConfig, collect

from .conftest import json_reply


def _accept(seen):
    key = {k.lower(): v for k, v in seen.headers.items()}.get("idempotency-key")
    return json_reply(201, {"id": 1, "sha256": "ab" * 32, "rounds": [], "idempotency_key": key})


def _form_field(body: bytes, name: str) -> str:
    marker = f'name="{name}"'.encode()
    part = body.split(marker, 1)[1].split(b"\r\n\r\n", 1)[1]
    return part.split(b"\r\n--", 1)[0].decode()


def test_training_keeps_the_statistics_and_the_upload_carries_them(tmp_path, fake_cloud):
    cloud = fake_cloud(_accept)
    cfg = RobotConfig(
        home=tmp_path / "car",
        sensor="depth",
        family="rural",
        seeds=(3,),
        frames=300,
        epochs=1,
        server_url=cloud.url,
        token="t",
    )
    robot = Robot(cfg, log=lambda m: None)
    for folder, track in zip(robot.data_folders(), cfg.seeds, strict=True):
        collect(CollectConfig("rural", track, cfg.frames, episode_frames=100), folder, progress=False)
    robot.train()
    kept = FeatureStats.from_json(json.loads(robot.feature_stats_path("general").read_text()))
    model = policy_load(robot.model_path("general"))
    again = feature_stats_compute(model, ShardDataset(robot.data_folders(), ["depth"]), seed=cfg.seed)
    assert kept.layer == "pooled" and np.allclose(kept.mean, again.mean) and kept.threshold > 0
    robot.upload("general")
    (post,) = [s for s in cloud.requests if s.method == "POST"]
    sent = json.loads(_form_field(post.body, "feature_stats"))
    assert sent == json.loads(robot.feature_stats_path("general").read_text())
    assert len(post.body) < 2 * len(robot.model_path("general").read_bytes())  # parameters and a summary only


def test_a_robot_without_its_frames_or_statistics_uploads_without_them(tmp_path, fake_cloud):
    cloud = fake_cloud(_accept)
    cfg = RobotConfig(home=tmp_path / "car", sensor="depth", family="rural", server_url=cloud.url, token="t")
    robot = Robot(cfg, log=lambda m: None)
    policy_save(policy_build("depth", seed=1), robot.model_path("general"))
    robot.upload("general")
    (post,) = [s for s in cloud.requests if s.method == "POST"]
    assert b'name="feature_stats"' not in post.body
