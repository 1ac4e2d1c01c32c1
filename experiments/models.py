"""Kept models: every trained policy of a run, copied out of the work folder beside the report, with an
index, so that anyone can re-drive a reported policy (``fil-sim evaluate --policy FILE``).

Layout: ``models/seed-<s>/<robot>/<role>.safetensors`` for a robot's own policies and
``models/seed-<s>/cloud/<role>-<sensor>.safetensors`` for the cloud's (guides, FedAvg, oracle);
``models/index.json`` lists ``{"path", "sensor", "family", "seed", "robot", "role"}`` per file, the path
relative to the index. A file already kept is never rewritten (the repository keeps each file once).

An unfinished seed's trained files are mirrored as they are made, under ``models/partial/seed-<s>/`` by
their path in the seed's work folder (:func:`partial_keep`), since the work folder keeps its JSON but not
its model files: a part stopped mid-seed, committed, goes on in another checkout from its last finished
step (:func:`partial_restore`), and the mirror goes once the seed's models are kept (:func:`partial_drop`).
Frames and scenes are never mirrored; they are recollected, seeded, as before.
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
    "label-oracle": "label-oracle",  # the guide trained on the expert's labels (the test bed's reference)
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


PARTIAL = "partial"
_NOT_MODELS = ("data", "outbox")  # folders of a seed whose .safetensors are frames or queued uploads


def partial_dir(root: Path, seed: int) -> Path:
    return Path(root) / PARTIAL / f"seed-{seed}"


def _seed_models(seed_root: Path) -> list[Path]:
    """The model files of a seed's work folder (not its frames' or scenes' shards)."""
    out = []
    for f in sorted(Path(seed_root).rglob("*.safetensors")):
        rel = f.relative_to(seed_root)
        if rel.parts[0].startswith("scenes") or any(part in _NOT_MODELS for part in rel.parts[:-1]):
            continue
        out.append(rel)
    return out


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".part")
    shutil.copyfile(src, tmp)
    tmp.replace(dst)  # never a half-copied model where a finished one is looked for


def partial_keep(seed_root: Path, root: Path, seed: int) -> int:
    """Mirror the model files of an unfinished seed's work folder ``seed_root`` under ``root``'s
    ``partial/seed-<seed>/`` (new or changed ones only); returns how many were copied."""
    seed_root, n = Path(seed_root), 0
    dst_root = partial_dir(root, seed)
    for rel in _seed_models(seed_root):
        src, dst = seed_root / rel, dst_root / rel
        if dst.exists() and dst.stat().st_size == src.stat().st_size and _sha256(dst) == _sha256(src):
            continue
        _copy(src, dst)
        n += 1
    return n


def partial_restore(seed_root: Path, root: Path, seed: int) -> int:
    """Put an unfinished seed's mirrored model files back where its work folder lacks them; returns how many."""
    src_root, n = partial_dir(root, seed), 0
    if not src_root.is_dir():
        return 0
    for src in sorted(src_root.rglob("*.safetensors")):
        dst = Path(seed_root) / src.relative_to(src_root)
        if not dst.exists():
            _copy(src, dst)
            n += 1
    return n


def partial_drop(root: Path, seed: int) -> bool:
    """Remove a seed's mirror (its models are kept, or its work starts afresh); whether there was one."""
    d = partial_dir(root, seed)
    if not d.is_dir():
        return False
    shutil.rmtree(d)
    parent = d.parent
    if parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
    return True


def models_keep(manifests: list[dict], root: Path) -> Path:
    """Copy every policy of ``manifests`` under ``root`` and write ``root/index.json``; return its path."""
    root = Path(root)
    index = root / "index.json"
    before = json.loads(index.read_text()) if index.exists() else {}
    retired = {e["path"]: e for e in before.get("models", []) if e.get("in_tree") is False}
    entries: list[dict] = []
    for man in sorted(manifests, key=lambda m: m["seed"]):
        families = {r["name"]: r["family"] for r in man["robots"]}
        for p in man["policies"]:
            role = role_of(p["method"])
            robot = p["robot"]
            rel = _kept_path(man["seed"], p)
            dst = root / rel
            src = Path(p["path"])
            if rel.as_posix() in retired and not dst.exists():  # its role left the tree: the entry stays
                entries.append(retired[rel.as_posix()])
                continue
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
    root.mkdir(parents=True, exist_ok=True)
    head = {k: v for k, v in before.items() if k == "roles_retired"}
    index.write_text(json.dumps({**head, "models": entries}, indent=1) + "\n")
    return index


RETIRED_WHY = (
    "a superseded run: the tree keeps only the headline run's models (each entry's sha256 checks a restored file)"
)


def models_retire(root: Path, commit: str) -> list[Path]:
    """Mark a superseded run's kept models as out of the tree: ``index.json`` records ``commit`` (one that
    holds the files) and the command that brings them back; returns the model files, for the caller to
    remove from the repository (``git rm``). The index's entries, with their SHA-256, stay."""
    root = Path(root)
    index_path = root / "index.json"
    index = json.loads(index_path.read_text())
    folder = root.as_posix()
    index = {
        "files_last_at": commit,
        "restore": f"git checkout {commit} -- {folder}",
        "why_removed": RETIRED_WHY,
        **{k: v for k, v in index.items() if k not in ("files_last_at", "restore", "why_removed")},
    }
    index_path.write_text(json.dumps(index, indent=1) + "\n")
    return sorted(root.rglob("*.safetensors"))


def models_missing(manifests: list[dict], root: Path) -> str | None:
    """None when every policy of ``manifests`` is in its work folder (after :func:`models_restore`); else a
    message naming how many are missing and, for a run whose models left the tree, how to restore them."""
    missing = [p["path"] for man in manifests for p in man["policies"] if not Path(p["path"]).exists()]
    if not missing:
        return None
    index_path = Path(root) / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    how = (
        f"its models left the tree; restore them with `{index['restore']}`"
        if "restore" in index
        else f"neither its work folder nor {root} holds them"
    )
    return f"{len(missing)} of the run's policies are missing (first: {missing[0]}): {how}"


ROLES_RETIRED_WHY = (
    "the tree's budget (150 MB under reports/): the headline run keeps the roles its report and the demo read; "
    "these roles' files left the tree (each entry's sha256 checks a restored file)"
)


def models_retire_roles(root: Path, commit: str, roles: set[str]) -> list[Path]:
    """Take some roles of a kept run out of the tree (the headline run over its budget): each of their
    entries stays in ``index.json`` with ``"in_tree": false``, and ``roles_retired`` records ``commit`` (one
    that holds the files) and the command that brings them back. Returns the files, for the caller to remove
    from the repository (``git rm``). :func:`models_keep` keeps the entries of a later part."""
    root = Path(root)
    index_path = root / "index.json"
    index = json.loads(index_path.read_text())
    known = {e["role"] for e in index["models"]}
    if unknown := sorted(set(roles) - known):
        raise ValueError(f"no kept model has role {', '.join(unknown)} (roles: {', '.join(sorted(known))})")
    files = []
    for e in index["models"]:
        if e["role"] in roles and e.get("in_tree", True):
            f = root / e["path"]
            if not f.exists() or _sha256(f) != e["sha256"]:
                raise ValueError(f"{f} is missing or differs from its index entry: nothing retired")
            e["in_tree"] = False
            e["files_last_at"] = commit
            files.append(f)
    # one pathspec per file name (``general.safetensors``, ``fedavg-rgb.safetensors``) over every seed's
    # robots and cloud: the index itself and the other roles' files are left as they are
    # (a later retirement of the same roles, after a later part, adds a record of its own: each restores
    # what its commit held)
    if not files:
        raise ValueError(f"every kept model of role {', '.join(sorted(roles))} is out of the tree already")
    names = sorted({f.name for f in files})
    paths = " ".join(f"'{root.as_posix()}/seed-*/*/{n}'" for n in names)
    entry = {"roles": sorted(roles), "files_last_at": commit, "restore": f"git checkout {commit} -- {paths}"}
    records = [*index.get("roles_retired", []), {**entry, "why_removed": ROLES_RETIRED_WHY}]
    index = {"roles_retired": records, "models": index["models"]}
    index_path.write_text(json.dumps(index, indent=1) + "\n")
    return sorted(files)
