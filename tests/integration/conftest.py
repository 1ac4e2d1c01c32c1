"""A real cloud (onebox.cloud.LocalCloud): gunicorn and a Celery worker process, a migrated
database and a sim scene database.

Two configurations: the embedded default (SQLite, kombu's filesystem transport) always, and production
(PostgreSQL and Redis) when ``FIL_TEST_POSTGRES_URL`` and ``FIL_TEST_REDIS_URL`` point at running servers
(``make test`` starts them with scripts/services.sh). In CI the production run is required. Every stack
gets a fresh database.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import secrets

import pytest

from onebox.cloud import LocalCloud

HAVE_PRODUCTION = bool(os.environ.get("FIL_TEST_POSTGRES_URL") and os.environ.get("FIL_TEST_REDIS_URL"))
# in CI the production configuration must run: a missing server is a failure there, not a skip
BACKENDS = ["embedded"] + (["production"] if HAVE_PRODUCTION or os.environ.get("CI") == "true" else [])
# a round that has not advanced for 20 s is re-sent, swept every 5 s: the fault tests' recovery in seconds
# The stack's tests fuse untrained or barely trained models (they test the system, not learning), whose
# labels collapse: the collapse check is off (tests/cloud_server/test_degraded.py tests it; the compose
# tests run it with robots trained enough).
SETTINGS = {
    "FIL_GUIDE_EPOCHS": "2",
    "FIL_TORCH_THREADS": "1",
    "FIL_WORKER_STALE_S": "20",
    "FIL_ROUND_STALE_S": "20",
    "FIL_ROUND_SWEEP_S": "5",
    "FIL_DEGRADED_LABEL_STD": "0",
    "FIL_DEGRADED_MODEL_STD": "0",
}


def _fresh_postgres() -> tuple[str, str]:
    import psycopg  # noqa: PLC0415

    name = f"fil_it_{secrets.token_hex(4)}"
    with psycopg.connect(os.environ["FIL_TEST_POSTGRES_URL"], autocommit=True) as c:
        c.execute(f"CREATE DATABASE {name}")
    return name, f"{os.environ['FIL_TEST_POSTGRES_URL'].rsplit('/', 1)[0]}/{name}"


def _drop_postgres(name: str) -> None:
    import psycopg  # noqa: PLC0415

    with psycopg.connect(os.environ["FIL_TEST_POSTGRES_URL"], autocommit=True) as c:
        c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


# Redis's sixteen databases, shared by every test process of a parallel run (pytest-xdist): 3 is the cloud
# benchmark's and 5 the compose stack's; each worker takes stacks' brokers from a share of its own, in turn,
# and empties one before it uses it, so two stacks never read each other's queues
_REDIS_SHARES = ((1, 2, 4, 6, 7, 8), (9, 10, 11, 12, 13, 14, 15))
_redis_turn = itertools.count()


def redis_broker() -> str:
    import redis  # noqa: PLC0415

    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    share = _REDIS_SHARES[int(worker.removeprefix("gw") or 0) % len(_REDIS_SHARES)]
    url = f"{os.environ['FIL_TEST_REDIS_URL'].rstrip('/')}/{share[next(_redis_turn) % len(share)]}"
    redis.Redis.from_url(url).flushdb()
    return url


@contextlib.contextmanager
def stack_on(
    folder,
    backend: str,
    database_url: str | None = None,
    broker_url: str | None = None,
    settings: dict[str, str] = SETTINGS,
    frames: int = 150,
):
    """A started LocalCloud on ``folder`` (the stack's settings; ``frames`` cloud scenes a family)."""
    cloud = LocalCloud(folder, database_url=database_url, broker_url=broker_url, settings=settings)
    cloud.backend = backend
    try:
        cloud.setup()
        cloud.manage(
            "collect_scenes", "--families", "industrial,coast", "--frames", str(frames), "--audit-frames", "60"
        )
        cloud.start()
        yield cloud
    finally:
        cloud.stop()


def production_required() -> None:
    if not HAVE_PRODUCTION:
        pytest.fail("CI must test PostgreSQL and Redis: FIL_TEST_POSTGRES_URL and FIL_TEST_REDIS_URL are not set")


@pytest.fixture(scope="module", params=BACKENDS)
def stack(request, tmp_path_factory):
    backend = request.param
    database, db_url, broker = None, None, None
    if backend == "production":
        production_required()
        database, db_url = _fresh_postgres()
        broker = redis_broker()
    try:
        with stack_on(tmp_path_factory.mktemp(f"stack-{backend}"), backend, db_url, broker) as cloud:
            yield cloud
    finally:
        if database:
            _drop_postgres(database)
