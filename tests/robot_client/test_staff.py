"""The staff client against a scripted cloud over real HTTP: what it sends, how it pages, waits and fails.
(tests/integration drives a real cloud through it.)"""

from __future__ import annotations

import base64
import json

import pytest

from robot_client.errors import Pending
from robot_client.http import CloudError
from robot_client.staff import StaffClient

from .conftest import json_reply


def _client(cloud) -> StaffClient:
    return StaffClient(cloud.url, ("operator", "s3cret"), retries=0)


def test_it_authenticates_as_staff_and_sends_the_api_bodies(fake_cloud):
    def script(seen):
        if seen.path == "/api/v1/robots/" and seen.method == "POST":
            return json_reply(201, {"id": 3, **json.loads(seen.body), "token": "fil_3.abc"})
        if seen.path == "/api/v1/rounds/" and seen.method == "POST":
            return json_reply(201, {"id": 8, **json.loads(seen.body)})
        if seen.path == "/api/v1/robots/3/token/":
            return (204, {}, b"") if seen.method == "DELETE" else json_reply(201, {"token": "fil_3.new"})
        return json_reply(404, {"error": {"code": "not_found", "message": "no such thing"}})

    cloud = fake_cloud(script)
    staff = _client(cloud)
    assert staff.robot_create("car-1", "rgb") == {"id": 3, "name": "car-1", "sensor": "rgb", "token": "fil_3.abc"}
    assert staff.round_start(rule="median", epochs=2, uploads=None) == {"id": 8, "rule": "median", "epochs": 2}
    assert staff.robot_token_rotate(3)["token"] == "fil_3.new"
    staff.robot_token_revoke(3)
    basic = "Basic " + base64.b64encode(b"operator:s3cret").decode()
    assert all(r.headers["Authorization"] == basic for r in cloud.requests)
    assert json.loads(cloud.requests[1].body) == {"rule": "median", "epochs": 2}  # left out: the cloud decides
    assert [r.method for r in cloud.requests[2:]] == ["POST", "DELETE"]
    with pytest.raises(CloudError, match="no such thing") as info:
        staff.round_get(99)
    assert info.value.status == 404


def test_lists_follow_every_page(fake_cloud):
    def script(seen):
        if "offset=2" in seen.path:
            return json_reply(200, {"count": 3, "next": None, "results": [{"id": 1}]})
        nxt = "http://testserver/api/v1/uploads/?limit=2&offset=2"
        return json_reply(200, {"count": 3, "next": nxt, "results": [{"id": 3}, {"id": 2}]})

    cloud = fake_cloud(script)
    assert [u["id"] for u in _client(cloud).uploads(limit=2)] == [3, 2, 1]
    assert cloud.requests[1].path == "/api/v1/uploads/?limit=2&offset=2"  # the cloud's next, on our host


def test_round_wait_reports_each_change_and_returns_the_ended_round(fake_cloud):
    states = iter(["pending", "labelling", "labelling", "training", "published"])

    def script(seen):
        state = next(states)
        return json_reply(200, {"id": 5, "state": state, "progress": {"stage": state, "fraction": 0.5}})

    lines: list[str] = []
    r = _client(fake_cloud(script)).round_wait(5, poll=0.01, on_change=lines.append)
    assert r["state"] == "published"
    assert [line.split(",")[0] for line in lines] == [
        "round 5: pending",
        "round 5: labelling",
        "round 5: training",
        "round 5: published",
    ]


def test_round_wait_gives_up_as_pending(fake_cloud):
    cloud = fake_cloud(lambda seen: json_reply(200, {"id": 5, "state": "labelling", "progress": {}}))
    with pytest.raises(Pending, match="round 5 has not ended"):
        _client(cloud).round_wait(5, timeout=0.05, poll=0.01)
