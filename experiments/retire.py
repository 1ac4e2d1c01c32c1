"""A finished run's bulky state out of the tree, restorable with git (issue 36's lean tree).

A run's report, ``results.json``, figures and indexes always stay. What may leave is what a run in parts
resumes from or re-reports from: ``work/`` (per-seed evaluations, fusion statistics, a study's cached
outcomes) and a mirror of unfinished models (``models/partial/``). Each retired folder keeps a
``retired.json``: the commit that last held the files, the command that brings them back, why they left,
and every file with its size and SHA-256, so that a restored file can be checked. The headline run and a
run still in progress keep their work; a superseded or finished run's leaves (``python
scripts/retire_models.py --work reports/<run>``). A kept model folder's own index is
:func:`experiments.models.models_retire`'s.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

RECORD = "retired.json"
# what stays at a work folder's root: the config's digest (tests pin it), the parts' wall-clock, what was reused,
# and every seed's manifest (a study that reads the run finds its policies and homes there)
WORK_KEPT = frozenset({"config.json", "parts.json", "reused.json", RECORD})
WORK_WHY = (
    "a finished or superseded run: its report and results.json hold every figure; the per-seed state it "
    "resumes and re-reports from leaves the tree (each entry's sha256 checks a restored file)"
)
PARTIAL_WHY = "a superseded run's mirror of unfinished models (the run that replaced it keeps its own copies)"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _work_keeps(rel: Path) -> bool:
    return (len(rel.parts) == 1 and rel.name in WORK_KEPT) or rel.name == "manifest.json"


def retire(folder: Path, commit: str, why: str, files: list[Path], keeps=lambda rel: rel.name == RECORD) -> list[Path]:
    """Record each of ``files`` (the folder's tracked files) that ``keeps`` does not keep in
    ``folder/retired.json``, with the commit that holds them, and return them, for the caller to remove from
    the repository (``git rm``). Retiring again adds the files added since and records the newer commit."""
    folder = Path(folder)
    record_path = folder / RECORD
    old = json.loads(record_path.read_text()) if record_path.exists() else {"files": []}
    gone = sorted(p for p in map(Path, files) if p.is_file() and not keeps(p.relative_to(folder)))
    entries = {e["path"]: e for e in old["files"]}
    for p in gone:
        rel = p.relative_to(folder).as_posix()
        entries[rel] = {"path": rel, "bytes": p.stat().st_size, "sha256": _sha256(p)}
    record = {
        "files_last_at": commit,
        "restore": f"git checkout {commit} -- {folder.as_posix()}",
        "why_removed": why,
        "files": [entries[k] for k in sorted(entries)],
    }
    folder.mkdir(parents=True, exist_ok=True)
    record_path.write_text(json.dumps(record, indent=1) + "\n")
    return gone


def work_retire(work: Path, commit: str, files: list[Path]) -> list[Path]:
    """:func:`retire` for a run's ``work/``: its root's config, parts and reuse record stay, and every
    seed's ``manifest.json``."""
    return retire(work, commit, WORK_WHY, files, _work_keeps)


def retired_hint(folder: Path) -> str:
    """'' for a folder whose state is in the tree; else how to bring it back (for an error message)."""
    record_path = Path(folder) / RECORD
    if not record_path.exists():
        return ""
    record = json.loads(record_path.read_text())
    return f" ({len(record['files'])} of its files left the tree; restore them with `{record['restore']}`)"
