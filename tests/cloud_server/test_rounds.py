"""Fusion rounds through the services: state transitions, idempotency, failure and re-run, online mode.

The services are called directly (they are what the Celery tasks call); the real worker process is in
tests/integration.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from safetensors.numpy import load_file

from cloud_server.federation import rounds
from cloud_server.federation.errors import NoParticipants, NoScenes, RoundConflict
from cloud_server.federation.models import FusionRound, RoundState, SceneCollection, Upload
from cloud_server.federation.rounds import (
    round_dir,
    round_fail,
    round_rerun,
    round_start,
)
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_guide_run, round_label_run
from cloud_server.guides.models import Guide
from fil.errors import UnknownNameError
from fil.wire import policy_decode

from .conftest import client_for, model_bytes


@pytest.fixture
def uploads(robots):
    return [
        upload_create(robot=robots[s][0], data=model_bytes(s, seed=i), sensor=s, preset="fast")[0]
        for i, s in enumerate(("rgb", "depth", "segmentation"))
    ]


def _run(r: FusionRound) -> FusionRound:
    assert round_label_run(r.id)
    for s in r.sensors:
        round_guide_run(r.id, s)
    return FusionRound.objects.get(pk=r.id)


def test_a_round_goes_pending_labelling_training_published(uploads, scenes, django_capture_on_commit_callbacks):
    with django_capture_on_commit_callbacks() as queued:
        r = round_start(epochs=2, sensors=["rgb", "depth"])
    assert r.state == RoundState.PENDING and len(queued) == 1  # the label task is queued on commit
    assert set(r.uploads.all()) == set(uploads)
    round_label_run(r.id)
    r.refresh_from_db()
    assert r.state == RoundState.TRAINING and r.labelled_at and r.attempts == 1
    labels = load_file(str(round_dir(r.id) / "labels.safetensors"))["labels"]
    assert labels.shape == (160,) and np.isfinite(labels).all()
    st = r.stats
    assert st["scenes"] == 160 and st["participants"] == 3
    assert sum(st["label"]["histogram"]["counts"]) == 160
    assert {m["sensor"] for m in st["models"]} == {"rgb", "depth", "segmentation"}
    assert st["audit"]["scenes"] == 80 and st["audit"]["fused_mae"] >= 0
    round_guide_run(r.id, "rgb")
    r.refresh_from_db()
    assert r.state == RoundState.TRAINING  # one of two guides: not yet published
    round_guide_run(r.id, "depth")
    r.refresh_from_db()
    assert r.state == RoundState.PUBLISHED and r.finished_at and r.progress["fraction"] == 1.0
    for g in r.guides.all():
        data = g.file.read()
        assert policy_decode(data, expected_sensor=g.sensor).sha256 == g.sha256
        assert len(g.history["history"]) >= 2 and "audit_mae" in g.metrics


def test_running_tasks_twice_publishes_one_guide_per_sensor(uploads, scenes):
    r = _run(round_start(epochs=1, sensors=["depth"]))
    first = Guide.objects.get(round=r)
    assert not round_label_run(r.id)  # already past labelling: nothing happens
    round_guide_run(r.id, "depth")
    assert list(Guide.objects.filter(round=r)) == [first]
    assert FusionRound.objects.get(pk=r.id).attempts == 1


def test_a_failed_round_records_its_error_and_can_be_rerun(uploads, scenes):
    r = round_start(epochs=1, sensors=["rgb"])
    round_fail(r.id, "round_label failed: OSError: disk full")
    r.refresh_from_db()
    assert r.state == RoundState.FAILED and "disk full" in r.error
    with pytest.raises(RoundConflict):
        round_rerun(_run(round_start(epochs=1, sensors=["rgb"])).id)  # a published round cannot be re-run
    again = round_rerun(r.id)
    assert again.state == RoundState.PENDING and again.error == ""
    assert _run(again).state == RoundState.PUBLISHED


def test_a_round_needs_participants_and_scenes(robots, db, scenes):
    with pytest.raises(NoParticipants):
        round_start()


def test_a_round_needs_a_scene_database(uploads):
    with pytest.raises(NoScenes):
        round_start()


def test_participants_are_the_newest_upload_of_each_robot(robots, scenes):
    rgb = robots["rgb"][0]
    old = upload_create(robot=rgb, data=model_bytes("rgb", 1), sensor="rgb", preset="fast")[0]
    new = upload_create(robot=rgb, data=model_bytes("rgb", 2), sensor="rgb", preset="fast")[0]
    r = round_start(epochs=1)
    assert list(r.uploads.all()) == [new] and old not in r.uploads.all()


def test_online_mode_starts_a_round_every_f_uploads_and_a_pending_one_takes_the_newest(
    robots, scenes, settings, django_capture_on_commit_callbacks
):
    settings.FIL_ONLINE_EVERY = 2
    c = client_for(robots["rgb"][1])

    def up(seed):
        form = {"file": SimpleUploadedFile("m", model_bytes("rgb", seed)), "sensor": "rgb", "preset": "fast"}
        assert c.post("/api/v1/uploads/", form, format="multipart").status_code == 201

    with django_capture_on_commit_callbacks():
        for seed in range(3):
            up(seed)
    (first,) = FusionRound.objects.order_by("id")  # after upload 2
    ups = list(Upload.objects.order_by("id"))
    assert first.mode == "online" and first.uploads.get() == ups[1]  # it fuses the newest model at its start
    rounds.round_label_begin(first.id)  # a worker takes it
    with django_capture_on_commit_callbacks():
        for seed in range(3, 8):
            up(seed)
    # upload 4 starts a second round; no worker takes it, so the rounds due after uploads 6 and 8 join it:
    # it fuses the newest model when it starts, instead of three rounds queueing behind one another
    later = list(FusionRound.objects.order_by("id"))[1:]
    ups = list(Upload.objects.order_by("id"))
    assert [r.mode for r in later] == ["online"] and later[0].uploads.get() == ups[7]
    assert later[0].progress["rounds_joined"] == 2 and "2 round(s) due" in later[0].requested_by
    assert FusionRound.objects.get(pk=first.id).uploads.get() == ups[1]  # a round already taken keeps its own


def test_a_task_that_finally_fails_records_the_failure_on_the_round(uploads, scenes):
    from cloud_server.federation.tasks import TRANSIENT, round_label  # noqa: PLC0415

    r = round_start(epochs=1)
    assert round_label.acks_late and OSError not in TRANSIENT  # a missing file is not retried
    round_label.on_failure(FileNotFoundError("uploads/x.safetensors"), "task-1", (r.id,), {}, None)
    r.refresh_from_db()
    assert r.state == RoundState.FAILED and "FileNotFoundError" in r.error and r.finished_at


def test_a_published_round_is_not_failed_by_a_late_duplicate(uploads, scenes):
    r = _run(round_start(epochs=1, sensors=["depth"]))
    round_fail(r.id, "a duplicate task failed late")
    assert FusionRound.objects.get(pk=r.id).state == RoundState.PUBLISHED


def _huge_model_bytes(sensor: str) -> bytes:
    import torch  # noqa: PLC0415

    from fil.policy import policy_build  # noqa: PLC0415
    from fil.wire import policy_encode  # noqa: PLC0415

    m = policy_build(sensor, num_classes=9 if sensor == "segmentation" else 0, seed=11)
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(1e30)  # finite weights (the decoder accepts them), outputs that overflow
    return policy_encode(m)


def test_a_broken_model_is_left_out_with_its_reason_and_the_round_publishes(robots, scenes, uploads):
    from cloud_server.robots.services import robot_create  # noqa: PLC0415

    broken, token = robot_create(name="broken-depth", sensor="depth")
    bad, _ = upload_create(robot=broken, data=_huge_model_bytes("depth"), sensor="depth", preset="fast")
    r = _run(round_start(epochs=1))
    assert r.state == RoundState.PUBLISHED, r.error
    assert [e["upload"] for e in r.stats["excluded"]] == [bad.id]
    assert "NaN or infinite" in r.stats["excluded"][0]["reason"]
    assert r.stats["participants"] == 3 and bad.id not in {m["upload"] for m in r.stats["models"]}
    # its owner learns why, in the upload's detail and in the round
    owner = client_for(token)
    mine = owner.get(f"/api/v1/uploads/{bad.id}/").json()
    assert mine["exclusions"] == [{"round": r.id, "reason": r.stats["excluded"][0]["reason"]}]
    seen = owner.get(f"/api/v1/rounds/{r.id}/").json()
    assert {p["upload"]: p["excluded"] for p in seen["participants"]} == {bad.id: mine["exclusions"][0]["reason"]}
    assert seen["participant_count"] == 3
    # another robot learns nothing about it
    other = client_for(robots["rgb"][1]).get(f"/api/v1/rounds/{r.id}/").json()
    assert bad.id not in {p["upload"] for p in other["participants"]} and "excluded" not in other["stats"]
    assert "NaN" not in str(other)


def test_a_round_whose_every_model_is_broken_fails_with_the_reasons(robots, scenes):
    upload_create(robot=robots["rgb"][0], data=_huge_model_bytes("rgb"), sensor="rgb", preset="fast")
    r = round_start(epochs=1)
    with pytest.raises(ValueError, match="every model of the round was left out"):
        round_label_run(r.id)


def test_a_scene_database_of_one_episode_publishes_with_no_validation_error(uploads, db, tmp_path):
    # one collection of a single episode: the guide has no validation frames, so its validation error is
    # undefined; JSON fields take no NaN (PostgreSQL refuses it), so it is stored as null
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    collect(CollectConfig("coast", 1001, 40, unlabeled=True, episode_frames=40), tmp_path / "one", progress=False)
    SceneCollection.objects.create(name="one", family="coast", seed=1001, frames=40, folder=str(tmp_path / "one"))
    r = round_start(epochs=1, sensors=["rgb"])
    round_label_run(r.id)
    round_guide_run(r.id, "rgb")
    r.refresh_from_db()
    assert r.state == RoundState.PUBLISHED
    g = r.guides.get()
    assert g.metrics["val_mae_to_fused"] is None and "audit_mae" not in g.metrics
    assert r.progress["guide_rgb"]["val_mae"] is None
    assert json.dumps(g.metrics, allow_nan=False) and json.dumps(r.progress, allow_nan=False)


class _Broker:
    """Stands in for the broker: records what is sent, or refuses like a broker that is down."""

    def __init__(self):
        self.sent, self.down = [], False

    def send_task(self, name, args):
        if self.down:
            from kombu.exceptions import OperationalError  # noqa: PLC0415

            raise OperationalError("Error 111 connecting to 127.0.0.1:6390. Connection refused.")
        self.sent.append((name, list(args)))


@pytest.fixture
def broker(monkeypatch):
    from cloud_server.federation import rounds  # noqa: PLC0415

    b = _Broker()
    monkeypatch.setattr(rounds.current_app, "send_task", b.send_task)
    return b


def _age(r: FusionRound, seconds: float) -> None:
    from datetime import timedelta  # noqa: PLC0415

    from django.utils import timezone  # noqa: PLC0415

    then = timezone.now() - timedelta(seconds=seconds)
    FusionRound.objects.filter(pk=r.pk).update(active_at=then, created_at=then)


def test_a_round_made_while_the_broker_is_down_is_kept_and_sent_by_the_sweep(
    uploads, scenes, broker, django_capture_on_commit_callbacks
):
    from cloud_server.federation.rounds import LABEL_TASK, round_sweep  # noqa: PLC0415

    broker.down = True
    with django_capture_on_commit_callbacks(execute=True):
        r = round_start(epochs=1, sensors=["rgb"])  # no exception: the round is stored, not sent
    r.refresh_from_db()
    assert r.state == RoundState.PENDING and r.sent_at is None and broker.sent == []
    assert round_sweep() == []  # within the grace of its own send on commit
    _age(r, 60)
    with django_capture_on_commit_callbacks(execute=True):
        assert round_sweep() == [(r.id, "not sent: label task re-sent")]  # still down: stays unsent
    assert FusionRound.objects.get(pk=r.id).sent_at is None
    broker.down = False
    _age(r, 60)
    with django_capture_on_commit_callbacks(execute=True):
        round_sweep()
    assert broker.sent == [(LABEL_TASK, [r.id])] and FusionRound.objects.get(pk=r.id).sent_at is not None
    assert _run(FusionRound.objects.get(pk=r.id)).state == RoundState.PUBLISHED


def test_an_upload_that_starts_an_online_round_while_the_broker_is_down_is_stored(
    robots, scenes, settings, broker, django_capture_on_commit_callbacks
):
    settings.FIL_ONLINE_EVERY = 1
    broker.down = True
    form = {"file": SimpleUploadedFile("m", model_bytes("rgb", 9)), "sensor": "rgb", "preset": "fast"}
    with django_capture_on_commit_callbacks(execute=True):
        resp = client_for(robots["rgb"][1]).post("/api/v1/uploads/", form, format="multipart")
    assert resp.status_code == 201, resp.content
    r = FusionRound.objects.get()
    assert r.mode == "online" and r.state == RoundState.PENDING and r.sent_at is None


def test_the_sweep_resends_a_stalled_round_once_per_deadline_and_only_the_missing_guides(
    uploads, scenes, broker, settings, django_capture_on_commit_callbacks
):
    from cloud_server.federation.rounds import GUIDE_TASK, LABEL_TASK, round_sweep  # noqa: PLC0415

    settings.FIL_ROUND_STALE_S = 600
    with django_capture_on_commit_callbacks(execute=True):
        r = round_start(epochs=1, sensors=["rgb", "depth"])
        assert round_label_run(r.id)  # labelled; the worker then dies before any guide is trained
        round_guide_run(r.id, "rgb")
    broker.sent.clear()
    assert round_sweep() == []  # it advanced a moment ago
    _age(r, 601)
    with django_capture_on_commit_callbacks(execute=True):
        assert round_sweep() == [(r.id, "stale: guide tasks re-sent for depth")]
        assert round_sweep() == []  # the re-send counts as activity: no second send before the deadline
    assert broker.sent == [(GUIDE_TASK, [r.id, "depth"])]
    round_guide_run(r.id, "depth")
    assert FusionRound.objects.get(pk=r.id).state == RoundState.PUBLISHED
    # a stalled labelling is re-sent as a label task, and the re-delivery counts as an attempt
    with django_capture_on_commit_callbacks(execute=True):
        s = round_start(epochs=1, sensors=["rgb"])
    FusionRound.objects.filter(pk=s.pk).update(state=RoundState.LABELLING, attempts=1)
    _age(s, 601)
    broker.sent.clear()
    with django_capture_on_commit_callbacks(execute=True):
        assert round_sweep() == [(s.id, "stale: label task re-sent")]
    assert broker.sent == [(LABEL_TASK, [s.id])]
    assert round_label_run(s.id) and FusionRound.objects.get(pk=s.id).attempts == 2


def test_a_stale_round_can_be_rerun_a_fresh_one_cannot(uploads, scenes, broker, django_capture_on_commit_callbacks):
    from cloud_server.federation.rounds import LABEL_TASK  # noqa: PLC0415

    with django_capture_on_commit_callbacks(execute=True):
        r = round_start(epochs=1, sensors=["rgb"])
    with pytest.raises(RoundConflict, match="has not advanced for 600 s"):
        round_rerun(r.id)
    _age(r, 601)
    broker.sent.clear()
    with django_capture_on_commit_callbacks(execute=True):
        assert round_rerun(r.id).state == RoundState.PENDING
    assert broker.sent == [(LABEL_TASK, [r.id])]


def test_an_ood_weighted_round_scores_every_scene_with_the_statistics_the_uploads_carried(
    robots, scenes, scene_folders
):
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.label import model_outputs_scored  # noqa: PLC0415
    from fil.fusion.ood_weighted import fuse_ood_weighted  # noqa: PLC0415
    from fil.ood import FeatureStats, feature_stats_compute  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    sent = {}
    for i, s in enumerate(("rgb", "depth", "segmentation")):
        data = model_bytes(s, seed=i)
        stats = None
        if s == "rgb":  # statistics of its features on these very scenes: they are its home
            model = policy_decode(data).to_model()
            home = ShardDataset(scene_folders / "main", ["rgb"], require_labels=False)
            stats = feature_stats_compute(model, home).to_json()
        elif s == "depth":  # statistics of a far-away home: every scene is strange to it
            stats = FeatureStats("pooled", np.full(64, 50.0), np.ones(64), 1.0, 100).to_json()
        sent[s] = upload_create(robot=robots[s][0], data=data, sensor=s, preset="fast", feature_stats=stats)[0]
    r = round_start(epochs=1, sensors=["rgb"], rule="ood_weighted")
    assert round_label_run(r.id)
    r.refresh_from_db()
    assert r.stats["feature_stats"] == {"sent": 2, "of": 3}
    labels = load_file(str(round_dir(r.id) / "labels.safetensors"))["labels"]
    ups = list(r.uploads.order_by("id"))
    models = [policy_load(u.file.path) for u in ups]
    st = [None if not u.feature_stats else FeatureStats.from_json(u.feature_stats) for u in ups]
    ds = ShardDataset(scene_folders / "main", ["rgb", "depth", "segmentation"], require_labels=False)
    passes = list(model_outputs_scored(models, ds.all().batches(64), st))
    outputs = np.concatenate([o for o, _ in passes], axis=1)
    scores = np.concatenate([sc for _, sc in passes], axis=1)
    assert np.isnan(scores[2]).all() and (scores[1] > 100).all()
    expected = fuse_ood_weighted(outputs, FusionContext.of([m.sensor for m in models]).with_scores(scores))
    assert np.allclose(labels, expected, atol=1e-5)
    assert not np.allclose(expected, np.median(outputs, axis=0), atol=1e-5)  # the scores changed the labels


def test_a_guide_samples_the_obstacle_scenes_as_configured_and_records_it(uploads, scenes, settings):
    """FIL_GUIDE_OBSTACLE_REPEAT: the scenes whose own segmentation capture shows an obstacle ahead enter
    each epoch that many times; the guide's metrics say how many such scenes the database had."""
    from cloud_server.federation.selectors import scene_folders  # noqa: PLC0415
    from fil.guide import obstacle_repeats  # noqa: PLC0415

    trained = {}
    for repeat in (1, 4):
        settings.FIL_GUIDE_OBSTACLE_REPEAT = repeat
        trained[repeat] = _run(round_start(epochs=1, sensors=["depth"])).guides.get()
    assert trained[1].metrics["sampling"] == {"obstacle_repeat": 1}
    expected = obstacle_repeats(scene_folders(), 4)
    assert (expected > 1).any()  # the test's database has obstacles ahead, or this checks nothing
    assert trained[4].metrics["sampling"] == {
        "obstacle_repeat": 4,
        "obstacle_scenes": int((expected > 1).sum()),
        "scenes": len(expected),
    }
    # the repeats went into the training view (the rounds' seeds differ, so their splits may too)
    assert trained[4].history["train_samples"] > trained[1].history["train_samples"]


def test_a_sensors_guide_takes_its_own_preset_from_the_settings_or_the_round(uploads, scenes, settings):
    """FIL_GUIDE_SENSOR_PRESETS, or the round's sensor_presets: that sensor's guide is trained, stored and
    served with its preset; the others keep the round's."""
    settings.FIL_GUIDE_SENSOR_PRESETS = {"rgb": "fine"}
    settings.FIL_GUIDE_OBSTACLE_REPEAT = 1
    r = _run(round_start(epochs=1, sensors=["rgb", "depth"]))
    assert r.sensor_presets == {"rgb": "fine"} and r.preset_of("depth") == r.preset == "fast"
    guides = {g.sensor: g for g in r.guides.all()}
    assert guides["rgb"].preset == "fine" and guides["depth"].preset == "fast"
    decoded = policy_decode(guides["rgb"].file.read(), expected_sensor="rgb", expected_preset="fine")
    assert decoded.preset == "fine"  # the decoder checked it against the wire format too
    # a round that names its presets gets exactly those; one that names only a preset takes it everywhere
    assert round_start(epochs=1, sensor_presets={}).sensor_presets == {}
    assert round_start(epochs=1, preset="wide").sensor_presets == {}
    with pytest.raises(UnknownNameError, match="rgb's preset"):
        round_start(epochs=1, sensor_presets={"rgb": "huge"})


def _beat(hostname: str, instance: str, age_s: float = 0.0) -> None:
    from datetime import timedelta  # noqa: PLC0415

    from django.utils import timezone  # noqa: PLC0415

    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415

    seen = timezone.now() - timedelta(seconds=age_s)
    WorkerHeartbeat.objects.update_or_create(hostname=hostname, defaults={"last_seen": seen, "instance": instance})


def test_a_step_whose_worker_is_lost_is_sent_again_at_once_and_only_once(
    uploads, scenes, broker, settings, django_capture_on_commit_callbacks
):
    from cloud_server.federation.rounds import GUIDE_TASK, LABEL_TASK, round_resume_lost  # noqa: PLC0415

    settings.FIL_WORKER_STALE_S, settings.FIL_ROUND_STALE_S = 30, 600
    with django_capture_on_commit_callbacks(execute=True):
        r = round_start(epochs=1, sensors=["rgb", "depth"])
    broker.sent.clear()
    # labelling, held by w1's first start: w1 beats, so nothing is lost
    assert rounds.round_label_begin(r.id, "w1@host#A") is not None
    _beat("w1@host", "A")
    assert round_resume_lost() == [] and broker.sent == []
    # w1 restarts under the same hostname: its first beat carries another token, and the step is lost
    _beat("w1@host", "B")
    with django_capture_on_commit_callbacks(execute=True):
        assert round_resume_lost() == [(r.id, "label")]
        assert round_resume_lost() == []  # sent once: the step waits for a worker to take it
    assert broker.sent == [(LABEL_TASK, [r.id])]
    assert FusionRound.objects.get(pk=r.id).holders["label"] == ""
    # the re-delivery takes it (an attempt more), labels, and the guides are sent; w2 takes rgb and dies
    with django_capture_on_commit_callbacks(execute=True):
        assert round_label_run(r.id, "w1@host#B")
    assert FusionRound.objects.get(pk=r.id).attempts == 2
    broker.sent.clear()
    _beat("w2@host", "C")
    assert rounds.round_guide_needed(r.id, "rgb", "w2@host#C") is not None
    assert rounds.round_guide_needed(r.id, "depth", "w1@host#B") is not None
    assert round_resume_lost() == []
    _beat("w2@host", "C", age_s=31)  # no beat for longer than FIL_WORKER_STALE_S
    with django_capture_on_commit_callbacks(execute=True):
        assert round_resume_lost() == [(r.id, "guide:rgb")]  # depth's worker lives: only rgb is sent
    assert broker.sent == [(GUIDE_TASK, [r.id, "rgb"])]
    round_guide_run(r.id, "depth", "w1@host#B")
    round_guide_run(r.id, "rgb", "w1@host#B")
    done = FusionRound.objects.get(pk=r.id)
    assert done.state == RoundState.PUBLISHED and done.guides.count() == 2
    assert round_resume_lost() == []  # a finished round holds nothing


def test_a_holder_without_any_heartbeat_is_lost_and_an_unrecorded_one_is_left_to_the_sweep(
    uploads, scenes, broker, django_capture_on_commit_callbacks
):
    from cloud_server.federation.rounds import round_resume_lost  # noqa: PLC0415

    with django_capture_on_commit_callbacks(execute=True):
        r = round_start(epochs=1, sensors=["rgb"])
        s = round_start(epochs=1, sensors=["rgb"])
    rounds.round_label_begin(r.id, "gone@host#A")  # a worker that never beat (its row pruned, or none)
    rounds.round_label_begin(s.id, "")  # a task that recorded no holder: only FIL_ROUND_STALE_S re-sends it
    with django_capture_on_commit_callbacks(execute=True):
        assert round_resume_lost() == [(r.id, "label")]


def test_a_restarted_worker_sends_again_what_no_worker_holds_and_a_duplicate_does_no_harm(
    uploads, scenes, broker, django_capture_on_commit_callbacks
):
    """The race of 2026-12-25: the worker died after the round entered training and before any guide task
    began, so no holder named it; the restarted worker's first beat sends those steps again."""
    from cloud_server.federation.rounds import GUIDE_TASK, round_resume_unheld  # noqa: PLC0415
    from cloud_server.robots.heartbeat import INSTANCE, heartbeat_write  # noqa: PLC0415

    with django_capture_on_commit_callbacks(execute=True):
        r = round_start(epochs=1, sensors=["rgb", "depth"])
        queued = round_start(epochs=1, sensors=["rgb"])  # sent, not begun
    broker.sent.clear()
    with django_capture_on_commit_callbacks(execute=True):
        assert round_label_run(r.id, "w1@host#A")  # labelled: both guides sent, neither begun
    assert rounds.round_guide_needed(r.id, "depth", "w1@host#A") is not None  # depth begun, rgb not
    broker.sent.clear()
    # a worker's first beat says whether it replaced another instance under its hostname
    assert heartbeat_write("w9@host") is False and heartbeat_write("w9@host") is False
    _beat("w9@host", "Z")
    assert heartbeat_write("w9@host") is True
    assert FusionRound.objects.get(pk=r.id).holders["guide:depth"] == "w1@host#A"
    with django_capture_on_commit_callbacks(execute=True):
        # depth's holder names it; a round not begun is the sweep's (its label task would plan anew)
        assert round_resume_unheld() == [(r.id, "guide:rgb")]
    assert broker.sent == [(GUIDE_TASK, [r.id, "rgb"])] and queued.id != r.id
    # the first rgb message was still queued after all: both copies run, one guide is kept
    round_guide_run(r.id, "rgb", f"w9@host#{INSTANCE}")
    round_guide_run(r.id, "rgb", f"w9@host#{INSTANCE}")
    round_guide_run(r.id, "depth", "w1@host#A")
    done = FusionRound.objects.get(pk=r.id)
    assert done.state == RoundState.PUBLISHED and done.guides.filter(sensor="rgb").count() == 1
    assert round_resume_unheld() == []  # a finished round has nothing to send


def test_a_task_of_a_round_that_is_gone_fails_quietly(db, caplog):
    round_fail(987654, "round_label failed: DoesNotExist")  # e.g. another cloud's message on a shared broker
    assert not FusionRound.objects.exists() and "does not exist" in caplog.text
