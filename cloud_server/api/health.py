"""Health: is the database reachable, the broker reachable, and a worker alive (recent heartbeat) AND
consuming (it took its own ping task within ``FIL_WORKER_CONSUME_S``, or has tasks running)? A worker
whose heartbeat thread runs while it cannot take messages (the broker is away, its consumer hangs) is
reported down."""

from __future__ import annotations

from datetime import timedelta

from celery import current_app
from django.conf import settings
from django.db import connection
from django.utils import timezone

from cloud_server.robots.models import WorkerHeartbeat


def health_check(web_only: bool = False) -> dict:
    out: dict = {}
    try:
        with connection.cursor() as c:
            c.execute("SELECT 1")
        out["database"] = {"ok": True, "vendor": connection.vendor}
    except Exception as e:
        out["database"] = {"ok": False, "error": f"{type(e).__name__}: {e}"}
    if web_only:
        out["ok"] = out["database"]["ok"]
        return out
    try:
        with current_app.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=2)
            out["broker"] = {"ok": True, "transport": conn.transport_cls}
    except Exception as e:
        out["broker"] = {"ok": False, "error": f"{type(e).__name__}: {e}"}
    out["worker"] = _worker()
    out["ok"] = all(out[k]["ok"] for k in ("database", "broker", "worker"))
    return out


def _worker() -> dict:
    try:
        now = timezone.now()
        since = now - timedelta(seconds=settings.FIL_WORKER_STALE_S)
        consumed_since = now - timedelta(seconds=settings.FIL_WORKER_CONSUME_S)
        beats = list(WorkerHeartbeat.objects.filter(last_seen__gte=since))
    except Exception as e:
        return {"ok": False, "error": f"{type(e).__name__}: {e}"}
    alive = [b.hostname for b in beats]
    consuming = [b.hostname for b in beats if b.busy or (b.consumed_at is not None and b.consumed_at >= consumed_since)]
    return {
        "ok": bool(consuming),
        "alive": alive,
        "consuming": consuming,
        "stale_after_s": settings.FIL_WORKER_STALE_S,
        "consume_within_s": settings.FIL_WORKER_CONSUME_S,
    }
