"""docker-compose.yml, checked without a Docker engine: structure, health conditions, and that every
command it names exists in this project."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .compose_file import ROOT, compose

BIN = Path(sys.executable).parent
ENV = {"SECRET_KEY": "x" * 50, "FIL_STAFF_PASSWORD": "pw"}
CLOUD = ("web", "worker", "init", "flower")
ROBOTS = ("robot-rgb", "robot-depth", "robot-segmentation")


@pytest.fixture(scope="module")
def services() -> dict:
    return compose(ENV)["services"]


def test_the_services_a_deployment_needs(services):
    assert set(services) == {"db", "redis", *CLOUD, *ROBOTS}
    assert services["db"]["image"].startswith("postgres:") and services["redis"]["image"].startswith("redis:")
    for name in (*CLOUD, *ROBOTS):
        assert services[name].get("image") == "fil-cloud" or services[name].get("build"), name
    assert services["web"]["build"] == "." and (ROOT / "Dockerfile").exists()


def test_start_order_waits_on_health(services):
    dep = {name: s.get("depends_on", {}) for name, s in services.items()}
    assert dep["web"] == {"db": {"condition": "service_healthy"}, "redis": {"condition": "service_healthy"}}
    assert dep["worker"]["web"]["condition"] == "service_healthy"
    assert dep["init"]["web"]["condition"] == "service_healthy"
    for r in ROBOTS:
        assert dep[r]["init"]["condition"] == "service_completed_successfully"
    for name in ("db", "redis", "web", "worker"):
        assert services[name]["healthcheck"]["test"], name


def test_volumes_and_configuration_from_the_environment(services):
    raw = compose()
    assert {"db-data", "fil-data", "tokens"} <= set(raw["volumes"])
    assert "db-data:/var/lib/postgresql/data" in services["db"]["volumes"]
    for name in ("web", "worker", "init"):
        env = services[name]["environment"]
        assert env["DATABASE_URL"].startswith("postgres://") and env["CELERY_BROKER_URL"].startswith("redis://")
        assert "fil-data:/var/lib/fil" in services[name]["volumes"]
    with pytest.raises(KeyError, match="SECRET_KEY"):  # no default secret
        compose({"FIL_STAFF_PASSWORD": "pw"})
    for r in ROBOTS:
        env = services[r]["environment"]
        assert env["FIL_TOKEN_FILE"].startswith("/tokens/") and "tokens:/tokens:ro" in services[r]["volumes"]
        assert env["FIL_TOKEN_FILE"].removeprefix("/tokens/").removesuffix(".token") in " ".join(
            services["init"]["command"]
        )  # init issues exactly the token each robot reads


def _management_commands() -> set[str]:
    res = subprocess.run([sys.executable, "manage.py", "help", "--commands"], cwd=ROOT, capture_output=True,
                         text=True, check=True)  # fmt: skip
    return set(res.stdout.split())


def test_every_command_exists_in_the_project(services):
    commands = _management_commands()
    for name, s in services.items():
        cmd = s.get("command")
        if cmd is None:
            continue
        if cmd[:2] == ["sh", "-c"]:
            parts = [p.strip().split() for p in cmd[2].split("&&")]
            parts = [p[1:] if p[0] == "exec" else p for p in parts]
        else:
            parts = [cmd]
        for argv in parts:
            exe = argv[0]
            assert (BIN / exe).exists() or shutil.which(exe), f"{name}: {exe} is not installed by the project"
            if exe == "python":
                assert argv[1] == "manage.py" and argv[2] in commands, f"{name}: manage.py {argv[2]}?"
            if exe == "celery":
                assert argv[1:3] == ["-A", "cloud_server"] and argv[3] in ("worker", "flower"), name
            if exe == "fil-robot":  # the arguments must parse as they stand (a --help would hide errors)
                from robot_client.cli import build_parser  # noqa: PLC0415

                args = build_parser().parse_args(argv[1:])
                assert args.cmd == "run" and args.mode == "online", name


def test_flower_is_installed_for_the_monitor():
    res = subprocess.run([str(BIN / "celery"), "-A", "cloud_server", "flower", "--help"], cwd=ROOT,
                         capture_output=True, text=True, check=False)  # fmt: skip
    assert res.returncode == 0 and "monitoring" in res.stdout
