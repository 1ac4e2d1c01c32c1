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


def test_a_policy_file_drives_at_its_own_size_and_a_size_that_cannot_feed_it_is_refused(tmp_path, capsys):
    """A `fine96` rgb policy takes 96x96 frames: plain `fil-sim evaluate --policy FILE` drives it at that size
    (it failed at the camera's default 64 before), on a drawn world as on a named one."""
    from fil.policy import policy_build  # noqa: PLC0415
    from fil.runtime import policy_save  # noqa: PLC0415

    path = tmp_path / "fine96.safetensors"
    policy_save(policy_build("rgb", "fine96", seed=0), path)
    argv = ["evaluate", "--policy", str(path), "--seeds", "30001", "--starts", "1", "--track-length", "60"]
    assert main([*argv, "--family", "draw:30001", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["family"] == "draw:30001" and out["frames"] > 0
    assert main([*argv, "--size", "64"]) == 2
    assert "takes 96x96 frames; --size 64 cannot feed it" in capsys.readouterr().err
    assert main([*argv, "--family", "draw:x"]) == 2
    assert "draw:<seed>" in capsys.readouterr().err
