"""Test tiers by folder: tests/integration/ is `integration` (real processes and servers: gunicorn, a
Celery worker, PostgreSQL, Redis), tests/deploy/ is `deploy` (the compose file), everything else `unit`
(no services). `slow` marks the longer experiments, which CI runs in their small configurations.
`make check` runs the unit tier without `slow`; `make test` runs every tier. Both run on two processes
(pytest-xdist, a test file to a process, so a file's module-scoped servers start once); each process then
gives torch one thread, so that two of them share the two cores instead of fighting over them."""

from __future__ import annotations

import os
from pathlib import Path

if os.environ.get("PYTEST_XDIST_WORKER"):  # before anything imports torch
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest

TESTS = Path(__file__).resolve().parent
TIER_OF_FOLDER = {"integration": "integration", "deploy": "deploy"}
# the longest file of the suite, scheduled first (565 s alone on 2026-12-22's clean clone, 1,165 s beside the
# rest on two processes): the critical path of a parallel run
LONGEST_FIRST = ("experiments/test_paper_smoke.py",)


def pytest_collection_modifyitems(config, items):
    for item in items:
        parts = Path(item.fspath).resolve().relative_to(TESTS).parts
        tier = TIER_OF_FOLDER.get(parts[0], "unit") if len(parts) > 1 else "unit"
        item.add_marker(getattr(pytest.mark, tier))
    # the longest files first (those with a slow test, then the real stacks), each file's tests together: on
    # two processes the longest file then runs beside the rest instead of alone at the end
    heavy = {item.fspath for item in items if item.get_closest_marker("slow")}
    stacks = {item.fspath for item in items if item.get_closest_marker("integration")}

    def order(item) -> int:
        if Path(item.fspath).resolve().relative_to(TESTS).as_posix() in LONGEST_FIRST:
            return 0
        return 1 if item.fspath in heavy else 2 if item.fspath in stacks else 3

    items.sort(key=order)
