"""Celery tasks of a fusion round: thin, by id, idempotent through the round's state.

Transient errors (database or broker connection) are retried with exponential backoff and jitter; any
final failure is recorded on the round. Tasks are queued on transaction commit by the services.
"""

from __future__ import annotations

from celery import Task, shared_task
from django.db import InterfaceError, OperationalError

from cloud_server.federation import rounds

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


@shared_task(base=RoundTask, name=rounds.LABEL_TASK)
def round_label(round_id: int) -> bool:
    return rounds.round_label_run(round_id)


@shared_task(base=RoundTask, name=rounds.GUIDE_TASK)
def round_train_guide(round_id: int, sensor: str) -> bool:
    return rounds.round_guide_run(round_id, sensor)


@shared_task(bind=True, name="robots.worker_ping", ignore_result=True, acks_late=False)
def worker_ping(self) -> None:
    """Sent by each worker's heartbeat; whichever worker consumes it records that it consumes."""
    heartbeat.consumed(self.request.hostname or "worker")


from cloud_server.robots import heartbeat  # noqa: E402  (connects the worker's heartbeat signals)
