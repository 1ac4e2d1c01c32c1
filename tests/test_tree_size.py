"""A lean tree (issue 36): what a clone downloads stays small. Tracked files outside reports/ are at most
5 MB each; tracked reports weigh no more than REPORTS_CEILING_MB, a ratchet at today's weight (the target
is 150 MB: the headline run's kept models, 117 MB, and every other run's report, JSON and figures); a run
whose models were retired keeps its index and no model file."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FILE_LIMIT_MB = 5.0
REPORTS_TARGET_MB = 150.0
REPORTS_CEILING_MB = 225.0  # lower it as runs are retired; never raise it


def _tracked() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [ROOT / p for p in out.decode().split("\0") if p and (ROOT / p).is_file()]


def test_no_tracked_file_outside_reports_is_larger_than_5_mb():
    big = [
        (p.relative_to(ROOT).as_posix(), round(p.stat().st_size / 1e6, 1))
        for p in _tracked()
        if p.relative_to(ROOT).parts[0] != "reports" and p.stat().st_size > FILE_LIMIT_MB * 1e6
    ]
    assert big == [], f"tracked files over {FILE_LIMIT_MB:.0f} MB: {big}"


def test_tracked_reports_stay_under_the_ceiling():
    weight = sum(p.stat().st_size for p in _tracked() if p.relative_to(ROOT).parts[0] == "reports") / 1e6
    assert weight <= REPORTS_CEILING_MB, (
        f"tracked reports weigh {weight:.1f} MB, over the ceiling of {REPORTS_CEILING_MB:.0f} MB (target "
        f"{REPORTS_TARGET_MB:.0f}): retire a superseded run's models with scripts/retire_models.py"
    )


def test_a_retired_runs_models_leave_an_index_and_no_file():
    tracked = {p.relative_to(ROOT).as_posix() for p in _tracked()}
    retired = [p for p in (ROOT / "reports").glob("*/models/index.json") if "restore" in json.loads(p.read_text())]
    assert retired, "no retired run found: the lean tree has at least the superseded full runs retired"
    for index in retired:
        models = index.parent.relative_to(ROOT).as_posix()
        d = json.loads(index.read_text())
        assert d["restore"] == f"git checkout {d['files_last_at']} -- {models}" and len(d["files_last_at"]) == 40
        assert all(len(m["sha256"]) == 64 for m in d["models"]) and d["models"]
        left = sorted(t for t in tracked if t.startswith(models + "/") and t.endswith(".safetensors"))
        assert left == [], f"{models} is retired but still tracks {len(left)} model file(s)"
