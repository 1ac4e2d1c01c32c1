"""Worker heartbeats: each Celery worker process writes its row every few seconds from a thread."""

from __future__ import annotations

import threading

from celery.signals import worker_ready, worker_shutdown
from django.db import close_old_connections
from django.utils import timezone

INTERVAL_S = 5.0
_stop = threading.Event()


def heartbeat_write(hostname: str) -> None:
    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415 (apps are ready only in the worker)

    WorkerHeartbeat.objects.update_or_create(hostname=hostname, defaults={"last_seen": timezone.now()})


def _loop(hostname: str) -> None:
    while not _stop.is_set():
        try:
            heartbeat_write(hostname)
        except Exception:  # the database may be briefly away; the next beat tries again
            pass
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
