"""Every study is registered by name, has its folder, command, report and docs page."""

from __future__ import annotations

from pathlib import Path

from experiments.cli import build_parser
from experiments.studies import STUDIES

ROOT = Path(__file__).resolve().parents[2]


def test_every_study_folder_is_registered_and_every_registered_study_exists():
    folders = {p.name for p in (ROOT / "experiments" / "studies").iterdir() if (p / "__init__.py").exists()}
    assert folders == set(STUDIES)
    commands = set(build_parser()._subparsers._group_actions[0].choices)
    for s in STUDIES.values():
        assert (ROOT / "experiments" / "studies" / s.name / "study.py").exists(), s.name
        assert s.command in commands, s.command
        assert (ROOT / "docs" / "experiments" / f"{s.page}.md").exists(), s.page
        for r in s.reports:
            assert (ROOT / "reports" / r / "report.md").exists() or any((ROOT / "reports" / r).glob("*/report.md")), r
