"""The README's main command in a small but real form: fil-demo end to end, as processes over HTTP."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from onebox.cloud import BIN, ROOT

TIMEOUT_S = 1200  # the demo alone takes about 3.5 min here; under a loaded CI machine's test run up to 4x that


def _logs_tail(out: Path, chars: int = 1500) -> str:
    """The last lines of every log the demo wrote (cloud web and worker, each robot): what a timeout shows."""
    parts = []
    for log in sorted(out.rglob("*.log")):
        text = log.read_text(errors="replace")
        lines = [line for line in text.splitlines() if "worker_ping" not in line]
        parts.append(f"--- {log.relative_to(out)}\n" + "\n".join(lines)[-chars:])
    return "\n".join(parts)


def _run_demo(cmd: list[str], out: Path) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(
            cmd, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S, stdin=subprocess.DEVNULL, check=False
        )
    except subprocess.TimeoutExpired as e:
        said = (e.stdout or b"").decode(errors="replace") if isinstance(e.stdout, bytes) else (e.stdout or "")
        raise AssertionError(f"fil-demo ran past {TIMEOUT_S} s; it said:\n{said[-3000:]}\n{_logs_tail(out)}") from e


def test_the_demo_runs_the_whole_pipeline_leaves_out_a_faulty_robot_and_stops_everything(tmp_path):
    """The README's demo, small: three robots over real HTTP, each at home in a narrow draw of its own, the
    last one (``--faulty constant:1``) uploading a constant policy; the real worker's round leaves it out
    with the reason, publishes every guide, and every robot transfers and is evaluated in two weathers on a
    fresh draw, beside the cloud's label oracle, whose gap closure is printed."""
    out = tmp_path / "demo"
    cmd = [
        str(BIN / "fil-demo"),
        "--quick",
        "--no-serve",
        "--out",
        str(out),
        "--scene-frames",
        "50",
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
        "--faulty",
        "constant:1",
    ]
    res = _run_demo(cmd, out)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    for step in ("step 1/5", "step 2/5", "step 3/5", "step 4/5", "step 5/5", "every process stopped"):
        assert step in res.stdout, step
    assert "Table 1" in res.stdout and "Table 2" in res.stdout and "/admin/federation/fusionround/" in res.stdout
    md = (out / "results.md").read_text()
    assert md.count("| local (general) |") == 3 and md.count("| cloud guide |") == 3
    assert md.count("| label oracle (expert labels, same scenes) |") == 3
    assert "| normal | fog | mean |" in md
    data = json.loads((out / "results.json").read_text())
    assert data["round"]["state"] == "published" and len(data["results"]) == 3
    # the faulty robot: named as such, left out of the round with the reason, and the round went on
    assert "segmentation-draw-50006-1 (segmentation in draw:50006, FAULTY: constant)" in res.stdout
    assert "left out upload" in res.stdout and "it steers +1.000 whatever it sees" in res.stdout
    assert sorted(g["sensor"] for g in data["round"]["guides"]) == ["depth", "rgb", "segmentation"]
    excluded = [p for p in data["round"]["participants"] if p["excluded"]]
    assert [p["robot"] for p in excluded] == ["segmentation-draw-50006-1"]
    for r in data["results"].values():
        assert {(e["policy"], e["weather"]) for e in r["evaluations"]} == {
            (m, w) for m in ("general", "guide", "transferred") for w in ("normal", "fog")
        }
        assert all(e["family"] == "draw:30000" for e in r["evaluations"])  # the validation range's first draw
        assert len(r["robot"]["seed"].split(",")) == 2  # each robot demonstrated on two tracks
    assert [r["robot"]["family"] for r in data["results"].values()] == ["draw:50001", "draw:50005", "draw:50006"]
    # the label oracle: one a sensor, driven on the very challenges of the robots' normal-weather runs, and
    # every robot's gap closure against it, for its guide and its transferred policy
    assert sorted(data["label_oracle"]) == ["depth", "rgb", "segmentation"]
    for name, r in data["results"].items():
        oracle = data["label_oracle"][r["robot"]["sensor"]]
        general = next(e for e in r["evaluations"] if e["policy"] == "general" and e["weather"] == "normal")
        assert oracle["family"] == "draw:30000" and oracle["weather"] == "normal"
        assert len(oracle["outcomes"]) == len(general["outcomes"]) > 0
        for arm in ("guide", "transferred"):
            c = data["gap_closure"][name][arm]
            assert c["challenges"] == len(general["outcomes"])
            assert c["local_pct"] == general["error_rate_pct"] and c["oracle_pct"] == oracle["error_rate_pct"]
    assert "Gap closed against the label oracle" in res.stdout and md.count("local fails") == 3
    assert (out / "label-oracle" / "label-oracle-rgb.json").exists()
    # the cloud's scene database: ten cloud draws, two tracks each, a quarter of the scenes in bad weather
    assert "scene database: 500 scenes over 20 tracks" in res.stdout and "'normal': 380" in res.stdout
    assert (out / "curves.png").stat().st_size > 10_000
    # nothing it started is left running
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True, check=False)
    assert left.stdout.strip() == "", left.stdout
