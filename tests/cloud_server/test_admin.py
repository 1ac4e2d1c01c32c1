"""The admin: round list and detail with participants, statistics and plots; the re-run action."""

from __future__ import annotations

import pytest

from cloud_server.federation.models import RoundState
from cloud_server.federation.rounds import round_fail, round_start
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_guide_run, round_label_run

from .conftest import model_bytes


@pytest.fixture
def admin_client(client, django_user_model):
    user = django_user_model.objects.create_superuser("admin", "a@example.org", "pw")
    client.force_login(user)
    return client


@pytest.fixture
def finished(robots, scenes):
    for i, s in enumerate(("rgb", "depth", "segmentation")):
        upload_create(robot=robots[s][0], data=model_bytes(s, i), sensor=s, preset="fast", metrics={"val_mae": 0.1})
    r = round_start(epochs=2, sensors=["rgb", "depth"])
    round_label_run(r.id)
    for s in r.sensors:
        round_guide_run(r.id, s)
    return r


def test_round_list_and_detail(admin_client, finished):
    listing = admin_client.get("/admin/federation/fusionround/")
    assert listing.status_code == 200 and b"published" in listing.content
    assert b"data:image/png" not in listing.content  # no plots (and no tensors) in list views
    page = admin_client.get(f"/admin/federation/fusionround/{finished.id}/change/").content.decode()
    for robot in ("rgb-robot", "depth-robot", "segmentation-robot"):
        assert robot in page
    assert "val_mae=0.1" in page  # reported metrics of the participants
    assert "160 scenes" in page and "against the audit subset" in page
    assert page.count('class="fil-plot"') == 4  # labels, spread, audit, training curves
    sampling = finished.guides.get(sensor="rgb").metrics["sampling"]  # FIL_GUIDE_OBSTACLE_REPEAT's default, 4
    assert f"{sampling['obstacle_scenes']:,} of 160, 4x an epoch" in page
    assert 'name="_save"' not in page  # read-only


def test_rerun_action_requeues_failed_rounds(admin_client, finished, robots, django_capture_on_commit_callbacks):
    failed = round_start(epochs=1)
    round_fail(failed.id, "boom")
    with django_capture_on_commit_callbacks() as queued:
        resp = admin_client.post(
            "/admin/federation/fusionround/",
            {"action": "rerun_failed", "_selected_action": [failed.id, finished.id]},
            follow=True,
        )
    assert resp.status_code == 200
    failed.refresh_from_db()
    finished.refresh_from_db()
    assert failed.state == RoundState.PENDING and finished.state == RoundState.PUBLISHED
    assert len(queued) == 1
    assert b"only failed rounds, and stale ones, are re-run" in resp.content


def test_scene_collection_list_shows_the_databases_composition(admin_client, db):
    from cloud_server.federation.models import SceneCollection  # noqa: PLC0415

    for name, fam, seed, w, sev, n, audit in (
        ("a", "coast", 1, "normal", 0.0, 30, False),
        ("b", "coast", 1, "fog", 0.6, 10, False),
        ("c", "town", 2, "normal", 0.0, 20, False),
        ("d", "town", 3, "normal", 0.0, 7, True),
    ):
        SceneCollection.objects.create(
            name=name, family=fam, seed=seed, weather=w, severity=sev, frames=n, folder=f"/x/{name}", audit=audit
        )
    page = admin_client.get("/admin/federation/scenecollection/").content.decode()
    assert "The scene database&#x27;s composition" in page or "The scene database's composition" in page
    assert "60 training scenes over 2 tracks (7 audit scenes" in page
    assert "<th>fog 0.6</th>" in page
    assert "<tr><td>coast</td><td>30</td><td>10</td><td>40</td></tr>" in page
    assert "<li>fog 0.6: visibility 76 m</li>" in page  # the severity in physical units
    assert "Frames: the cloud&#x27;s 64x64 frames" in page or "Frames: the cloud's 64x64 frames" in page
    assert "Captured at other sizes" not in page  # folders without a collection are not counted as other sizes


def test_the_composition_names_collections_captured_at_other_sizes(admin_client, db, scene_folders, settings):
    """Scenes captured at 64x64 while FIL_FRAME_SIZES now gives rgb 96: the page says so and names them."""
    from cloud_server.federation.models import SceneCollection  # noqa: PLC0415

    SceneCollection.objects.create(
        name="main", family="industrial", seed=1001, frames=160, folder=str(scene_folders / "main")
    )
    settings.FIL_FRAME_SIZES = {"rgb": 96, "depth": 64, "segmentation": 64}
    page = admin_client.get("/admin/federation/scenecollection/").content.decode().replace("&#x27;", "'")
    assert "Frames: the cloud's frames (rgb 96x96; depth, segmentation 64x64)" in page
    assert "no model of today's sizes can label them: main (run collect_scenes to recapture)" in page


def test_an_uploads_page_says_which_feature_statistics_it_carried(admin_client, robots):
    import numpy as np  # noqa: PLC0415

    from fil.ood import FeatureStats  # noqa: PLC0415

    stats = FeatureStats("pooled", np.zeros(64), np.ones(64), 1.5, 4000).to_json()
    with_stats = upload_create(
        robot=robots["rgb"][0], data=model_bytes("rgb", 0), sensor="rgb", preset="fast", feature_stats=stats
    )[0]
    without = upload_create(robot=robots["depth"][0], data=model_bytes("depth", 1), sensor="depth", preset="fast")[0]
    page = admin_client.get(f"/admin/federation/upload/{with_stats.id}/change/").content.decode()
    assert "pooled: 64 units over 4,000 frames, threshold 1.5" in page
    assert "none sent" in admin_client.get(f"/admin/federation/upload/{without.id}/change/").content.decode()
    assert "none sent" in admin_client.get("/admin/federation/upload/").content.decode()
