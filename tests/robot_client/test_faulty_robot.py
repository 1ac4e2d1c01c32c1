"""A faulty robot (``fault``) uploads its fault over real HTTP and keeps its honest policy; the cloud is
scripted. The faults themselves are tested in tests/fil/test_faults.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from fil.errors import UnknownNameError
from fil.faults import fault_apply
from fil.policy import policy_build
from fil.runtime import policy_load, policy_save
from fil.wire import policy_decode, policy_encode
from robot_client.cli import build_parser
from robot_client.robot import Robot, RobotConfig

from .conftest import json_reply


def _accept(seen):
    key = {k.lower(): v for k, v in seen.headers.items()}.get("idempotency-key")
    return json_reply(201, {"id": 1, "sha256": "ab" * 32, "rounds": [], "idempotency_key": key})


def _robot(tmp_path, url, fault):
    cfg = RobotConfig(home=tmp_path / "car", sensor="depth", family="rural", server_url=url, token="t", fault=fault)
    robot = Robot(cfg, log=lambda m: None)
    honest = policy_build("depth", seed=3)
    policy_save(honest, robot.model_path("general"))
    (robot.home / "history" / "general.json").write_text(json.dumps({"best_val_mae": 0.031}))
    return robot, honest


@pytest.mark.parametrize("fault", ["negated", "constant", "huge"])
def test_a_faulty_robot_sends_its_fault_and_keeps_its_honest_policy(tmp_path, fake_cloud, fault):
    cloud = fake_cloud(_accept)
    robot, honest = _robot(tmp_path, cloud.url, fault)
    assert robot.upload("general") is not None
    (post,) = [s for s in cloud.requests if s.method == "POST"]
    expected = policy_encode(fault_apply(honest, fault, seed=0))
    assert expected in post.body and policy_encode(honest) not in post.body
    assert b'"val_mae": 0.031' in post.body  # it claims the honest policy's validation error
    kept = policy_load(robot.model_path("general"))
    x = torch.rand(4, 1, 64, 64)
    with torch.no_grad():
        assert np.allclose(kept.eval()(x).numpy(), honest.eval()(x).numpy())
    assert policy_decode(expected).sensor == "depth"  # a valid upload: the cloud has to contain it


def test_an_honest_robot_sends_its_policy_unchanged(tmp_path, fake_cloud):
    cloud = fake_cloud(_accept)
    robot, honest = _robot(tmp_path, cloud.url, None)
    robot.upload("general")
    assert policy_encode(honest) in cloud.requests[-1].body


def test_unknown_faults_are_refused_by_the_config_and_the_cli(tmp_path, capsys):
    with pytest.raises(UnknownNameError, match="fault"):
        RobotConfig(home=tmp_path, sensor="rgb", family="town", fault="sneaky")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--fault", "sneaky", "train"])
    assert "invalid choice" in capsys.readouterr().err
    assert build_parser().parse_args(["--fault", "targeted", "train"]).fault == "targeted"
