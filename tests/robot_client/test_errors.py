"""The robot's typed errors: the library raises them and never exits; only fil-robot maps them to codes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from robot_client import cli
from robot_client.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_PENDING,
    EXIT_USAGE,
    GuideRefused,
    MissingStep,
    NeedsCloud,
    Pending,
    RobotError,
    RobotUsageError,
    RoundEnded,
)
from robot_client.http import CloudError, CloudUnreachable, NoGuideYet
from robot_client.robot import Robot, RobotConfig

LIBRARY = Path(cli.__file__).parent


def test_the_library_never_raises_system_exit():
    for f in sorted(LIBRARY.glob("*.py")):
        if f.name == "cli.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                call = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                assert getattr(call, "id", None) != "SystemExit", f"{f.name}:{node.lineno} raises SystemExit"


def test_every_error_has_one_base():
    for cls in (
        CloudError,
        CloudUnreachable,
        NoGuideYet,
        GuideRefused,
        MissingStep,
        NeedsCloud,
        Pending,
        RobotUsageError,
        RoundEnded,
    ):
        assert issubclass(cls, RobotError), cls


def test_the_library_says_what_is_missing(tmp_path):
    robot = Robot(RobotConfig(home=tmp_path, sensor="rgb", family="town"), log=lambda m: None)
    with pytest.raises(NeedsCloud, match="--server and --token"):
        robot.client()
    with pytest.raises(MissingStep, match="no general policy"):
        robot.load("general")
    with pytest.raises(MissingStep, match="fil-robot collect"):
        robot.sources()
    e = RoundEnded(4, "degraded", "labels collapsed")
    assert (e.round_id, e.state) == (4, "degraded") and "no guide" in str(e) and "labels collapsed" in str(e)


@pytest.mark.parametrize(
    ("error", "code", "said"),
    [
        (MissingStep("no demonstrations in x"), EXIT_FAILED, "error: no demonstrations in x"),
        (RoundEnded(3, "failed", "boom"), EXIT_FAILED, "round 3 failed: boom"),
        (GuideRefused("degraded guide"), EXIT_FAILED, "degraded guide"),
        (CloudError(401, "not_authenticated", "bad token", "u"), EXIT_FAILED, "is the token right?"),
        (CloudUnreachable("http://x", OSError("refused")), EXIT_FAILED, "unreachable"),
        (NoGuideYet(404, "not_found", "no rgb guide published yet", "u"), EXIT_PENDING, "no rgb guide"),
        (Pending("the upload is in the outbox"), EXIT_PENDING, "outbox"),
        (RobotUsageError("--every must be at least 1"), EXIT_USAGE, "--every"),
        (KeyboardInterrupt(), EXIT_INTERRUPTED, "interrupted"),
    ],
)
def test_fil_robot_maps_each_error_to_its_exit_code(monkeypatch, capsys, error, code, said):
    def boom(args):
        raise error

    monkeypatch.setattr(cli, "_dispatch", boom)
    assert cli.main(["--sensor", "rgb", "--family", "town", "train"]) == code
    assert said in capsys.readouterr().err


def test_a_bad_environment_value_is_a_usage_error_naming_it(monkeypatch, capsys):
    monkeypatch.setenv("FIL_FRAMES", "lots")
    with pytest.raises(SystemExit) as info:
        cli.build_parser()
    assert info.value.code == EXIT_USAGE and "FIL_FRAMES='lots'" in capsys.readouterr().err
    monkeypatch.setenv("FIL_FRAMES", "500")
    monkeypatch.setenv("FIL_SEEDS", "1,x")
    with pytest.raises(SystemExit):
        cli.build_parser()
    assert "FIL_SEEDS" in capsys.readouterr().err
    monkeypatch.setenv("FIL_SEEDS", "1,2")
    assert cli.build_parser().parse_args(["train"]).seeds == (1, 2)
    monkeypatch.setenv("FIL_PRESET", "huge")  # compose gives each robot its net this way
    with pytest.raises(SystemExit):
        cli.build_parser()
    assert "FIL_PRESET" in capsys.readouterr().err
    monkeypatch.setenv("FIL_PRESET", "fine96")
    assert cli.build_parser().parse_args(["train"]).preset == "fine96"


def test_help_documents_the_exit_codes():
    text = cli.build_parser().format_help()
    assert "exit codes: 0 done, 1 failed, 2 bad usage, 3 pending" in " ".join(text.split())
