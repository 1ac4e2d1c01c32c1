"""Fusion round services: start, label, train guides, publish, fail, re-run.

State machine: pending -> labelling -> training -> published, or -> failed from any running state; a
failed round can be re-run (back to pending). Every step takes the round's row lock and checks the state
first, so running a task twice does no harm: a labelled round is not labelled again, a sensor whose guide
exists is not trained again, and publishing happens once.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from celery import current_app, group
from django.conf import settings
from django.db import transaction
from django.db.models import Max
from django.utils import timezone

from cloud_server.federation.errors import NoParticipants, NoScenes, RoundConflict
from cloud_server.federation.models import FusionRound, RoundMode, RoundState, SceneCollection, Upload
from fil.errors import UnknownNameError
from fil.fusion import FUSION_RULE_NAMES
from fil.presets import PRESET_NAMES
from fil.sensors import SENSOR_NAMES

log = logging.getLogger(__name__)
LABEL_TASK = "federation.round_label"
GUIDE_TASK = "federation.round_train_guide"


def round_dir(round_id: int) -> Path:
    return Path(settings.MEDIA_ROOT) / "rounds" / str(round_id)


def latest_uploads() -> list[Upload]:
    """The newest upload of every active robot: the participants of a new round."""
    newest = Upload.objects.filter(robot__active=True).values("robot").annotate(last=Max("id")).values("last")
    return list(Upload.objects.filter(id__in=newest).select_related("robot").order_by("id"))


def _check_choice(kind: str, value: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise UnknownNameError(kind, value, valid)


@transaction.atomic
def round_start(
    *,
    mode: str = RoundMode.OFFLINE,
    rule: str | None = None,
    l2: float | None = None,
    epochs: int | None = None,
    preset: str | None = None,
    sensors: list[str] | None = None,
    upload_ids: list[int] | None = None,
    requested_by: str = "",
) -> FusionRound:
    rule = rule or settings.FIL_FUSION_RULE
    preset = preset or settings.FIL_GUIDE_PRESET
    sensors = list(dict.fromkeys(sensors or settings.FIL_GUIDE_SENSORS))
    _check_choice("fusion rule", rule, FUSION_RULE_NAMES)
    _check_choice("preset", preset, PRESET_NAMES)
    for s in sensors:
        _check_choice("sensor", s, SENSOR_NAMES)
    if upload_ids:
        uploads = list(Upload.objects.filter(id__in=upload_ids))
        missing = sorted(set(upload_ids) - {u.id for u in uploads})
        if missing:
            raise NoParticipants(f"no uploads with ids {missing}")
    else:
        uploads = latest_uploads()
    if not uploads:
        raise NoParticipants("no robot has uploaded a model yet: nothing to fuse")
    if not SceneCollection.objects.filter(audit=False).exists():
        raise NoScenes("the cloud has no scene database yet: run manage.py collect_scenes")
    r = FusionRound.objects.create(
        mode=mode,
        rule=rule,
        l2=settings.FIL_FUSION_L2 if l2 is None else float(l2),
        epochs=epochs or settings.FIL_GUIDE_EPOCHS,
        preset=preset,
        sensors=sensors,
        requested_by=requested_by,
        progress={"stage": "queued", "fraction": 0.0},
    )
    r.uploads.set(uploads)
    transaction.on_commit(lambda: current_app.send_task(LABEL_TASK, args=[r.id]))
    return r


def round_progress(round_id: int, **progress: object) -> None:
    """Merge into the round's progress without touching any other column (safe while others write)."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        r.progress = {**r.progress, **progress}
        FusionRound.objects.filter(pk=round_id).update(progress=r.progress)


def _enter(round_id: int, allowed: tuple[str, ...], new_state: str) -> FusionRound | None:
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state not in allowed:
            log.info("round %s is %s: nothing to do for %s", round_id, r.state, new_state)
            return None
        if r.state != new_state:
            r.state = new_state
            if new_state == RoundState.LABELLING:
                r.attempts += 1
                r.started_at = r.started_at or timezone.now()
            r.save(update_fields=["state", "attempts", "started_at"])
        return r


def round_label_run(round_id: int) -> bool:
    """Label the scenes with the round's fusion rule; then queue the guides. False if there was nothing to do."""
    from cloud_server.federation.labelling import round_label_scenes  # noqa: PLC0415 (it imports this module)

    r = _enter(round_id, (RoundState.PENDING, RoundState.LABELLING), RoundState.LABELLING)
    if r is None:
        return False
    t0 = time.perf_counter()
    stats = round_label_scenes(r)
    stats["timings"] = {**stats.get("timings", {}), "labelling_s": round(time.perf_counter() - t0, 3)}
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state != RoundState.LABELLING:
            return False
        r.state = RoundState.TRAINING
        r.labelled_at = timezone.now()
        r.stats = stats
        r.progress = {**r.progress, "stage": "training", "fraction": 0.5}
        r.save(update_fields=["state", "labelled_at", "stats", "progress"])
        sensors = list(r.sensors)
        guides = group(current_app.signature(GUIDE_TASK, args=[round_id, s]) for s in sensors)
        transaction.on_commit(guides.apply_async)  # the guides train in parallel, one task per sensor
    return True


def round_guide_run(round_id: int, sensor: str) -> bool:
    """Train the round's guide for one sensor (skipped if it exists), then publish if all are there."""
    from cloud_server.guides.services import guide_train_for_round  # noqa: PLC0415 (it imports this module)

    r = FusionRound.objects.get(pk=round_id)
    if r.state != RoundState.TRAINING:
        return False
    if not r.guides.filter(sensor=sensor).exists():
        guide_train_for_round(r, sensor)
    round_publish_if_complete(round_id)
    return True


def round_publish_if_complete(round_id: int) -> bool:
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        done = set(r.guides.values_list("sensor", flat=True))
        if r.state != RoundState.TRAINING or not set(r.sensors) <= done:
            return False
        r.state = RoundState.PUBLISHED
        r.finished_at = timezone.now()
        timings = dict(r.stats.get("timings", {}))
        timings["total_s"] = round((r.finished_at - r.started_at).total_seconds(), 3) if r.started_at else None
        r.stats = {**r.stats, "timings": timings}
        r.progress = {**r.progress, "stage": "published", "fraction": 1.0}
        r.save(update_fields=["state", "finished_at", "stats", "progress"])
    log.info("round %s published guides for %s", round_id, ", ".join(sorted(done)))
    return True


def round_fail(round_id: int, error: str) -> None:
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state in (RoundState.PUBLISHED, RoundState.FAILED):
            return
        r.state = RoundState.FAILED
        r.error = error[:5000]
        r.finished_at = timezone.now()
        r.progress = {**r.progress, "stage": "failed"}
        r.save(update_fields=["state", "error", "finished_at", "progress"])
    log.error("round %s failed: %s", round_id, error)


@transaction.atomic
def round_rerun(round_id: int) -> FusionRound:
    """Run a failed round again through the same tasks; guides it already made are kept."""
    r = FusionRound.objects.select_for_update().get(pk=round_id)
    if r.state != RoundState.FAILED:
        raise RoundConflict(f"round {round_id} is {r.state}; only a failed round can be re-run")
    r.state = RoundState.PENDING
    r.error = ""
    r.finished_at = None
    r.progress = {"stage": "queued", "fraction": 0.0}
    r.save(update_fields=["state", "error", "finished_at", "progress"])
    transaction.on_commit(lambda: current_app.send_task(LABEL_TASK, args=[round_id]))
    return r
