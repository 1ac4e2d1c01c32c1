"""Take a superseded run's kept models out of the tree, keeping their index (``python scripts/retire_models.py
reports/<run> ...``): each run's ``models/index.json`` records the commit that holds the files (HEAD, which
must be clean) and the command that restores them; the model files are removed with ``git rm``. Commit the
result. The lean tree's rule (docs/experiments/index.md): the headline run's models stay, no other run's.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.models import models_retire


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], check=True, capture_output=True, text=True).stdout.strip()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run folders, e.g. reports/fil")
    args = ap.parse_args(argv)
    commit = _git("rev-parse", "HEAD")
    for run in map(Path, args.runs):
        models = run / "models"
        if _git("status", "--porcelain", "--", str(models)):
            raise SystemExit(f"error: {models} has uncommitted changes; commit first, so HEAD holds its files")
        files = models_retire(models, commit)
        if not files:
            raise SystemExit(f"error: {models} holds no model files")
        for i in range(0, len(files), 200):
            _git("rm", "-q", "--", *map(str, files[i : i + 200]))
        size = sum(int(_git("cat-file", "-s", f"{commit}:{f.as_posix()}")) for f in files)
        print(
            f"{run}: {len(files)} model files ({size / 1e6:.1f} MB) out of the tree; restore with "
            f"`git checkout {commit} -- {models.as_posix()}`"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
