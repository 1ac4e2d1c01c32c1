"""POST /api/v1/uploads/: every success and error path, and that nothing of a rejected upload is stored."""

from __future__ import annotations

import io
import json

import pytest
import torch
from django.core.files.uploadedfile import SimpleUploadedFile

from cloud_server.federation.models import Upload
from fil.policy import policy_build
from fil.wire import policy_encode

from .conftest import client_for, model_bytes

URL = "/api/v1/uploads/"


def _post(client, data: bytes, sensor: str = "rgb", preset: str = "fast", key: str | None = None, **extra):
    form = {"file": SimpleUploadedFile("m.safetensors", data), "sensor": sensor, "preset": preset, **extra}
    headers = {"HTTP_IDEMPOTENCY_KEY": key} if key else {}
    return client.post(URL, form, format="multipart", **headers)


def _stored(settings) -> list:
    root = settings.MEDIA_ROOT / "uploads"
    return [p for p in root.rglob("*") if p.is_file()] if root.exists() else []


def _error(resp, status: int, code: str) -> dict:
    assert resp.status_code == status, resp.content
    body = resp.json()["error"]
    assert body["status"] == status and body["code"] == code, body
    assert "Traceback" not in resp.content.decode()
    return body


def test_a_valid_upload_is_stored_with_its_metadata(robots, settings):
    robot, token = robots["rgb"]
    data = model_bytes("rgb")
    resp = _post(client_for(token), data, metrics=json.dumps({"val_mae": 0.03, "epochs": 12}))
    assert resp.status_code == 201, resp.content
    body = resp.json()
    u = Upload.objects.get(pk=body["id"])
    assert (u.robot, u.sensor, u.preset, u.size) == (robot, "rgb", "fast", len(data))
    assert body["metrics"] == {"val_mae": 0.03, "epochs": 12} and len(body["sha256"]) == 64
    assert u.file.read() == data


def test_segmentation_uploads_carry_the_cloud_class_count(robots):
    resp = _post(client_for(robots["segmentation"][1]), model_bytes("segmentation"), sensor="segmentation")
    assert resp.status_code == 201 and resp.json()["num_classes"] == 9


def test_idempotent_retry_gives_the_same_response_and_one_row(robots):
    c = client_for(robots["depth"][1])
    data = model_bytes("depth")
    first = _post(c, data, sensor="depth", key="k-1")
    again = _post(c, data, sensor="depth", key="k-1")
    assert first.status_code == again.status_code == 201
    assert first.json() == again.json()
    assert again.headers.get("Idempotent-Replayed") == "true"
    assert Upload.objects.count() == 1


def test_a_conflicting_replay_is_409(robots, settings):
    c = client_for(robots["depth"][1])
    assert _post(c, model_bytes("depth", seed=1), sensor="depth", key="k-2").status_code == 201
    _error(_post(c, model_bytes("depth", seed=2), sensor="depth", key="k-2"), 409, "idempotency_conflict")
    assert Upload.objects.count() == 1 and len(_stored(settings)) == 1


def test_no_or_a_bad_token_is_401(robots, settings):
    _error(_post(client_for(None), model_bytes("rgb")), 401, "not_authenticated")
    body = _error(_post(client_for("fil_0000000000.wrong"), model_bytes("rgb")), 401, "authentication_failed")
    assert "invalid or revoked" in body["message"]
    assert not _stored(settings)


def test_a_revoked_token_is_401(robots):
    from cloud_server.robots.services import token_revoke  # noqa: PLC0415

    robot, token = robots["rgb"]
    token_revoke(robot=robot)
    _error(_post(client_for(token), model_bytes("rgb")), 401, "authentication_failed")


def test_uploading_for_another_sensor_is_403(robots, settings):
    body = _error(_post(client_for(robots["rgb"][1]), model_bytes("depth"), sensor="depth"), 403, "sensor_not_allowed")
    assert "rgb sensor" in body["message"]
    assert not _stored(settings) and not Upload.objects.exists()


def test_a_staff_user_cannot_upload(staff_client):
    _error(_post(staff_client, model_bytes("rgb")), 403, "permission_denied")


@pytest.mark.parametrize(
    ("make", "code", "tensor"),
    [
        ("pickle", "pickle", None),
        ("garbage", "not_safetensors", None),
        ("truncated", "truncated", None),
        ("nan", "non_finite", "head.7.bias"),
        ("depth_as_rgb", "sensor_mismatch", "features.0.0.weight"),
        ("paper_declared_fast", "not_expected", None),
    ],
)
def test_a_model_the_decoder_refuses_is_400_with_its_code(robots, settings, make, code, tensor):
    data = model_bytes("rgb")
    preset = "fast"  # the form field; the file's own metadata must agree with it
    if make == "pickle":
        buf = io.BytesIO()
        torch.save(policy_build("rgb").state_dict(), buf)
        data = buf.getvalue()
    elif make == "garbage":
        data = b"\x07" * 5000
    elif make == "truncated":
        data = data[:-100]
    elif make == "nan":
        from safetensors.torch import save  # noqa: PLC0415

        from fil.wire import policy_decode  # noqa: PLC0415

        d = policy_decode(data)
        t = dict(d.tensors)
        t["head.7.bias"] = torch.tensor([float("nan")])
        meta = json.loads(data[8 : 8 + int.from_bytes(data[:8], "little")])["__metadata__"]
        data = save(t, metadata=meta)
    elif make == "depth_as_rgb":
        from safetensors.torch import save  # noqa: PLC0415

        from fil.policy import policy_spec_hash  # noqa: PLC0415

        m = policy_build("depth")
        meta = {
            "format": "fil-policy",
            "format_version": "1",
            "sensor": "rgb",
            "preset": "fast",
            "num_classes": "0",
            "spec_hash": policy_spec_hash("rgb"),
        }
        data = save(dict(m.state_dict()), metadata=meta)
    elif make == "paper_declared_fast":  # a valid paper-preset model sent with preset=fast
        data = policy_encode(policy_build("rgb", "paper"))
    body = _error(_post(client_for(robots["rgb"][1]), data, preset=preset), 400, code)
    assert body.get("tensor") == tensor
    assert not _stored(settings) and not Upload.objects.exists()


def test_over_the_size_limit_is_413_and_nothing_is_stored(robots, settings):
    settings.FIL_UPLOAD_MAX_BYTES = 100_000
    body = _error(_post(client_for(robots["rgb"][1]), model_bytes("rgb")), 413, "too_large")
    assert "100,000" in body["message"]
    assert not _stored(settings) and not Upload.objects.exists()


def test_the_limit_holds_while_streaming_without_content_length(robots, settings):
    from django.core.files.uploadhandler import StopFutureHandlers  # noqa: PLC0415

    from cloud_server.federation.upload_limit import LimitedUploadHandler, UploadTooLarge  # noqa: PLC0415

    settings.FIL_UPLOAD_MAX_BYTES = 1000
    h = LimitedUploadHandler()
    h.handle_raw_input(None, {}, 0, b"x")  # no Content-Length to refuse on
    with pytest.raises(StopFutureHandlers):  # the handler takes the file for itself
        h.new_file("file", "m", "application/octet-stream", None)
    h.receive_data_chunk(b"\0" * 600, 0)
    with pytest.raises(UploadTooLarge):
        h.receive_data_chunk(b"\0" * 600, 600)


def test_wrong_content_type_is_415(robots):
    resp = client_for(robots["rgb"][1]).post(URL, {"sensor": "rgb"}, format="json")
    _error(resp, 415, "unsupported_media_type")


def test_missing_fields_and_bad_metrics_are_400(robots):
    c = client_for(robots["rgb"][1])
    resp = c.post(URL, {"sensor": "rgb", "preset": "fast"}, format="multipart")
    body = _error(resp, 400, "invalid")
    assert "file" in body["fields"]
    _error(_post(c, model_bytes("rgb"), metrics=json.dumps({"images": [1, 2, 3]})), 400, "invalid_metrics")
    _error(_post(c, model_bytes("rgb"), metrics="{not json"), 400, "invalid")
    assert not Upload.objects.exists()


@pytest.mark.parametrize(
    ("metrics", "reason"),
    [
        ('{"val_mae": 0.1, "val_mae": 0.2}', "duplicate key"),
        ("[" * 5000 + "]" * 5000, "nested"),  # deeper than Python's recursion limit: was a 500
        ('{"val_mae": NaN}', "NaN"),
        ('{"val_mae": 1e999}', "out of range"),
        ('{"epochs": ' + "9" * 400 + "}", "out of range"),
        ('{"\\udc00": 1}', "lone surrogate"),
        ('{"x": "' + "a" * 200_000 + '"}', "no more than 16384 characters"),  # refused without being echoed
    ],
)
def test_metrics_that_only_a_lenient_parser_reads_are_400_and_nothing_is_stored(robots, settings, metrics, reason):
    resp = _post(client_for(robots["rgb"][1]), model_bytes("rgb"), metrics=metrics)
    body = _error(resp, 400, "invalid")
    assert reason in json.dumps(body["fields"]["metrics"])
    assert len(resp.content) < 2000
    assert not Upload.objects.exists() and not _stored(settings)


def test_metrics_beyond_a_floats_exact_range_are_refused(robots):
    resp = _post(client_for(robots["rgb"][1]), model_bytes("rgb"), metrics=json.dumps({"epochs": 2**60}))
    _error(resp, 400, "invalid_metrics")
    assert not Upload.objects.exists()


@pytest.mark.parametrize("key", ["k" * 201, "with space", "caf\u00e9"])
def test_an_idempotency_key_is_checked_before_the_database_sees_it(robots, key):
    resp = _post(client_for(robots["rgb"][1]), model_bytes("rgb"), key=key)
    body = _error(resp, 400, "invalid")
    assert "Idempotency-Key" in body["fields"] and key not in resp.content.decode()
    assert not Upload.objects.exists()


def test_robots_see_their_own_uploads_staff_see_all(robots, staff_client):
    for sensor in ("rgb", "depth"):
        assert _post(client_for(robots[sensor][1]), model_bytes(sensor), sensor=sensor).status_code == 201
    mine = client_for(robots["rgb"][1]).get(URL).json()["results"]
    assert [u["robot"] for u in mine] == ["rgb-robot"]
    assert staff_client.get(URL).json()["count"] == 2
    other = Upload.objects.get(robot__name="depth-robot")
    _error(client_for(robots["rgb"][1]).get(f"{URL}{other.id}/"), 404, "not_found")


def test_an_upload_whose_commit_fails_leaves_no_file_and_its_retry_is_stored_once(robots, settings, monkeypatch):
    from django.db import OperationalError  # noqa: PLC0415

    from cloud_server.federation import services  # noqa: PLC0415

    c = client_for(robots["rgb"][1])
    data = model_bytes("rgb", seed=3)

    def database_gone(upload):
        raise OperationalError("server closed the connection unexpectedly")

    monkeypatch.setattr(services, "_online_count", database_gone)  # fails inside the row's transaction
    c.raise_request_exception = False
    resp = _post(c, data, key="retry-1")
    body = _error(resp, 503, "database_unavailable")  # the robot may retry: the key makes that safe
    assert resp["Retry-After"] == "5" and "retry later" in body["message"]
    assert not Upload.objects.exists() and _stored(settings) == []  # neither row nor file
    monkeypatch.undo()
    again = _post(c, data, key="retry-1")
    assert again.status_code == 201, again.content
    replay = _post(c, data, key="retry-1")
    assert replay.status_code == 201 and replay.json()["id"] == again.json()["id"]  # the same answer again
    assert Upload.objects.count() == 1 and len(_stored(settings)) == 1
    assert Upload.objects.get().file.read() == data


def test_every_row_has_its_own_whole_file(robots, settings):
    c1, c2 = client_for(robots["rgb"][1]), client_for(robots["rgb"][1])
    data = model_bytes("rgb", seed=4)
    a, b = _post(c1, data).json(), _post(c2, data).json()  # the same bytes twice, no key: two rows
    files = [Upload.objects.get(pk=x["id"]).file for x in (a, b)]
    assert files[0].name != files[1].name and all(f.read() == data for f in files)
    assert all(len(f.name) <= Upload._meta.get_field("file").max_length for f in files)  # PostgreSQL checks it
    assert not [p for p in _stored(settings) if ".part-" in p.name]  # no temporary file left behind


def test_the_sweep_removes_old_orphans_and_stray_parts_and_keeps_what_rows_reference(robots, settings):
    import os  # noqa: PLC0415
    import time  # noqa: PLC0415

    from django.core.management import call_command  # noqa: PLC0415

    from cloud_server.federation.files import GRACE_S, sweep_orphans  # noqa: PLC0415

    kept = Upload.objects.get(pk=_post(client_for(robots["rgb"][1]), model_bytes("rgb")).json()["id"])
    folder = settings.MEDIA_ROOT / "uploads" / "2026" / "01" / "01"
    folder.mkdir(parents=True)
    orphan, part, young = folder / "a-1.safetensors", folder / "b-2.safetensors.part-ff", folder / "c-3.safetensors"
    old = time.time() - GRACE_S - 60
    for p in (orphan, part, young):
        p.write_bytes(b"x")
    for p in (orphan, part):
        os.utime(p, (old, old))
    os.utime(kept.file.path, (old, old))  # old, but a row references it
    res = sweep_orphans()
    assert sorted(res.removed) == ["uploads/2026/01/01/a-1.safetensors", "uploads/2026/01/01/b-2.safetensors.part-ff"]
    assert young.exists() and kept.file.read() == model_bytes("rgb")  # too young to judge; referenced
    out = io.StringIO()
    call_command("sweep_files", "--grace-s", "0", stdout=out)
    assert "removed uploads/2026/01/01/c-3.safetensors" in out.getvalue() and "1 removed, 1 kept" in out.getvalue()


def _feature_stats(units: int = 64, **change) -> str:
    body = {
        "format": "fil-feature-stats/1",
        "layer": "pooled",
        "mean": [0.1] * units,
        "var": [0.5] * units,
        "threshold": 2.0,
        "frames": 4000,
    }
    return json.dumps(body | change)


def test_feature_statistics_travel_with_the_upload_and_are_kept(robots):
    resp = _post(client_for(robots["rgb"][1]), model_bytes("rgb"), feature_stats=_feature_stats())
    assert resp.status_code == 201, resp.content
    assert resp.json()["feature_stats"] == {"layer": "pooled", "units": 64, "frames": 4000}
    u = Upload.objects.get(pk=resp.json()["id"])
    assert u.feature_stats["mean"] == [0.1] * 64 and u.feature_stats["threshold"] == 2.0
    plain = _post(client_for(robots["rgb"][1]), model_bytes("rgb", seed=1))
    assert plain.status_code == 201 and plain.json()["feature_stats"] is None  # optional


@pytest.mark.parametrize(
    ("stats", "code", "reason"),
    [
        (_feature_stats(units=32), "invalid_feature_stats", "has 64 units; the statistics have 32"),
        (_feature_stats(layer="conv1"), "invalid_feature_stats", "unknown feature layer 'conv1'"),
        (_feature_stats(threshold=-1), "invalid_feature_stats", "threshold must be a finite number above 0"),
        (_feature_stats(extra=[1]), "invalid_feature_stats", "unknown keys ['extra']"),
        (_feature_stats().replace("0.5", "NaN", 1), "invalid", "not valid JSON"),
        ('{"mean": [[[[1]]]]}', "invalid", "not valid JSON"),
        ("[1, 2]", "invalid_feature_stats", "must be a JSON object"),
    ],
)
def test_malformed_feature_statistics_are_400_naming_the_problem_and_nothing_is_stored(
    robots, settings, stats, code, reason
):
    resp = _post(client_for(robots["rgb"][1]), model_bytes("rgb"), feature_stats=stats)
    body = _error(resp, 400, code)
    assert reason in json.dumps(body)
    assert not Upload.objects.exists() and not _stored(settings)
