"""The demo's command-line options that need no running cloud: robots and faulty robots."""

from __future__ import annotations

import pytest

from fil.clikit import UsageError
from onebox.demo import _faulty, _parse_robots, build_parser


def test_faulty_robots_are_given_as_fault_and_count(capsys):
    assert _faulty("constant:1") == ("constant", 1)
    args = build_parser().parse_args(["--faulty", "targeted:2", "--screen", "exclude"])
    assert args.faulty == ("targeted", 2) and args.screen == "exclude"
    assert build_parser().parse_args([]).faulty == (None, 0) and build_parser().parse_args([]).screen == "exclude"
    for bad in ("constant", "sneaky:1", "constant:0", "constant:x"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["--faulty", bad])
        assert "FAULT:COUNT" in capsys.readouterr().err


def test_robots_are_sensor_family_pairs():
    robots = _parse_robots("rgb:town,depth:rural", per_sensor=2, first_seed=1, tracks=2)
    assert [r["name"] for r in robots] == ["rgb-town-1", "rgb-town-2", "depth-rural-1", "depth-rural-2"]
    assert robots[1]["seed"] == "11,12"
    with pytest.raises(UsageError, match="sensor:family"):
        _parse_robots("rgb", per_sensor=1)


def test_presets_are_sensor_preset_pairs_and_the_default_is_reports_full_fines(capsys):
    from experiments.config import SIZES  # noqa: PLC0415
    from onebox.demo import _presets  # noqa: PLC0415

    assert build_parser().parse_args([]).presets == dict(SIZES["full-2026-12-17b"].sensor_presets) == {"rgb": "fine"}
    assert _presets("rgb=fine96") == dict(SIZES["full"].sensor_presets)  # the full run's, an option
    from onebox.demo import cloud_settings  # noqa: PLC0415

    env = cloud_settings(build_parser().parse_args(["--presets", "rgb=fine96"]))
    assert (env["FIL_GUIDE_SENSOR_PRESETS"], env["FIL_FRAME_SIZES"]) == ("rgb=fine96", "rgb=96")
    assert cloud_settings(build_parser().parse_args([]))["FIL_FRAME_SIZES"] == ""
    assert build_parser().parse_args(["--presets", ""]).presets == {}
    assert _presets("depth=wide, rgb=fine") == {"depth": "wide", "rgb": "fine"}
    for bad in ("rgb", "lidar=fine", "rgb=huge", "rgb=fine,rgb=fast"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["--presets", bad])
        assert "sensor=preset" in capsys.readouterr().err


def test_the_robot_of_a_heavier_preset_trains_on_two_threads_and_the_others_on_one():
    from onebox.demo import _robot_cmd, robot_threads  # noqa: PLC0415

    args = build_parser().parse_args([])  # rgb `fine`, depth and segmentation `fast`
    args.frames = 600

    class Cloud:
        url = "http://127.0.0.1:1"

    threads = {}
    for parsed in _parse_robots(args.robots, per_sensor=1):
        r = {**parsed, "home": "/tmp/x", "token": "t"}
        cmd = _robot_cmd(args, Cloud(), r, robot_threads(args.presets.get(r["sensor"], "fast")))
        threads[r["sensor"]] = cmd[cmd.index("--threads") + 1]
        evaluating = _robot_cmd(args, Cloud(), r)  # evaluation: one thread for every robot
        assert evaluating[evaluating.index("--threads") + 1] == "1"
    assert threads == {"rgb": "2", "depth": "1", "segmentation": "1"}
