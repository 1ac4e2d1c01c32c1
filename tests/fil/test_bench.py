import pytest

from fil.bench import run_bench
from fil.presets import PRESET_NAMES


@pytest.mark.slow  # the quick benchmark trains and drives for minutes: `make test` runs it, `make check` does not
def test_quick_bench_reports_every_figure_beside_its_baseline():
    lines = []
    res = run_bench(quick=True, log=lines.append)
    assert {"fast", "paper", "wide", "fine"} <= set(PRESET_NAMES)  # every preset's training rate is a figure
    assert set(res["train"]) == {f"{p}/{s}" for p in PRESET_NAMES for s in ("rgb", "depth", "segmentation")}
    assert all(v["samples_per_s"] > 0 for v in res["train"].values())
    assert res["train"]["fine96/rgb"]["image"] == "96x96" and res["train"]["fine/rgb"]["image"] == "64x64"
    assert set(res["layout"]) == {"rgb", "depth", "segmentation"}  # the trainer's layout beside the default
    assert all(v["default_samples_per_s"] > 0 and v["channels_last_samples_per_s"] > 0 for v in res["layout"].values())
    assert any("channels-last" in line and "default layout" in line for line in lines)
    t = res["transfer"]
    assert t["full_backprop_epoch_s"] > 0 and t["cached_head_epoch_s"] > 0
    assert t["speedup"] == pytest.approx(t["full_backprop_epoch_s"] / t["cached_head_epoch_s"], rel=0.05)
    for d in res["decode"].values():
        assert d["plain_mb_per_s"] > 0 and d["decoder_mb_per_s"] > 0
    assert any("full backprop" in line and "cached features" in line for line in lines)
    assert any("plain safetensors" in line and "strict decoder" in line for line in lines)
