"""A whole cloud on this machine, as real processes: gunicorn serving the API and admin, and a Celery
worker. Used by the integration tests, the cloud benchmark and the embedded demo.

    cloud = LocalCloud(Path("var/demo"))                 # embedded default: SQLite + filesystem broker
    cloud.manage("migrate", "--noinput")
    cloud.start()                                        # returns once /api/v1/health/ says ok
    ...
    cloud.stop()

Production-like: pass ``database_url`` (PostgreSQL) and ``broker_url`` (Redis).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import requests

from robot_client.staff import StaffClient

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalCloud:
    def __init__(
        self,
        data_dir: Path,
        *,
        database_url: str | None = None,
        broker_url: str | None = None,
        port: int | None = None,
        web_workers: int = 2,
        worker_concurrency: int = 2,
        settings: dict[str, str] | None = None,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.web_workers, self.worker_concurrency = web_workers, worker_concurrency
        self.procs: dict[str, subprocess.Popen] = {}
        self.staff = ("operator", secrets.token_urlsafe(12))
        self.env = {
            **os.environ,
            "FIL_DATA_DIR": str(self.data_dir),
            "DEBUG": "0",
            "SECRET_KEY": secrets.token_urlsafe(50),
            "ALLOWED_HOSTS": "127.0.0.1,localhost",
            # plain HTTP on loopback: no TLS proxy in front of it
            "SECURE_SSL_REDIRECT": "0",
            "SESSION_COOKIE_SECURE": "0",
            "CSRF_COOKIE_SECURE": "0",
            "SECURE_HSTS_SECONDS": "0",
            "DJANGO_SUPERUSER_USERNAME": self.staff[0],
            "DJANGO_SUPERUSER_PASSWORD": self.staff[1],
            "DJANGO_SUPERUSER_EMAIL": "operator@localhost",
            "PYTHONUNBUFFERED": "1",
            "CELERY_BROKER_URL": broker_url or "filesystem://",
            **(settings or {}),
        }
        if database_url:
            self.env["DATABASE_URL"] = database_url
        else:
            self.env.pop("DATABASE_URL", None)

    def manage(self, *args: str, timeout: float = 1800) -> str:
        """Run a management command against this cloud; raises with its output if it fails."""
        res = subprocess.run(
            [sys.executable, "manage.py", *args],
            cwd=ROOT,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
        if res.returncode != 0:
            raise RuntimeError(f"manage.py {' '.join(args)} failed:\n{res.stdout}\n{res.stderr}")
        return res.stdout

    def setup(self) -> None:
        """Create the data folder, migrate, and create the staff user."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.manage("migrate", "--noinput")
        self.manage("createsuperuser", "--noinput")

    def staff_client(self, **kw) -> StaffClient:
        """The staff API of this cloud, as its operator (robot_client.staff)."""
        return StaffClient(self.url, self.staff, **kw)

    def create_robot(self, name: str, sensor: str) -> str:
        return self.manage("create_robot", "--name", name, "--sensor", sensor).strip()

    def _spawn(self, name: str, cmd: list[str]) -> None:
        log = open(self.data_dir / f"{name}.log", "a")  # noqa: SIM115 (open for the process's lifetime)
        self.procs[name] = subprocess.Popen(
            cmd, cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )

    def start_worker(self, wait_ready: float | None = None) -> float | None:
        """Start the Celery worker; with ``wait_ready`` seconds, wait until it logs that it is ready to
        consume and return that moment (``time.time()``), else return None at once."""
        log = self.data_dir / "worker.log"
        offset = log.stat().st_size if log.exists() else 0
        worker = [str(BIN / "celery"), "-A", "cloud_server", "worker", "--loglevel", "INFO"]
        worker += ["--concurrency", str(self.worker_concurrency), "-n", f"fil-{self.port}@%h"]
        self._spawn("worker", worker)
        if wait_ready is None:
            return None
        deadline = time.time() + wait_ready
        while time.time() < deadline:
            with open(log, "rb") as f:
                f.seek(offset)
                if b" ready." in f.read():
                    return time.time()
            if self.procs["worker"].poll() is not None:
                raise RuntimeError(f"the worker process died:\n{self.logs()}")
            time.sleep(0.1)
        raise RuntimeError(f"the worker did not become ready in {wait_ready:.0f} s:\n{self.logs()}")

    def kill_worker(self) -> None:
        """SIGKILL the worker's whole process group, as a crash or an OOM kill would: nothing acknowledges."""
        p = self.procs.pop("worker")
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)

    def restart_worker(self, concurrency: int, settings: dict[str, str] | None = None) -> float:
        """Stop the worker (SIGTERM: it finishes its task first) and start it again with ``concurrency``
        processes and ``settings`` added to its environment; returns when it is ready to consume."""
        p = self.procs.pop("worker", None)
        if p is not None and p.poll() is None:
            os.kill(p.pid, signal.SIGTERM)  # its main process, which stops its pool (see stop)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=60)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
        self.worker_concurrency = concurrency
        self.env.update(settings or {})
        return self.start_worker(wait_ready=120)

    def start(self, timeout: float = 180) -> None:
        """Start the worker and the web server; return when the health endpoint reports all parts ok."""
        self.start_worker()
        web = [str(BIN / "gunicorn"), "cloud_server.wsgi", "-b", f"127.0.0.1:{self.port}"]
        web += ["--workers", str(self.web_workers), "--timeout", "300"]
        self._spawn("web", web)
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                if requests.get(f"{self.url}/api/v1/health/", timeout=10).json().get("ok"):
                    return
            except (requests.RequestException, ValueError):
                pass
            self.check_alive()
            time.sleep(0.5)
        raise RuntimeError(f"the cloud did not become healthy in {timeout:.0f} s:\n{self.logs()}")

    def check_alive(self) -> None:
        """Raise :class:`RuntimeError` (with the logs) if a process of the cloud has exited: a caller that
        waits on the cloud's work stops at once instead of waiting out its timeout on a dead worker."""
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise RuntimeError(f"the {name} process died (exit {p.returncode}):\n{self.logs()}")

    def logs(self, tail: int = 3000) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-tail:]}" for p in sorted(self.data_dir.glob("*.log")))

    def stop(self) -> None:
        """SIGTERM to each process's leader (gunicorn's master, Celery's main process), which stops its own
        children; whatever of a process group is left after 30 s is killed. Sent to the whole group, the
        worker's pool processes died under its main process, which then hung in its warm shutdown until the
        SIGKILL: 30 s on every stop, against 7.5 s this way (2026-12-25)."""
        for p in self.procs.values():
            if p.poll() is None:
                os.kill(p.pid, signal.SIGTERM)
        for p in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=30)
            with contextlib.suppress(ProcessLookupError):  # none left of the group: the usual case
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
        self.procs.clear()

    def __enter__(self) -> LocalCloud:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
