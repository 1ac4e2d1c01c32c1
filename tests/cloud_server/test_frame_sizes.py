"""A cloud whose sensors' frames differ in size (FIL_FRAME_SIZES, e.g. rgb at 96x96 for ``fine96``): the
scene database captured at those sizes, uploads and guides taken only in presets that fit their sensor,
and a model that does not fit the scenes on disk left out of a round with the sizes named."""

from __future__ import annotations

import json

import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from django.core.management import call_command

from cloud_server.federation.models import FusionRound, SceneCollection, Upload
from cloud_server.federation.rounds import round_start
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_guide_run, round_label_run
from fil.dataset import ShardDataset
from fil.policy import policy_build
from fil.wire import policy_decode, policy_encode

from .conftest import client_for, model_bytes

RGB96 = {"rgb": 96, "depth": 64, "segmentation": 64}


def _error(resp, status: int, code: str) -> dict:
    assert resp.status_code == status, resp.content
    body = resp.json()["error"]
    assert body["code"] == code, body
    return body


@pytest.fixture
def rgb96(settings):
    settings.FIL_FRAME_SIZES = dict(RGB96)
    settings.FIL_GUIDE_SENSOR_PRESETS = {"rgb": "fine96"}
    settings.FIL_GUIDE_OBSTACLE_REPEAT = 1
    return settings


def _form(sensor: str, preset: str) -> dict:
    k = 9 if sensor == "segmentation" else 0
    data = policy_encode(policy_build(sensor, preset, num_classes=k))
    return {"file": SimpleUploadedFile("m.safetensors", data), "sensor": sensor, "preset": preset}


def test_uploads_and_rounds_take_only_presets_that_fit_their_sensors_frames(robots, staff_client, rgb96):
    rgb, depth = client_for(robots["rgb"][1]), client_for(robots["depth"][1])
    assert rgb.post("/api/v1/uploads/", _form("rgb", "fine96"), format="multipart").status_code == 201
    body = _error(rgb.post("/api/v1/uploads/", _form("rgb", "fast"), format="multipart"), 400, "invalid")
    assert "preset 'fast' takes 64x64 frames but this cloud's rgb frames are 96x96" in body["message"]
    assert "the presets for rgb here: fine96" in body["message"]
    body = _error(depth.post("/api/v1/uploads/", _form("depth", "fine96"), format="multipart"), 400, "invalid")
    assert "this cloud's depth frames are 64x64; the presets for depth here: fast, paper, wide, fine" in body["message"]
    form = {**_form("rgb", "fine96"), "preset": "huge"}
    body = _error(rgb.post("/api/v1/uploads/", form, format="multipart"), 400, "invalid")
    assert "(the presets of the cloud's frames (rgb 96x96; depth, segmentation 64x64))" in body["message"]
    assert list(Upload.objects.values_list("sensor", "preset")) == [("rgb", "fine96")]  # the refused: nothing
    # a round whose rgb guide would take another size is refused before anything is queued
    body = _error(staff_client.post("/api/v1/rounds/", {"preset": "wide"}, format="json"), 400, "preset_misfit")
    assert "preset 'wide' takes 64x64 frames but this cloud's rgb frames are 96x96" in body["message"]
    body = _error(
        staff_client.post("/api/v1/rounds/", {"sensor_presets": {"rgb": "fine96", "depth": "fine96"}}, format="json"),
        400,
        "preset_misfit",
    )
    assert "depth frames are 64x64" in body["message"]
    assert not FusionRound.objects.exists()


def test_the_default_cloud_refuses_fine96_naming_its_frames(robots):
    body = _error(
        client_for(robots["rgb"][1]).post("/api/v1/uploads/", _form("rgb", "fine96"), format="multipart"),
        400,
        "invalid",
    )
    assert "not one of: fast, paper, wide, fine (the presets of the cloud's 64x64 frames)" in body["message"]
    assert not Upload.objects.exists()


@pytest.mark.django_db
def test_collect_scenes_captures_each_sensor_at_its_size_and_recaptures_after_a_change(rgb96, tmp_path, capsys):
    rgb96.FIL_SCENE_DIR = tmp_path / "scenes"
    call_command("collect_scenes", "--families", "industrial", "--frames", "12")
    (c,) = SceneCollection.objects.all()
    meta = json.loads((tmp_path / "scenes" / c.name / "meta.json").read_text())
    assert meta["frame_sizes"] == RGB96
    ds = ShardDataset(c.folder, ["rgb", "depth", "segmentation"], require_labels=False)
    assert (ds.frame_size_of("rgb"), ds.frame_size_of("depth"), ds.frame_size_of("segmentation")) == (
        (96, 96),
        (64, 64),
        (64, 64),
    )
    call_command("collect_scenes", "--families", "industrial", "--frames", "12")  # same sizes: kept
    assert "exists, kept" in capsys.readouterr().out
    rgb96.FIL_FRAME_SIZES = {"rgb": 64, "depth": 64, "segmentation": 64}
    call_command("collect_scenes", "--families", "industrial", "--frames", "12")
    assert "recaptured" in capsys.readouterr().out
    meta = json.loads((tmp_path / "scenes" / c.name / "meta.json").read_text())
    assert meta["frame_sizes"] == {"rgb": 64, "depth": 64, "segmentation": 64}


def test_a_round_at_96_trains_and_serves_a_fine96_rgb_guide(robots, rgb96, tmp_path):
    rgb96.FIL_SCENE_DIR = tmp_path / "scenes"
    call_command("collect_scenes", "--families", "industrial", "--frames", "40")
    for i, (sensor, preset) in enumerate((("rgb", "fine96"), ("depth", "fast"))):
        k = 0
        data = policy_encode(policy_build(sensor, preset, num_classes=k, seed=i))
        upload_create(robot=robots[sensor][0], data=data, sensor=sensor, preset=preset)
    r = round_start(epochs=1, sensors=["rgb", "depth"])
    assert round_label_run(r.id)
    for s in r.sensors:
        round_guide_run(r.id, s)
    r = FusionRound.objects.get(pk=r.id)
    assert r.state == "published", r.error
    assert r.stats["participants"] == 2 and r.stats["excluded"] == []
    guides = {g.sensor: g for g in r.guides.all()}
    assert (guides["rgb"].preset, guides["depth"].preset) == ("fine96", "fast")
    assert policy_decode(guides["rgb"].file.read(), expected_sensor="rgb").preset == "fine96"


def test_a_model_that_does_not_fit_the_scenes_on_disk_is_left_out_with_the_sizes(robots, scenes, rgb96):
    """Scenes captured at 64x64 before FIL_FRAME_SIZES gave rgb 96: the fine96 upload cannot label them, so
    it is left out with the reason (its robot sees it in its upload's detail) and the others fuse."""
    up = upload_create(
        robot=robots["rgb"][0], data=policy_encode(policy_build("rgb", "fine96")), sensor="rgb", preset="fine96"
    )[0]
    upload_create(robot=robots["depth"][0], data=model_bytes("depth"), sensor="depth", preset="fast")
    r = round_start(epochs=1, sensors=["depth"])
    assert round_label_run(r.id)
    round_guide_run(r.id, "depth")
    r = FusionRound.objects.get(pk=r.id)
    assert r.state == "published", r.error
    (ex,) = r.stats["excluded"]
    assert ex["upload"] == up.id and r.stats["participants"] == 1
    assert "takes 96x96 frames but the scene database's rgb frames are 64x64" in ex["reason"]
    detail = client_for(robots["rgb"][1]).get(f"/api/v1/uploads/{up.id}/").json()
    assert detail["exclusions"] == [{"round": r.id, "reason": ex["reason"]}]
