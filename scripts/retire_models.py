"""Take a finished or superseded run's bulky files out of the tree, keeping an index of them
(``python scripts/retire_models.py [--models] [--work] [--partial] reports/<run> ...``).

- ``--models`` (the default): the run's kept models; ``models/index.json`` keeps every entry
  (experiments.models.models_retire).
- ``--work``: the state the run resumes and re-reports from (per-seed evaluations, fusion statistics, a
  study's cached outcomes); the work folder's config, parts, reuse record and every seed's manifest stay, and
  ``work/retired.json`` lists the rest (experiments.retire.work_retire).
- ``--partial``: a superseded run's mirror of unfinished models, ``models/partial/`` (its ``retired.json``).
- ``--roles fedavg,transferred-median-all``: only those roles of a run's kept models, the headline run's
  when it is over the tree's budget; their entries stay in ``models/index.json``, marked ``"in_tree":
  false``, and ``roles_retired`` gives the restore command (experiments.models.models_retire_roles).

Each index records the commit that holds the files (HEAD, which must be clean in those folders), the
command that restores them and every file's SHA-256; the files are removed with ``git rm``. Commit the
result. The lean tree's rule (reports/README.md): the headline run keeps its models and its work, a run in
progress its work; every other run keeps its report, results, figures and indexes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.models import models_retire, models_retire_roles
from experiments.retire import PARTIAL_WHY, retire, work_retire


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], check=True, capture_output=True, text=True).stdout.strip()


def _retire(folder: Path, commit: str, how) -> None:
    if _git("status", "--porcelain", "--", str(folder)):
        raise SystemExit(f"error: {folder} has uncommitted changes; commit first, so HEAD holds its files")
    tracked = [Path(f) for f in _git("ls-files", "--", str(folder)).splitlines()]
    known = set(tracked)
    files = [f for f in how(folder, commit, tracked) if f in known]
    if not files:
        raise SystemExit(f"error: {folder} holds no tracked file to retire")
    for i in range(0, len(files), 200):
        _git("rm", "-q", "--", *map(str, files[i : i + 200]))
    size = sum(int(_git("cat-file", "-s", f"{commit}:{f.as_posix()}")) for f in files)
    print(
        f"{folder}: {len(files)} files ({size / 1e6:.1f} MB) out of the tree; restore with "
        f"`git checkout {commit} -- {folder.as_posix()}`"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run folders from the repository root, e.g. reports/fil")
    ap.add_argument("--models", action="store_true", help="the kept models (the default when no part is named)")
    ap.add_argument("--work", action="store_true", help="the work folder's per-seed state")
    ap.add_argument("--partial", action="store_true", help="the mirror of unfinished models (models/partial)")
    ap.add_argument("--roles", default=None, help="comma-separated roles of the kept models to retire, the rest kept")
    args = ap.parse_args(argv)
    os.chdir(Path(__file__).resolve().parents[1])  # run folders are named from the repository's root
    commit = _git("rev-parse", "HEAD")
    roles = {r.strip() for r in (args.roles or "").split(",") if r.strip()}
    for run in map(Path, args.runs):
        if roles:
            _retire(run / "models", commit, lambda f, c, tracked: models_retire_roles(f, c, roles))
        elif args.models or not (args.work or args.partial):
            _retire(run / "models", commit, lambda f, c, tracked: models_retire(f, c))
        if args.work:
            _retire(run / "work", commit, work_retire)
        if args.partial:
            _retire(run / "models" / "partial", commit, lambda f, c, tracked: retire(f, c, PARTIAL_WHY, tracked))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
