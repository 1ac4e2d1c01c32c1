"""Fusion round services, the round's state machine: start, enter and leave each step, publish, fail,
re-run, sweep. The steps themselves (labelling, a guide per sensor) are chained by the round's tasks
(``cloud_server.federation.tasks``), so this module imports neither step.

State machine: pending -> labelling -> training -> published, or -> failed from any running state; a
failed round can be re-run (back to pending), and so can a stale one. A round whose fused labels collapsed
(fil.fusion.collapse) is degraded: it ends labelling -> degraded with the reason and trains no guide, or,
with ``FIL_PUBLISH_DEGRADED``, goes on to publish guides that say they are degraded. Re-running a degraded
round would fuse the same models into the same labels, so it is not offered. Every step takes the round's row lock
and checks the state first, so running a task twice does no harm: a labelled round is not labelled again,
a sensor whose guide exists is not trained again, and publishing happens once.

Rounds always finish. A task is handed to the broker after the commit; if the broker is down the round
stays "queued, not sent" (``sent_at`` is null) and the request that made it still succeeds. The sweep
(:func:`round_sweep`, run by every worker each minute) sends what was not sent and re-sends the task of a
round that has not advanced (``active_at``) for ``FIL_ROUND_STALE_S``: a worker killed mid-round leaves
its message unacknowledged in the broker, and the sweep does not wait for the broker's visibility timeout.
A round with many scenes is labelled in chunks (``FIL_LABEL_CHUNK_SCENES``): the label task plans them
(:func:`round_label_planned`), any worker takes any chunk (:func:`round_chunk_begin`, :func:`round_chunk_done`)
and the last chunk done sends the merge (:func:`round_merge_begin`); a chunk or a merge of an attempt that
is over does nothing. Sooner still: each running step (the plan, each chunk, the merge, each sensor's guide)
records the worker that holds it (``holders``), and every worker's
heartbeat re-sends at once a step whose worker is known lost (:func:`round_resume_lost`: its heartbeat
older than ``FIL_WORKER_STALE_S``, or the worker restarted); ``FIL_ROUND_STALE_S`` stays the last resort
for a step that hangs while its worker lives. A re-sent task that meets a round already further along does
nothing.
"""

from __future__ import annotations

import logging
from datetime import timedelta

from celery import current_app
from django.conf import settings
from django.db import transaction
from django.utils import timezone
from kombu.exceptions import OperationalError as KombuOperationalError

from cloud_server.federation.errors import NoParticipants, NoScenes, RoundConflict
from cloud_server.federation.frames import cloud_preset_names, preset_check
from cloud_server.federation.models import FusionRound, RoundMode, RoundState, SceneCollection, Upload
from cloud_server.federation.selectors import latest_uploads, round_dir
from fil.errors import UnknownNameError
from fil.fusion import FUSION_RULE_NAMES
from fil.sensors import SENSOR_NAMES

log = logging.getLogger(__name__)
LABEL_TASK = "federation.round_label"
CHUNK_TASK = "federation.round_label_chunk"
MERGE_TASK = "federation.round_label_merge"
GUIDE_TASK = "federation.round_train_guide"


__all__ = ["latest_uploads", "round_dir"]  # re-exported reads (cloud_server.federation.selectors)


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
    sensor_presets: dict[str, str] | None = None,
    sensors: list[str] | None = None,
    upload_ids: list[int] | None = None,
    requested_by: str = "",
) -> FusionRound:
    rule = rule or settings.FIL_FUSION_RULE
    preset = preset or settings.FIL_GUIDE_PRESET
    # a round that names the presets gets exactly those; else the settings' (a round with only ``preset``
    # given takes it for every sensor)
    if sensor_presets is None:
        sensor_presets = {} if preset != settings.FIL_GUIDE_PRESET else dict(settings.FIL_GUIDE_SENSOR_PRESETS)
    sensors = list(dict.fromkeys(sensors or settings.FIL_GUIDE_SENSORS))
    _check_choice("fusion rule", rule, FUSION_RULE_NAMES)
    _check_choice("preset", preset, cloud_preset_names())
    for s in sensors:
        _check_choice("sensor", s, SENSOR_NAMES)
    for s, p in sensor_presets.items():
        _check_choice("sensor", s, SENSOR_NAMES)
        _check_choice(f"{s}'s preset", p, cloud_preset_names())
    for s in sensors:  # each guide's preset takes its sensor's frames (FIL_FRAME_SIZES), or nothing is queued
        preset_check(s, sensor_presets.get(s, preset))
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
        sensor_presets={s: p for s, p in sensor_presets.items() if p != preset},
        sensors=sensors,
        requested_by=requested_by,
        progress={"stage": "queued", "fraction": 0.0},
    )
    r.uploads.set(uploads)
    transaction.on_commit(lambda: _send(r.id, LABEL_TASK, [r.id]))
    return r


def round_take_newest(requested_by: str) -> FusionRound | None:
    """The newest online round still pending, its participants made the newest uploads (the round due now
    joins it); None if there is none. Under the round's row lock, so a worker that takes it meanwhile
    takes it either before (and it is not pending) or after (with the newest participants)."""
    with transaction.atomic():
        pending = FusionRound.objects.filter(mode=RoundMode.ONLINE, state=RoundState.PENDING).order_by("-id")
        r = pending.select_for_update().first()
        if r is None:
            return None
        uploads = latest_uploads()
        if not uploads:
            return None
        r.uploads.set(uploads)
        taken = int((r.progress or {}).get("rounds_joined", 0)) + 1
        FusionRound.objects.filter(pk=r.pk).update(
            requested_by=f"{requested_by} (the newest uploads of {taken} round(s) due while it was pending)"[:150],
            progress={**r.progress, "rounds_joined": taken},
        )
    log.info("round %s: still pending, it takes the newest uploads (%s)", r.pk, requested_by)
    return r


BROKER_DOWN = (OSError, KombuOperationalError)  # what a send raises when the broker cannot be reached


def _send(round_id: int, name: str, args: list) -> bool:
    """Hand a round's task to the broker; on failure leave the round "queued, not sent" for the sweep."""
    try:
        current_app.send_task(name, args=args)
    except BROKER_DOWN as e:
        log.warning("round %s: %s not sent (%s: %s); the sweep sends it", round_id, name, type(e).__name__, e)
        FusionRound.objects.filter(pk=round_id).update(sent_at=None)
        return False
    FusionRound.objects.filter(pk=round_id).update(sent_at=timezone.now())
    return True


def _send_guides(round_id: int, sensors: list[str]) -> None:
    for s in sensors:  # the guides train in parallel, one task per sensor
        _send(round_id, GUIDE_TASK, [round_id, s])


def round_progress(round_id: int, **progress: object) -> None:
    """Merge into the round's progress without touching any other column (safe while others write)."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        r.progress = {**r.progress, **progress}
        FusionRound.objects.filter(pk=round_id).update(progress=r.progress, active_at=timezone.now())


def _enter(round_id: int, allowed: tuple[str, ...], new_state: str, holder: str = "") -> FusionRound | None:
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state not in allowed:
            log.info("round %s is %s: nothing to do for %s", round_id, r.state, new_state)
            return None
        if new_state == RoundState.LABELLING:  # every delivery that starts labelling counts, re-deliveries too
            r.attempts += 1
            r.started_at = r.started_at or timezone.now()
            r.holders = {**r.holders, LABEL_STEP: holder}
        r.state = new_state
        r.active_at = timezone.now()
        r.save(update_fields=["state", "attempts", "started_at", "active_at", "holders"])
        return r


LABEL_STEP = "label"  # the labelling in one task, or its plan
MERGE_STEP = "label:merge"  # the chunked labelling's merge


def guide_step(sensor: str) -> str:
    return f"guide:{sensor}"


def chunk_step(index: int) -> str:
    return f"label:{index}"


def _plan_of(r: FusionRound) -> dict | None:
    """The labelling plan of the round's current attempt (chunked labelling), or None."""
    plan = r.label_plan or {}
    return plan if r.state == RoundState.LABELLING and plan.get("attempt") == r.attempts else None


def round_label_planned(round_id: int, plan: dict) -> bool:
    """Record the plan of a chunked labelling and send its chunks, one task each (any worker takes any);
    False if the round left this attempt's labelling meanwhile."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state != RoundState.LABELLING or r.attempts != plan["attempt"]:
            return False
        holders = {k: v for k, v in r.holders.items() if not k.startswith("label")}
        holders |= {chunk_step(i): "" for i in range(plan["chunks"])}
        progress = {**r.progress, "stage": "labelling", "chunks": plan["chunks"], "chunks_done": 0}
        FusionRound.objects.filter(pk=round_id).update(
            label_plan=plan, holders=holders, progress=progress, active_at=timezone.now()
        )
        attempt, chunks = plan["attempt"], plan["chunks"]
        transaction.on_commit(lambda: [_send(round_id, CHUNK_TASK, [round_id, attempt, i]) for i in range(chunks)])
    group = plan.get("group", len(plan["models"]))
    log.info("round %s: labelling in %s chunks of %s scenes x %s models", round_id, plan["chunks"], plan["size"], group)
    return True


def round_chunk_begin(round_id: int, attempt: int, index: int, holder: str = "") -> tuple[FusionRound, dict] | None:
    """Take chunk ``index`` of the labelling's ``attempt``, held by ``holder``; None if it is done, or the
    round is past that attempt (a late or repeated delivery)."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        plan = _plan_of(r)
        if plan is None or plan["attempt"] != attempt or index in plan["done"] or not 0 <= index < plan["chunks"]:
            log.info("round %s: chunk %s of attempt %s has nothing to do", round_id, index, attempt)
            return None
        r.holders = {**r.holders, chunk_step(index): holder}
        FusionRound.objects.filter(pk=round_id).update(holders=r.holders, active_at=timezone.now())
        return r, plan


def round_chunk_done(round_id: int, attempt: int, index: int, seconds: float) -> bool:
    """Record chunk ``index`` as done; the last one sends the merge. False if the attempt is over."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        plan = _plan_of(r)
        if plan is None or plan["attempt"] != attempt:
            return False
        new = index not in plan["done"]
        if new:
            by = {**plan.get("by", {}), str(index): r.holders.get(chunk_step(index), "")}  # who labelled it
            done = sorted([*plan["done"], index])
            plan = {**plan, "done": done, "seconds": {**plan["seconds"], str(index): seconds}, "by": by}
        holders = {k: v for k, v in r.holders.items() if k != chunk_step(index)}
        last = new and len(plan["done"]) == plan["chunks"]  # a chunk done twice sends no second merge
        if last:
            holders[MERGE_STEP] = ""
        fraction = round(0.5 * len(plan["done"]) / plan["chunks"], 4)
        progress = {**r.progress, "stage": "labelling", "fraction": fraction, "chunks_done": len(plan["done"])}
        FusionRound.objects.filter(pk=round_id).update(
            label_plan=plan, holders=holders, progress=progress, active_at=timezone.now()
        )
        if last:
            transaction.on_commit(lambda: _send(round_id, MERGE_TASK, [round_id, attempt]))
    return True


def round_merge_begin(round_id: int, attempt: int, holder: str = "") -> tuple[FusionRound, dict] | None:
    """Take the merge of the labelling's ``attempt``; None unless every chunk of it is done."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        plan = _plan_of(r)
        if r.state != RoundState.LABELLING or plan is None or plan["attempt"] != attempt:
            return None
        if len(plan["done"]) != plan["chunks"]:
            return None
        r.holders = {**r.holders, MERGE_STEP: holder}
        FusionRound.objects.filter(pk=round_id).update(holders=r.holders, active_at=timezone.now())
        return r, plan


def round_label_begin(round_id: int, holder: str = "") -> FusionRound | None:
    """Enter labelling (pending or labelling before a re-delivery), held by ``holder`` (the worker's
    identity); None if the round is past it."""
    return _enter(round_id, (RoundState.PENDING, RoundState.LABELLING), RoundState.LABELLING, holder)


def round_labelled(round_id: int, stats: dict, labelling_s: float) -> bool:
    """Record the labelling step's statistics; end a collapsed round as degraded (unless
    ``FIL_PUBLISH_DEGRADED``) or queue the guides. False if the round left labelling meanwhile."""
    stats["timings"] = {**stats.get("timings", {}), "labelling_s": round(labelling_s, 3)}
    reason = (stats.get("collapse") or {}).get("reason")
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state != RoundState.LABELLING:
            return False
        r.labelled_at = timezone.now()
        r.stats = stats
        r.active_at = timezone.now()
        r.degraded, r.degraded_reason = reason is not None, reason or ""
        fields = ["state", "labelled_at", "stats", "progress", "active_at", "degraded", "degraded_reason"]
        if reason is not None and not settings.FIL_PUBLISH_DEGRADED:
            r.state = RoundState.DEGRADED  # labelled, judged, ended: no guide is trained on collapsed labels
            r.finished_at = r.labelled_at
            r.progress = {**r.progress, "stage": "degraded", "fraction": 1.0}
            r.save(update_fields=[*fields, "finished_at"])
            log.warning("round %s is degraded, no guides (FIL_PUBLISH_DEGRADED is off): %s", round_id, reason)
            return True
        r.state = RoundState.TRAINING
        r.progress = {**r.progress, "stage": "training", "fraction": 0.5}
        r.save(update_fields=fields)
        sensors = list(r.sensors)
        transaction.on_commit(lambda: _send_guides(round_id, sensors))
    if reason is not None:
        log.warning("round %s is degraded; its guides are published as degraded: %s", round_id, reason)
    return True


def round_guide_needed(round_id: int, sensor: str, holder: str = "") -> FusionRound | None:
    """The round if it is training and has no guide for ``sensor`` yet (the step then recorded as held by
    ``holder``), else None."""
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().get(pk=round_id)
        if r.state != RoundState.TRAINING or r.guides.filter(sensor=sensor).exists():
            return None
        r.holders = {**r.holders, guide_step(sensor): holder}
        FusionRound.objects.filter(pk=round_id).update(holders=r.holders)
    return r


def round_is_training(round_id: int) -> bool:
    return FusionRound.objects.filter(pk=round_id, state=RoundState.TRAINING).exists()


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
        r.active_at = r.finished_at
        r.save(update_fields=["state", "finished_at", "stats", "progress", "active_at"])
    log.info("round %s published guides for %s", round_id, ", ".join(sorted(done)))
    return True


def round_fail(round_id: int, error: str) -> None:
    with transaction.atomic():
        r = FusionRound.objects.select_for_update().filter(pk=round_id).first()
        if r is None:  # a task of a round that is gone (deleted, or another cloud's on a shared broker)
            log.warning("round %s does not exist; its task's failure is not recorded: %s", round_id, error)
            return
        if r.state in (RoundState.PUBLISHED, RoundState.FAILED, RoundState.DEGRADED):
            return
        r.state = RoundState.FAILED
        r.error = error[:5000]
        r.finished_at = timezone.now()
        r.progress = {**r.progress, "stage": "failed"}
        r.save(update_fields=["state", "error", "finished_at", "progress"])
    log.error("round %s failed: %s", round_id, error)


def round_is_stale(r: FusionRound, now=None) -> bool:
    """A pending or running round that has not advanced for ``FIL_ROUND_STALE_S``."""
    if r.state not in RUNNING:
        return False
    last = r.active_at or r.created_at
    return (now or timezone.now()) - last > timedelta(seconds=settings.FIL_ROUND_STALE_S)


RUNNING = (RoundState.PENDING, RoundState.LABELLING, RoundState.TRAINING)


@transaction.atomic
def round_rerun(round_id: int) -> FusionRound:
    """Run a failed or stale round again through the same tasks; guides it already made are kept."""
    r = FusionRound.objects.select_for_update().get(pk=round_id)
    if r.state != RoundState.FAILED and not round_is_stale(r):
        raise RoundConflict(
            f"round {round_id} is {r.state}; only a failed round, or one that has not advanced for "
            f"{settings.FIL_ROUND_STALE_S} s, can be re-run"
        )
    if r.state == RoundState.TRAINING:  # keep the labels and the guides it made; train the missing ones
        r.active_at = timezone.now()
        r.save(update_fields=["active_at"])
        missing = [s for s in r.sensors if s not in set(r.guides.values_list("sensor", flat=True))]
        transaction.on_commit(lambda: _send_guides(round_id, missing))
        return r
    r.state = RoundState.PENDING
    r.error = ""
    r.finished_at = None
    r.active_at = timezone.now()
    r.progress = {"stage": "queued", "fraction": 0.0}
    r.save(update_fields=["state", "error", "finished_at", "progress", "active_at"])
    transaction.on_commit(lambda: _send(round_id, LABEL_TASK, [round_id]))
    return r


def _worker_lost(holder: str, beats: dict, now) -> bool:
    """Whether the worker ``<hostname>#<instance>`` is gone: no heartbeat row, a row that has not been
    written for ``FIL_WORKER_STALE_S``, or one a restarted worker wrote with another start token. An empty
    holder (a step already sent again, or recorded before holders existed) is not judged here."""
    if not holder:
        return False
    hostname, _, instance = holder.rpartition("#")
    beat = beats.get(hostname)
    if beat is None:
        return True
    last_seen, current = beat
    stale = now - last_seen > timedelta(seconds=settings.FIL_WORKER_STALE_S)
    return stale or bool(current and instance and current != instance)


def _steps_needed(r: FusionRound) -> list[str]:
    if r.state == RoundState.LABELLING:
        plan = _plan_of(r)
        if plan is None:
            return [LABEL_STEP]
        left = [chunk_step(i) for i in range(plan["chunks"]) if i not in plan["done"]]
        return left or [MERGE_STEP]
    done = set(r.guides.values_list("sensor", flat=True))
    return [guide_step(s) for s in r.sensors if s not in done]


def round_resume_lost(now=None) -> list[tuple[int, str]]:
    """Send again, at once, every running step whose worker is lost (see :func:`_worker_lost`), and mark
    it so (its holder "") until a worker takes it; returns (round id, step) for each step sent."""
    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415 (a sibling app's table)

    now = now or timezone.now()
    beats = {
        h: (seen, inst) for h, seen, inst in WorkerHeartbeat.objects.values_list("hostname", "last_seen", "instance")
    }
    sent: list[tuple[int, str]] = []
    for candidate in FusionRound.objects.filter(state__in=(RoundState.LABELLING, RoundState.TRAINING)).order_by("id"):
        if not any(_worker_lost(candidate.holders.get(s, ""), beats, now) for s in _steps_needed(candidate)):
            continue
        with transaction.atomic():
            r = FusionRound.objects.select_for_update().get(pk=candidate.pk)
            lost = [s for s in _steps_needed(r) if _worker_lost(r.holders.get(s, ""), beats, now)]
            if not lost:
                continue
            held = {s: r.holders.get(s, "") for s in lost}
            FusionRound.objects.filter(pk=r.pk).update(holders={**r.holders, **dict.fromkeys(lost, "")}, active_at=now)
            rid, attempt = r.pk, r.attempts
            transaction.on_commit(lambda rid=rid, lost=lost, attempt=attempt: _send_steps(rid, lost, attempt))
        for step in lost:
            log.warning("round %s: %s was held by %s, which is lost; sent again", rid, step, held[step])
            sent.append((rid, step))
    return sent


def round_resume_unheld(now=None) -> list[tuple[int, str]]:
    """A worker restarted under its hostname: send again every chunk and guide of a running round that no
    worker holds.

    A step is held from the moment its task begins; a message the lost predecessor had received but not
    begun (reserved, never acknowledged) names no holder, so :func:`round_resume_lost` cannot see it, and
    it would wait for the broker's visibility timeout or the sweep's ``FIL_ROUND_STALE_S`` (2026-12-25: a
    worker killed as its round entered training, before any guide task began, left the round in training
    past the test's 600 s). A second copy of a chunk or a guide is harmless where the first message was
    still queued: a chunk done twice writes the same block under its own temporary name and sends no
    second merge, a sensor's second guide is discarded at its save. A plan or a merge (a second would
    start another attempt, or merge blocks the first removed) is left to the sweep. Returns (round id,
    step) for each step sent."""
    now = now or timezone.now()
    sent: list[tuple[int, str]] = []
    running = (RoundState.LABELLING, RoundState.TRAINING)
    for candidate in FusionRound.objects.filter(state__in=running, sent_at__isnull=False).order_by("id"):
        with transaction.atomic():
            r = FusionRound.objects.select_for_update().get(pk=candidate.pk)
            if r.state not in running:
                continue
            steps = [
                s
                for s in _steps_needed(r)
                if s.startswith(("label:", "guide:")) and s != MERGE_STEP and not r.holders.get(s, "")
            ]
            if not steps:
                continue
            FusionRound.objects.filter(pk=r.pk).update(active_at=now)
            rid, attempt = r.pk, r.attempts
            transaction.on_commit(lambda rid=rid, steps=steps, attempt=attempt: _send_steps(rid, steps, attempt))
        for step in steps:
            log.warning("round %s: %s held by no worker when a worker restarted; sent again", rid, step)
            sent.append((rid, step))
    return sent


def _send_steps(round_id: int, steps: list[str], attempt: int) -> None:
    """Send each step's task again: the labelling (or its plan), a chunk, the merge, or a sensor's guide."""
    for step in steps:
        if step == LABEL_STEP:
            _send(round_id, LABEL_TASK, [round_id])
        elif step == MERGE_STEP:
            _send(round_id, MERGE_TASK, [round_id, attempt])
        elif step.startswith("label:"):
            _send(round_id, CHUNK_TASK, [round_id, attempt, int(step.removeprefix("label:"))])
        else:
            _send_guides(round_id, [step.removeprefix("guide:")])


UNSENT_GRACE_S = 30  # a round's first send happens on commit; the sweep leaves it this long to do so


def round_sweep(now=None) -> list[tuple[int, str]]:
    """Send what was not sent, re-send what stopped advancing; returns (round id, what was done)."""
    now = now or timezone.now()
    done = []
    for candidate in FusionRound.objects.filter(state__in=RUNNING).order_by("id"):
        last = candidate.active_at or candidate.created_at
        unsent = candidate.sent_at is None and now - last > timedelta(seconds=UNSENT_GRACE_S)
        if not (unsent or round_is_stale(candidate, now)):
            continue
        with transaction.atomic():
            r = FusionRound.objects.select_for_update().get(pk=candidate.pk)
            if r.state not in RUNNING:
                continue
            FusionRound.objects.filter(pk=r.pk).update(active_at=now)  # one re-send per deadline
            why = "not sent" if unsent else "stale"
            rid = r.pk
            if r.state == RoundState.TRAINING:
                missing = [s for s in r.sensors if s not in set(r.guides.values_list("sensor", flat=True))]
                transaction.on_commit(lambda rid=rid, missing=missing: _send_guides(rid, missing))
                done.append((rid, f"{why}: guide tasks re-sent for {', '.join(missing) or 'no sensor'}"))
            else:
                transaction.on_commit(lambda rid=rid: _send(rid, LABEL_TASK, [rid]))
                done.append((rid, f"{why}: label task re-sent"))
        log.warning("round sweep: round %s %s", rid, done[-1][1])
    return done
