"""The sealed exam in bad weather (experiments.testbed_weather) on made-up outcomes; its run on the smoke
test bed is in test_testbed.py's end-to-end test."""

from __future__ import annotations

from dataclasses import replace

import pytest

from experiments.config import SIZES
from experiments.testbed import targets
from experiments.testbed_weather import analyse, sees_through, target_cells
from tests.experiments.test_testbed import _rows


def _in(rows: list[dict], weather: str) -> list[dict]:
    return [{**r, "weather": weather} for r in rows]


def _fail(local: int, transferred: int) -> dict:
    five = lambda k: [i < k for i in range(5)]  # noqa: E731
    return {
        "local": [five(local), five(local - 1)],
        "fil-median": [five(transferred), five(max(transferred - 1, 0))],
        "straight": [five(5), five(5)],
        "expert": [five(0), five(0)],
    }


def test_the_weathers_a_sensor_sees_through_are_the_weather_checks():
    assert sees_through("rgb", "fog") == (True, 17.5)
    assert sees_through("depth", "rain") == (False, 33.2)  # the check's own-weather policy failed 33%
    assert sees_through("depth", "dust") == (True, 8.4)


def test_transferred_below_general_in_a_weather_that_counts_meets_the_target():
    cfg = replace(SIZES["testbed-smoke"], robots=(("rgb", "town"),))
    seeds = (1, 2, 3, 4)
    normal = _rows(_fail(3, 2), seeds=seeds)
    better = _in(_rows(_fail(4, 1), seeds=seeds), "fog")  # transferred fails 1 of 10 where general fails 7
    res = analyse(cfg, normal + better, ("fog",))
    fog = res["cells"]["rgb"]["fog"]
    assert fog["general_pct"] == pytest.approx(70.0) and fog["transferred_pct"] == pytest.approx(10.0)
    assert fog["floor_pct"] == pytest.approx(100.0) and fog["counts"] and fog["check_pct"] == 17.5
    assert fog["comparison"]["verdict"] == "helps"
    assert res["target"] == {"met": True, "cells": 1}
    assert "rgb fog -60.0 pp" in target_cells(res) and "helps" in target_cells(res)
    assert res["cells"]["rgb"]["normal"]["counts"]  # normal weather is the exam's own row, beside
    # the same transfer no better than general in fog misses it
    same = _in(_rows(_fail(4, 4), seeds=seeds), "fog")
    missed = analyse(cfg, normal + same, ("fog",))
    assert missed["target"]["met"] is False
    # the exam's targets table reads it; without it the target is not measured
    exam = {"primary": [], "sensors": {}, "seeds": [1, 2, 3, 4]}
    row = next(t for t in targets(exam, {}, None, None, {**res, "seeds": [1, 2, 3, 4]}) if "weather" in t["target"])
    assert row["met"] is True and row["value"].startswith("seeds 1, 2, 3, 4: rgb fog")
    row = next(t for t in targets(exam, {}, None) if "weather" in t["target"])
    assert row["met"] is None and "not measured in bad weather" in row["value"]
