"""The front door and the docs site: README stays a front door, and the reference pages generated from
the code (command lines, REST API, configuration) match what the code would write now."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = ROOT / "docs" / "reference"


def test_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250, "README.md is the front door: measurements go to docs/ and reports/"
    dated = re.findall(r"\b20\d\d-\d\d-\d\d\b", text)
    assert not dated, f"README.md holds dates {dated}: dated measurements belong in docs/benchmarks.md or reports/"
    for target in re.findall(r"\]\(([^)#\s]+)", text):  # every link into the repository resolves
        if not re.match(r"^[a-z]+:", target):
            assert (ROOT / target).exists(), f"README.md links to {target}, which does not exist"


def _check(pages: Path, home: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "scripts/docs_pages.py", "--check", "--dir", str(pages)],
        check=False,
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={"PATH": "/usr/bin:/bin", "FIL_DATA_DIR": str(home), "HOME": str(home)},
        timeout=300,
    )


def test_generated_reference_pages_match_the_code(tmp_path):
    run = _check(PAGES, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]


def test_the_check_fails_on_a_page_edited_by_hand(tmp_path):
    pages = tmp_path / "pages"
    shutil.copytree(PAGES, pages)
    page = pages / "configuration.md"
    page.write_text(page.read_text() + "\nan edit by hand\n")
    run = _check(pages, tmp_path)
    assert run.returncode == 1 and "configuration.md" in run.stderr


def test_the_version_is_the_changelogs_newest_release():
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d\d-\d\d$", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert releases and releases[0] == declared, f"pyproject says {declared}, CHANGELOG's newest is {releases[:1]}"
