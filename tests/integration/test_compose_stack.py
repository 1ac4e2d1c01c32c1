"""docker-compose's services started as local processes, with the commands and environment the compose
file gives them (hosts and paths mapped to this machine), against a real PostgreSQL and Redis: web
(migrate, gunicorn), a Celery worker, the init step, and three robots in online mode (Algorithm 1, small
f). Rounds must run, guides be published, and every robot transfer onto a guide. The TLS proxy in front is
not among them (plain HTTP on loopback here): make compose-test runs the whole file over HTTPS."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import subprocess
import time

import pytest
import requests

from onebox.cloud import BIN, ROOT, free_port

from ..deploy.compose_file import compose
from .conftest import HAVE_PRODUCTION, _drop_postgres, _fresh_postgres

ROBOTS = ("robot-rgb", "robot-depth", "robot-segmentation")
# robots trained just enough that their last round is not degraded (400 frames and 3 epochs give models
# whose outputs vary by about 0.001, and every round collapses; 2,000 frames and 3 epochs 0.03 to 0.10);
# three uploads each
SMALL = {"--every": "1", "--epochs": "3", "--wait-guide": "300", "--scene-frames": "150", "--audit-frames": "40"}


def _set_flags(cmd: list[str]) -> list[str]:
    out = list(cmd)
    for i, a in enumerate(out[:-1]):
        if a in SMALL:
            out[i + 1] = SMALL[a]
    return out


def test_compose_services_run_online_fil(tmp_path):
    if not HAVE_PRODUCTION:
        if os.environ.get("CI") == "true":
            pytest.fail("CI must run this against PostgreSQL and Redis")
        pytest.skip("needs PostgreSQL and Redis (make test starts them)")
    staff_pw = secrets.token_urlsafe(10)
    settings = {
        "SECRET_KEY": secrets.token_urlsafe(50),
        "FIL_STAFF_PASSWORD": staff_pw,
        "FIL_ONLINE_EVERY": "3",
        "FIL_FLOWER_PASSWORD": secrets.token_urlsafe(10),
        "FIL_GUIDE_EPOCHS": "2",
        "FIL_ROBOT_FRAMES": "2000",
    }
    services = compose(settings)["services"]
    database, db_url = _fresh_postgres()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    host_paths = {"/tokens": str(tmp_path / "tokens"), "/var/lib/fil": str(tmp_path / "data")}
    procs: dict[str, subprocess.Popen] = {}

    def env_of(name: str) -> dict[str, str]:
        env = {**os.environ, **{k: str(v) for k, v in services[name]["environment"].items()}}
        env["PATH"] = f"{BIN}:{env['PATH']}"
        if "DATABASE_URL" in env:  # the compose hosts db and redis are this machine's servers
            env["DATABASE_URL"] = db_url
            env["CELERY_BROKER_URL"] = os.environ["FIL_TEST_REDIS_URL"] + "/5"
        for k, v in list(env.items()):
            for inside, outside in host_paths.items():
                if v.startswith(inside):
                    env[k] = outside + v[len(inside) :]
        if "FIL_SERVER_URL" in env:  # TLS is the proxy's, which make compose-test runs: here plain HTTP
            env["FIL_SERVER_URL"] = url
            env.pop("FIL_CA_BUNDLE")
            env["FIL_ROBOT_HOME"] = str(tmp_path / name)
        if name == "web":
            env["SECURE_SSL_REDIRECT"] = "0"
        env["FIL_TORCH_THREADS"] = "1"
        return env

    def cmd_of(name: str) -> list[str]:
        cmd = [c.replace("0.0.0.0:8000", f"127.0.0.1:{port}") for c in services[name]["command"]]
        cmd = [host_paths.get(c, c) for c in cmd]
        return _set_flags(cmd)

    def start(name: str) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115
        procs[name] = subprocess.Popen(
            cmd_of(name), cwd=ROOT, env=env_of(name), stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        return procs[name]

    def logs() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-2500:]}" for p in sorted(tmp_path.glob("*.log")))

    try:
        start("web")
        deadline = time.time() + 120
        while True:
            try:
                if requests.get(f"{url}/api/v1/health/?scope=web", timeout=5).status_code == 200:
                    break
            except requests.RequestException:
                pass
            assert time.time() < deadline and procs["web"].poll() is None, logs()
            time.sleep(0.5)
        start("worker")
        init = start("init")
        assert init.wait(timeout=300) == 0, logs()
        assert sorted(p.name for p in (tmp_path / "tokens").iterdir()) == [
            "depth-1.token",
            "rgb-1.token",
            "segmentation-1.token",
        ]
        for r in ROBOTS:
            start(r)
        for r in ROBOTS:
            assert procs[r].wait(timeout=600) == 0, logs()

        auth = (services["init"]["environment"]["DJANGO_SUPERUSER_USERNAME"], staff_pw)
        rounds = requests.get(f"{url}/api/v1/rounds/", auth=auth, timeout=30).json()["results"]
        assert rounds and all(r["mode"] == "online" for r in rounds)
        published = [r for r in rounds if r["state"] == "published"]
        assert published, logs()
        assert {g["sensor"] for g in published[0]["guides"]} == {"rgb", "depth", "segmentation"}
        assert not published[0]["degraded"], published[0]["degraded_reason"]  # the robots learnt something
        for r in ROBOTS:
            online = json.loads((tmp_path / r / "history" / "online.json").read_text())
            uploads = [e for e in online["events"] if e["event"] == "upload"]
            transfers = [e for e in online["events"] if e["event"] == "transfer"]
            assert len(uploads) == 3 and transfers, f"{r} never transferred:\n{logs()}"
            assert (tmp_path / r / "models" / "online.safetensors").exists()
    finally:
        for p in procs.values():  # each leader stops its own children (onebox.cloud.LocalCloud.stop)
            if p.poll() is None:
                os.kill(p.pid, signal.SIGTERM)
        for p in procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=30)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
        _drop_postgres(database)
