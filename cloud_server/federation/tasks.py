"""Celery tasks of a fusion round: thin, by id, idempotent through the round's state.

The chaining of a round's steps lives here: each task enters its step through the state machine
(``rounds``), runs the step (``labelling``, ``guides.services``), and leaves it through the state machine,
which queues the next step's tasks on commit. So rounds, labelling and the guides import one another not at
all (tests/test_import_rules.py checks that the project has no import cycle).

Transient errors (database or broker connection) are retried with exponential backoff and jitter; any
final failure is recorded on the round. Tasks are queued on transaction commit by the services.
"""

from __future__ import annotations

import time

from celery import Task, shared_task
from django.db import InterfaceError, OperationalError

from cloud_server.federation import labelling, rounds
from cloud_server.guides.services import guide_train_for_round

TRANSIENT = (OperationalError, InterfaceError, ConnectionError, TimeoutError)


class RoundTask(Task):
    acks_late = True
    reject_on_worker_lost = True
    autoretry_for = TRANSIENT
    retry_backoff = 5
    retry_backoff_max = 300
    retry_jitter = True
    max_retries = 5

    def on_failure(self, exc, task_id, args, kwargs, einfo) -> None:
        rounds.round_fail(int(args[0]), f"{self.name} failed: {type(exc).__name__}: {exc}")


def round_label_run(round_id: int, holder: str = "") -> bool:
    """Label the scenes with the round's fusion rule, then queue the guides; or, for a round with more
    scenes than one chunk, plan the chunks and send them. False if there was nothing to do.
    ``holder``: the worker running it (heartbeat.worker_identity), recorded on the round's step."""
    r = rounds.round_label_begin(round_id, holder)
    if r is None:
        return False
    t0 = time.perf_counter()
    inp = labelling.label_inputs(r)
    plan = labelling.label_plan(r, inp)
    if plan is not None:
        return rounds.round_label_planned(round_id, plan)
    stats = labelling.round_label_scenes(r, inp)
    return rounds.round_labelled(round_id, stats, time.perf_counter() - t0)


def round_chunk_run(round_id: int, attempt: int, index: int, holder: str = "") -> bool:
    """Label chunk ``index`` of the plan of the labelling's ``attempt``; the last chunk sends the merge.
    False if there was nothing to do (done already, or the attempt is over)."""
    taken = rounds.round_chunk_begin(round_id, attempt, index, holder)
    if taken is None:
        return False
    r, plan = taken
    seconds = labelling.round_label_chunk(r, plan, index)
    return rounds.round_chunk_done(round_id, attempt, index, round(seconds, 3))


def round_merge_run(round_id: int, attempt: int, holder: str = "") -> bool:
    """Merge the chunks of the labelling's ``attempt`` and fuse, then queue the guides."""
    taken = rounds.round_merge_begin(round_id, attempt, holder)
    if taken is None:
        return False
    r, plan = taken
    stats = labelling.round_label_merge(r, plan)
    started = r.started_at.timestamp() if r.started_at else time.time()
    return rounds.round_labelled(round_id, stats, time.time() - started)


def round_guide_run(round_id: int, sensor: str, holder: str = "") -> bool:
    """Train the round's guide for one sensor (skipped if it exists), then publish if all are there.
    False if the round is not training."""
    r = rounds.round_guide_needed(round_id, sensor, holder)
    if r is not None:
        guide_train_for_round(r, sensor)
    elif not rounds.round_is_training(round_id):
        return False
    rounds.round_publish_if_complete(round_id)
    return True


@shared_task(bind=True, base=RoundTask, name=rounds.LABEL_TASK)
def round_label(self, round_id: int) -> bool:
    return round_label_run(round_id, heartbeat.worker_identity(self.request.hostname))


@shared_task(bind=True, base=RoundTask, name=rounds.CHUNK_TASK)
def round_label_chunk(self, round_id: int, attempt: int, index: int) -> bool:
    return round_chunk_run(round_id, attempt, index, heartbeat.worker_identity(self.request.hostname))


@shared_task(bind=True, base=RoundTask, name=rounds.MERGE_TASK)
def round_label_merge(self, round_id: int, attempt: int) -> bool:
    return round_merge_run(round_id, attempt, heartbeat.worker_identity(self.request.hostname))


@shared_task(bind=True, base=RoundTask, name=rounds.GUIDE_TASK)
def round_train_guide(self, round_id: int, sensor: str) -> bool:
    return round_guide_run(round_id, sensor, heartbeat.worker_identity(self.request.hostname))


@shared_task(bind=True, name="robots.worker_ping", ignore_result=True, acks_late=False)
def worker_ping(self) -> None:
    """Sent by each worker's heartbeat; whichever worker consumes it records that it consumes."""
    heartbeat.consumed(self.request.hostname or "worker")


from cloud_server.robots import heartbeat  # noqa: E402  (connects the worker's heartbeat signals)
