"""The cloud benchmark stays runnable: its quick form against PostgreSQL and Redis (about two minutes)."""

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
    # the curve: the same 12 uploads and 1,000 scenes labelled in chunks by 1 and by 2 worker processes
    curve = res["curve"]
    assert [(r["uploads"], r["workers"]) for r in curve["rows"]] == [(12, 1), (12, 2)]
    for r in curve["rows"]:
        assert r["chunked"] and r["chunks"] == 4 and r["chunk_scenes"] == 256 and r["scenes"] == 1000
        assert sum(r["chunks_by"].values()) == 4  # every chunk labelled, by this cloud's worker host
        assert len(r["process_peak_rss_mb"]) == r["workers"] and min(r["process_peak_rss_mb"]) > 0
        assert 0 < r["labelling_s"] < r["total_s"] and set(r["guide_train_s"]) == {"rgb", "depth", "segmentation"}
    base = curve["baseline"]
    assert base["uploads"] == 12 and not base["chunked"] and base["chunks"] == 1 and base["label_threads"] == 2
    assert set(curve["projection"]["workers"]) == {"1", "8", "32"}
    hours = [curve["projection"]["workers"][w]["total_s"] for w in ("1", "8", "32")]
    assert hours[0] > hours[1] > hours[2] > 0
    assert curve["speedup"]["uploads"] == 12 and curve["speedup"]["labelling"] > 0
    assert (tmp_path / "curve.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "baseline, decode + write" in out and "labelling" in out and "fleet round: 12 models" in out
    assert "curve: 2 workers label the 12-upload round" in out and "projected on paper, 1,000 robots" in out
