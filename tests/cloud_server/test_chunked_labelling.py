"""Labelling in chunks across workers (issue 38): the plan, chunks in any order, the merge, and a chunk
whose worker is lost. The fused labels must be byte-identical to the one-task path's on the same inputs.

The services and task bodies are called directly (what the Celery tasks call); the real workers are in
tests/integration. BATCH is 64 here, so that the fixture's 160 scenes make chunks of one batch or two, the
last one short."""

# ruff: noqa: F811 (the broker fixture, imported from test_rounds, is every test's argument)
from __future__ import annotations

import numpy as np
import pytest

from cloud_server.federation import labelling, rounds
from cloud_server.federation.models import FusionRound, RoundState
from cloud_server.federation.rounds import CHUNK_TASK, LABEL_TASK, MERGE_TASK, round_dir, round_start
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_chunk_run, round_label_run, round_merge_run
from fil.ood import feature_stats_compute
from fil.wire import policy_decode

from .conftest import model_bytes
from .test_rounds import _beat, broker  # noqa: F401 (the fixture)


@pytest.fixture
def small_batches(monkeypatch):
    monkeypatch.setattr(labelling, "BATCH", 64)


def _fleet(robots, scene_folders, scored: bool) -> None:
    """Two robots per sensor, each with one upload (with feature statistics for the first of each, scored)."""
    from cloud_server.robots.services import robot_create  # noqa: PLC0415
    from fil.dataset import ShardDataset  # noqa: PLC0415

    for i, s in enumerate(("rgb", "depth", "segmentation")):
        fleet = [robots[s][0], robot_create(name=f"{s}-second", sensor=s)[0]]
        for k, robot in enumerate(fleet):
            data = model_bytes(s, seed=10 * i + k)
            stats = None
            if scored and k == 0:
                home = ShardDataset(scene_folders / "main", [s], require_labels=False)
                stats = feature_stats_compute(policy_decode(data).to_model(), home).to_json()
            upload_create(robot=robot, data=data, sensor=s, preset="fast", feature_stats=stats)


def _label_in_chunks(settings, broker, rule: str, capture, size: int = 64, group: int = 0) -> FusionRound:
    """The round labelled chunk by chunk, in an odd order; ``group``: models a chunk (0: all six)."""
    settings.FIL_LABEL_CHUNK_SCENES, settings.FIL_LABEL_CHUNK_MODELS = size, group
    n = -(-160 // size) * (-(-6 // group) if group else 1)
    with capture(execute=True):
        r = round_start(epochs=1, sensors=["rgb"], rule=rule)
    broker.sent.clear()
    with capture(execute=True):
        assert round_label_run(r.id, "w1@host#A")  # the plan: three chunk tasks, nothing labelled yet
    r.refresh_from_db()
    plan = r.label_plan
    assert r.state == RoundState.LABELLING and plan["chunks"] == n and plan["size"] == size and plan["done"] == []
    assert plan["group"] == (group or 6) and plan["ranges"] * plan["groups"] == n
    assert broker.sent == [(CHUNK_TASK, [r.id, 1, i]) for i in range(n)]
    assert not (round_dir(r.id) / "labels.safetensors").exists()
    broker.sent.clear()
    order = list(range(n))[::-1]  # any order, any worker
    order[-1], order[0] = order[0], order[-1]
    for k, i in enumerate(order):
        with capture(execute=True):
            assert round_chunk_run(r.id, 1, i, f"w{i}@host#B")
        last = k == n - 1
        assert broker.sent == ([(MERGE_TASK, [r.id, 1])] if last else [])  # the last one done sends the merge
    assert not round_chunk_run(r.id, 1, 0, "late@host#C")  # a chunk done already does nothing
    with capture(execute=True):
        assert round_merge_run(r.id, 1, "w1@host#A")
    r.refresh_from_db()
    assert not round_merge_run(r.id, 1, "w1@host#A")  # the round went on: a repeated merge does nothing
    assert not list(round_dir(r.id).glob("*.f32")) and not list(round_dir(r.id).glob("*.part"))  # no block left
    return r


@pytest.mark.parametrize(
    ("rule", "size", "group"),
    [
        ("median", 64, 0),
        ("median", 128, 0),
        ("ood_weighted", 64, 0),
        ("median", 64, 4),  # models in groups of 4 and 2 on each range of scenes
        ("ood_weighted", 256, 4),  # every scene in one range, the models in two groups
        ("median", 64, 1),  # one model a chunk
    ],
)
def test_chunked_labels_are_byte_identical_to_the_one_task_path(
    robots,
    scenes,
    scene_folders,
    settings,
    broker,
    small_batches,
    rule,
    size,
    group,
    django_capture_on_commit_callbacks,
):
    _fleet(robots, scene_folders, scored=rule == "ood_weighted")
    many = _label_in_chunks(settings, broker, rule, django_capture_on_commit_callbacks, size, group)
    assert many.state == RoundState.TRAINING
    chunked = (round_dir(many.id) / "labels.safetensors").read_bytes()
    # the one-task path on the very same round (the same inputs and the same history of earlier rounds)
    settings.FIL_LABEL_CHUNK_SCENES = 0
    one = labelling.round_label_scenes(FusionRound.objects.get(pk=many.id))
    assert (round_dir(many.id) / "labels.safetensors").read_bytes() == chunked  # labels and spread, bit for bit
    assert {k: v for k, v in one.items() if k != "timings"} == {k: v for k, v in many.stats.items() if k != "timings"}
    n = -(-160 // size) * (-(-6 // group) if group else 1)
    assert many.stats["timings"]["chunks"] == n and many.stats["timings"]["chunk_scenes"] == size
    assert many.stats["timings"]["chunk_models"] == (group or 6)
    assert many.stats["timings"]["chunks_by"] == {f"w{i}@host": 1 for i in range(n)}  # who labelled each chunk
    assert many.stats["participants"] == 6
    if rule == "ood_weighted":
        assert many.stats["feature_stats"] == {"sent": 3, "of": 6}


def test_a_chunk_whose_worker_is_lost_is_sent_again_alone(
    robots,
    scenes,
    scene_folders,
    settings,
    broker,
    small_batches,
    django_capture_on_commit_callbacks,
):
    _fleet(robots, scene_folders, scored=False)
    settings.FIL_LABEL_CHUNK_SCENES, settings.FIL_WORKER_STALE_S = 64, 30
    capture = django_capture_on_commit_callbacks
    with capture(execute=True):
        r = round_start(epochs=1, sensors=["rgb", "depth"])
    _beat("w1@host", "A")
    with capture(execute=True):
        assert round_label_run(r.id, "w1@host#A")
    broker.sent.clear()
    with capture(execute=True):
        assert round_chunk_run(r.id, 1, 0, "w1@host#A")
    _beat("w2@host", "B")
    assert rounds.round_chunk_begin(r.id, 1, 1, "w2@host#B") is not None  # w2 takes chunk 1 ...
    assert rounds.round_resume_lost() == []  # ... and lives; chunk 2 is queued, held by nobody yet
    _beat("w2@host", "C")  # ... then w2 is restarted: its chunk is lost, and only that one is sent again
    with capture(execute=True):
        assert rounds.round_resume_lost() == [(r.id, "label:1")]
        assert rounds.round_resume_lost() == []
    assert broker.sent == [(CHUNK_TASK, [r.id, 1, 1])]
    assert FusionRound.objects.get(pk=r.id).attempts == 1  # the same attempt: the done chunk is kept
    broker.sent.clear()
    for i in (1, 2):
        with capture(execute=True):
            assert round_chunk_run(r.id, 1, i, "w1@host#A")
    assert broker.sent == [(MERGE_TASK, [r.id, 1])]
    # the merge's worker is lost too: the merge is sent again
    assert rounds.round_merge_begin(r.id, 1, "w2@host#C") is not None
    _beat("w2@host", "C", age_s=31)
    broker.sent.clear()
    with capture(execute=True):
        assert rounds.round_resume_lost() == [(r.id, "label:merge")]
    assert broker.sent == [(MERGE_TASK, [r.id, 1])]
    with capture(execute=True):
        assert round_merge_run(r.id, 1, "w1@host#A")
    r = FusionRound.objects.get(pk=r.id)
    assert r.state == RoundState.TRAINING
    assert r.stats["timings"]["chunks_by"] == {"w1@host": 3}  # the lost chunk counts for who did it again


def test_chunks_no_worker_holds_are_sent_again_at_a_restart_and_a_chunk_done_twice_merges_once(
    robots,
    scenes,
    scene_folders,
    settings,
    broker,
    small_batches,
    django_capture_on_commit_callbacks,
):
    _fleet(robots, scene_folders, scored=False)
    settings.FIL_LABEL_CHUNK_SCENES = 64
    capture = django_capture_on_commit_callbacks
    with capture(execute=True):
        r = round_start(epochs=1, sensors=["rgb"])
        assert round_label_run(r.id, "w1@host#A")  # planned: three chunks sent, none begun
    assert rounds.round_chunk_begin(r.id, 1, 0, "w1@host#A") is not None  # chunk 0 begun, 1 and 2 not
    broker.sent.clear()
    with capture(execute=True):
        assert rounds.round_resume_unheld() == [(r.id, "label:1"), (r.id, "label:2")]
    assert broker.sent == [(CHUNK_TASK, [r.id, 1, i]) for i in (1, 2)]
    broker.sent.clear()
    with capture(execute=True):
        for i in (0, 1, 2):
            assert round_chunk_run(r.id, 1, i, "w1@host#A")
        # the first message of chunk 2 was still queued after all: it runs again, and sends no second merge
        labelling.round_label_chunk(FusionRound.objects.get(pk=r.id), FusionRound.objects.get(pk=r.id).label_plan, 2)
        assert rounds.round_chunk_done(r.id, 1, 2, 0.1)
        assert rounds.round_resume_unheld() == []  # only the merge is left: the sweep's, not this
    assert broker.sent == [(MERGE_TASK, [r.id, 1])]
    assert not list(round_dir(r.id).glob("*.part"))  # every copy's temporary file was its own, and is gone
    with capture(execute=True):
        assert round_merge_run(r.id, 1, "w1@host#A")
        assert not round_merge_run(r.id, 1, "w1@host#A")  # a second merge finds the round past labelling
    assert FusionRound.objects.get(pk=r.id).state == RoundState.TRAINING


def test_a_re_delivered_label_task_plans_a_new_attempt_and_the_old_chunks_do_nothing(
    robots,
    scenes,
    scene_folders,
    settings,
    broker,
    small_batches,
    django_capture_on_commit_callbacks,
):
    _fleet(robots, scene_folders, scored=False)
    settings.FIL_LABEL_CHUNK_SCENES = 64
    capture = django_capture_on_commit_callbacks
    with capture(execute=True):
        r = round_start(epochs=1, sensors=["rgb"])
        assert round_label_run(r.id, "w1@host#A")
        assert round_chunk_run(r.id, 1, 0, "w1@host#A")
    broker.sent.clear()
    with capture(execute=True):  # the sweep's last resort: the label task again, a new attempt
        assert round_label_run(r.id, "w1@host#A")
    assert broker.sent == [(CHUNK_TASK, [r.id, 2, i]) for i in range(3)]
    assert not round_chunk_run(r.id, 1, 1, "w1@host#A")  # a chunk of the first attempt: nothing to do
    assert not round_merge_run(r.id, 1, "w1@host#A")
    with capture(execute=True):
        for i in range(3):
            assert round_chunk_run(r.id, 2, i, "w1@host#A")
        assert round_merge_run(r.id, 2, "w1@host#A")
    r.refresh_from_db()
    assert r.state == RoundState.TRAINING and r.attempts == 2 and r.stats["scenes"] == 160
    assert np.isfinite(r.stats["label"]["mean"])


def test_a_small_round_stays_one_task_and_the_setting_rounds_to_whole_batches(settings):
    settings.FIL_LABEL_CHUNK_SCENES, settings.FIL_LABEL_CHUNK_MODELS = 1000, 100
    assert labelling.chunk_size(1024) == 0  # no more scenes than one chunk (1000 rounds up to 1024)
    assert labelling.chunk_size(1024, 100) == 0  # ... and no more models than one group
    assert labelling.chunk_size(1024, 101) == 1024  # more models: one range of scenes, two groups
    assert labelling.chunk_size(1025) == 1024
    assert labelling.models_per_chunk(300) == 100 and labelling.models_per_chunk(7) == 7
    settings.FIL_LABEL_CHUNK_MODELS = 0
    assert labelling.chunk_size(1024, 10**4) == 0 and labelling.models_per_chunk(300) == 300
    settings.FIL_LABEL_CHUNK_SCENES = 0
    assert labelling.chunk_size(10**6, 10**4) == 0
    assert LABEL_TASK == "federation.round_label"


def test_a_chunk_loads_only_its_own_models(
    robots, scenes, scene_folders, settings, broker, small_batches, monkeypatch, django_capture_on_commit_callbacks
):
    """What bounds a chunk's memory: it decodes its group's models, never the whole fleet's."""
    _fleet(robots, scene_folders, scored=False)
    settings.FIL_LABEL_CHUNK_SCENES, settings.FIL_LABEL_CHUNK_MODELS = 64, 4
    capture = django_capture_on_commit_callbacks
    with capture(execute=True):
        r = round_start(epochs=1, sensors=["rgb"])
        assert round_label_run(r.id, "w1@host#A")
    plan = FusionRound.objects.get(pk=r.id).label_plan
    assert (plan["ranges"], plan["groups"], plan["chunks"]) == (3, 2, 6)
    loaded: list[str] = []
    real = labelling.policy_load
    monkeypatch.setattr(labelling, "policy_load", lambda path: loaded.append(str(path)) or real(path))
    for i in range(plan["chunks"]):
        loaded.clear()
        g0, g1, start, stop = labelling.chunk_cell(plan, i)
        with capture(execute=True):
            assert round_chunk_run(r.id, 1, i, "w1@host#A")
        assert len(loaded) == g1 - g0 == (4 if i < 3 else 2)
        block = np.load(round_dir(r.id) / f"block-1-{i}.f32")
        assert block.shape == (g1 - g0, stop - start) == (g1 - g0, 64 if i % 3 < 2 else 32)
