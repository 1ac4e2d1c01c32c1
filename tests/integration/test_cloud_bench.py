"""The cloud benchmark stays runnable: its quick form against PostgreSQL and Redis (about a minute)."""

from __future__ import annotations

import json
import os

import pytest

from onebox.cloud_bench import main

pytestmark = pytest.mark.skipif(
    not (os.environ.get("FIL_TEST_POSTGRES_URL") and os.environ.get("FIL_TEST_REDIS_URL"))
    and os.environ.get("CI") != "true",
    reason="needs PostgreSQL and Redis (make test starts them)",
)


def test_quick_cloud_bench_reports_uploads_beside_the_baseline_and_a_round_split(tmp_path, capsys):
    assert main(["--quick", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    assert [r["robots"] for r in res["uploads"]] == [1, 10, 50]
    assert all(r["uploads_per_s"] > 0 and r["p95_ms"] >= r["p50_ms"] > 0 for r in res["uploads"])
    assert res["decode_write"]["p50_ms"] > 0
    (rnd,) = res["rounds"]
    assert rnd["scenes"] == 1000 and rnd["participants"] == 3
    assert 0 < rnd["labelling_s"] < rnd["total_s"] and set(rnd["guide_train_s"]) == {"rgb", "depth", "segmentation"}
    assert (tmp_path / "bench.png").stat().st_size > 10_000
    # the fleet round: mixed sensors, the faulty ones left out, its labelling beside the raw inference rate
    fleet = res["fleet"]
    assert fleet["models"] == 12 and fleet["scenes"] == 1000 and fleet["faulty"] == 1 and fleet["left_out"] >= 1
    assert fleet["labelling_model_scenes_per_s"] > 0 and fleet["raw_model_scenes_per_s"] > 0
    assert fleet["raw_contiguous_model_scenes_per_s"] > 0
    assert set(fleet["guide_train_s"]) == {"rgb", "depth", "segmentation"} and fleet["worker_peak_rss_mb"] > 0
    out = capsys.readouterr().out
    assert "baseline, decode + write" in out and "labelling" in out and "fleet round: 12 models" in out
