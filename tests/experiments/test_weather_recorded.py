"""The weather check that full's config carries is the one measured in reports/weather."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.config import SIZES

ROOT = Path(__file__).resolve().parents[2]


def test_full_carries_the_measured_weather_check():
    res = json.loads((ROOT / "reports" / "weather" / "results.json").read_text())
    measured = {(c["sensor"], c["weather"]): c["mean_error_pct"] for c in res["cells"] if c["weather"] != "normal"}
    recorded = {(s, w): pct for s, w, pct in SIZES["full"].weather_check}
    assert recorded.keys() == measured.keys()
    for cell, pct in recorded.items():
        assert pct == pytest.approx(measured[cell], abs=0.05), cell
    assert res["config"]["family"] == SIZES["full"].validation and res["config"]["severity"] == SIZES["full"].severity
