"""Test tiers by folder: tests/integration/ is `integration` (real processes and servers: gunicorn, a
Celery worker, PostgreSQL, Redis), tests/deploy/ is `deploy` (the compose file), everything else `unit`
(no services). `slow` marks the longer experiments, which CI runs in their small configurations.
`make check` runs the unit tier without `slow`; `make test` runs every tier."""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
TIER_OF_FOLDER = {"integration": "integration", "deploy": "deploy"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        parts = Path(item.fspath).resolve().relative_to(TESTS).parts
        tier = TIER_OF_FOLDER.get(parts[0], "unit") if len(parts) > 1 else "unit"
        item.add_marker(getattr(pytest.mark, tier))
