"""Packaging by role: a robot installs no server, the core installs neither, and every import the code of a
role makes is among its role's requirements."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
SERVER_ONLY = {
    "django",
    "django-environ",
    "djangorestframework",
    "drf-spectacular",
    "psycopg",
    "redis",
    "celery",
    "gunicorn",
    "whitenoise",
    "flower",
}


def _name(req: str) -> str:
    return re.split(r"[\[<>=!~; ]", req, maxsplit=1)[0].lower()


def closure(extra: str | None) -> set[str]:
    """Every distribution an install of the role pulls in from this project's own lists."""
    reqs = list(PROJECT["dependencies"])
    todo, seen = ([extra] if extra else []), set()
    while todo:
        e = todo.pop()
        if e in seen:
            continue
        seen.add(e)
        for r in PROJECT["optional-dependencies"][e]:
            if _name(r) == PROJECT["name"]:
                todo += re.search(r"\[(.*)\]", r).group(1).split(",")
            else:
                reqs.append(r)
    return {_name(r) for r in reqs}


def test_the_core_is_torch_numpy_and_safetensors():
    assert closure(None) == {"torch", "numpy", "safetensors"}
    assert "torch==2.13.0" in PROJECT["dependencies"]  # pinned: never a CUDA build


def test_a_robot_installs_no_server():
    robot = closure("robot")
    assert not robot & SERVER_ONLY, robot & SERVER_ONLY
    assert {"pybullet", "requests", "matplotlib"} <= robot


def test_the_server_and_the_experiments_have_what_they_import():
    assert closure("server") >= SERVER_ONLY and "pybullet" in closure("server")  # collect_scenes renders scenes
    assert {"scipy", "requests", "pybullet"} <= closure("experiments")
    assert closure("dev") >= closure("robot") | closure("server") | closure("experiments") | {"pytest"}


def test_the_image_installs_the_server_and_the_robot_roles():
    assert 'fil-pip-install ".[server,robot]"' in (ROOT / "Dockerfile").read_text()
