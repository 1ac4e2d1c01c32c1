"""Faults on the real stack (gunicorn, a Celery worker process; PostgreSQL and Redis in CI): a worker
whose whole process group is killed mid-round, and the round still publishes exactly one guide per sensor,
with nothing lost and nothing doubled.

These tests take the broker and the database down, so their production stack runs on a PostgreSQL and a
Redis of its own (scripts/services.sh in a folder of the module's, on free ports), never on the servers
that ``make test`` started for every test: stopping that Redis (``shutdown nosave``) empties every
database of it and restarting that PostgreSQL ends every connection, which a test running beside these
on the other pytest-xdist process would meet as a fault of its own (CI 2026-12-24: the lost-worker
test's round lost a guide task and stayed in training for its 600 s).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import pytest
import requests

from .conftest import BACKENDS, production_required, stack_on
from .test_round_end_to_end import PRIVATE, _upload, trained_models  # noqa: F401 (the fixture)

SERVICES = Path(__file__).resolve().parents[2] / "scripts" / "services.sh"


def _own_services(folder: Path) -> dict[str, str]:
    """Start a PostgreSQL and a Redis for this module alone; returns FIL_TEST_* as services.sh prints them."""
    env = {k: v for k, v in os.environ.items() if k not in ("FIL_PG_PORT", "FIL_REDIS_PORT")}
    out = subprocess.run(
        [str(SERVICES), "start", str(folder)], check=True, capture_output=True, text=True, timeout=180, env=env
    ).stdout
    urls = dict(line.removeprefix("export ").split("=", 1) for line in out.splitlines() if line.startswith("export "))
    return urls


@pytest.fixture(scope="module", params=BACKENDS)
def stack(request, tmp_path_factory):
    """conftest's stack, but in production on servers of this module's own (the module docstring)."""
    backend = request.param
    services, db_url, broker = None, None, None
    if backend == "production":
        production_required()
        # under /tmp itself: PostgreSQL runs as its own user, who cannot enter pytest's private folders
        services = Path(tempfile.mkdtemp(prefix="fil-fault-services."))
        urls = _own_services(services)
        db_url, broker = urls["FIL_TEST_POSTGRES_URL"], f"{urls['FIL_TEST_REDIS_URL']}/1"
    try:
        with stack_on(tmp_path_factory.mktemp(f"faults-{backend}"), backend, db_url, broker) as cloud:
            cloud.services_dir = services
            yield cloud
    finally:
        if services is not None:
            if broker:  # the outage test starts Redis again without services.sh's pid file
                subprocess.run(["redis-cli", "-u", broker, "shutdown", "nosave"], check=False, capture_output=True)
            subprocess.run([str(SERVICES), "stop", str(services)], check=False, capture_output=True, timeout=120)
            shutil.rmtree(services, ignore_errors=True)


def _round(stack, rid: int) -> dict:
    return stack.staff_client().round_get(rid)


def _wait(stack, rid: int, states: tuple[str, ...], timeout: float) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = _round(stack, rid)
        if r["state"] in states:
            return r
        time.sleep(0.5)
    raise AssertionError(f"round {rid} never reached {states}: {r['state']}\n{stack.logs()}")


def test_a_round_whose_worker_is_killed_mid_training_still_publishes_once(stack, trained_models):  # noqa: F811
    tokens = {s: stack.create_robot(f"crash-{s}-{stack.backend}", s) for s in PRIVATE}
    for sensor, data in trained_models.items():
        up = _upload(stack, tokens[sensor], sensor, data, str(uuid.uuid4()))
        assert up.status_code == 201, f"{up.text}\n{stack.logs()}"
    # enough epochs that the guides are still training when the worker dies
    rid = stack.staff_client().round_start(epochs=20)["id"]
    before = _wait(stack, rid, ("training", "published", "failed"), 300)
    assert before["state"] == "training", before
    t_kill = time.time()
    stack.kill_worker()  # SIGKILL to the process group: the tasks in flight are never acknowledged
    stack.start_worker()
    after = _wait(stack, rid, ("published", "failed"), 600)
    recovery_s = time.time() - t_kill
    assert after["state"] == "published", f"{after.get('error')}\n{stack.logs()}"
    assert sorted(g["sensor"] for g in after["guides"]) == sorted(after["sensors"])  # one guide per sensor
    assert after["attempts"] == 1  # labelling was not repeated: only the missing guides were re-sent
    print(f"[{stack.backend}] killed in training, published {recovery_s:.0f} s later")
    for sensor in after["sensors"]:
        assert stack.staff_client().guide(sensor, rid)["round"] == rid
    health = requests.get(f"{stack.url}/api/v1/health/", timeout=10).json()
    assert health["ok"], health


def _redis(stack, action: str) -> None:
    from urllib.parse import urlsplit  # noqa: PLC0415

    port = str(urlsplit(stack.env["CELERY_BROKER_URL"]).port)
    if action == "stop":
        subprocess.run(["redis-cli", "-p", port, "shutdown", "nosave"], check=False, capture_output=True, timeout=30)
    else:
        subprocess.run(
            [
                "redis-server",
                "--bind",
                "127.0.0.1",
                "--port",
                port,
                "--daemonize",
                "yes",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            check=True,
            capture_output=True,
            timeout=30,
        )
        for _ in range(100):
            ping = subprocess.run(["redis-cli", "-p", port, "ping"], check=False, capture_output=True, timeout=5)
            if ping.returncode == 0:
                return
            time.sleep(0.1)


def test_a_broker_outage_loses_no_upload_and_no_round(stack, trained_models):  # noqa: F811

    if stack.backend != "production":
        pytest.skip("the embedded broker is a folder: it cannot go down apart from the disk")
    tokens = {s: stack.create_robot(f"outage-{s}", s) for s in PRIVATE}
    _redis(stack, "stop")
    try:
        for sensor, data in trained_models.items():  # uploads need no broker
            up = _upload(stack, tokens[sensor], sensor, data, str(uuid.uuid4()))
            assert up.status_code == 201, up.text
        resp = requests.post(f"{stack.url}/api/v1/rounds/", json={"epochs": 2}, auth=stack.staff, timeout=60)
        assert resp.status_code == 201, f"{resp.text}\n{stack.logs()}"  # stored, queued, not sent
        rid = resp.json()["id"]
        r = _round(stack, rid)
        assert r["state"] == "pending" and r["sent_at"] is None
        health = requests.get(f"{stack.url}/api/v1/health/", timeout=30).json()
        assert not health["ok"] and not health["broker"]["ok"]
    finally:
        _redis(stack, "start")
    t0 = time.time()
    after = _wait(stack, rid, ("published", "failed"), 600)
    assert after["state"] == "published", f"{after.get('error')}\n{stack.logs()}"
    assert sorted(g["sensor"] for g in after["guides"]) == sorted(after["sensors"])
    print(f"[{stack.backend}] broker back, round published {time.time() - t0:.0f} s later")


def test_a_database_restart_under_uploads_stores_each_upload_exactly_once(stack, trained_models):  # noqa: F811
    import hashlib  # noqa: PLC0415
    import threading  # noqa: PLC0415

    import torch  # noqa: PLC0415

    from fil.wire import policy_decode, policy_encode  # noqa: PLC0415
    from robot_client.http import CloudClient  # noqa: PLC0415

    if stack.backend != "production":
        pytest.skip("restarts the stack's own PostgreSQL server: production only")
    token = stack.create_robot(f"restart-{uuid.uuid4().hex[:6]}", "rgb")
    client = CloudClient(stack.url, token, retries=10, backoff=0.5)
    model = policy_decode(trained_models["rgb"]).to_model()
    blobs = []
    for i in range(8):  # eight distinct models: each upload is told apart by its bytes and its key
        with torch.no_grad():
            model.head[-2].bias.fill_(0.001 * i)
        blobs.append(policy_encode(model))
    results, errors = {}, []

    def robot() -> None:
        for i, blob in enumerate(blobs):
            try:
                results[i] = client.upload(blob, sensor="rgb", preset="fast", metrics={"i": i}, key=f"restart-{i}")
            except Exception as e:  # reported below
                errors.append(f"upload {i}: {e}")
            time.sleep(0.3)

    t = threading.Thread(target=robot)
    t.start()
    time.sleep(0.8)  # a couple of uploads in, the database goes away and comes back
    root = Path(__file__).resolve().parents[2]
    subprocess.run(
        [str(root / "scripts" / "services.sh"), "restart-pg", str(stack.services_dir)],
        check=True,
        timeout=120,
    )
    t.join(timeout=600)
    assert not errors, f"{errors}\n{stack.logs()}"
    mine = client._json("GET", "uploads/?limit=100")
    rows = mine["results"]
    assert mine["count"] == len(blobs) and len({r["sha256"] for r in rows}) == len(blobs)  # none lost or doubled
    assert sorted(r["id"] for r in results.values()) == sorted(r["id"] for r in rows)
    assert {hashlib.sha256(b).hexdigest() for b in blobs} == {r["sha256"] for r in rows}
    # every file on disk belongs to a row: no upload left a file behind when its transaction failed
    on_disk = [p for p in (stack.data_dir / "media" / "uploads").rglob("*") if p.is_file()]
    # a plain request with no retry, after the restart: persistent connections were checked, none is dead
    staff = requests.get(f"{stack.url}/api/v1/uploads/?limit=100", auth=stack.staff, timeout=30)
    assert staff.status_code == 200, staff.text
    assert len(on_disk) == staff.json()["count"], (on_disk, staff.json()["count"])
