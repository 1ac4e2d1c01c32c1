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


def _cloud(fake_cloud, script):
    """A scripted cloud that also hands out staff tokens (its first request is the client's login)."""

    def answer(seen):
        if seen.path == "/api/v1/staff/token/":
            return json_reply(201, {"token": "tok", "expires_in_s": 60})
        return script(seen)

    return fake_cloud(answer)


def test_it_authenticates_as_staff_and_sends_the_api_bodies(fake_cloud):
    def script(seen):
        if seen.path == "/api/v1/staff/token/" and seen.method == "POST":
            return json_reply(201, {"token": "tok-1", "expires_in_s": 28800})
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
    # the password once, for a staff token; every later request carries the token, never the password
    login, *calls = cloud.requests
    assert (login.method, login.path, login.headers["Authorization"]) == ("POST", "/api/v1/staff/token/", basic)
    assert all(r.headers["Authorization"] == "Staff tok-1" for r in calls)
    assert json.loads(calls[1].body) == {"rule": "median", "epochs": 2}  # left out: the cloud decides
    assert [r.method for r in calls[2:]] == ["POST", "DELETE"]
    with pytest.raises(CloudError, match="no such thing") as info:
        staff.round_get(99)
    assert info.value.status == 404


def test_an_expired_staff_token_is_fetched_again_once_and_a_cloud_without_them_gets_basic(fake_cloud):
    logins = []

    def script(seen):
        if seen.path == "/api/v1/staff/token/":
            logins.append(seen.headers["Authorization"])
            return json_reply(201, {"token": f"tok-{len(logins)}", "expires_in_s": 1})
        if seen.headers.get("Authorization") == "Staff tok-1":  # the first token has expired
            return json_reply(401, {"error": {"code": "not_authenticated", "message": "expired staff token"}})
        return json_reply(200, {"id": 5, "state": "published"})

    cloud = fake_cloud(script)
    assert _client(cloud).round_get(5)["id"] == 5
    assert [(r.path, r.headers["Authorization"]) for r in cloud.requests][1:] == [
        ("/api/v1/rounds/5/", "Staff tok-1"),
        ("/api/v1/staff/token/", logins[1]),
        ("/api/v1/rounds/5/", "Staff tok-2"),
    ]
    assert len(logins) == 2 and logins[0].startswith("Basic ")

    def old_cloud(seen):  # no staff tokens: a 404 for the endpoint, Basic for everything after it
        if seen.path == "/api/v1/staff/token/":
            return json_reply(404, {"error": {"code": "not_found", "message": "no such endpoint"}})
        return json_reply(200, {"id": 5, "state": "published"})

    cloud = fake_cloud(old_cloud)
    staff = _client(cloud)
    staff.round_get(5)
    staff.round_get(5)
    basic = "Basic " + base64.b64encode(b"operator:s3cret").decode()
    assert [r.path for r in cloud.requests] == ["/api/v1/staff/token/", "/api/v1/rounds/5/", "/api/v1/rounds/5/"]
    assert all(r.headers["Authorization"] == basic for r in cloud.requests)

    def refusing(seen):  # wrong password: the 401 of the token endpoint is the error, not a loop
        return json_reply(401, {"error": {"code": "authentication_failed", "message": "invalid username/password"}})

    cloud = fake_cloud(refusing)
    with pytest.raises(CloudError, match="invalid username/password") as info:
        _client(cloud).round_get(5)
    assert info.value.status == 401 and len(cloud.requests) == 1


def test_lists_follow_every_page(fake_cloud):
    def script(seen):
        if "offset=2" in seen.path:
            return json_reply(200, {"count": 3, "next": None, "results": [{"id": 1}]})
        nxt = "http://testserver/api/v1/uploads/?limit=2&offset=2"
        return json_reply(200, {"count": 3, "next": nxt, "results": [{"id": 3}, {"id": 2}]})

    cloud = _cloud(fake_cloud, script)
    assert [u["id"] for u in _client(cloud).uploads(limit=2)] == [3, 2, 1]
    assert cloud.requests[2].path == "/api/v1/uploads/?limit=2&offset=2"  # the cloud's next, on our host


def test_round_wait_reports_each_change_and_returns_the_ended_round(fake_cloud):
    states = iter(["pending", "labelling", "labelling", "training", "published"])

    def script(seen):
        state = next(states)
        return json_reply(200, {"id": 5, "state": state, "progress": {"stage": state, "fraction": 0.5}})

    lines: list[str] = []
    r = _client(_cloud(fake_cloud, script)).round_wait(5, poll=0.01, on_change=lines.append)
    assert r["state"] == "published"
    assert [line.split(",")[0] for line in lines] == [
        "round 5: pending",
        "round 5: labelling",
        "round 5: training",
        "round 5: published",
    ]


def test_round_wait_gives_up_as_pending(fake_cloud):
    cloud = _cloud(fake_cloud, lambda seen: json_reply(200, {"id": 5, "state": "labelling", "progress": {}}))
    with pytest.raises(Pending, match="round 5 has not ended"):
        _client(cloud).round_wait(5, timeout=0.05, poll=0.01)


def test_round_wait_stops_when_its_check_raises(fake_cloud):
    # the demo's check: the cloud's worker has died, so the round would wait out its whole timeout
    cloud = _cloud(fake_cloud, lambda seen: json_reply(200, {"id": 5, "state": "pending", "progress": {}}))
    calls = []

    def check() -> None:
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("the worker process died (exit 1)")

    with pytest.raises(RuntimeError, match="worker process died"):
        _client(cloud).round_wait(5, timeout=60, poll=0.01, check=check)
    polls = [r for r in cloud.requests if r.path.endswith("/rounds/5/")]
    assert len(polls) == 2  # two polls, then the check ended the wait before a third
