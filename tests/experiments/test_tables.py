"""Aggregation of evaluation rows into the tables, on hand-made rows (a unit test)."""

from __future__ import annotations

import pytest

from experiments.config import config_for
from experiments.tables import table1, table2


def _row(seed, method, sensor, weather, failed, total=10, robot=None):
    counts = {
        "obstacle": {"total": 2, "failed": min(failed, 2)},
        "turn": {"total": 4, "failed": 0},
        "straight": {"total": total - 6, "failed": failed - min(failed, 2)},
    }
    return {
        "seed": seed,
        "method": method,
        "sensor": sensor,
        "robot": robot,
        "weather": weather,
        "error_rate_pct": 100.0 * failed / total,
        "hit_obstacle_pct": 50.0 * min(failed, 2),
        "missed_turns_pct": 0.0,
        "straight_mistakes_pct": 100.0 * (failed - min(failed, 2)) / (total - 6),
        "counts": counts,
        "challenges": {"total": total, "failed": failed},
    }


@pytest.fixture
def cfg():
    return config_for("smoke", robots=(("rgb", "town"),), weathers=("normal", "fog"), eval_robots=2)


def _rows():
    rows = []
    for seed, (loc, guide, tr) in {1: (6, 4, 2), 2: (8, 4, 4)}.items():
        for w in ("normal", "fog"):
            rows.append(_row(seed, "local", "rgb", w, loc, robot="rgb-1"))
            rows.append(_row(seed, "local", "rgb", w, loc - 2, robot="rgb-2"))  # two robots, averaged per seed
            rows.append(_row(seed, "fil-median", "rgb", w, tr, robot="rgb-1"))
            rows.append(_row(seed, "fil-median", "rgb", w, tr, robot="rgb-2"))
        rows.append(_row(seed, "guide-median", "rgb", "normal", guide))
    return rows


def test_cells_average_robots_within_a_seed_then_seeds_and_pool_counts(cfg):
    t1 = table1(cfg, _rows())
    local = t1["rgb"]["local"]["error_rate_pct"]
    assert local["per_seed"] == {1: 50.0, 2: 70.0}  # (60+40)/2, (80+60)/2
    assert local["mean"] == pytest.approx(60.0)
    assert local["ci95"] == pytest.approx(12.706 * 10.0, rel=1e-4)  # sd 14.14 / sqrt(2) = 10
    assert (local["failed"], local["total"]) == (6 + 4 + 8 + 6, 40)
    assert t1["rgb"]["local"]["hit_obstacle_pct"]["total"] == 8
    assert "guide-mean" not in t1["rgb"]  # nothing evaluated, no row


def test_table2_averages_weathers_and_keeps_only_methods_evaluated_in_every_weather(cfg):
    t2 = table2(cfg, _rows())
    assert t2["rgb"]["fil-median"]["mean"]["mean"] == pytest.approx(30.0)
    assert t2["rgb"]["local"]["mean"]["per_seed"] == {1: 50.0, 2: 70.0}
    assert set(t2["rgb"]) == {"local", "fil-median"}  # the guide is evaluated in normal weather only
