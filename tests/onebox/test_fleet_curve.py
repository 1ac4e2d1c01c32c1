"""The fleet-size curve's arithmetic (issue 38): the speedup verdict, the memory growth and the projection
to 1,000 robots x 100,000 scenes, from rows shaped like the benchmark's (the real rounds run in
tests/integration/test_cloud_bench.py)."""

from __future__ import annotations

import pytest

from onebox.cloud_bench import PROJECT_MODELS, PROJECT_SCENES, curve_projection, curve_summary


def _row(uploads: int, workers: int, labelling_s: float, inference_s: float, peak_mb: float) -> dict:
    guides = {"rgb": 30.0, "depth": 20.0, "segmentation": 10.0}
    return {
        "uploads": uploads,
        "workers": workers,
        "scenes": 10_000,
        "labelling_s": labelling_s,
        "inference_s": inference_s,
        "chunk_s_per_model_scene": inference_s / (uploads * 10_000),
        "guide_train_s": guides,
        "guides_s": 60.0,
        "total_s": labelling_s + 60.0,
        "process_peak_rss_mb": [peak_mb] * workers,
    }


ROWS = [
    _row(10, 1, 22.0, 20.0, 500.0),
    _row(100, 1, 210.0, 200.0, 520.0),
    _row(10, 2, 12.0, 20.0, 480.0),
    _row(100, 2, 120.0, 210.0, 530.0),
]


def test_the_projection_divides_chunk_work_over_workers_and_keeps_the_merge_serial():
    p = curve_projection(ROWS, scenes=10_000)
    assert p["from"] == {"uploads": 100, "scenes": 10_000, "workers": 1}  # the largest one-worker round
    assert p["chunk_s_per_model_scene"] == pytest.approx(200.0 / 1e6)
    assert p["serial_s_per_model_scene"] == pytest.approx(10.0 / 1e6)  # labelling less the chunks' work
    work = PROJECT_MODELS * PROJECT_SCENES
    scale = PROJECT_SCENES / 10_000
    one, eight = p["workers"]["1"], p["workers"]["8"]
    assert one["labelling_s"] == pytest.approx(work * 200e-6 + work * 10e-6)
    assert eight["labelling_s"] == pytest.approx(work * 200e-6 / 8 + work * 10e-6)
    # one guide task per sensor: one after another on one worker, side by side on three or more
    assert one["guides_s"] == pytest.approx(60.0 * scale)
    assert eight["guides_s"] == pytest.approx(30.0 * scale) == p["workers"]["32"]["guides_s"]
    assert one["total_s"] == pytest.approx(one["labelling_s"] + one["guides_s"])


def test_a_projection_from_two_workers_counts_their_chunk_work_once_in_the_serial_part():
    rows = [r | {"workers": 2} for r in ROWS[:2]]
    p = curve_projection(rows, scenes=10_000)
    assert p["from"]["workers"] == 2  # the fewest workers measured
    assert p["serial_s_per_model_scene"] == pytest.approx((210.0 - 200.0 / 2) / 1e6)


def test_the_summary_gives_the_speedup_verdict_and_the_memory_growth():
    c = {"rows": ROWS, "projection": curve_projection(ROWS, 10_000)}
    lines = curve_summary(c)
    assert c["speedup"]["uploads"] == 100 and c["speedup"]["labelling"] == pytest.approx(210.0 / 120.0)
    assert "1.75x faster than 1" in lines[0] and "met" in lines[0]
    assert c["memory"] == {"smallest_fleet_mb": 500.0, "largest_fleet_mb": 520.0, "growth_mb": 20.0}
    slow = [r | {"labelling_s": 150.0} if r["workers"] == 2 and r["uploads"] == 100 else r for r in ROWS]
    c = {"rows": slow, "projection": curve_projection(slow, 10_000)}
    assert "missed" in curve_summary(c)[0]
