"""Hostile input across the API: every bad number, name, header or body is a 4xx with the API's error
shape and a message that names the problem without echoing the input; nothing is stored."""

from __future__ import annotations

import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from rest_framework.test import APIClient

from cloud_server.federation.models import FusionRound, Upload

from .conftest import client_for, model_bytes

HUGE = "9" * 40


def _error(resp, status: int, code: str) -> dict:
    assert resp.status_code == status, resp.content[:500]
    body = resp.json()["error"]
    assert body["status"] == status and body["code"] == code, body
    assert "Traceback" not in resp.content.decode()
    return body


@pytest.mark.parametrize("scheme", ["bearer", "BEARER", "Bearer", "bEaReR"])
def test_the_bearer_scheme_is_case_insensitive(robots, scheme):
    c = APIClient()
    c.credentials(HTTP_AUTHORIZATION=f"{scheme} {robots['rgb'][1]}")
    assert c.get("/api/v1/robots/me/").status_code == 200


@pytest.mark.parametrize(
    "url",
    [f"/api/v1/uploads/{HUGE}/", f"/api/v1/rounds/{HUGE}/", f"/api/v1/rounds/{HUGE}/guides/rgb/", "/api/v1/rounds/-1/"],
)
def test_ids_beyond_64_bits_are_404_not_500(robots, url):
    _error(client_for(robots["rgb"][1]).get(url), 404, "not_found")


@pytest.mark.parametrize(
    ("query", "name"),
    [(f"offset={HUGE}", "offset"), ("offset=-1", "offset"), (f"limit={HUGE}", "limit"), ("limit=\u0663", "limit")],
)
def test_limit_and_offset_out_of_range_are_400(robots, query, name):
    body = _error(client_for(robots["rgb"][1]).get(f"/api/v1/uploads/?{query}"), 400, "invalid")
    assert name in body["fields"]


def test_a_huge_limit_is_capped_and_a_plain_one_works(robots):
    c = client_for(robots["rgb"][1])
    assert c.get("/api/v1/uploads/?limit=5&offset=0").status_code == 200
    assert c.get("/api/v1/uploads/?limit=100000").status_code == 200


def test_a_rounds_upload_list_out_of_range_is_400_and_no_round_is_left(db, staff_client):
    for uploads in ([int(HUGE)], [0], list(range(1, 1500))):
        resp = staff_client.post("/api/v1/rounds/", {"uploads": uploads}, format="json")
        body = _error(resp, 400, "invalid")
        assert "uploads" in body["fields"]
    assert not FusionRound.objects.exists()


def test_a_bad_choice_is_named_without_echoing_the_input(robots):
    value = "x" * 200_000
    form = {"file": SimpleUploadedFile("m.safetensors", model_bytes("rgb")), "sensor": value, "preset": "fast"}
    resp = client_for(robots["rgb"][1]).post("/api/v1/uploads/", form, format="multipart")
    body = _error(resp, 400, "invalid")
    assert "not one of: rgb, depth, segmentation" in body["message"]
    assert len(resp.content) < 2000 and not Upload.objects.exists()


def test_djangos_request_limits_are_413_and_400_not_500(robots, settings):
    c = client_for(robots["rgb"][1])
    settings.DATA_UPLOAD_MAX_MEMORY_SIZE = 1000
    form = {
        "file": SimpleUploadedFile("m.safetensors", model_bytes("rgb")),
        "sensor": "rgb",
        "preset": "fast",
        "metrics": "{" + " " * 5000 + "}",
    }
    _error(c.post("/api/v1/uploads/", form, format="multipart"), 413, "too_large")
    settings.DATA_UPLOAD_MAX_MEMORY_SIZE = 1024 * 1024
    settings.DATA_UPLOAD_MAX_NUMBER_FIELDS = 10
    many = {f"f{i}": "1" for i in range(50)}
    _error(c.post("/api/v1/uploads/", many, format="multipart"), 400, "too_many_fields")
    settings.DATA_UPLOAD_MAX_NUMBER_FIELDS = 1000
    settings.DATA_UPLOAD_MAX_NUMBER_FILES = 2
    files = {f"f{i}": SimpleUploadedFile(f"{i}.bin", b"x") for i in range(5)}
    _error(c.post("/api/v1/uploads/", files, format="multipart"), 400, "too_many_files")
    assert not Upload.objects.exists()


def test_a_body_without_content_length_or_with_an_encoding_is_named_as_such(robots):
    c = client_for(robots["rgb"][1])
    boundary = "BoUnDaRy"
    field = 'Content-Disposition: form-data; name="sensor"'
    body = f"--{boundary}\r\n{field}\r\n\r\nrgb\r\n--{boundary}--\r\n".encode()
    ctype = f"multipart/form-data; boundary={boundary}"
    resp = c.generic("POST", "/api/v1/uploads/", body, content_type=ctype, HTTP_CONTENT_ENCODING="gzip")
    _error(resp, 415, "unsupported_content_encoding")
    resp = c.generic("POST", "/api/v1/uploads/", b"", content_type=ctype, HTTP_TRANSFER_ENCODING="chunked")
    body = _error(resp, 411, "length_required")
    assert "Content-Length" in body["message"]
    assert not Upload.objects.exists()


def test_a_lying_content_length_is_refused_without_being_echoed(robots, settings):
    from cloud_server.federation.upload_limit import LimitedUploadHandler, UploadTooLarge  # noqa: PLC0415

    h = LimitedUploadHandler()
    with pytest.raises(UploadTooLarge) as info:
        h.handle_raw_input(None, {}, 10**15, b"x")
    assert str(10**15) not in str(info.value.detail) and "1,000,000,000,000,000" not in str(info.value.detail)
    assert "Content-Length" in str(info.value.detail)


def test_uploads_and_round_requests_are_rate_limited_per_robot_with_retry_after(robots, settings, staff_client):
    from django.core.cache import cache  # noqa: PLC0415

    cache.clear()
    settings.FIL_THROTTLE_RATES = {"uploads": "2/min", "rounds": "3/min"}
    rgb, depth = client_for(robots["rgb"][1]), client_for(robots["depth"][1])
    for _ in range(2):
        form = {"file": SimpleUploadedFile("m", model_bytes("rgb")), "sensor": "rgb", "preset": "fast"}
        assert rgb.post("/api/v1/uploads/", form, format="multipart").status_code == 201
    form = {"file": SimpleUploadedFile("m", model_bytes("rgb")), "sensor": "rgb", "preset": "fast"}
    resp = rgb.post("/api/v1/uploads/", form, format="multipart")
    _error(resp, 429, "throttled")
    assert 1 <= int(resp.headers["Retry-After"]) <= 60
    assert Upload.objects.count() == 2  # the refused one was not stored
    assert rgb.get("/api/v1/uploads/").status_code == 200  # listing is not an upload
    form = {"file": SimpleUploadedFile("m", model_bytes("depth")), "sensor": "depth", "preset": "fast"}
    assert depth.post("/api/v1/uploads/", form, format="multipart").status_code == 201  # another robot's own rate
    for _ in range(3):
        assert depth.get("/api/v1/rounds/").status_code == 200
    _error(depth.get("/api/v1/rounds/1/"), 429, "throttled")
    for _ in range(5):  # staff are not limited
        assert staff_client.get("/api/v1/rounds/").status_code == 200
    cache.clear()


def test_a_model_of_a_research_presets_frame_size_is_refused_and_not_stored(robots, staff_client):
    """``fine96`` is a valid model file (the imitation study's 96×96 input), but the cloud's scenes are 64×64:
    its upload, and a round or guide asking for it, are refused with the reason and nothing is stored."""
    from fil.policy import policy_build  # noqa: PLC0415
    from fil.wire import policy_encode  # noqa: PLC0415

    data = policy_encode(policy_build("rgb", "fine96"))
    form = {"file": SimpleUploadedFile("m.safetensors", data), "sensor": "rgb", "preset": "fine96"}
    body = _error(client_for(robots["rgb"][1]).post("/api/v1/uploads/", form, format="multipart"), 400, "invalid")
    assert "not one of: fast, paper, wide, fine (the presets of the cloud's 64x64 frames)" in body["message"]
    for payload in ({"preset": "fine96"}, {"sensor_presets": {"rgb": "fine96"}}):
        body = _error(staff_client.post("/api/v1/rounds/", payload, format="json"), 400, "invalid")
        assert "64x64 frames" in str(body["fields"])
    assert not Upload.objects.exists() and not FusionRound.objects.exists()
