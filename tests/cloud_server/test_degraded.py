"""Degenerate rounds (issue 16, item 5): fused labels that collapsed end the round as degraded, with the
reason for staff, the API and the admin; its guides are published only with FIL_PUBLISH_DEGRADED, and then
every guide says it is degraded.

The fixture models are untrained, so their round collapses by the default thresholds (the conftest turns
the check off for every other test; these set the defaults back).
"""

from __future__ import annotations

import pytest

from cloud_server.federation.errors import RoundConflict
from cloud_server.federation.models import FusionRound, RoundState
from cloud_server.federation.rounds import round_fail, round_rerun, round_start
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_guide_run, round_label_run
from fil.fusion.collapse import LABEL_STD_MIN, MODEL_STD_MIN

from .conftest import client_for, model_bytes


@pytest.fixture
def collapse_check(settings):
    settings.FIL_DEGRADED_LABEL_STD = LABEL_STD_MIN
    settings.FIL_DEGRADED_MODEL_STD = MODEL_STD_MIN
    return settings


@pytest.fixture
def untrained(robots):
    return [
        upload_create(robot=robots[s][0], data=model_bytes(s, seed=i), sensor=s, preset="fast")[0]
        for i, s in enumerate(("rgb", "depth", "segmentation"))
    ]


@pytest.fixture
def admin_client(client, django_user_model):
    client.force_login(django_user_model.objects.create_superuser("admin", "a@example.org", "pw"))
    return client


def test_a_round_of_collapsed_labels_ends_degraded_with_no_guides(
    collapse_check, untrained, scenes, robots, staff_client, admin_client, django_capture_on_commit_callbacks
):
    r = round_start(epochs=1)
    with django_capture_on_commit_callbacks(execute=False) as queued:
        assert round_label_run(r.id)
    r.refresh_from_db()
    assert r.state == RoundState.DEGRADED and r.degraded and r.finished_at and queued == []  # no guide task
    assert "fused labels vary by" in r.degraded_reason and "3 of the 3 private models are near-constant" in (
        r.degraded_reason
    )
    collapse = r.stats["collapse"]
    assert collapse["degraded"] and collapse["label_std"] < LABEL_STD_MIN and collapse["near_constant_models"] == 3
    assert not r.guides.exists() and r.progress["stage"] == "degraded"
    # staff and the round's robots are told why, in the API; nothing to fetch
    staff = staff_client.get(f"/api/v1/rounds/{r.id}/").json()
    assert staff["state"] == "degraded" and staff["degraded"] and staff["degraded_reason"] == r.degraded_reason
    robot = client_for(robots["rgb"][1])
    seen = robot.get(f"/api/v1/rounds/{r.id}/").json()
    assert seen["state"] == "degraded" and seen["degraded_reason"] == r.degraded_reason
    assert robot.get("/api/v1/guides/rgb/").status_code == 404
    # and the operator, in the admin
    page = admin_client.get(f"/admin/federation/fusionround/{r.id}/change/").content.decode()
    assert "yes (no guides)" in page and "near-constant" in page
    # it is an end: not failed by a late duplicate, not offered again
    round_fail(r.id, "late duplicate")
    r.refresh_from_db()
    assert r.state == RoundState.DEGRADED and r.error == ""
    with pytest.raises(RoundConflict):
        round_rerun(r.id)


def test_with_publish_degraded_the_guides_are_published_and_say_so(collapse_check, untrained, scenes, robots):
    collapse_check.FIL_PUBLISH_DEGRADED = True
    r = round_start(epochs=1, sensors=["rgb"])
    assert round_label_run(r.id)
    assert FusionRound.objects.get(pk=r.id).state == RoundState.TRAINING
    round_guide_run(r.id, "rgb")
    r.refresh_from_db()
    assert r.state == RoundState.PUBLISHED and r.degraded
    g = client_for(robots["rgb"][1]).get("/api/v1/guides/rgb/").json()
    assert g["round"] == r.id and g["degraded"] is True and g["degraded_reason"] == r.degraded_reason


def test_a_healthy_round_is_not_degraded(untrained, scenes, staff_client):
    # the conftest's thresholds (0) stand for models that vary: nothing collapses
    r = round_start(epochs=1, sensors=["rgb"])
    round_label_run(r.id)
    round_guide_run(r.id, "rgb")
    r.refresh_from_db()
    assert r.state == RoundState.PUBLISHED and not r.degraded and r.stats["collapse"]["reason"] is None
    g = staff_client.get("/api/v1/guides/rgb/").json()
    assert g["degraded"] is False and g["degraded_reason"] == ""
