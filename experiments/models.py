"""Kept models: every trained policy of a run, copied out of the work folder beside the report, with an
index, so that anyone can re-drive a reported policy (``fil-sim evaluate --policy FILE``).

Layout: ``models/seed-<s>/<robot>/<role>.safetensors`` for a robot's own policies and
``models/seed-<s>/cloud/<role>-<sensor>.safetensors`` for the cloud's (guides, FedAvg, oracle);
``models/index.json`` lists ``{"path", "sensor", "family", "seed", "robot", "role"}`` per file, the path
relative to the index. A file already kept is never rewritten (the repository keeps each file once).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

ROLES = {  # experiment method -> role in the index (the names of the first kept run never change)
    "local": "general",
    "fil-median": "transferred",  # the paper's head-only transfer of the median guide
    "fil-median-block": "transferred-median-block",
    "fil-mean": "transferred-mean",
    "guide-median": "guide",
    "guide-mean": "guide-mean",
    "fedavg": "fedavg",
    "oracle": "oracle",
}


def role_of(method: str) -> str:
    """The index role of a method: the fixed names above, else ``guide-<rule>`` / ``transferred-<name>``."""
    if method in ROLES:
        return ROLES[method]
    if method.startswith("guide-"):
        return method
    if method.startswith("fil-"):
        return "transferred-" + method[len("fil-") :]
    raise ValueError(f"no kept-model role for method {method!r}")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _kept_path(seed: int, p: dict) -> Path:
    role = role_of(p["method"])
    if p["robot"]:
        return Path(f"seed-{seed}") / p["robot"] / f"{role}.safetensors"
    return Path(f"seed-{seed}") / "cloud" / f"{role}-{p['sensor']}.safetensors"


def models_restore(manifests: list[dict], root: Path) -> int:
    """Put kept models back where a work folder's manifests expect them (a fresh checkout has the JSON of
    the work folder but not its model files), so its seeds can be evaluated again, e.g. on another split.
    Returns how many files were restored."""
    n = 0
    for man in manifests:
        for p in man["policies"]:
            src, dst = Path(root) / _kept_path(man["seed"], p), Path(p["path"])
            if not dst.exists() and src.exists():
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
                n += 1
    return n


def models_keep(manifests: list[dict], root: Path) -> Path:
    """Copy every policy of ``manifests`` under ``root`` and write ``root/index.json``; return its path."""
    root = Path(root)
    entries: list[dict] = []
    for man in sorted(manifests, key=lambda m: m["seed"]):
        families = {r["name"]: r["family"] for r in man["robots"]}
        for p in man["policies"]:
            role = role_of(p["method"])
            robot = p["robot"]
            rel = _kept_path(man["seed"], p)
            dst = root / rel
            src = Path(p["path"])
            if not dst.exists():
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
            elif src.exists() and _sha256(src) != _sha256(dst):
                raise ValueError(f"{dst} is kept already and differs from {src}: refusing to rewrite a kept model")
            entries.append(
                {
                    "path": rel.as_posix(),
                    "sensor": p["sensor"],
                    "family": families.get(robot) if robot else None,
                    "seed": man["seed"],
                    "robot": robot or "cloud",
                    "role": role,
                    "sha256": _sha256(dst),
                }
            )
    index = root / "index.json"
    root.mkdir(parents=True, exist_ok=True)
    index.write_text(json.dumps({"models": entries}, indent=1) + "\n")
    return index
