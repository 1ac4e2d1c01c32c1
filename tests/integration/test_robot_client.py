"""Robots against a real cloud (gunicorn and a Celery worker): the CLI end to end, clear errors, and
proof that the only request bodies a robot sends are wire-format models and small JSON."""

from __future__ import annotations

import email
import email.policy
import json
import threading
import time

import pytest
import requests

from fil.ood import FeatureStats
from fil.wire import policy_decode
from robot_client.cli import main as robot_main

from ..robot_client.conftest import fake_cloud  # noqa: F401 (the recording proxy)

pytestmark = pytest.mark.parametrize("stack", ["embedded"], indirect=True)


def _proxy(fake_cloud, target: str):  # noqa: F811
    """A recording reverse proxy in front of the real cloud."""

    def forward(seen):
        headers = {k: v for k, v in seen.headers.items() if k.lower() not in ("host", "content-length")}
        r = requests.request(seen.method, target + seen.path, headers=headers, data=seen.body, timeout=300)
        passed = ("content-type", "etag", "x-fil-sha256", "x-fil-round", "idempotent-replayed")
        keep = {k: v for k, v in r.headers.items() if k.lower() in passed}
        return r.status_code, keep, r.content

    return fake_cloud(forward)


def _operator_starts_a_round_when_uploads_arrive(stack, n: int, stop: threading.Event) -> None:
    staff = stack.staff_client()
    while not stop.is_set():
        if staff.uploads_count() >= n:
            staff.round_start(epochs=2, sensors=["depth"])
            return
        time.sleep(0.5)


def _check_bodies(recorded) -> dict[str, int]:
    kinds = {"empty": 0, "json": 0, "model": 0, "feature_stats": 0}
    for r in recorded:
        ctype = r.headers.get("Content-Type", "")
        if not r.body:
            kinds["empty"] += 1
        elif ctype.startswith("application/json"):
            assert len(r.body) < 4096, f"a large JSON body to {r.path}"
            json.loads(r.body)
            kinds["json"] += 1
        elif ctype.startswith("multipart/form-data"):
            msg = email.message_from_bytes(f"Content-Type: {ctype}\r\n\r\n".encode() + r.body, policy=email.policy.HTTP)
            parts = list(msg.iter_parts())
            files = [p for p in parts if p.get_filename()]
            assert len(files) == 1, f"{r.path}: {len(files)} files in one request"
            model = policy_decode(files[0].get_payload(decode=True)).to_model()  # the one file is a model
            for p in parts:
                if p.get_filename():
                    continue
                payload = p.get_payload(decode=True)
                if p.get_param("name", header="content-disposition") == "feature_stats":
                    # a summary of the model's own features (two vectors of its layer's width), never a frame
                    st = FeatureStats.from_json(json.loads(payload), model)
                    assert st.width <= 256 and len(payload) < 16 * 1024
                    kinds["feature_stats"] += 1
                else:
                    assert len(payload) < 1024, f"a large form field {p.get_param('name')}"
            kinds["model"] += 1
        else:
            raise AssertionError(f"{r.method} {r.path} sent a {ctype!r} body of {len(r.body)} bytes")
    return kinds


def test_run_offline_end_to_end_sends_only_models_and_small_json(stack, fake_cloud, tmp_path, capsys):  # noqa: F811
    token = stack.create_robot("depth-car", "depth")
    proxy = _proxy(fake_cloud, stack.url)
    stop = threading.Event()
    operator = threading.Thread(target=_operator_starts_a_round_when_uploads_arrive, args=(stack, 1, stop))
    operator.start()
    base = [
        "--home",
        str(tmp_path / "car"),
        "--server",
        proxy.url,
        "--token",
        token,
        "--sensor",
        "depth",
        "--family",
        "rural",
        "--frames",
        "400",
        "--epochs",
        "2",
        "--transfer-epochs",
        "2",
    ]
    try:
        assert robot_main([*base, "run", "--mode", "offline", "--no-evaluate", "--wait", "300"]) == 0
    finally:
        stop.set()
        operator.join()
    out = capsys.readouterr().out
    assert "upload: general policy sent as upload" in out and "guide: round" in out and "transfer:" in out
    result = json.loads((tmp_path / "car" / "history" / "run-offline.json").read_text())
    assert result["round"] >= 1 and result["transferred_val_mae"] > 0
    assert (tmp_path / "car" / "models" / "transferred.safetensors").exists()

    # the guide again: unchanged, so not downloaded (ETag)
    assert robot_main([*base, "guide"]) == 0
    assert "is unchanged" in capsys.readouterr().out
    kinds = _check_bodies(proxy.requests)
    assert kinds["model"] == 1 and kinds["feature_stats"] == 1 and kinds["empty"] >= 3
    weights = [r for r in proxy.requests if r.path.endswith("/weights/")]
    assert len(weights) == 2 and "If-None-Match" in weights[-1].headers

    assert robot_main([*base, "plot"]) == 0
    assert (tmp_path / "car" / "curves.png").stat().st_size > 10_000
    assert "curves.png" in capsys.readouterr().out
    assert (
        robot_main([*base, "evaluate", "--model", "transferred", "--eval-seeds", "3", "--starts", "1", "--json"]) == 0
    )
    ev = json.loads(capsys.readouterr().out)
    assert ev["family"] == "rural" and ev["counts"]["turn"]["total"] > 0


def test_clear_errors_for_a_bad_token_and_a_missing_guide(stack, tmp_path, capsys):
    base = ["--home", str(tmp_path / "r"), "--server", stack.url, "--sensor", "segmentation", "--family", "highway"]
    assert robot_main([*base, "--token", "fil_0123456789.nope", "guide"]) == 1  # refused: failed, not usage
    err = capsys.readouterr().err
    assert "401" in err and "token" in err
    token = stack.create_robot("seg-car", "segmentation")
    assert robot_main([*base, "--token", token, "guide"]) == 3  # pending: no round has published one yet
    assert "no segmentation guide published yet; run again after a fusion round" in capsys.readouterr().err


def test_an_upload_for_an_unreachable_cloud_waits_in_the_outbox(stack, tmp_path, capsys):
    token = stack.create_robot("rgb-car", "rgb")
    home = tmp_path / "rgb"
    base = [
        "--home",
        str(home),
        "--token",
        token,
        "--sensor",
        "rgb",
        "--family",
        "town",
        "--frames",
        "200",
        "--epochs",
        "1",
    ]
    assert robot_main([*base, "collect"]) == 0 and robot_main([*base, "train"]) == 0
    assert robot_main([*base, "--server", "http://127.0.0.1:9", "upload"]) == 3  # nothing listens on port 9
    assert "waits in" in capsys.readouterr().out
    assert len(list((home / "outbox").glob("*.safetensors"))) == 1
    assert robot_main([*base, "--server", stack.url, "outbox"]) == 0
    assert "delivered upload" in capsys.readouterr().out
    assert not list((home / "outbox").glob("*.safetensors"))
