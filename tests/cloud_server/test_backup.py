"""The backup's manifest checks (cloud_server.federation.backup): a backup restores only as it was made."""

from __future__ import annotations

import json

import pytest

from cloud_server.federation.backup import BackupError, backup, restore, verify


@pytest.fixture
def saved(transactional_db, settings, tmp_path):  # SQLite's backup API needs no open transaction
    settings.MEDIA_ROOT = tmp_path / "media"
    settings.FIL_SCENE_DIR = tmp_path / "scenes"
    (tmp_path / "media" / "guides").mkdir(parents=True)
    (tmp_path / "media" / "guides" / "g.safetensors").write_bytes(b"weights")
    (tmp_path / "scenes" / "town-1").mkdir(parents=True)
    (tmp_path / "scenes" / "town-1" / "meta.json").write_text("{}")
    return backup(tmp_path / "backup")


def test_a_backup_lists_every_file_with_its_hash_and_verifies(saved):
    m = verify(saved.folder)
    paths = {f["path"] for f in m["files"]}
    assert paths == {"db.sqlite3", "media/guides/g.safetensors", "scenes/town-1/meta.json"}
    assert m["engine"] == "sqlite" and saved.files == 3
    with pytest.raises(BackupError, match="not empty"):
        backup(saved.folder)


def test_a_missing_an_extra_or_an_unreadable_manifest_is_refused(saved):
    extra = saved.folder / "media" / "guides" / "planted.safetensors"
    extra.write_bytes(b"x")
    with pytest.raises(BackupError, match=r"planted\.safetensors is in the backup but not in its manifest"):
        verify(saved.folder)
    extra.unlink()
    (saved.folder / "scenes" / "town-1" / "meta.json").unlink()
    with pytest.raises(BackupError, match=r"scenes/town-1/meta\.json is in the manifest but not in the backup"):
        verify(saved.folder)
    (saved.folder / "manifest.json").write_text("[1, 2]")
    with pytest.raises(BackupError, match="not a backup manifest"):
        verify(saved.folder)
    (saved.folder / "manifest.json").unlink()
    with pytest.raises(BackupError, match="not a backup"):
        verify(saved.folder)


def test_a_path_out_of_the_backup_is_refused(saved):
    m = json.loads((saved.folder / "manifest.json").read_text())
    m["files"].append({"path": "../outside", "sha256": "0" * 64, "bytes": 1})
    (saved.folder / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BackupError, match=r"\.\./outside is in the manifest but not in the backup"):
        verify(saved.folder)


def test_restore_goes_into_an_empty_cloud_only(saved):
    from cloud_server.robots.models import Robot  # noqa: PLC0415

    Robot.objects.create(name="already-here", sensor="rgb")
    with pytest.raises(BackupError, match="already holds Robot rows"):
        restore(saved.folder)


@pytest.mark.django_db
def test_inside_a_transaction_a_sqlite_backup_is_refused_not_hung(tmp_path):
    with pytest.raises(BackupError, match="outside a transaction"):
        backup(tmp_path / "b")
