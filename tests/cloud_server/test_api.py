"""Rounds, guides, robots, health and the schema over the REST API."""

from __future__ import annotations

import pytest

from cloud_server.federation.models import FusionRound
from cloud_server.federation.rounds import round_start
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_guide_run, round_label_run
from cloud_server.robots.models import Robot
from fil.wire import policy_decode

from .conftest import client_for, model_bytes


@pytest.fixture
def published(robots, scenes):
    for i, s in enumerate(("rgb", "depth")):
        upload_create(robot=robots[s][0], data=model_bytes(s, i), sensor=s, preset="fast")
    r = round_start(epochs=1, sensors=["rgb", "depth"])
    round_label_run(r.id)
    for s in r.sensors:
        round_guide_run(r.id, s)
    return r


def _error(resp, status: int, code: str) -> dict:
    assert resp.status_code == status, resp.content
    body = resp.json()["error"]
    assert body["code"] == code, body
    return body


def test_rounds_list_and_detail(published, robots):
    c = client_for(robots["rgb"][1])
    listed = c.get("/api/v1/rounds/").json()["results"]
    assert [r["id"] for r in listed] == [published.id] and listed[0]["state"] == "published"
    d = c.get(f"/api/v1/rounds/{published.id}/").json()
    assert [p["robot"] for p in d["participants"]] == ["rgb-robot"] and d["participant_count"] == 2  # own only
    assert {g["sensor"] for g in d["guides"]} == {"rgb", "depth"}
    assert d["stats"]["scenes"] == 160 and d["progress"]["stage"] == "published"
    _error(c.get("/api/v1/rounds/999/"), 404, "not_found")


def test_a_robot_sees_only_its_own_part_of_a_round_and_staff_see_everything(published, robots, staff_client):
    d = client_for(robots["segmentation"][1]).get(f"/api/v1/rounds/{published.id}/").json()
    text = str(d)
    assert d["participants"] == [] and d["participant_count"] == 2  # did not take part; the others unnamed
    assert "depth-robot" not in text and "rgb-robot" not in text and "scene_folders" not in text
    assert "/" not in str(d["stats"])  # no server path
    assert "models" not in d["stats"] and "model_mae" not in text and d["requested_by"] is None
    assert {"label", "spread", "scenes"} <= set(d["stats"])
    staff = staff_client.get(f"/api/v1/rounds/{published.id}/").json()
    assert {p["robot"] for p in staff["participants"]} == {"rgb-robot", "depth-robot"}
    assert staff["stats"]["scene_folders"] and staff["stats"]["models"]


def test_staff_start_offline_rounds_robots_cannot(robots, scenes, staff_client, django_capture_on_commit_callbacks):
    upload_create(robot=robots["rgb"][0], data=model_bytes("rgb"), sensor="rgb", preset="fast")
    _error(client_for(robots["rgb"][1]).post("/api/v1/rounds/", {}, format="json"), 403, "permission_denied")
    with django_capture_on_commit_callbacks() as queued:
        resp = staff_client.post(
            "/api/v1/rounds/", {"rule": "trimmed_mean", "epochs": 3, "sensors": ["depth"]}, format="json"
        )
    assert resp.status_code == 201, resp.content
    body = resp.json()
    assert (body["rule"], body["epochs"], body["sensors"], body["state"]) == ("trimmed_mean", 3, ["depth"], "pending")
    assert len(queued) == 1
    body = _error(staff_client.post("/api/v1/rounds/", {"rule": "max"}, format="json"), 400, "invalid")
    assert "rule" in body["fields"]


def test_starting_a_round_without_uploads_is_409(db, scenes, staff_client):
    body = _error(staff_client.post("/api/v1/rounds/", {}, format="json"), 409, "no_participants")
    assert "nothing to fuse" in body["message"]


def test_latest_guide_and_its_weights_with_etag(published, robots):
    c = client_for(robots["depth"][1])
    meta = c.get("/api/v1/guides/depth/").json()
    assert meta["round"] == published.id and meta["sensor"] == "depth" and len(meta["sha256"]) == 64
    assert meta["history"]["history"][0]["epoch"] == 0
    resp = c.get("/api/v1/guides/depth/weights/")
    assert resp.status_code == 200 and resp["ETag"] == f'"{meta["sha256"]}"'
    data = b"".join(resp.streaming_content)
    assert policy_decode(data, expected_sensor="depth").sha256 == meta["sha256"]
    again = c.get("/api/v1/guides/depth/weights/", HTTP_IF_NONE_MATCH=f'"{meta["sha256"]}"')
    assert again.status_code == 304 and not again.content
    older = c.get(f"/api/v1/rounds/{published.id}/guides/depth/weights/")
    assert older.status_code == 200 and older["X-Fil-Round"] == str(published.id)


def test_guides_that_do_not_exist_are_404(db, robots):
    c = client_for(robots["rgb"][1])
    body = _error(c.get("/api/v1/guides/rgb/"), 404, "not_found")
    assert "no rgb guide published yet" in body["message"]
    _error(c.get("/api/v1/guides/lidar/weights/"), 404, "not_found")
    _error(client_for(None).get("/api/v1/guides/rgb/"), 401, "not_authenticated")


def test_robot_me_and_staff_robot_management(robots, staff_client):
    me = client_for(robots["depth"][1]).get("/api/v1/robots/me/").json()
    assert me["name"] == "depth-robot" and me["sensor"] == "depth"
    _error(client_for(robots["depth"][1]).get("/api/v1/robots/"), 403, "permission_denied")
    created = staff_client.post("/api/v1/robots/", {"name": "r9", "sensor": "rgb"}, format="json")
    assert created.status_code == 201 and created.json()["token"].startswith("fil_")
    token = created.json()["token"]
    assert client_for(token).get("/api/v1/robots/me/").json()["name"] == "r9"
    rid = created.json()["id"]
    new = staff_client.post(f"/api/v1/robots/{rid}/token/").json()["token"]
    _error(client_for(token).get("/api/v1/robots/me/"), 401, "authentication_failed")  # the old one is revoked
    assert client_for(new).get("/api/v1/robots/me/").status_code == 200
    staff_client.patch(f"/api/v1/robots/{rid}/", {"active": False}, format="json")
    assert not Robot.objects.get(pk=rid).active
    _error(client_for(new).get("/api/v1/robots/me/"), 401, "authentication_failed")
    _error(staff_client.post("/api/v1/robots/", {"name": "r10", "sensor": "sonar"}, format="json"), 400, "invalid")


def test_tokens_are_stored_only_as_hashes(robots):
    robot, token = robots["rgb"]
    row = robot.tokens.get()
    assert token not in (row.key_hash, row.prefix) and len(row.key_hash) == 64


def test_health_reports_each_part_and_details_only_to_staff(db, staff_client, robots):
    resp = client_for(None).get("/api/v1/health/")
    body = resp.json()
    assert body["database"] == {"ok": True}  # no vendor, transport or worker host name without credentials
    assert body["worker"] == {"ok": False} and resp.status_code == 503  # no worker runs in unit tests
    assert set(body) == {"ok", "database", "broker", "worker"}
    assert client_for(robots["rgb"][1]).get("/api/v1/health/").json()["database"] == {"ok": True}
    assert client_for("not-a-token").get("/api/v1/health/").status_code == 503  # bad credentials: no 401 here
    staff = staff_client.get("/api/v1/health/").json()
    assert staff["database"]["vendor"] == "sqlite" and "alive" in staff["worker"]


def test_a_worker_that_beats_but_does_not_consume_is_reported_down(db, staff_client):
    from datetime import timedelta  # noqa: PLC0415

    from django.utils import timezone  # noqa: PLC0415

    from cloud_server.robots.heartbeat import consumed, heartbeat_write  # noqa: PLC0415
    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415

    heartbeat_write("w1@host")  # its heartbeat thread runs, but it has taken no message
    worker = staff_client.get("/api/v1/health/").json()["worker"]
    assert worker["alive"] == ["w1@host"] and worker["consuming"] == [] and not worker["ok"]
    consumed("w1@host")  # it took its ping
    resp = staff_client.get("/api/v1/health/")
    assert resp.json()["worker"]["consuming"] == ["w1@host"] and resp.json()["worker"]["ok"]
    old = timezone.now() - timedelta(seconds=120)
    WorkerHeartbeat.objects.filter(hostname="w1@host").update(consumed_at=old)  # a minute with no message...
    assert not staff_client.get("/api/v1/health/").json()["worker"]["ok"]
    heartbeat_write("w1@host", busy=True)  # ...is fine while it runs a long task (it consumed that one)
    assert staff_client.get("/api/v1/health/").json()["worker"]["ok"]


def test_schema_describes_every_endpoint_and_its_auth(client):
    resp = client.get("/api/v1/schema/", HTTP_ACCEPT="application/vnd.oai.openapi+json")
    assert resp.status_code == 200
    schema = resp.json()
    paths = schema["paths"]
    for p in (
        "/api/v1/uploads/",
        "/api/v1/rounds/",
        "/api/v1/guides/{sensor}/weights/",
        "/api/v1/robots/me/",
        "/api/v1/health/",
    ):
        assert p in paths, p
    upload = paths["/api/v1/uploads/"]["post"]
    assert {"400", "401", "403", "409", "413", "415"} <= set(upload["responses"])
    assert "multipart/form-data" in upload["requestBody"]["content"]
    assert schema["components"]["securitySchemes"]["robotToken"]["scheme"] == "bearer"
    docs = client.get("/api/v1/docs/")
    assert docs.status_code == 200 and b"swagger" in docs.content.lower()


def test_staff_rerun_a_failed_round_over_the_api(robots, scenes, staff_client, django_capture_on_commit_callbacks):
    from cloud_server.federation.rounds import round_fail  # noqa: PLC0415

    upload_create(robot=robots["rgb"][0], data=model_bytes("rgb"), sensor="rgb", preset="fast")
    r = round_start(epochs=1)
    _error(staff_client.post(f"/api/v1/rounds/{r.id}/rerun/"), 409, "round_conflict")  # pending, not failed
    round_fail(r.id, "round_label failed: RuntimeError: boom")
    assert staff_client.get(f"/api/v1/rounds/{r.id}/").json()["error"].endswith("boom")
    robot_view = client_for(robots["rgb"][1]).get(f"/api/v1/rounds/{r.id}/").json()
    assert robot_view["error"] == "the round failed; an operator can see why"  # no exception text
    with django_capture_on_commit_callbacks() as queued:
        resp = staff_client.post(f"/api/v1/rounds/{r.id}/rerun/")
    assert resp.status_code == 202 and resp.json()["state"] == "pending" and len(queued) == 1
    _error(client_for(robots["rgb"][1]).post(f"/api/v1/rounds/{r.id}/rerun/"), 403, "permission_denied")
    _error(staff_client.post("/api/v1/rounds/9999/rerun/"), 404, "not_found")


def test_staff_give_a_sensors_guide_its_own_preset_and_bad_names_are_refused(
    robots, scenes, staff_client, django_capture_on_commit_callbacks
):
    upload_create(robot=robots["rgb"][0], data=model_bytes("rgb"), sensor="rgb", preset="fast")
    with django_capture_on_commit_callbacks():
        resp = staff_client.post("/api/v1/rounds/", {"sensor_presets": {"rgb": "fine"}}, format="json")
    assert resp.status_code == 201, resp.content
    assert resp.json()["sensor_presets"] == {"rgb": "fine"} and resp.json()["preset"] == "fast"
    for bad, named in (({"lidar": "fine"}, "lidar"), ({"rgb": "huge"}, "not one of")):
        body = _error(staff_client.post("/api/v1/rounds/", {"sensor_presets": bad}, format="json"), 400, "invalid")
        assert named in str(body["fields"]["sensor_presets"])
    assert FusionRound.objects.count() == 1  # nothing of a refused request is stored


def test_a_robot_does_not_see_which_worker_hosts_labelled_a_rounds_chunks():
    from cloud_server.api.serializers import _robot_stats  # noqa: PLC0415

    stats = {"scenes": 2048, "timings": {"labelling_s": 9.5, "chunks": 2, "chunks_by": {"worker@a1b2": 2}}}
    assert _robot_stats(stats)["timings"] == {"labelling_s": 9.5, "chunks": 2}
    assert stats["timings"]["chunks_by"] == {"worker@a1b2": 2}  # the operator's copy is untouched


def test_a_staff_password_buys_a_staff_token_that_expires_and_dies_with_a_new_password(
    db, robots, django_user_model, settings
):
    """``POST staff/token/`` (Basic, staff only) gives ``Authorization: Staff <token>``, checked by an HMAC
    instead of the password hasher; a tampered, expired or outdated token is a 401 naming the way out."""
    import base64  # noqa: PLC0415

    from rest_framework.test import APIClient  # noqa: PLC0415

    from cloud_server.api import staff_auth  # noqa: PLC0415

    settings.PASSWORD_HASHERS = ["django.contrib.auth.hashers.MD5PasswordHasher"]  # tokens, not hashing, here
    op = django_user_model.objects.create_user("op", password="pw", is_staff=True)
    django_user_model.objects.create_user("visitor", password="pw", is_staff=False)

    def basic(user: str, pw: str) -> APIClient:
        c = APIClient()
        c.credentials(HTTP_AUTHORIZATION="Basic " + base64.b64encode(f"{user}:{pw}".encode()).decode())
        return c

    resp = basic("op", "pw").post("/api/v1/staff/token/")
    assert resp.status_code == 201, resp.content
    body = resp.json()
    assert body["expires_in_s"] == staff_auth.STAFF_TOKEN_MAX_AGE_S and "pw" not in body["token"]
    staff = APIClient()
    staff.credentials(HTTP_AUTHORIZATION=f"Staff {body['token']}")
    assert staff.get("/api/v1/robots/").status_code == 200  # a staff-only endpoint
    assert "vendor" in staff.get("/api/v1/health/").json()["database"]  # the details only staff see
    # the token cannot renew itself, nor can a robot or a non-staff user get one
    assert staff.post("/api/v1/staff/token/").status_code in (401, 403)
    assert basic("visitor", "pw").post("/api/v1/staff/token/").status_code == 403
    assert basic("op", "wrong").post("/api/v1/staff/token/").status_code == 401
    _error(client_for(robots["rgb"][1]).post("/api/v1/staff/token/"), 401, "not_authenticated")  # a robot token: none
    # tampered, expired, or from before a password change: 401, with where a new one comes from
    forged = APIClient()
    forged.credentials(HTTP_AUTHORIZATION=f"Staff {body['token'][:-2]}xx")
    assert "POST /api/v1/staff/token/" in _error(forged.get("/api/v1/robots/"), 401, "authentication_failed")["message"]
    assert staff_auth.staff_token_user(body["token"]) == op
    assert staff_auth.staff_token_user(body["token"], max_age=-1) is None  # expired
    op.set_password("new")
    op.save()
    assert staff.get("/api/v1/robots/").status_code == 401
    op.set_password("pw")
    op.is_staff = False
    op.save()
    assert staff_auth.staff_token_user(staff_auth.signing.dumps({"u": op.pk, "h": "x"}, salt="other")) is None
    with pytest.raises(ValueError, match="staff"):
        staff_auth.staff_token_issue(op)
