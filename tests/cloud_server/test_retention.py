"""Retention (cloud_server.federation.retention): old uploads' files go by policy, never one a row needs."""

from __future__ import annotations

from pathlib import Path

from django.conf import settings as dj_settings
from django.core.files.uploadedfile import SimpleUploadedFile

from cloud_server.federation.models import FusionRound, RoundState, Upload
from cloud_server.federation.retention import disk_used, prune_uploads, uploads_kept

from .conftest import client_for, model_bytes


def _upload(robot, seed: int) -> Upload:
    form = {
        "file": SimpleUploadedFile("m", model_bytes(robot[0].sensor, seed)),
        "sensor": robot[0].sensor,
        "preset": "fast",
    }
    resp = client_for(robot[1]).post("/api/v1/uploads/", form, format="multipart")
    assert resp.status_code == 201, resp.content
    return Upload.objects.get(pk=resp.json()["id"])


def _round(state: str, uploads: list[Upload], finished_offset: int = 0) -> FusionRound:
    from datetime import timedelta  # noqa: PLC0415

    from django.utils import timezone  # noqa: PLC0415

    r = FusionRound.objects.create(state=state, sensors=["rgb"])
    r.uploads.set(uploads)
    if state in ("published", "degraded"):
        FusionRound.objects.filter(pk=r.pk).update(finished_at=timezone.now() + timedelta(seconds=finished_offset))
    return r


def _on_disk(u: Upload) -> bool:
    return bool(u.file.name) and (Path(dj_settings.MEDIA_ROOT) / u.file.name).exists()


def test_pruning_keeps_every_file_a_kept_row_needs(robots, settings, django_capture_on_commit_callbacks):
    rgb = robots["rgb"]
    ups = [_upload(rgb, s) for s in range(1, 7)]  # one robot, six uploads in turn
    old = _round(RoundState.PUBLISHED, ups[0:2], finished_offset=-300)
    recent = _round(RoundState.PUBLISHED, ups[2:3], finished_offset=-100)
    failed = _round(RoundState.FAILED, ups[3:4])  # may be re-run with the same inputs
    running = _round(RoundState.TRAINING, ups[4:5])
    # ups[5] is the robot's newest: the next round's input
    settings.FIL_RETAIN_ROUNDS = 0
    assert prune_uploads().pruned == []  # the default prunes nothing
    with django_capture_on_commit_callbacks(execute=True):
        res = prune_uploads(retain_rounds=1)
    assert sorted(res.pruned) == [ups[0].id, ups[1].id]  # only the older finished round's inputs
    assert res.freed_bytes == ups[0].size + ups[1].size
    for u in Upload.objects.all():
        if u.id in res.pruned:
            assert u.file.name == "" and u.pruned_at is not None and u.sha256  # the row stays, without its file
        else:
            assert _on_disk(u), u  # every row that keeps a name finds its file
    assert uploads_kept(1) >= {ups[2].id, ups[3].id, ups[4].id, ups[5].id}
    assert {old.id, recent.id, failed.id, running.id} == set(FusionRound.objects.values_list("id", flat=True))
    with django_capture_on_commit_callbacks(execute=True):
        assert prune_uploads(retain_rounds=1).pruned == []  # nothing twice


def test_disk_used_counts_each_folder(robots, settings, tmp_path):
    settings.FIL_SCENE_DIR = tmp_path / "scenes"
    (tmp_path / "scenes" / "a").mkdir(parents=True)
    (tmp_path / "scenes" / "a" / "shard").write_bytes(b"x" * 10)
    u = _upload(robots["rgb"], 1)
    used = disk_used()
    assert used["scenes"] == 10 and used["uploads"] >= u.size and used["guides"] == 0
