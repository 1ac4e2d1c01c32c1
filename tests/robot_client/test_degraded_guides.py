"""A robot never moves onto a degraded guide without being told, against a scripted cloud over real HTTP:
it refuses one (saying why and how to accept it), takes it with accept_degraded, and stops waiting for a
round that ended degraded."""

from __future__ import annotations

import hashlib

import pytest

from fil.policy import policy_build
from fil.wire import policy_encode
from robot_client.errors import GuideRefused, RoundEnded
from robot_client.robot import Robot, RobotConfig

from .conftest import json_reply

GUIDE = policy_encode(policy_build("depth", seed=3))
SHA = hashlib.sha256(GUIDE).hexdigest()
REASON = "the fused labels vary by 0.0080 across the scenes"


def _cloud(fake_cloud, degraded: bool, round_state: str = "published"):
    def script(seen):
        if seen.path.endswith("/weights/"):
            return 200, {"Content-Type": "application/octet-stream", "ETag": f'"{SHA}"'}, GUIDE
        if "/guides/depth/" in seen.path:
            return json_reply(
                200,
                {
                    "round": 4,
                    "sensor": "depth",
                    "sha256": SHA,
                    "degraded": degraded,
                    "degraded_reason": REASON if degraded else "",
                },
            )
        if seen.path.startswith("/api/v1/uploads/"):
            return json_reply(200, {"id": 9, "rounds": [4]})
        if seen.path.startswith("/api/v1/rounds/4/"):
            return json_reply(
                200,
                {
                    "id": 4,
                    "state": round_state,
                    "progress": {},
                    "error": "",
                    "degraded": degraded,
                    "degraded_reason": REASON if degraded else "",
                },
            )
        return json_reply(404, {"error": {"code": "not_found", "message": seen.path}})

    return fake_cloud(script)


def _robot(tmp_path, cloud, **kw) -> tuple[Robot, list[str]]:
    said: list[str] = []
    cfg = RobotConfig(
        home=tmp_path / "robot", sensor="depth", family="rural", server_url=cloud.url, token="fil_x.y", **kw
    )
    return Robot(cfg, log=said.append), said


def test_a_degraded_guide_is_refused_with_the_reason_and_the_way_to_accept_it(tmp_path, fake_cloud):
    robot, _ = _robot(tmp_path, _cloud(fake_cloud, degraded=True))
    with pytest.raises(GuideRefused) as info:
        robot.fetch_guide()
    msg = str(info.value)
    assert "round 4 is degraded" in msg and REASON in msg and "--accept-degraded" in msg
    assert not robot.model_path("guide").exists()  # nothing kept


def test_a_robot_told_to_accept_takes_it_and_says_so(tmp_path, fake_cloud):
    robot, said = _robot(tmp_path, _cloud(fake_cloud, degraded=True), accept_degraded=True)
    assert robot.fetch_guide() and robot.model_path("guide").read_bytes() == GUIDE
    assert any("degraded" in line and REASON in line for line in said)


def test_a_healthy_guide_is_taken_without_a_word_about_degradation(tmp_path, fake_cloud):
    robot, said = _robot(tmp_path, _cloud(fake_cloud, degraded=False))
    assert robot.fetch_guide() and not any("degraded" in line for line in said)


def test_waiting_for_a_round_that_ended_degraded_stops_with_the_reason(tmp_path, fake_cloud):
    robot, _ = _robot(tmp_path, _cloud(fake_cloud, degraded=True, round_state="degraded"))
    with pytest.raises(RoundEnded) as info:
        robot.wait_for_round(9, timeout=30, poll=0.01)
    assert "round 4 is degraded" in str(info.value) and REASON in str(info.value)
