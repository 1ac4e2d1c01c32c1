from __future__ import annotations

import pytest
from rest_framework.test import APIClient

from cloud_server.federation.models import SceneCollection
from cloud_server.robots.services import robot_create
from fil.policy import policy_build
from fil.wire import policy_encode


@pytest.fixture(autouse=True)
def _media(settings, tmp_path):
    settings.MEDIA_ROOT = tmp_path / "media"
    settings.FIL_SCENE_DIR = tmp_path / "scenes"
    settings.FIL_ONLINE_EVERY = 0
    # the fixture models are untrained (fresh weights vary by about 1e-4 over the scenes), so every round
    # of theirs would be degraded: the collapse check is off here except in the tests of it, which set
    # the thresholds back (tests/cloud_server/test_degraded.py)
    settings.FIL_DEGRADED_LABEL_STD = 0.0
    settings.FIL_DEGRADED_MODEL_STD = 0.0


@pytest.fixture
def robots(db):
    """One robot per sensor, with its token."""
    out = {}
    for sensor in ("rgb", "depth", "segmentation"):
        robot, token = robot_create(name=f"{sensor}-robot", sensor=sensor)
        out[sensor] = (robot, token)
    return out


def client_for(token: str | None = None) -> APIClient:
    c = APIClient()
    if token:
        c.credentials(HTTP_AUTHORIZATION=f"Bearer {token}")
    return c


@pytest.fixture
def staff_client(db, django_user_model):
    user = django_user_model.objects.create_user("op", password="pw", is_staff=True)
    c = APIClient()
    c.force_authenticate(user)
    return c


def model_bytes(sensor: str, seed: int = 0) -> bytes:
    return policy_encode(policy_build(sensor, num_classes=9 if sensor == "segmentation" else 0, seed=seed))


@pytest.fixture(scope="session")
def scene_folders(tmp_path_factory):
    """Small multi-sensor scene collections from sim: 160 unlabeled town scenes, 80 audit scenes."""
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    root = tmp_path_factory.mktemp("scenes")
    collect(CollectConfig("industrial", 1001, 160, unlabeled=True, episode_frames=40), root / "main", progress=False)
    collect(CollectConfig("industrial", 1501, 80, episode_frames=40), root / "audit", progress=False)
    return root


@pytest.fixture
def scenes(db, scene_folders):
    SceneCollection.objects.create(
        name="main", family="industrial", seed=1001, frames=160, folder=str(scene_folders / "main")
    )
    SceneCollection.objects.create(
        name="audit", family="industrial", seed=1501, frames=80, folder=str(scene_folders / "audit"), audit=True
    )
