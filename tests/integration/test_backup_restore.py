"""Backup and restore on the real stack (issue 37): a cloud with a published round is backed up
(``fil-cloud backup``), restored into an empty cloud of the same kind (``fil-cloud restore``), and a robot
of the first cloud, with its own token, fetches the same guide from the second (same ETag, same bytes). A
backup whose file was altered is refused, naming the file, and the empty cloud stays empty."""

from __future__ import annotations

import json
import uuid

import pytest
import requests

from onebox.cloud import LocalCloud

from .conftest import SETTINGS, _drop_postgres, _fresh_postgres, redis_broker
from .test_faults import _wait
from .test_round_end_to_end import PRIVATE, _upload, trained_models  # noqa: F401 (the fixture)


def _guide(cloud, token: str, sensor: str) -> tuple[str, bytes]:
    h = {"Authorization": f"Bearer {token}"}
    w = requests.get(f"{cloud.url}/api/v1/guides/{sensor}/weights/", headers=h, timeout=60)
    assert w.status_code == 200, w.text
    return w.headers["ETag"], w.content


def _empty_cloud(stack, folder):
    database = db_url = broker = None
    if stack.backend == "production":
        database, db_url = _fresh_postgres()
        broker = redis_broker()
    cloud = LocalCloud(folder, database_url=db_url, broker_url=broker, settings=SETTINGS)
    cloud.data_dir.mkdir(parents=True)
    cloud.manage("migrate", "--noinput")
    return cloud, database


def test_a_backup_restored_into_an_empty_cloud_serves_the_same_guides(stack, trained_models, tmp_path):  # noqa: F811
    tokens = {s: stack.create_robot(f"bk-{s}-{stack.backend}", s) for s in PRIVATE}
    for sensor, data in trained_models.items():
        assert _upload(stack, tokens[sensor], sensor, data, str(uuid.uuid4())).status_code == 201
    rid = stack.staff_client().round_start(epochs=1)["id"]
    assert _wait(stack, rid, ("published", "failed"), 600)["state"] == "published"
    before = {s: _guide(stack, tokens[s], s) for s in PRIVATE}

    out = tmp_path / "backup"
    print(stack.manage("backup", str(out)))
    manifest = json.loads((out / "manifest.json").read_text())
    paths = [f["path"] for f in manifest["files"]]
    assert any(p.startswith("media/guides/") for p in paths) and any(p.startswith("media/uploads/") for p in paths)
    assert any(p.startswith("scenes/") for p in paths)

    # an altered backup is refused before anything is touched
    bad = tmp_path / "altered"
    stack.manage("backup", str(bad))
    victim = next(p for p in (bad / "media" / "guides").iterdir())
    victim.write_bytes(victim.read_bytes()[:-1] + b"\0")
    other, database = _empty_cloud(stack, tmp_path / "other")
    try:
        with pytest.raises(RuntimeError, match=r"does not match the manifest's SHA-256"):
            other.manage("restore", str(bad))
        with pytest.raises(RuntimeError, match=r"does not match"):
            other.manage("restore", "--check", str(bad))
        assert not (other.data_dir / "media").exists()  # nothing of it was placed

        print(other.manage("restore", str(out)))
        with pytest.raises(RuntimeError, match="restore goes into an empty cloud"):
            other.manage("restore", str(out))  # the second time, it is no longer empty
        other.start()
        for sensor in PRIVATE:  # the robot's token came with the database
            assert _guide(other, tokens[sensor], sensor) == before[sensor]
        other.staff = stack.staff  # the operator's account came with the database too
        r = other.staff_client().round_get(rid)
        assert r["state"] == "published" and {g["sensor"] for g in r["guides"]} == set(PRIVATE)
    finally:
        other.stop()
        if database:
            _drop_postgres(database)
