"""A lean tree (issue 36): what a clone downloads stays small. Tracked files outside reports/ are at most
5 MB each; tracked reports weigh no more than REPORTS_CEILING_MB (the headline run's kept models and work,
and every other run's report, results, figures and indexes: 146.9 MB on 2026-12-24 with full-96's models,
117 MB, which left for the sealed exam's on 2026-12-25); a run whose
models were retired keeps its index and no model file; a retired work folder or mirror keeps its
``retired.json`` and none of the files it lists."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FILE_LIMIT_MB = 5.0
REPORTS_CEILING_MB = 150.0  # issue 36's target; never raise it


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
        f"tracked reports weigh {weight:.1f} MB, over the ceiling of {REPORTS_CEILING_MB:.0f} MB: retire a "
        "superseded run's models, or a finished run's work, with scripts/retire_models.py (reports/README.md)"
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


def test_a_retired_folder_keeps_its_record_and_none_of_the_files_it_lists():
    tracked = {p.relative_to(ROOT).as_posix() for p in _tracked()}
    records = sorted((ROOT / "reports").glob("*/work/retired.json")) + sorted(
        (ROOT / "reports").glob("*/models/partial/retired.json")
    )
    assert records, "no retired work folder: the lean tree retires every finished run's work"
    for path in records:
        folder = path.parent.relative_to(ROOT).as_posix()
        d = json.loads(path.read_text())
        assert d["restore"] == f"git checkout {d['files_last_at']} -- {folder}" and len(d["files_last_at"]) == 40
        assert d["files"] and all(len(e["sha256"]) == 64 and e["bytes"] >= 0 for e in d["files"])
        still = [e["path"] for e in d["files"] if f"{folder}/{e['path']}" in tracked]
        assert still == [], f"{folder} is retired but still tracks {len(still)} of its files (first: {still[:1]})"
