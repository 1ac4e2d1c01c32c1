"""One experiment seed, end to end, in one process: private data, local policies, the cloud's scene
database, fusion (median and mean), guides, FedAvg, the centralized oracle, and layer transfers.

Everything is written under ``work/seed-<s>/`` in the formats the system uses (dataset folders, wire-format
policies, JSON histories); ``manifest.json`` lists the policies and histories, and is written last, so a
seed with a manifest is complete. Fusion and guide training call the functions the cloud's Celery tasks
call (``fusion_label_batches`` over the scenes in 256-scene batches, ``guide_train``).
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from experiments.config import TRANSFER_NAMES, ExperimentConfig
from experiments.fedavg import fedavg_train
from experiments.models import partial_dir, partial_keep
from fil.dataset import ShardDataset
from fil.fusion import SCORED_RULES
from fil.fusion.label import fusion_label_batches
from fil.fusion.report import fusion_audit, label_summary
from fil.guide import guide_train, obstacle_repeats
from fil.ood import FeatureStats
from fil.policy import policy_build
from fil.runtime import policy_load, policy_save
from fil.sources import DatasetSource
from fil.train import TrainConfig, evaluate_errors, mean_baseline_mae, train_bc
from fil.transfer import transfer
from robot_client.robot import Robot, RobotConfig
from sim.collect import CollectConfig, collect
from sim.families import family_slug
from sim.scenes import scene_plan

LABEL_BATCH = 256  # the cloud's labelling batch (cloud_server.federation.labelling.BATCH)
LABEL_ORACLE = "label-oracle"  # the method of a guide trained on the expert's labels of the cloud's scenes
TURN_STEER = 0.1  # a scene without an obstacle ahead whose lane-keeping steer exceeds this is a turn


def scene_kinds(scene_folders: list[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The expert's labels of the cloud's scenes and each scene's kind: ``obstacle`` (its segmentation shows
    an obstacle ahead, fil.guide.obstacle_repeats), else ``turn`` (the expert's lane-keeping steer beyond
    TURN_STEER), else ``straight``. Reads the expert's labels: a measurement, never a training input."""
    ds = ShardDataset(scene_folders, ["segmentation"])
    expert = ds.all().labels().astype(np.float64)
    lane = ds.row_values("lane_steering").astype(np.float64)
    obstacle = obstacle_repeats(scene_folders, 2) > 1
    turn = ~obstacle & (np.abs(lane) > TURN_STEER)
    return expert, {"all": np.ones_like(obstacle), "obstacle": obstacle, "turn": turn, "straight": ~obstacle & ~turn}


def label_error_by_kind(scene_folders: list[str], labels: np.ndarray, kinds=None) -> dict[str, dict]:
    """The fused labels' MAE against the expert's by scene kind (``scene_kinds``)."""
    expert, masks = kinds or scene_kinds(scene_folders)
    err = np.abs(np.asarray(labels, dtype=np.float64) - expert)
    return {k: {"scenes": int(m.sum()), "mae": float(err[m].mean()) if m.any() else None} for k, m in masks.items()}


def rules_by_kind(uploads, reported, feats, scene_folders: list[str], sensors: list[str]) -> dict[str, dict]:
    """Every fusion rule's labels of the same scenes scored by scene kind: the models run once over the
    scenes (with their out-of-distribution scores), every rule reads the same outputs."""
    from fil.fusion import FUSION_RULE_NAMES, fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.label import model_outputs_scored  # noqa: PLC0415

    scenes = ShardDataset(scene_folders, sensors, require_labels=False)
    ctx = FusionContext.of([m.sensor for m in uploads], reported)
    labels: dict[str, list[np.ndarray]] = {r: [] for r in FUSION_RULE_NAMES}
    for outputs, scores in model_outputs_scored(uploads, scenes.all().batches(LABEL_BATCH), feats):
        for rule in FUSION_RULE_NAMES:
            if rule in SCORED_RULES and scores is None:
                continue
            labels[rule].append(fusion_rule_get(rule)(outputs, ctx.with_scores(scores)))
    kinds = scene_kinds(scene_folders)
    return {r: label_error_by_kind(scene_folders, np.concatenate(v), kinds) for r, v in labels.items() if v}


def robot_tracks(seed: int, index: int, tracks: int) -> list[int]:
    """The own-family tracks robot ``index`` demonstrates on: the first is ``10*seed + index`` (the one
    track of a one-track robot); the rest, ``5000 + 100*seed + 50*index + t``, never meet another robot's,
    the cloud's scenes (1000+) or the evaluations' (up to two robots a sensor with up to 50 tracks each:
    the config checks that)."""
    if tracks > 1 and (tracks > MAX_ROBOT_TRACKS or index >= 2):
        raise ValueError(f"robots with several tracks: at most {MAX_ROBOT_TRACKS} tracks and two robots a sensor")
    return [10 * seed + index] + [5000 + 100 * seed + 50 * index + t for t in range(1, tracks)]


MAX_ROBOT_TRACKS = 50


def robot_specs(cfg: ExperimentConfig, seed: int) -> list[dict]:
    """Robot j of a sensor demonstrates on ``cfg.robot_tracks`` private tracks of its family (the first
    ``10*seed + j``); tracks differ per seed and per robot."""
    out = []
    for sensor, family in cfg.robots_of(seed):
        for j in range(cfg.robots_per_sensor):
            tracks = robot_tracks(seed, j, cfg.robot_tracks)
            out.append(
                {
                    "name": f"{sensor}-{j + 1}",
                    "sensor": sensor,
                    "family": family,
                    "index": j,
                    "track_seed": tracks[0],
                    "track_seeds": tracks,
                }
            )
    return out


def eval_track_seeds(cfg: ExperimentConfig, seed: int) -> list[int]:
    return [100 + 10 * seed + j for j in range(cfg.eval_tracks)]


def seed_dir(work: Path, seed: int) -> Path:
    return work / f"seed-{seed}"


class _Log:
    def __init__(self, seed: int) -> None:
        self.seed, self.t0 = seed, time.time()

    def __call__(self, msg: str) -> None:
        print(f"[seed {self.seed} {time.time() - self.t0:6.0f} s] {msg}", file=sys.stderr, flush=True)


def _train_cfg(cfg: ExperimentConfig, epochs: int, seed: int) -> TrainConfig:
    return TrainConfig(epochs=epochs, lr=cfg.lr, l2=cfg.l2, seed=seed, threads=1, patience=epochs + 1)


def train_general(
    cfg: ExperimentConfig, seed: int, spec: dict, robot: Robot, preset: str | None = None, progress: bool = True
):
    """Step 2 for one robot (``robot_specs`` entry ``spec``): its general policy trained on its own frames
    with the run's recipe and seeds, in ``preset`` (the sensor's, by default). Returns (model, the
    training's result, (train, validation sources))."""
    train, val, k = robot.sources()
    preset = preset or cfg.preset_of(spec["sensor"])
    model = policy_build(spec["sensor"], preset, k, seed=seed * 100 + spec["index"])
    desc = f"[seed {seed}] {spec['name']} local"
    epochs = cfg.epochs_of(spec["sensor"])
    res = train_bc(model, train, val, _train_cfg(cfg, epochs, seed), progress=progress, desc=desc)
    return model, res, (train, val)


def _history(path: Path, d: dict) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(d, indent=1))
    return str(path)


def _done(model: Path, history: Path) -> dict | None:
    """The history of a model an interrupted run of this seed already trained (its history is written
    after the model, so both there means it finished), else None: a seed resumes where it stopped."""
    if model.exists() and history.exists():
        return json.loads(history.read_text())
    return None


def robots_collect(
    cfg: ExperimentConfig,
    root: Path,
    seed: int,
    log: Callable[[str], None],
    sensors: tuple[str, ...] | None = None,
    collect_data: bool = True,
) -> list[dict]:
    """The seed's robots (``robot_specs`` with a :class:`Robot` each, under ``root/robots``; only those of
    ``sensors`` if given), their private demonstrations collected where missing (every sensor captured, so
    that the oracle can pool them; not with ``collect_data`` False: the robots only)."""
    robots = [r for r in robot_specs(cfg, seed) if sensors is None or r["sensor"] in sensors]
    sizes = cfg.frame_sizes()  # every sensor at its preset's input size (the oracle pools every robot's frames)
    for r in robots:
        rc = RobotConfig(
            home=root / "robots" / r["name"],
            sensor=r["sensor"],
            family=r["family"],
            seeds=tuple(r["track_seeds"]),
            frames=cfg.frames // cfg.robot_tracks,  # per track
            preset=cfg.preset_of(r["sensor"]),
            epochs=cfg.epochs_of(r["sensor"]),
            transfer_epochs=cfg.transfer_epochs,
            lr=cfg.lr,
            l2=cfg.l2,
            seed=seed,
            threads=1,
            weighting=cfg.weighting,
        )
        r["robot"] = Robot(rc, log=log)
        if not collect_data:
            continue
        for folder, track in zip(r["robot"].data_folders(), r["track_seeds"], strict=True):
            if not (folder / "meta.json").exists():
                collect(CollectConfig(r["family"], track, rc.frames, sizes=sizes), folder, progress=False)
        where = ", ".join(map(str, r["track_seeds"]))
        log(f"collected {cfg.frames} frames for {r['name']} ({r['family']} track(s) {where})")
    return robots


def cloud_scenes(cfg: ExperimentConfig, root: Path, seed: int) -> tuple[list[str], list[str], list[str]]:
    """The seed's cloud scene database and audit subset under ``root/scenes``, collected where missing:
    (scene folders, audit folders, the family of each audit folder)."""
    scene_folders, audit_folders, audit_family = [], [], []
    share = cfg.scene_weather_share
    sizes = cfg.frame_sizes()  # each sensor's view at its guide's input size
    families = cfg.scene_families_of(seed)
    # family i's first track is 1000 + 10*seed + i (its audit 500 above), as a one-track database always had
    plan = scene_plan(families, cfg.scene_frames, cfg.scene_tracks, share, first_seed=1000 + 10 * seed)
    for spec in plan:
        slug = family_slug(spec.family)
        folder = root / "scenes" / (f"{slug}-{spec.seed}" if spec.weather == "normal" else spec.name)
        if not (folder / "meta.json").exists():
            c = CollectConfig(
                spec.family,
                spec.seed,
                spec.frames,
                # captured labelled only for the label oracle: FIL's fusion and guides never read the labels
                unlabeled=not cfg.label_oracle,
                weather=spec.weather,
                severity=spec.severity,
                sizes=sizes,
                stride=cfg.scene_stride,
            )
            collect(c, folder, progress=False)
        scene_folders.append(str(folder))
    if cfg.audit_frames:
        for spec in scene_plan(families, cfg.audit_frames, cfg.scene_tracks, share, first_seed=1500 + 10 * seed):
            slug = family_slug(spec.family)
            name = f"audit-{slug}-{spec.seed}" if spec.weather == "normal" else f"audit-{spec.name}"
            folder = root / "scenes" / name
            if not (folder / "meta.json").exists():
                c = CollectConfig(
                    spec.family,
                    spec.seed,
                    spec.frames,
                    weather=spec.weather,
                    severity=spec.severity,
                    sizes=sizes,
                    stride=cfg.scene_stride,
                )
                collect(c, folder, progress=False)
            audit_folders.append(str(folder))
            audit_family.append(spec.family)
    return scene_folders, audit_folders, audit_family


def load_manifest(root: Path) -> dict:
    """A seed's manifest (``root/manifest.json``) with its policies' files under ``root``: a manifest names
    them by the absolute paths of the checkout that trained them, so a run read in another checkout (a
    fresh clone, a worktree, CI) finds its own copies, never the first checkout's."""
    root = Path(root).absolute()  # absolute, as written: a job may run from another directory
    man = json.loads((root / "manifest.json").read_text())
    for p in man.get("policies", []):
        for key in ("path", "history"):
            parts = Path(p[key]).parts if p.get(key) else ()
            if root.name in parts:
                last = len(parts) - 1 - parts[::-1].index(root.name)
                p[key] = str(root.joinpath(*parts[last + 1 :]))
    return man


def run_seed(cfg: ExperimentConfig, work: Path, seed: int, keep: Path | None = None) -> dict:
    """Train everything of one seed; return (and write) its manifest. ``keep``: the run's kept-models
    folder, under whose ``partial/`` each step's model files are mirrored as they are made
    (experiments.models.partial_keep), so that a part stopped mid-seed can go on elsewhere."""
    torch.set_num_threads(1)
    root = seed_dir(work, seed)
    manifest_path = root / "manifest.json"
    if manifest_path.exists():
        manifest = load_manifest(root)
        if manifest.get("gate_only") and not cfg.gate_only:  # a gate's seed, now trained in full (reused)
            return _Seed(cfg, root, seed, keep).run(manifest_path)
        if cfg.label_oracle and "rules_by_kind" not in manifest:  # finished before that measurement existed
            manifest = _Seed(cfg, root, seed, keep).backfill_rules(manifest, manifest_path)
        return manifest
    return _Seed(cfg, root, seed, keep).run(manifest_path)


class _Seed:
    """One seed's steps in order, each resumable (a model whose history exists is reused); every trained
    policy is added to ``policies`` and every step's wall time to ``timings``."""

    def __init__(self, cfg: ExperimentConfig, root: Path, seed: int, keep: Path | None = None) -> None:
        self.cfg, self.root, self.seed, self.keep = cfg, root, seed, keep
        self.log = _Log(seed)
        self.cloud = root / "cloud"
        self.cloud.mkdir(parents=True, exist_ok=True)
        self.policies: list[dict] = []
        self.timings: dict[str, float] = {}
        self.robots: list[dict] = []
        self.rules_by_kind: dict | None = None  # every rule's label error by scene kind (label_oracle runs)

    def add(self, method: str, sensor: str, path: Path, robot: str | None = None, **extra: object) -> None:
        self.policies.append(
            {
                "id": f"{method}/{robot or sensor}",
                "method": method,
                "sensor": sensor,
                "robot": robot,
                "path": str(path),
                **extra,
            }
        )

    def mirror(self) -> None:
        """After each step: its model files mirrored under the kept-models folder's ``partial/``."""
        if self.keep is not None:
            n = partial_keep(self.root, self.keep, self.seed)
            if n:
                self.log(f"{n} model file(s) mirrored into {partial_dir(self.keep, self.seed)}")

    def run(self, manifest_path: Path) -> dict:
        cfg = self.cfg
        # 1. private demonstrations: each robot drives its own family's tracks. Frames are captured with every
        # sensor so that the centralized oracle can pool them; each robot itself only ever reads its own sensor.
        t = time.perf_counter()
        self.robots = robots_collect(cfg, self.root, self.seed, self.log)
        self.timings["collect_robots_s"] = time.perf_counter() - t
        t = time.perf_counter()
        self.local()
        self.timings["local_s"] = time.perf_counter() - t
        # 3. the cloud's own scene database: unlabeled multi-sensor scenes, never of the held-out family,
        # plus a small expert-labelled audit subset that only measures label quality
        t = time.perf_counter()
        scene_folders, audit_folders, audit_family = cloud_scenes(cfg, self.root, self.seed)
        self.log(
            f"cloud scenes: {cfg.scene_frames} x {len(cfg.scene_families_of(self.seed))} families over "
            f"{cfg.scene_tracks} "
            f"track(s) each, {cfg.scene_weather_share:.0%} in bad weather; audit {cfg.audit_frames} each"
        )
        self.timings["collect_scenes_s"] = time.perf_counter() - t
        fusion = self.fusion_and_guides(scene_folders, audit_folders, audit_family)
        if not cfg.gate_only:
            self.fedavg()
        self.oracle()
        t = time.perf_counter()
        if not cfg.gate_only:
            self.transfers()
        self.timings["transfer_s"] = time.perf_counter() - t
        if not cfg.keep_data:  # the models and histories stay; the frames are easy to recapture
            for r in self.robots:
                shutil.rmtree(r["robot"].home / "data", ignore_errors=True)
            shutil.rmtree(self.root / "scenes", ignore_errors=True)
        manifest = {
            "seed": self.seed,
            "robots": [{k: v for k, v in r.items() if k != "robot"} for r in self.robots],
            "eval_tracks": eval_track_seeds(cfg, self.seed),
            "scene_families": list(cfg.scene_families_of(self.seed)),
            **({"gate_only": True} if cfg.gate_only else {}),
            **({"rules_by_kind": self.rules_by_kind} if self.rules_by_kind is not None else {}),
            "policies": self.policies,
            "fusion": fusion,
            "timings": self.timings,
        }
        self.timings["train_total_s"] = time.time() - self.log.t0
        manifest_path.write_text(json.dumps(manifest, indent=1))
        self.log(f"trained everything in {time.time() - self.log.t0:.0f} s")
        return manifest

    def backfill_rules(self, manifest: dict, manifest_path: Path) -> dict:
        """Every rule's label error by scene kind for a seed that finished without it: its scenes captured
        again (the same plan and seeds give the same scenes), its uploads read back, the scenes dropped
        again."""
        cfg = self.cfg
        self.robots = robots_collect(cfg, self.root, self.seed, self.log, collect_data=False)
        scene_folders, _, _ = cloud_scenes(cfg, self.root, self.seed)
        uploads = [policy_load(r["robot"].model_path("general")) for r in self.robots]
        # the feature statistics need the robots' own frames, which a finished seed no longer keeps: the
        # rules that read them (ood_*) are left out of a filled-in seed unless the frames are still there
        have = all(f.exists() for r in self.robots for f in r["robot"].data_folders())
        feats = [self.feature_stats(r, m) for r, m in zip(self.robots, uploads, strict=True)] if have else None
        reported = [r["val_mae"] for r in manifest["robots"]]
        by_rule = rules_by_kind(uploads, reported, feats, scene_folders, list(cfg.sensors))
        (self.cloud / "rules-by-kind.json").write_text(json.dumps(by_rule, indent=1))
        if not cfg.keep_data:
            shutil.rmtree(self.root / "scenes", ignore_errors=True)
        manifest["rules_by_kind"] = by_rule
        manifest_path.write_text(json.dumps(manifest, indent=1))
        self.log("every rule's labels scored by scene kind (filled in for a seed that finished before)")
        return manifest

    def local(self) -> None:
        """2. local imitation learning (formulas 1-2): each robot's general policy, on its own sensor only."""
        for r in self.robots:
            robot: Robot = r["robot"]
            path, hist_path = robot.model_path("general"), robot.home / "history" / "general.json"
            done = _done(path, hist_path)
            if done is None:
                model, res, (train, val) = train_general(self.cfg, self.seed, r, robot)
                policy_save(model, path)
                done = {**res.to_dict(), "mean_baseline_mae": mean_baseline_mae(train, val) if val else None}
                _history(hist_path, done)
                self.mirror()
            best = done.get("best_val_mae")
            r["val_mae"] = best if best is not None and np.isfinite(best) else None  # reported with its upload
            self.add("local", r["sensor"], path, r["name"], history=str(hist_path))

    def fusion_and_guides(self, scene_folders: list[str], audit_folders: list[str], audit_family: list[str]) -> dict:
        """4-5. knowledge fusion (formulas 3-4) with each rule, then its guides (formula 5). Only the
        uploaded parameters reach the cloud, read through the strict decoder as the server reads an upload."""
        cfg, cloud = self.cfg, self.cloud
        uploads = [policy_load(r["robot"].model_path("general")) for r in self.robots]
        reported = [r["val_mae"] for r in self.robots]
        # the feature statistics each upload carries (fil.ood), for the rules that score every scene
        feats = None
        if any(rule in SCORED_RULES for rule in cfg.rules):
            feats = [self.feature_stats(r, m) for r, m in zip(self.robots, uploads, strict=True)]
        scenes = ShardDataset(scene_folders, list(cfg.sensors), require_labels=False)
        audit = ShardDataset(audit_folders, list(cfg.sensors)) if audit_folders else None
        fusion: dict[str, dict] = {}
        for rule in () if cfg.gate_only else cfg.rules:
            t = time.perf_counter()
            stats_path = cloud / f"fusion-{rule}.json"
            guide_files = [
                (cloud / f"guide-{rule}-{s}.safetensors", cloud / f"guide-{rule}-{s}.json") for s in cfg.sensors
            ]
            if stats_path.exists() and all(_done(m, h) is not None for m, h in guide_files):
                fusion[rule] = json.loads(stats_path.read_text())  # labelled and guided before an interruption
                for sensor, (m, h) in zip(cfg.sensors, guide_files, strict=True):
                    self.add(f"guide-{rule}", sensor, m, history=str(h))
                self.log(f"fusion {rule}: reused from an interrupted run of this seed")
                continue
            labels, stats = self.label(uploads, (reported, feats), scenes, audit, audit_family, rule, t)
            fusion[rule] = stats
            stats_path.write_text(json.dumps(stats, indent=1))
            self.log(
                f"fusion {rule}: {len(labels)} scenes labelled, spread mean {stats['spread_mean']:.3f}"
                + (f", fused labels vs expert (audit) MAE {stats['audit_fused_mae']:.4f}" if audit else "")
            )
            if cfg.label_oracle:
                stats["by_scene_kind"] = label_error_by_kind(scene_folders, labels)
                stats_path.write_text(json.dumps(stats, indent=1))
                self.log(f"fusion {rule}: labels' error by scene kind {stats['by_scene_kind']}")
            for sensor in cfg.sensors:
                self.guide(rule, sensor, scene_folders, labels, audit)
            self.log(f"guides ({rule}) trained for {', '.join(cfg.sensors)}")
        if cfg.label_oracle:  # the same scenes, the same training, the expert's labels: perfect fusion
            path = cloud / "rules-by-kind.json"
            if not path.exists():  # every rule's labels of the same scenes, by scene kind (a measurement)
                feats = feats or [self.feature_stats(r, m) for r, m in zip(self.robots, uploads, strict=True)]
                by_rule = rules_by_kind(uploads, reported, feats, scene_folders, list(cfg.sensors))
                path.write_text(json.dumps(by_rule, indent=1))
            self.rules_by_kind = json.loads(path.read_text())
            expert = ShardDataset(scene_folders, ["segmentation"]).all().labels().astype(np.float32)
            for sensor in cfg.sensors:
                self.guide(LABEL_ORACLE, sensor, scene_folders, expert, audit)
            self.log(f"label oracles trained for {', '.join(cfg.sensors)}")
        return fusion

    @staticmethod
    def feature_stats(robot: dict, model) -> FeatureStats:
        """A robot's feature statistics as its upload carries them: kept from its training, else computed
        on its own frames (a model reused from an earlier run)."""
        path = robot["robot"].feature_stats_path("general")
        if path.exists():
            return FeatureStats.from_json(json.loads(path.read_text()), model)
        return robot["robot"].feature_stats(model)

    def label(self, uploads, known, scenes, audit, audit_family, rule: str, t0: float):
        """The fused labels of every scene with ``rule``, and the label statistics (``label_s``: the time since
        ``t0`` to the labels, the audit not counted; then the audit). ``known``: what the cloud knows of each
        upload, (its reported validation error, its feature statistics or None)."""
        reported, feats = known
        parts = list(fusion_label_batches(uploads, scenes.all().batches(LABEL_BATCH), rule, reported, feats))
        labels = np.concatenate([fb.labels for fb in parts]).astype(np.float32)
        summary = label_summary(labels, np.concatenate([fb.spread for fb in parts]))
        stats = {
            "scenes": len(labels),
            "label_std": summary["label"]["std"],
            "spread_mean": summary["spread"]["mean"],
            "spread_p95": summary["spread"]["p95"],
            "label_s": time.perf_counter() - t0,
        }
        if audit is not None:  # label quality per model and per scene family: who knows which scenes
            fam = np.array(audit_family)[audit.folder_of_row[audit.all().rows]]
            a = fusion_audit(uploads, audit.all().batches(LABEL_BATCH), rule, reported, groups=fam, stats=feats)
            names = [r["name"] for r in self.robots]
            stats["audit_fused_mae"] = a["fused_mae"]
            stats["audit_model_mae"] = dict(zip(names, a["model_mae"], strict=True))
            stats["audit_by_family"] = {
                family: {
                    "fused_mae": a["by_group"][family]["fused_mae"],
                    "model_mae": dict(zip(names, a["by_group"][family]["model_mae"], strict=True)),
                }
                for family in self.cfg.scene_families
                if family in a["by_group"]
            }
        return labels, stats

    def guide(self, rule: str, sensor: str, scene_folders: list[str], labels: np.ndarray, audit) -> None:
        """5. one guide per sensor type, with the function the cloud's guide task calls (``rule`` names the
        labels: a fusion rule's, or LABEL_ORACLE's, the expert's own)."""
        t = time.perf_counter()
        path, hist_path = self.cloud / f"guide-{rule}-{sensor}.safetensors", self.cloud / f"guide-{rule}-{sensor}.json"
        method = LABEL_ORACLE if rule == LABEL_ORACLE else f"guide-{rule}"
        if _done(path, hist_path) is not None:
            self.add(method, sensor, path, history=str(hist_path))
            return
        e = self.cfg.guide_epochs
        gcfg = TrainConfig(epochs=e, lr=self.cfg.lr, l2=self.cfg.l2, seed=self.seed, threads=1, patience=e + 1)
        n = self.cfg.guide_obstacle_repeat
        repeats = obstacle_repeats(scene_folders, n) if n > 1 else None
        preset = self.cfg.preset_of(sensor)
        model, res = guide_train(scene_folders, labels, sensor, preset, gcfg, progress=True, repeats=repeats)
        policy_save(model, path)
        extra = {}
        if audit is not None:
            extra["audit_mae"] = evaluate_errors(model, DatasetSource(audit.all(), sensor))[0]
        hist = _history(hist_path, {**res.to_dict(), **extra})
        self.mirror()
        self.add(method, sensor, path, history=hist)
        self.timings[f"guide_{rule}_{sensor}_s"] = time.perf_counter() - t

    def fedavg(self) -> None:
        """6. FedAvg among the robots of each sensor type (the same epochs as local training)."""
        cfg = self.cfg
        for sensor in cfg.sensors:
            t = time.perf_counter()
            path, hist_path = self.cloud / f"fedavg-{sensor}.safetensors", self.cloud / f"fedavg-{sensor}.json"
            if _done(path, hist_path) is not None:
                self.add("fedavg", sensor, path, history=str(hist_path))
                continue
            sources = [r["robot"].sources() for r in self.robots if r["sensor"] == sensor]
            clients = [(train, val) for train, val, _ in sources]
            model, res = fedavg_train(
                sensor,
                clients,
                cfg.epochs_of(sensor) // cfg.fedavg_local_epochs,
                cfg.fedavg_local_epochs,
                _train_cfg(cfg, cfg.epochs_of(sensor), self.seed),
                preset=cfg.preset_of(sensor),
                num_classes=sources[0][2],
                desc=f"[seed {self.seed}] fedavg {sensor}",
            )
            policy_save(model, path)
            self.add("fedavg", sensor, path, history=_history(hist_path, res.to_dict()))
            self.mirror()
            self.timings[f"fedavg_{sensor}_s"] = time.perf_counter() - t

    def oracle(self) -> None:
        """7. the centralized oracle: every robot's raw frames and expert labels pooled, seen by this sensor
        (the privacy-violating upper bound; a real fleet could not even do this, since each robot has one
        sensor)."""
        cfg = self.cfg
        folders = [f for r in self.robots for f in r["robot"].data_folders()]
        for sensor in cfg.sensors:
            t = time.perf_counter()
            path, hist_path = self.cloud / f"oracle-{sensor}.safetensors", self.cloud / f"oracle-{sensor}.json"
            if _done(path, hist_path) is not None:
                self.add("oracle", sensor, path, history=str(hist_path))
                continue
            pooled = ShardDataset(folders, [sensor])
            tr, va = pooled.split(0.2, seed=self.seed)
            model = policy_build(sensor, cfg.preset_of(sensor), pooled.num_classes, seed=self.seed * 100 + 99)
            res = train_bc(
                model,
                DatasetSource(tr, sensor),
                DatasetSource(va, sensor),
                _train_cfg(cfg, cfg.oracle_epochs, self.seed),
                desc=f"[seed {self.seed}] oracle {sensor}",
            )
            policy_save(model, path)
            self.add("oracle", sensor, path, history=_history(hist_path, res.to_dict()))
            self.mirror()
            self.timings[f"oracle_{sensor}_s"] = time.perf_counter() - t

    def transfers(self) -> None:
        """8. layer transfer: each robot fine-tunes the guide of its sensor on its own data."""
        for r in self.robots:
            robot = r["robot"]
            train, val, _ = robot.sources()
            for name in self.cfg.transfers:
                path = robot.model_path(f"transferred-{name}")
                hist_path = robot.home / "history" / f"transfer-{name}.json"
                if _done(path, hist_path) is None:
                    rule, layers = TRANSFER_NAMES[name]
                    guide = policy_load(
                        self.cloud / f"guide-{rule}-{r['sensor']}.safetensors", expected_sensor=r["sensor"]
                    )
                    model, res = transfer(
                        guide,
                        train,
                        val,
                        _train_cfg(self.cfg, self.cfg.transfer_epochs, self.seed),
                        layers=layers,
                        progress=False,
                    )
                    policy_save(model, path)
                    _history(hist_path, res.to_dict())
                    self.mirror()
                self.add(f"fil-{name}", r["sensor"], path, r["name"], history=str(hist_path))
            self.log(f"{r['name']}: transferred from the guides ({', '.join(self.cfg.transfers)})")
