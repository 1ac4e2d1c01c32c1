"""Worker heartbeats: each Celery worker process writes its row every few seconds from a thread, with
its start token (:data:`INSTANCE`); at every beat it re-sends the round steps whose worker is lost
(:func:`cloud_server.federation.rounds.round_resume_lost`), each minute it sweeps the rounds
(:func:`cloud_server.federation.rounds.round_sweep`: sends what was not sent, re-sends what stopped
advancing) and every few minutes the files that no row references
(:func:`cloud_server.federation.files.sweep_orphans`).

A worker is lost when its row has not been written for ``FIL_WORKER_STALE_S`` or carries another start
token (a worker restarted under the same hostname): its steps are sent again within one beat, not after
the broker's visibility timeout or the rounds' ``FIL_ROUND_STALE_S``. A restarted worker's first beat also
re-sends every running step no worker holds (:func:`cloud_server.federation.rounds.round_resume_unheld`):
what its predecessor had received but not yet begun."""

from __future__ import annotations

import logging
import os
import secrets
import threading
import time

from celery.signals import worker_ready, worker_shutdown
from django.conf import settings
from django.db import close_old_connections
from django.utils import timezone

log = logging.getLogger(__name__)
INTERVAL_S = 5.0
ROUND_SWEEP_EVERY_S = 60.0
FILE_SWEEP_EVERY_S = 300.0
_stop = threading.Event()
# this worker's start token: made when the worker's main process imports the tasks, so the pool's forked
# children (which run the tasks) share it with the heartbeat thread; a restarted worker has a new one
INSTANCE = f"{os.getpid()}-{secrets.token_hex(4)}"


def worker_identity(hostname: str | None) -> str:
    """``<hostname>#<instance>``: what a task records as the holder of the round step it runs."""
    return f"{hostname or 'worker'}#{INSTANCE}"


PING_TASK = "robots.worker_ping"
PING_EVERY_S = 10.0


def heartbeat_write(hostname: str, busy: bool = False) -> bool:
    """Write this worker's row; True when the row carried another start token (this worker replaced one
    that ran under the same hostname)."""
    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415 (apps are ready only in the worker)

    before = WorkerHeartbeat.objects.filter(hostname=hostname).values_list("instance", flat=True).first()
    WorkerHeartbeat.objects.update_or_create(
        hostname=hostname, defaults={"last_seen": timezone.now(), "busy": busy, "instance": INSTANCE}
    )
    return bool(before) and before != INSTANCE


def consumed(hostname: str) -> None:
    """A worker consumed a message: what its ping task records (for health: alive AND consuming)."""
    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415

    WorkerHeartbeat.objects.filter(hostname=hostname).update(consumed_at=timezone.now())


def _busy() -> bool:
    from celery.worker import state  # noqa: PLC0415

    return bool(state.active_requests)


def _ping() -> None:
    from celery import current_app  # noqa: PLC0415

    current_app.send_task(PING_TASK, expires=PING_EVERY_S * 6)  # a ping nobody took in a minute is dropped


def _loop(hostname: str) -> None:
    from cloud_server.federation.files import sweep_orphans  # noqa: PLC0415
    from cloud_server.federation.retention import prune  # noqa: PLC0415
    from cloud_server.federation.rounds import round_resume_lost, round_resume_unheld, round_sweep  # noqa: PLC0415

    last = {"ping": 0.0, "lost": 0.0, "rounds": 0.0, "files": 0.0, "retention": 0.0}
    every = float(getattr(settings, "FIL_ROUND_SWEEP_S", ROUND_SWEEP_EVERY_S))
    sweeps = (
        ("ping", PING_EVERY_S, _ping),
        ("lost", INTERVAL_S, round_resume_lost),
        ("rounds", every, round_sweep),
        ("files", FILE_SWEEP_EVERY_S, sweep_orphans),
        ("retention", FILE_SWEEP_EVERY_S, prune),
    )
    while not _stop.is_set():
        try:
            if heartbeat_write(hostname, busy=_busy()):
                # a restart: what the predecessor had received and not begun (no holder names it); what it
                # held (its holder names it) is round_resume_lost's, the first sweep below
                round_resume_unheld()
            for name, every, sweep in sweeps:
                if time.monotonic() - last[name] >= every:
                    last[name] = time.monotonic()
                    sweep()
        except Exception:  # the database or the broker may be briefly away; the next beat tries again
            log.warning("heartbeat or sweep failed; retrying in %s s", INTERVAL_S, exc_info=True)
        finally:
            close_old_connections()
        _stop.wait(INTERVAL_S)


@worker_ready.connect
def _start(sender=None, **kwargs) -> None:
    hostname = getattr(sender, "hostname", None) or "worker"
    threading.Thread(target=_loop, args=(hostname,), name="fil-heartbeat", daemon=True).start()


@worker_shutdown.connect
def _stop_beats(**kwargs) -> None:
    _stop.set()
