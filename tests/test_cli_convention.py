"""One convention for every command line (fil.clikit): --version, the exit codes in --help, usage errors
exit 2, Ctrl-C exits 130, lists are comma-separated."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from fil.clikit import EXIT_EPILOG, UsageError, comma_list, flatten, interruptible, version

ROOT = Path(__file__).resolve().parent.parent
# fil-cloud is Django's manage.py command line (its own --help, --version and -v), not one of ours
SCRIPTS = {
    k: v
    for k, v in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"].items()
    if k != "fil-cloud"
}


def _main(entry: str):
    module, _, name = entry.partition(":")
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_command_has_version_and_documents_its_exit_codes(script, capsys):
    main = _main(SCRIPTS[script])
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"{script} {version()}"
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert EXIT_EPILOG in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_bad_usage_exits_2(script, capsys):
    with pytest.raises(SystemExit) as info:
        _main(SCRIPTS[script])(["--no-such-option"])
    assert info.value.code == 2
    assert f"{script}: error:" in capsys.readouterr().err


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_ctrl_c_exits_130_not_0(script, monkeypatch, capsys):
    main = _main(SCRIPTS[script])
    assert getattr(main, "__wrapped__", None) is not None, f"{script}'s main is not @interruptible"

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", interrupted)
    assert main([]) == 130
    assert "interrupted" in capsys.readouterr().err


def test_an_installed_script_prints_its_version():
    res = subprocess.run(
        [str(Path(sys.executable).parent / "fil"), "--version"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0 and res.stdout.strip() == f"fil {version()}", res.stderr


def test_comma_lists():
    parse = comma_list(("rgb", "depth"), kind="sensor")
    assert parse("rgb, depth") == ["rgb", "depth"]
    with pytest.raises(argparse.ArgumentTypeError, match="unknown sensor 'lidar'; valid: rgb, depth"):
        parse("rgb,lidar")
    with pytest.raises(argparse.ArgumentTypeError, match="at least one"):
        parse(",")
    assert flatten([["a", "b"], ["c"]]) == ["a", "b", "c"]


def test_fil_takes_comma_separated_and_space_separated_folders(monkeypatch):
    from fil import cli  # noqa: PLC0415

    seen = {}
    monkeypatch.setattr(cli, "cmd_fuse", lambda args: seen.setdefault("args", args) and 0)
    ap = cli.build_parser()
    ap._subparsers._group_actions[0].choices["fuse"].set_defaults(fn=cli.cmd_fuse)
    monkeypatch.setattr(cli, "build_parser", lambda: ap)
    assert cli.main(["fuse", "--models", "a.st,b.st", "c.st", "--scenes", "s1,s2", "--out", "x"]) == 0
    assert seen["args"].models == ["a.st", "b.st", "c.st"] and seen["args"].scenes == ["s1", "s2"]


def test_a_usage_error_the_parser_could_not_see_exits_2(tmp_path, capsys):
    from experiments.cli import main as experiment  # noqa: PLC0415

    assert experiment(["compare", "--run", str(tmp_path), "--baseline-run", str(tmp_path), "--out", "x"]) == 2
    assert "holds no paper run" in capsys.readouterr().err


def test_interruptible_passes_results_through():
    @interruptible
    def main(argv=None) -> int:
        return 3

    assert main([]) == 3 and main.__name__ == "main"

    @interruptible
    def refuses(argv=None) -> int:
        raise UsageError("--every must be at most --epochs")

    assert refuses([]) == 2


VALID = {  # a command line each script parses; the environment check stops it before anything runs
    "fil": ["inspect", "m.safetensors"],
    "fil-sim": ["bench"],
    "fil-robot": ["collect"],
    "fil-demo": [],
    "fil-experiment": ["testbed", "--report-only"],
    "fil-bench": [],
}


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_a_bad_environment_value_is_a_usage_error_naming_it(script, monkeypatch, capsys):
    assert set(VALID) == set(SCRIPTS), "give the new script a command line here"
    monkeypatch.setenv("FIL_LOG_FORMAT", "xml")
    with pytest.raises(SystemExit) as info:
        _main(SCRIPTS[script])(VALID[script])
    assert info.value.code == 2
    assert "FIL_LOG_FORMAT='xml'" in capsys.readouterr().err
