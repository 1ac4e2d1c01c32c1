"""``fil-bench`` puts the three benchmarks' figures in one table beside their baselines.
The benchmarks themselves are tested where they live (tests/sim, tests/fil, tests/integration); here
they are replaced by fakes that return figures of their shape, to check the summary (a unit test)."""

from __future__ import annotations

import json

from fil import bench as fil_bench
from onebox import cloud_bench
from onebox.system_bench import run_bench
from sim import bench as sim_bench


def test_summary_has_every_figure_beside_its_baseline(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(
        sim_bench,
        "run_bench",
        lambda quick: {
            "render_fps": {"1_process": 500.0, "2_processes": 990.0},
            "collect_labelled_fps": {"1_process": 450.0, "2_processes": 850.0},
        },
    )
    monkeypatch.setattr(
        fil_bench,
        "run_bench",
        lambda quick: {
            "train": {
                "fast/rgb": {"samples_per_s": 3700, "params": 134497},
                "paper/rgb": {"samples_per_s": 100, "params": 4270753},
            },
            "transfer": {"frames": 2560, "cached_head_epoch_s": 0.04, "full_backprop_epoch_s": 0.7, "speedup": 17.5},
        },
    )

    def fake_cloud(argv):
        out = tmp_path / "out" / "cloud"
        out.mkdir(parents=True)
        (out / "bench.json").write_text(
            json.dumps(
                {
                    "uploads": [{"robots": 10, "p50_ms": 47.0, "p95_ms": 64.0}],
                    "decode_write": {"p50_ms": 1.4, "p95_ms": 1.9},
                    "rounds": [{"scenes": 1000, "epochs": 2, "total_s": 4.9, "labelling_s": 0.9}],
                    "curve": {
                        "speedup": {"uploads": 12, "labelling": 1.8, "total": 1.5},
                        "projection": {"workers": {"1": {"total_s": 36000.0}, "8": {"total_s": 5400.0}}},
                    },
                }
            )
        )
        assert argv == ["--quick", "--out", str(out)]
        return 0

    monkeypatch.setattr(cloud_bench, "main", fake_cloud)
    res = run_bench(quick=True, out=tmp_path / "out")
    names = [r[0] for r in res["summary"]]
    assert any("render" in n for n in names) and any("training fast/rgb" in n for n in names)
    assert any("10 robots at once" in n for n in names) and any("fusion round on 1,000 scenes" in n for n in names)
    rows = {r[0]: r for r in res["summary"]}
    assert rows["uploads, 10 robots at once: p50 / p95"][1:] == [
        "47.0 / 64.0 ms",
        "decode + write, one process: 1.4 / 1.9 ms",
    ]
    assert "17.5x" in rows["transfer epoch, 2560 frames: cached features"][2]
    md = (tmp_path / "out" / "bench.md").read_text()
    assert md.count("\n") == len(names) + 2
    assert "fusion round" in capsys.readouterr().out
    assert rows["labelling 12 uploads in chunks: 2 workers against 1"][1] == "1.80x"
    assert rows["projected round, 1,000 robots x 100k scenes, 8 worker(s)"][1] == "1.50 h"
