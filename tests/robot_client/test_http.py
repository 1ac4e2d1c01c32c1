"""The robot's HTTP client against a deliberately flaky cloud: retries, errors, outbox, guide checks."""

from __future__ import annotations

import hashlib
import socket

import pytest

from fil.errors import WireFormatError
from fil.policy import policy_build
from fil.wire import policy_encode
from robot_client.http import CloudClient, CloudError, CloudUnreachable, NoGuideYet
from robot_client.outbox import Outbox

from .conftest import json_reply

MODEL = policy_encode(policy_build("depth", seed=0))
UPLOADED = {"id": 7, "sha256": hashlib.sha256(MODEL).hexdigest(), "rounds": [], "idempotency_key": None}


def _client(cloud, **kw) -> CloudClient:
    return CloudClient(
        cloud.url if hasattr(cloud, "url") else cloud, "fil_x.y", retries=kw.pop("retries", 4), backoff=0.01, **kw
    )


def test_5xx_is_retried_until_it_works(fake_cloud):
    def script(seen):
        if len(cloud.requests) <= 2:
            return json_reply(503, {"error": {"code": "busy", "message": "try later"}})
        return json_reply(201, {**UPLOADED, "idempotency_key": seen.headers["Idempotency-Key"]})

    cloud = fake_cloud(script)
    body = _client(cloud).upload(MODEL, sensor="depth", preset="fast", metrics={}, key="k1")
    assert body["id"] == 7 and len(cloud.requests) == 3
    assert {r.headers["Idempotency-Key"] for r in cloud.requests} == {"k1"}  # every retry is the same upload


def test_a_rate_limit_is_retried_after_the_wait_the_cloud_names(fake_cloud):
    import time  # noqa: PLC0415

    def script(seen):
        if len(cloud.requests) == 1:
            return json_reply(429, {"error": {"code": "throttled", "message": "slow down"}}, {"Retry-After": "1"})
        return json_reply(201, UPLOADED)

    cloud = fake_cloud(script)
    t0 = time.monotonic()
    body = _client(cloud).upload(MODEL, sensor="depth", preset="fast", metrics={}, key="k9")
    assert body["id"] == 7 and len(cloud.requests) == 2
    assert time.monotonic() - t0 >= 0.9  # waited as told (the backoff alone is 10 ms)


def test_a_4xx_is_never_retried_and_its_message_is_kept(fake_cloud):
    cloud = fake_cloud(lambda s: json_reply(403, {"error": {"code": "sensor_not_allowed", "message": "not yours"}}))
    with pytest.raises(CloudError) as info:
        _client(cloud).upload(MODEL, sensor="depth", preset="fast", metrics={}, key="k2")
    assert len(cloud.requests) == 1
    assert (info.value.status, info.value.code, info.value.message) == (403, "sensor_not_allowed", "not yours")


def test_5xx_forever_gives_up_with_an_error(fake_cloud):
    cloud = fake_cloud(lambda s: json_reply(500, {"error": {"code": "server_error", "message": "x"}}))
    with pytest.raises(CloudError) as info:
        _client(cloud, retries=2).me()
    assert info.value.status >= 500 and len(cloud.requests) == 3


def _dead_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}"  # closed again: nothing listens there


def test_an_unreachable_cloud_names_its_url():
    url = _dead_url()
    with pytest.raises(CloudUnreachable, match=f"the cloud at {url} is unreachable after retries"):
        _client(url, retries=2).me()


def test_no_guide_yet_is_a_clear_404(fake_cloud):
    cloud = fake_cloud(lambda s: json_reply(404, {"error": {"code": "not_found", "message": "no rgb guide yet"}}))
    with pytest.raises(NoGuideYet, match="no rgb guide published yet; run again after a fusion round"):
        _client(cloud).guide_meta("rgb")


def test_undelivered_uploads_wait_in_the_outbox_and_go_when_the_cloud_is_back(tmp_path, fake_cloud):
    box = Outbox(tmp_path / "outbox")
    p = box.add(MODEL, sensor="depth", preset="fast", metrics={"val_mae": 0.1})
    assert box.flush(_client(_dead_url(), retries=1), log=lambda m: None) == []
    assert [q.key for q in box.pending()] == [p.key]  # still there after a failed attempt
    keys = []

    def script(seen):
        keys.append(seen.headers["Idempotency-Key"])
        return json_reply(201, {**UPLOADED, "idempotency_key": keys[-1]})

    cloud = fake_cloud(script)
    sent = box.flush(_client(cloud), log=lambda m: None)
    assert [b["idempotency_key"] for b in sent] == [p.key] == keys
    assert box.pending() == []


def test_an_upload_the_cloud_refuses_is_set_aside_not_retried(tmp_path, fake_cloud):
    box = Outbox(tmp_path / "outbox")
    box.add(MODEL, sensor="depth", preset="fast", metrics={})
    cloud = fake_cloud(lambda s: json_reply(400, {"error": {"code": "wrong_shape", "message": "bad"}}))
    box.flush(_client(cloud), log=lambda m: None)
    assert box.pending() == [] and len(list((tmp_path / "outbox" / "rejected").glob("*.error.json"))) == 1
    box.flush(_client(cloud), log=lambda m: None)
    assert len(cloud.requests) == 1


def _guide_cloud(fake_cloud, served: bytes, claimed: bytes):
    sha = hashlib.sha256(claimed).hexdigest()

    def script(seen):
        if seen.path.endswith("/weights/"):
            return 200, {"ETag": f'"{sha}"', "Content-Type": "application/octet-stream"}, served
        return json_reply(200, {"round": 3, "sensor": "depth", "sha256": sha})

    return fake_cloud(script)


def test_a_guide_whose_sha256_does_not_match_is_refused(fake_cloud):
    other = policy_encode(policy_build("depth", seed=1))
    with pytest.raises(CloudError) as info:
        _client(_guide_cloud(fake_cloud, served=other, claimed=MODEL)).guide_fetch("depth")
    assert info.value.code == "sha256_mismatch"


def test_a_guide_that_fails_the_decoder_is_refused(fake_cloud):
    junk = b"\x80\x04 definitely a pickle"
    with pytest.raises(WireFormatError) as info:
        _client(_guide_cloud(fake_cloud, served=junk, claimed=junk)).guide_fetch("depth")
    assert info.value.code.value == "pickle"


def test_the_client_refuses_to_send_anything_but_a_model(fake_cloud):
    cloud = fake_cloud(lambda s: json_reply(201, UPLOADED))
    with pytest.raises(WireFormatError):
        _client(cloud).upload(b"frames and labels", sensor="depth", preset="fast", metrics={}, key="k")
    assert cloud.requests == []
