"""Worker heartbeats: each Celery worker process writes its row every few seconds from a thread, and
every few minutes sweeps the files that no row references (:func:`cloud_server.federation.files.sweep_orphans`)."""

from __future__ import annotations

import threading
import time

from celery.signals import worker_ready, worker_shutdown
from django.db import close_old_connections
from django.utils import timezone

INTERVAL_S = 5.0
SWEEP_EVERY_S = 300.0
_stop = threading.Event()


def heartbeat_write(hostname: str) -> None:
    from cloud_server.robots.models import WorkerHeartbeat  # noqa: PLC0415 (apps are ready only in the worker)

    WorkerHeartbeat.objects.update_or_create(hostname=hostname, defaults={"last_seen": timezone.now()})


def _loop(hostname: str) -> None:
    from cloud_server.federation.files import sweep_orphans  # noqa: PLC0415

    last_sweep = 0.0
    while not _stop.is_set():
        try:
            heartbeat_write(hostname)
            if time.monotonic() - last_sweep >= SWEEP_EVERY_S:
                last_sweep = time.monotonic()
                sweep_orphans()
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
