"""A real cloud: migrated database, sim scene database, gunicorn, and a Celery worker process.

Two configurations: the embedded default (SQLite, kombu's filesystem transport) always, and production
(PostgreSQL and Redis) when ``FIL_TEST_POSTGRES_URL`` and ``FIL_TEST_REDIS_URL`` point at running servers
(``scripts/services.sh start`` prints them; ``.ci/run`` starts them). Every stack gets a fresh database.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import requests

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CloudStack:
    def __init__(self, tmp: Path, backend: str) -> None:
        self.tmp, self.backend = tmp, backend
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.database: str | None = None
        self.staff = ("operator", secrets.token_urlsafe(12))
        self.env = {
            **os.environ,
            "FIL_DATA_DIR": str(tmp / "data"),
            "DEBUG": "0",
            "SECRET_KEY": secrets.token_urlsafe(50),
            "ALLOWED_HOSTS": "127.0.0.1,localhost",
            "SECURE_SSL_REDIRECT": "0",
            "SESSION_COOKIE_SECURE": "0",
            "CSRF_COOKIE_SECURE": "0",
            "SECURE_HSTS_SECONDS": "0",
            "FIL_GUIDE_EPOCHS": "2",
            "FIL_TORCH_THREADS": "1",
            "FIL_WORKER_STALE_S": "20",
            "DJANGO_SUPERUSER_USERNAME": self.staff[0],
            "DJANGO_SUPERUSER_PASSWORD": self.staff[1],
            "DJANGO_SUPERUSER_EMAIL": "op@example.org",
            "PYTHONUNBUFFERED": "1",
        }
        if backend == "production":
            import psycopg  # noqa: PLC0415

            name = f"fil_it_{secrets.token_hex(4)}"
            with psycopg.connect(os.environ["FIL_TEST_POSTGRES_URL"], autocommit=True) as c:
                c.execute(f"CREATE DATABASE {name}")
            base = os.environ["FIL_TEST_POSTGRES_URL"].rsplit("/", 1)[0]
            self.env["DATABASE_URL"] = f"{base}/{name}"
            self.database = name
            redis_db = secrets.randbelow(15) + 1
            self.env["CELERY_BROKER_URL"] = os.environ["FIL_TEST_REDIS_URL"].rstrip("/") + f"/{redis_db}"
        else:
            self.env.pop("DATABASE_URL", None)
            self.env["CELERY_BROKER_URL"] = "filesystem://"

    def manage(self, *args: str, timeout: float = 600) -> str:
        res = subprocess.run([sys.executable, "manage.py", *args], cwd=ROOT, env=self.env, capture_output=True,
                             text=True, timeout=timeout, check=False)  # fmt: skip
        assert res.returncode == 0, f"manage.py {' '.join(args)} failed:\n{res.stdout}\n{res.stderr}"
        return res.stdout

    def _spawn(self, name: str, cmd: list[str]) -> None:
        log = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115 (kept open for the process's life)
        self.procs.append(subprocess.Popen(cmd, cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True))  # fmt: skip

    def start(self) -> None:
        (self.tmp / "data").mkdir(parents=True, exist_ok=True)
        self.manage("migrate", "--noinput")
        self.manage("createsuperuser", "--noinput")
        self.manage("collect_scenes", "--families", "industrial,coast", "--frames", "150", "--audit-frames", "60")
        self._spawn("worker", [str(BIN / "celery"), "-A", "cloud_server", "worker", "--concurrency", "2",
                               "--loglevel", "INFO", "-n", f"w-{self.backend}@%h"])  # fmt: skip
        self._spawn("web", [str(BIN / "gunicorn"), "cloud_server.wsgi", "-b", f"127.0.0.1:{self.port}",
                            "--workers", "2", "--timeout", "120"])  # fmt: skip
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                if requests.get(f"{self.url}/api/v1/health/", timeout=10).json().get("ok"):
                    return
            except (requests.RequestException, ValueError):
                pass
            for p in self.procs:
                assert p.poll() is None, f"a process of the stack died; see {self.tmp}/*.log:\n{self.logs()}"
            time.sleep(0.5)
        raise AssertionError(f"the stack did not become healthy:\n{self.logs()}")

    def robot(self, name: str, sensor: str) -> str:
        return self.manage("create_robot", "--name", name, "--sensor", sensor).strip()

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in self.tmp.glob("*.log"))

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
        if self.database:
            import psycopg  # noqa: PLC0415

            with psycopg.connect(os.environ["FIL_TEST_POSTGRES_URL"], autocommit=True) as c:
                c.execute(f"DROP DATABASE IF EXISTS {self.database} WITH (FORCE)")


HAVE_PRODUCTION = bool(os.environ.get("FIL_TEST_POSTGRES_URL") and os.environ.get("FIL_TEST_REDIS_URL"))
# in CI the production configuration must run: a missing server is a failure there, not a skip
BACKENDS = ["embedded"] + (["production"] if HAVE_PRODUCTION or os.environ.get("CI") == "true" else [])


@pytest.fixture(scope="module", params=BACKENDS)
def stack(request, tmp_path_factory):
    if request.param == "production" and not HAVE_PRODUCTION:
        pytest.fail("CI must test PostgreSQL and Redis: FIL_TEST_POSTGRES_URL and FIL_TEST_REDIS_URL are not set")
    s = CloudStack(tmp_path_factory.mktemp(f"stack-{request.param}"), request.param)
    try:
        s.start()
        yield s
    finally:
        s.stop()
