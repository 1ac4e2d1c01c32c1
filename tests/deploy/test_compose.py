"""docker-compose.yml, checked without a Docker engine: structure, health conditions, and that every
command it names exists in this project."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from .compose_file import ROOT, compose

BIN = Path(sys.executable).parent
ENV = {"SECRET_KEY": "x" * 50, "FIL_STAFF_PASSWORD": "pw", "FIL_FLOWER_PASSWORD": "fpw"}
CLOUD = ("web", "worker", "init", "flower")
ROBOTS = ("robot-rgb", "robot-depth", "robot-segmentation")


@pytest.fixture(scope="module")
def services() -> dict:
    return compose(ENV)["services"]


def test_the_services_a_deployment_needs(services):
    assert set(services) == {"db", "redis", "proxy", *CLOUD, *ROBOTS}
    assert services["db"]["image"].startswith("postgres:") and services["redis"]["image"].startswith("redis:")
    for name in (*CLOUD, *ROBOTS):
        assert services[name].get("image") == "fil-cloud" or services[name].get("build"), name
    assert services["web"]["build"]["context"] == "." and (ROOT / "Dockerfile").exists()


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
        compose({"FIL_STAFF_PASSWORD": "pw", "FIL_FLOWER_PASSWORD": "fpw"})
    with pytest.raises(KeyError, match="FIL_FLOWER_PASSWORD"):  # Flower is never published without a password
        compose({"SECRET_KEY": "x" * 50, "FIL_STAFF_PASSWORD": "pw"})
    for r in ROBOTS:
        env = services[r]["environment"]
        assert env["FIL_TOKEN_FILE"].startswith("/tokens/") and "tokens:/tokens:ro" in services[r]["volumes"]
        assert env["FIL_TOKEN_FILE"].removeprefix("/tokens/").removesuffix(".token") in " ".join(
            services["init"]["command"]
        )  # init issues exactly the token each robot reads
    # each robot's net, and the cloud's frame sizes beside its guides' presets, from the environment: the full
    # run's rgb at 96x96 is three variables, and the robot's preset choices take it
    assert {services[r]["environment"]["FIL_PRESET"] for r in ROBOTS} == {"fast"}
    env = {"SECRET_KEY": "x" * 50, "FIL_STAFF_PASSWORD": "pw", "FIL_FLOWER_PASSWORD": "fpw"}
    full = compose(
        {**env, "FIL_RGB_PRESET": "fine96", "FIL_GUIDE_SENSOR_PRESETS": "rgb=fine96", "FIL_FRAME_SIZES": "rgb=96"}
    )
    assert full["services"]["robot-rgb"]["environment"]["FIL_PRESET"] == "fine96"
    assert full["services"]["robot-depth"]["environment"]["FIL_PRESET"] == "fast"
    for name in ("web", "worker", "init"):
        assert full["services"][name]["environment"]["FIL_FRAME_SIZES"] == "rgb=96"


def _management_commands() -> set[str]:
    res = subprocess.run(
        [sys.executable, "manage.py", "help", "--commands"], cwd=ROOT, capture_output=True, text=True, check=True
    )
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
    res = subprocess.run(
        [str(BIN / "celery"), "-A", "cloud_server", "flower", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0 and "monitoring" in res.stdout


def test_the_worker_scales_out(services):
    """`docker compose up --scale worker=N`: nothing of the worker's may clash between its containers."""
    worker = services["worker"]
    assert "container_name" not in worker and "ports" not in worker and "hostname" not in worker
    assert "%h" in worker["command"][worker["command"].index("--hostname") + 1]  # each container its own node


def test_the_worker_healthcheck_pings_that_worker_and_flower_asks_for_credentials(services):
    worker = services["worker"]
    cmd = worker["command"]
    assert cmd[cmd.index("--hostname") + 1] == "worker@%h"  # a node name the healthcheck can address
    test = worker["healthcheck"]["test"]
    assert test[0] == "CMD-SHELL" and "inspect ping" in test[1] and "-d worker@$$HOSTNAME" in test[1]
    # the broker alone, without loading the app (Django, the tasks, torch): a ping within its timeout under load
    assert '-b "$$CELERY_BROKER_URL"' in test[1] and "-A" not in test[1].split()
    assert "CELERY_BROKER_URL" in worker["environment"]
    assert "web:8000" not in " ".join(test)  # not the web service's health
    assert services["flower"]["environment"]["FLOWER_BASIC_AUTH"] == "operator:fpw"


def test_every_image_builds_from_one_dockerfile_on_a_chosen_base(services):
    for name in ("web", *ROBOTS):
        build = services[name]["build"]
        assert build["context"] == "." and set(build["args"]) == {"BASE_IMAGE", "TORCH_INDEX_URL"}, name
        assert build["args"]["BASE_IMAGE"] == "python:3.11-slim"
    text = (ROOT / "Dockerfile").read_text()
    assert "ARG BASE_IMAGE=python:3.11-slim" in text and "FROM ${BASE_IMAGE}" in text
    assert '"torch==2.13.0+cpu"' in text  # the CPU build or nothing, never a CUDA wheel of several GB
    assert "python3 -m venv /opt/venv" in text and "COPY experiments experiments" in text
    ignored = set((ROOT / ".dockerignore").read_text().split())
    assert {".venv", ".git", "results", "reports", ".env"} <= ignored


def test_https_end_to_end_only_the_proxy_is_published(services):
    """TLS ends at the proxy (issue 37): nothing else publishes a port, the robots reach the cloud over HTTPS
    and verify the proxy's certificate against the CA it writes to the certs volume."""
    assert {name for name, s in services.items() if s.get("ports")} == {"proxy"}
    proxy = services["proxy"]
    assert proxy["ports"] == ["8443:443", "8080:80", "5555:5555"] and proxy["volumes"] == ["certs:/certs"]
    assert proxy["build"]["context"] == "docker/proxy" and proxy["depends_on"]["web"]["condition"] == "service_healthy"
    assert "/certs/ca.pem" in proxy["healthcheck"]["test"][1]
    text = (ROOT / "docker" / "proxy" / "Dockerfile").read_text()
    assert "ARG BASE_IMAGE=debian:bookworm-slim" in text and "nginx openssl" in text
    conf = (ROOT / "docker" / "proxy" / "nginx.conf").read_text()
    assert "proxy_set_header X-Forwarded-Proto https;" in conf and '"https_required"' in conf
    assert "listen 443 ssl;" in conf and "listen 5555 ssl;" in conf and "http://web:8000" in conf
    for name in ("web", "flower"):
        assert "ports" not in services[name] and services[name]["expose"], name
    for r in ROBOTS:
        env = services[r]["environment"]
        assert env["FIL_SERVER_URL"] == "https://proxy" and env["FIL_CA_BUNDLE"] == "/certs/ca.pem", r
        assert "certs:/certs:ro" in services[r]["volumes"], r
        assert services[r]["depends_on"]["proxy"]["condition"] == "service_healthy", r
    env = services["web"]["environment"]
    assert "proxy" in env["ALLOWED_HOSTS"].split(",")  # the Host the robots send
    assert [env[k] for k in ("SECURE_SSL_REDIRECT", "SESSION_COOKIE_SECURE", "CSRF_COOKIE_SECURE")] == ["1"] * 3
    # the web healthcheck comes from inside, marked as the proxy marks what it forwards
    assert "X-Forwarded-Proto" in " ".join(services["web"]["healthcheck"]["test"])


def test_the_local_override_replaces_only_the_public_images():
    raw = yaml.safe_load((ROOT / "docker-compose.local.yml").read_text())
    assert set(raw["services"]) == {"db", "redis", "proxy"}
    assert {raw["services"][s]["image"] for s in ("db", "redis")} == {"fil-local/postgres:15", "fil-local/redis:7"}
    # the proxy is built, never pulled: on the local route, on the Debian base scripts/docker-local.sh makes
    assert raw["services"]["proxy"] == {"build": {"args": {"BASE_IMAGE": "fil-local/debian:bookworm"}}}
    for f in ("postgres.Dockerfile", "redis.Dockerfile", "postgres-entrypoint.sh"):
        assert (ROOT / "docker" / "local" / f).exists(), f


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="Debian's docker-compose is not installed")
def test_docker_compose_itself_reads_the_file_and_the_local_override(tmp_path):
    env = tmp_path / "compose.env"
    env.write_text("".join(f"{k}={v}\n" for k, v in ENV.items()))
    res = subprocess.run(
        [
            "docker-compose",
            "--env-file",
            str(env),
            "-f",
            "docker-compose.yml",
            "-f",
            "docker-compose.local.yml",
            "config",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    merged = yaml.safe_load(res.stdout)["services"]
    assert merged["db"]["image"] == "fil-local/postgres:15" and merged["web"]["image"] == "fil-cloud"
    assert merged["worker"]["healthcheck"]["test"][1].endswith("-d worker@$$HOSTNAME")


def test_the_wheel_carries_every_file_the_packages_read(tmp_path):
    """The image installs the project from a wheel, not in place: templates and data must be in it."""
    import zipfile  # noqa: PLC0415

    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    (wheel,) = tmp_path.glob("fil_cloud-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    wanted = set()
    for pkg in ("sim", "fil", "robot_client", "cloud_server", "experiments", "onebox"):
        for f in (ROOT / pkg).rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc":
                wanted.add(f.relative_to(ROOT).as_posix())
    assert wanted - names == set()
