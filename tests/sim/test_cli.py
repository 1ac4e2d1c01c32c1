from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim.cli import main


@pytest.mark.parametrize(
    ("argv", "valid"),
    [
        (["evaluate", "--family", "mars"], "town, rural, highway, neighborhood"),
        (["evaluate", "--weather", "hail"], "normal, rain, snow, fog, dust"),
        (["collect", "--frames", "5", "--sensors", "rgb,lidar", "--out", "x"], "rgb, depth, segmentation"),
        (["evaluate", "--policy", "wobbly"], "expert, always-left, straight"),
    ],
)
def test_bad_names_give_clear_errors(argv, valid, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unknown" in err and valid in err


def test_render_writes_a_png(tmp_path):
    out = tmp_path / "view.png"
    assert main(["render", "--family", "neighborhood", "--seed", "2", "--weather", "dust", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000


def test_evaluate_json_is_clean_on_stdout():
    cmd = [sys.executable, "-m", "sim.cli", "evaluate", "--policy", "always-left", "--seeds", "1", "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    d = json.loads(out)
    assert d["policy"] == "always-left" and d["missed_turns_pct"] > 90


def test_collect_cli(tmp_path):
    assert main(["collect", "--family", "rural", "--frames", "30", "--sensors", "depth", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "meta.json").read_text())["stats"]["frames"] == 30
    sized = tmp_path / "sized"
    assert main(["collect", "--frames", "10", "--sensors", "rgb,depth", "--sizes", "rgb=96", "--out", str(sized)]) == 0
    assert json.loads((sized / "meta.json").read_text())["frame_sizes"] == {"rgb": 96, "depth": 64}
    assert main(["collect", "--frames", "10", "--sizes", "rgb:96", "--out", str(tmp_path / "x")]) == 2
