"""Reusing another run's work that this run would redo exactly (``fil-experiment paper --reuse FROM``).

A run whose configuration differs from a finished run's only in the cloud's database and guides
(``CLOUD_ONLY``) trains the same robots on the same frames, with the same seeds: their local policies,
FedAvg and the oracle never see the cloud's scenes, and the references drive without any policy. A run
that also gives some sensor another preset (``preset`` / ``sensor_presets``) trains that sensor's policies
afresh and reuses the others': every policy is built and seeded per robot or per sensor, and the frames a
robot collects do not depend on its net, so a sensor whose preset is unchanged trains exactly as before. Training
here is deterministic (the four local policies a 3x-database run trained before this existed were
byte-identical to the earlier run's), so copying those policies, their histories and their closed-loop
evaluations is the computation itself, not an approximation of it. What depends on the database (fusion,
guides, transfers and their evaluations) is always computed afresh.

Every copied file is listed in ``reused.json`` in the work folder, with its SHA-256 and the source run's
digest; the report names the source. A file already in the work folder is never overwritten.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from experiments.config import ADDED_DEFAULTS, ExperimentConfig
from experiments.evaluation import EVAL_DIRS, OWN_DIR, OWN_FAMILY, REFERENCES
from experiments.models import _kept_path
from experiments.pipeline import seed_dir

# fields that reach only the cloud's scene database, its labels and its guides, and what is built on them
# (which rules label, which transfers of their guides the robots make): a run differing in these alone
# trains the same robots, FedAvg and oracle
CLOUD_ONLY = frozenset(
    {
        "scene_frames",
        "scene_tracks",
        "scene_stride",
        "scene_weather_share",
        "audit_frames",
        "guide_epochs",
        "guide_obstacle_repeat",
        "rules",
        "transfers",
    }
)
# fields that choose each sensor's net: a sensor whose preset differs is trained afresh, the others reused
PRESET_FIELDS = frozenset({"preset", "sensor_presets"})
# methods whose policies and evaluations do not depend on the cloud's database
INDEPENDENT = frozenset({"local", "fedavg", "oracle"})


class ReuseError(ValueError):
    """The source run cannot be reused by this configuration."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _differing(a: dict, b: dict) -> set[str]:
    return {k for k in set(a) | set(b) if k != "seeds" and a.get(k) != b.get(k)}


def _preset_of(config: dict, sensor: str) -> str:
    """A stamped configuration's preset for ``sensor`` (ExperimentConfig.preset_of on its JSON form)."""
    return {s: p for s, p in config.get("sensor_presets", [])}.get(sensor, config["preset"])


def check_reusable(cfg: ExperimentConfig, source_work: Path) -> tuple[str, tuple[str, ...]]:
    """(the source run's digest, the sensors whose work is reusable) if its configuration differs from
    ``cfg`` only in ``CLOUD_ONLY`` and in the presets of some sensors (those are left out); else
    :class:`ReuseError` naming the fields that differ."""
    stamp = Path(source_work) / "config.json"
    if not stamp.exists():
        raise ReuseError(f"{source_work} holds no experiment run (no config.json)")
    old = json.loads(stamp.read_text())
    mine = json.loads(json.dumps(cfg.to_dict()))  # tuples as lists, as the stamp stores them
    # a field added since that run began is at its default there (the digest rule), never at this run's
    theirs = {**mine, **ADDED_DEFAULTS, **old["config"]}
    other = _differing(mine, theirs) - CLOUD_ONLY - PRESET_FIELDS
    if other:
        raise ReuseError(
            f"{source_work} differs from this configuration in {', '.join(sorted(other))}, not only in the "
            f"cloud's database ({', '.join(sorted(CLOUD_ONLY))}) or a sensor's preset: its robots would not "
            "be this run's"
        )
    sensors = tuple(s for s in cfg.sensors if cfg.preset_of(s) == _preset_of(theirs, s))
    if not sensors:
        changed = sorted(_differing(mine, theirs) & PRESET_FIELDS)
        raise ReuseError(
            f"{source_work} differs from this configuration in {', '.join(changed)}: every sensor's policies "
            "take another preset here, so none of its robots would be this run's"
        )
    return old["digest"], sensors


def _target(p: dict, root: Path) -> Path:
    """Where this run's pipeline writes a policy of an independent method (experiments.pipeline.run_seed)."""
    if p["method"] == "local":
        return root / "robots" / p["robot"] / "models" / "general.safetensors"
    return root / "cloud" / f"{p['method']}-{p['sensor']}.safetensors"


def _copy(src: Path, dst: Path, listing: list[dict]) -> None:
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    listing.append({"path": str(dst), "from": str(src), "sha256": _sha256(dst)})


def reuse_independent(cfg: ExperimentConfig, work: Path, source: Path) -> dict[int, int]:
    """Copy, for each of ``cfg``'s seeds not yet trained in ``work`` and finished in the run at ``source``
    (its folder, holding ``work/`` and maybe ``models/``), the policies of ``INDEPENDENT`` methods of the
    sensors ``check_reusable`` allows, their histories and every evaluation of them and of the references.
    Returns files copied per seed."""
    source = Path(source)
    source_work = source / "work" if (source / "work" / "config.json").exists() else source
    digest, sensors = check_reusable(cfg, source_work)
    record_path = Path(work) / "reused.json"
    record = json.loads(record_path.read_text()) if record_path.exists() else {"from": {}, "files": []}
    copied: dict[int, int] = {}
    for seed in cfg.seeds:
        root, src_root = seed_dir(work, seed), seed_dir(source_work, seed)
        manifest = src_root / "manifest.json"
        if (root / "manifest.json").exists() or not manifest.exists():
            continue
        man = json.loads(manifest.read_text())
        listing: list[dict] = []
        mine = [p for p in man["policies"] if p["method"] in INDEPENDENT and p["sensor"] in sensors]
        lent = []  # the policies whose model file is there to copy: only their evaluations are reused
        for p in mine:
            model = Path(p["path"])
            if not model.exists():
                model = source / "models" / _kept_path(seed, p)
            if not model.exists():
                continue  # neither in its work folder nor kept (a retired run): this run trains and drives it
            lent.append(p)
            _copy(model, _target(p, root), listing)
            hist = Path(p["history"]) if p.get("history") else None
            if hist is not None and hist.exists():
                name = "general.json" if p["method"] == "local" else f"{p['method']}-{p['sensor']}.json"
                sub = Path("robots") / p["robot"] / "history" if p["method"] == "local" else Path("cloud")
                _copy(hist, root / sub / name, listing)
        reused = {f"{p['method']}_{p['robot'] or p['sensor']}" for p in lent}
        reused |= {f"{m}_all" for m in REFERENCES}
        for folder in EVAL_DIRS.values():
            for f in sorted((src_root / folder).glob("*.json")):
                if f.name.rsplit("-", 1)[0] in reused:
                    _copy(f, root / folder / f.name, listing)
        robots = {p["robot"] for p in lent if p["method"] == "local"}
        for f in sorted((src_root / OWN_DIR).glob(f"{OWN_FAMILY}_*.json")):
            if f.stem.split("_", 1)[1] in robots:
                _copy(f, root / OWN_DIR / f.name, listing)
        record["from"][str(seed)] = {
            "run": str(source_work),
            "digest": digest,
            "sensors": list(sensors),
            "fresh": [x for x in cfg.sensors if x not in sensors],
        }
        record["files"] += listing
        copied[seed] = len(listing)
    Path(work).mkdir(parents=True, exist_ok=True)
    record_path.write_text(json.dumps(record, indent=1))
    return copied
