"""The README's main command in a small but real form: fil-demo end to end, as processes over HTTP."""

from __future__ import annotations

import json
import subprocess

from onebox.cloud import BIN, ROOT


def test_the_demo_runs_the_whole_pipeline_and_stops_everything(tmp_path):
    out = tmp_path / "demo"
    cmd = [
        str(BIN / "fil-demo"),
        "--quick",
        "--no-serve",
        "--out",
        str(out),
        "--scene-frames",
        "100",
        "--audit-frames",
        "30",
        "--frames",
        "2000",
        "--epochs",
        "3",
        "--transfer-epochs",
        "2",
        "--guide-epochs",
        "2",
        "--weather",
        "normal,fog",
        "--starts",
        "1",
        "--tracks",
        "2",
        "--weighting",
        "steer",
        "--scene-tracks",
        "2",
        "--weather-share",
        "0.25",
    ]
    res = subprocess.run(
        cmd, cwd=ROOT, capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL, check=False
    )
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    for step in ("step 1/5", "step 2/5", "step 3/5", "step 4/5", "step 5/5", "every process stopped"):
        assert step in res.stdout, step
    assert "Table 1" in res.stdout and "Table 2" in res.stdout and "/admin/federation/fusionround/" in res.stdout
    md = (out / "results.md").read_text()
    assert md.count("| local (general) |") == 3 and md.count("| cloud guide |") == 3
    assert "| normal | fog | mean |" in md
    data = json.loads((out / "results.json").read_text())
    assert data["round"]["state"] == "published" and len(data["results"]) == 3
    for r in data["results"].values():
        assert {(e["policy"], e["weather"]) for e in r["evaluations"]} == {
            (m, w) for m in ("general", "guide", "transferred") for w in ("normal", "fog")
        }
        assert all(e["family"] == "neighborhood" for e in r["evaluations"])
        assert len(r["robot"]["seed"].split(",")) == 2  # each robot demonstrated on two tracks
    # the cloud's scene database: two tracks a family, a quarter of the scenes in bad weather
    assert "scene database: 500 scenes over 10 tracks" in res.stdout and "'normal': 380" in res.stdout
    assert (out / "curves.png").stat().st_size > 10_000
    # nothing it started is left running
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True, check=False)
    assert left.stdout.strip() == "", left.stdout


def test_a_faulty_robot_in_the_demo_is_left_out_and_the_round_goes_on(tmp_path):
    """``--faulty constant:1``: the last robot uploads a constant policy over real HTTP; the real worker's
    round leaves it out with the reason, publishes every guide, and every robot transfers."""
    out = tmp_path / "demo"
    cmd = [
        str(BIN / "fil-demo"),
        "--quick",
        "--no-serve",
        "--out",
        str(out),
        "--scene-frames",
        "100",
        "--audit-frames",
        "30",
        "--frames",
        "2000",
        "--epochs",
        "3",
        "--transfer-epochs",
        "2",
        "--guide-epochs",
        "2",
        "--weather",
        "normal",
        "--starts",
        "1",
        "--faulty",
        "constant:1",
    ]
    res = subprocess.run(
        cmd, cwd=ROOT, capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL, check=False
    )
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "segmentation-highway-1 (segmentation in highway, FAULTY: constant)" in res.stdout
    assert "left out upload" in res.stdout and "it steers +1.000 whatever it sees" in res.stdout
    data = json.loads((out / "results.json").read_text())
    assert data["round"]["state"] == "published" and len(data["results"]) == 3
    assert sorted(g["sensor"] for g in data["round"]["guides"]) == ["depth", "rgb", "segmentation"]
    excluded = [p for p in data["round"]["participants"] if p["excluded"]]
    assert [p["robot"] for p in excluded] == ["segmentation-highway-1"]
