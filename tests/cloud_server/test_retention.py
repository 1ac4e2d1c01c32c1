"""Retention (cloud_server.federation.retention): old uploads' and guides' files go by policy, never one a
row needs."""

from __future__ import annotations

from pathlib import Path

from django.conf import settings as dj_settings
from django.core.files.base import ContentFile
from django.core.files.uploadedfile import SimpleUploadedFile

from cloud_server.federation.models import FusionRound, RoundState, Upload
from cloud_server.federation.retention import disk_used, guides_kept, prune_guides, prune_uploads, uploads_kept
from cloud_server.guides.models import Guide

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


def _guide(r: FusionRound, sensor: str) -> Guide:
    data = f"weights of {sensor} in round {r.id}".encode()
    return Guide.objects.create(
        round=r,
        sensor=sensor,
        preset="fast",
        file=ContentFile(data, name=f"g{r.id}{sensor}"),
        sha256="0" * 64,
        size=len(data),
    )


def test_guide_pruning_keeps_the_newest_and_the_served_and_old_ones_answer_410(
    robots, settings, django_capture_on_commit_callbacks, admin_client
):
    rounds = [_round(RoundState.PUBLISHED, [], finished_offset=t) for t in (-400, -300, -100)]
    training = _round(RoundState.TRAINING, [])  # its guides are still being made: never touched
    guides = {(r.id, s): _guide(r, s) for r in rounds for s in ("rgb", "depth")}
    depth_only = _round(RoundState.DEGRADED, [], finished_offset=-50)  # the newest finished, but not served
    newest_degraded = _guide(depth_only, "depth")
    partial = _guide(training, "rgb")
    settings.FIL_RETAIN_GUIDES = 0
    assert prune_guides().pruned == []  # the default keeps every guide
    with django_capture_on_commit_callbacks(execute=True):
        res = prune_guides(retain_guides=1)
    old, mid, new = rounds
    # rgb keeps its newest finished (round 3); depth keeps the degraded round's (newest finished) and the
    # one it serves as its newest (round 3's: guide_latest_for_sensor takes published rounds only)
    want = {guides[(r.id, s)].id for r in (old, mid) for s in ("rgb", "depth")}
    assert set(res.pruned) == want and res.freed_bytes == sum(Guide.objects.get(pk=i).size for i in want)
    assert guides_kept(1) >= {guides[(new.id, "rgb")].id, guides[(new.id, "depth")].id, newest_degraded.id, partial.id}
    for g in Guide.objects.all():
        if g.id in res.pruned:
            assert g.file.name == "" and g.pruned_at is not None and g.sha256  # the row stays, without its file
        else:
            assert g.file.name and (Path(dj_settings.MEDIA_ROOT) / g.file.name).exists(), g
    c = client_for(robots["rgb"][1])
    gone = c.get(f"/api/v1/rounds/{old.id}/guides/rgb/weights/")
    assert gone.status_code == 410 and gone.json()["error"]["code"] == "guide_pruned"
    assert "GET guides/rgb/ for the newest" in gone.json()["error"]["message"]
    meta = c.get(f"/api/v1/rounds/{old.id}/guides/rgb/").json()  # what it was is still told
    assert meta["pruned_at"] is not None and meta["round"] == old.id
    served = c.get("/api/v1/guides/rgb/weights/")
    assert served.status_code == 200 and served["X-Fil-Round"] == str(new.id)
    with django_capture_on_commit_callbacks(execute=True):
        assert prune_guides(retain_guides=1).pruned == []  # nothing twice
    settings.FIL_RETAIN_GUIDES = 1
    listing = admin_client.get("/admin/federation/fusionround/").content.decode()
    assert "newest 1 of finished rounds" in listing
    assert f"{len(want)} guide files pruned so far" in listing
