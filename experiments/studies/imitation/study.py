"""The imitation study: which recipe makes a robot's own policy competent, chosen on the validation family.

"Training alone" is only a fair baseline if the robot's own policy is as good as honest effort makes it.
This study trains each robot's general policy under several named recipes (how many of its family's
tracks it demonstrates on, how many frames, epochs, loss weighting) and drives every policy on the same
challenges: unseen tracks of the VALIDATION family (never the test family) and unseen tracks of the
robot's OWN family. Each recipe is compared with the first (the paper run's robots) by paired
differences with the experiment's hierarchical bootstrap and per-seed t intervals
(:mod:`experiments.paired`), overall and per challenge kind.

Everything lands in ``OUT/work/seed-<s>/`` (data, models, histories, evaluations) and is reused by a
rerun, so the study runs in parts; ``OUT/report.md``, ``results.json`` and ``imitation.png`` cover every
finished seed.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from experiments.config import DEFAULT_ROBOTS, SIZES
from experiments.evaluation import EvalJob, own_track_seeds, run_eval
from experiments.kit import run_log
from experiments.paired import compare
from experiments.pipeline import robot_tracks
from experiments.run import parts_wall, record_part
from sim.track import CHALLENGE_KINDS

KINDS = CHALLENGE_KINDS


@dataclass(frozen=True)
class Recipe:
    tracks: int  # of the robot's own family, each demonstrated with frames // tracks frames
    frames: int
    epochs: int
    weighting: str = "none"
    preset: str | None = None  # the policy's preset; None: the study's (``fast``)

    def image_size(self, default_preset: str) -> int:
        """The frames' height and width: the preset's input size (demonstrations are collected at it)."""
        from fil.presets import preset_get  # noqa: PLC0415

        return preset_get(self.preset or default_preset).image_size

    @property
    def label(self) -> str:
        w = "" if self.weighting == "none" else f", {self.weighting}-weighted"
        p = "" if self.preset is None else f", preset `{self.preset}`"
        return f"{self.frames:,} frames over {self.tracks} track(s), {self.epochs} epochs{w}{p}"


RECIPES: dict[str, Recipe] = {
    "one-track": Recipe(tracks=1, frames=2000, epochs=30),  # the full experiment's robots until 2026-12-16
    "six-tracks": Recipe(tracks=6, frames=12000, epochs=10),
    "six-tracks-steer": Recipe(tracks=6, frames=12000, epochs=10, weighting="steer"),
    "twelve-tracks": Recipe(tracks=12, frames=24000, epochs=6),
    # added 2026-12-17 for rgb's obstacles: the net's width, and the resolution its stem throws away
    "twelve-tracks-wide": Recipe(tracks=12, frames=24000, epochs=6, preset="wide"),
    "twelve-tracks-fine": Recipe(tracks=12, frames=24000, epochs=6, preset="fine"),
    # added 2026-12-17: the input size (``fine96`` is ``fine`` on 96x96 frames, collected at that size)
    "twelve-tracks-fine96": Recipe(tracks=12, frames=24000, epochs=6, preset="fine96"),
}
SMOKE_RECIPES = {
    "one-track": Recipe(tracks=1, frames=400, epochs=1),  # two episodes: one of them validates
    "two-tracks-steer": Recipe(tracks=2, frames=800, epochs=1, weighting="steer"),
    "two-tracks-fine": Recipe(tracks=2, frames=800, epochs=1, preset="fine"),
    "two-tracks-fine96": Recipe(tracks=2, frames=800, epochs=1, preset="fine96"),
}


@dataclass(frozen=True)
class StudyConfig:
    seeds: tuple[int, ...] = (1, 2, 3, 4)
    recipes: tuple[str, ...] = ("one-track", "six-tracks", "six-tracks-steer")
    robots: tuple[tuple[str, str], ...] = DEFAULT_ROBOTS
    family: str = SIZES["full"].validation  # the study drives only here and in the robots' own families
    eval_tracks: int = 2
    eval_track_length: float = 900.0
    eval_starts: int = 3
    preset: str = "fast"
    lr: float = 1e-3
    l2: float = 1e-5
    smoke: bool = False

    def recipe(self, name: str) -> Recipe:
        table = SMOKE_RECIPES if self.smoke else RECIPES
        if name not in table:
            raise ValueError(f"unknown recipe {name!r}; valid: {', '.join(table)}")
        return table[name]

    def __post_init__(self) -> None:
        if not self.recipes:
            raise ValueError("give at least one recipe")
        for name in self.recipes:
            self.recipe(name)
        if not self.robots:
            raise ValueError("give at least one robot (sensor)")
        if self.family == SIZES["full"].heldout:
            raise ValueError("the imitation study chooses recipes: it must not drive in the test family")


def own_eval_tracks(cfg: StudyConfig, seed: int) -> list[int]:
    return list(own_track_seeds(cfg.eval_tracks, seed))


def val_eval_tracks(cfg: StudyConfig, seed: int) -> list[int]:
    return [100 + 10 * seed + j for j in range(cfg.eval_tracks)]


say = run_log("studies.imitation")


def _log(seed: int, msg: str) -> None:
    say(f"seed {seed}: {msg}")


def train_robot(cfg: StudyConfig, root: Path, seed: int, sensor: str, family: str, index: int) -> list[dict]:
    """Collect (once per track) and train one robot under every recipe; return the policies' rows."""
    from fil.dataset import ShardDataset  # noqa: PLC0415 (a fresh worker process)
    from fil.policy import policy_build  # noqa: PLC0415
    from fil.presets import FRAME_SIZE  # noqa: PLC0415
    from fil.runtime import policy_save  # noqa: PLC0415
    from fil.sources import DatasetSource  # noqa: PLC0415
    from fil.train import TrainConfig, mean_baseline_mae, train_bc  # noqa: PLC0415
    from sim.camera import CameraConfig  # noqa: PLC0415
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    torch.set_num_threads(1)
    out = []
    for name in cfg.recipes:
        r = cfg.recipe(name)
        path = root / name / f"{sensor}.safetensors"
        hist_path = path.with_suffix(".json")
        per_track = r.frames // r.tracks
        size = r.image_size(cfg.preset)
        px = "" if size == FRAME_SIZE else f"-{size}px"  # 64x64 folders keep their names of earlier runs
        folders = [root / "data" / f"{family}-{t}-{per_track}{px}" for t in robot_tracks(seed, index, r.tracks)]
        if not hist_path.exists():  # a trained recipe needs no frames (its evaluations drive the model)
            t0 = time.perf_counter()
            for folder, track in zip(folders, robot_tracks(seed, index, r.tracks), strict=True):
                if not (folder / "meta.json").exists():
                    camera = CameraConfig(width=size, height=size)
                    collect(CollectConfig(family, track, per_track, sensors=(sensor,)), folder, camera, progress=False)
            collect_s = time.perf_counter() - t0
            ds = ShardDataset(folders, [sensor])
            train, val = ds.split(0.2, seed=seed)
            tr, va = DatasetSource(train, sensor), DatasetSource(val, sensor)
            model = policy_build(sensor, r.preset or cfg.preset, ds.num_classes, seed=seed * 100 + index)
            tc = TrainConfig(
                epochs=r.epochs,
                lr=cfg.lr,
                l2=cfg.l2,
                seed=seed,
                threads=1,
                patience=r.epochs + 1,
                weighting=r.weighting,
            )
            res = train_bc(model, tr, va, tc, progress=False)
            path.parent.mkdir(parents=True, exist_ok=True)
            policy_save(model, path)
            hist = {
                **res.to_dict(),
                "mean_baseline_mae": mean_baseline_mae(tr, va),
                "recipe": asdict(r),
                "collect_s": collect_s,
                "frames": len(ds),
            }
            hist_path.write_text(json.dumps(hist, indent=1))
            _log(seed, f"{sensor} {name}: {len(ds)} frames, val MAE {res.best_val_mae:.4f}, {res.wall_s:.0f} s")
        out.append({"recipe": name, "sensor": sensor, "family": family, "path": str(path), "history": str(hist_path)})
    return out


def _jobs(cfg: StudyConfig, root: Path, seed: int, policies: list[dict]) -> list[EvalJob]:
    jobs = []
    families = {s: f for s, f in cfg.robots}
    for where, family, tracks in (("validation", cfg.family, val_eval_tracks(cfg, seed)),):
        for ref in ("expert", "straight"):
            jobs.append(_job(cfg, root, seed, f"{ref}/all", ref, "all", None, None, family, tracks, where))
        for p in policies:
            jobs.append(
                _job(
                    cfg,
                    root,
                    seed,
                    f"{p['recipe']}/{p['sensor']}",
                    p["recipe"],
                    p["sensor"],
                    p["sensor"],
                    p["path"],
                    family,
                    tracks,
                    where,
                )
            )
    for sensor, family in families.items():  # own family: the references drive each family once
        tracks = own_eval_tracks(cfg, seed)
        where = f"own-{sensor}"
        for ref in ("expert", "straight"):
            jobs.append(_job(cfg, root, seed, f"{ref}/all", ref, "all", None, None, family, tracks, where))
        for p in policies:
            if p["sensor"] == sensor:
                jobs.append(
                    _job(
                        cfg,
                        root,
                        seed,
                        f"{p['recipe']}/{sensor}",
                        p["recipe"],
                        sensor,
                        sensor,
                        p["path"],
                        family,
                        tracks,
                        where,
                    )
                )
    return jobs


def _job(cfg, root, seed, pid, method, sensor, robot, path, family, tracks, where) -> EvalJob:
    out = root / "evals" / where / f"{pid.replace('/', '_')}.json"
    return EvalJob(
        seed,
        pid,
        method,
        sensor,
        robot,
        path,
        "normal",
        0.0,
        family,
        tuple(tracks),
        cfg.eval_track_length,
        cfg.eval_starts,
        str(out),
    )


def run_study(cfg: StudyConfig, out: Path, workers: int = 2) -> dict:
    work = out / "work"
    (work).mkdir(parents=True, exist_ok=True)
    (work / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    ctx = multiprocessing.get_context("spawn")
    t0 = time.time()
    part = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "seeds": list(cfg.seeds), "recipes": list(cfg.recipes)}
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        trains = {
            (seed, sensor): pool.submit(train_robot, cfg, work / f"seed-{seed}", seed, sensor, family, 0)
            for seed in cfg.seeds
            for sensor, family in cfg.robots
        }
        evals = []
        for seed in cfg.seeds:
            policies = [p for sensor, _ in cfg.robots for p in trains[(seed, sensor)].result()]
            for job in _jobs(cfg, work / f"seed-{seed}", seed, policies):
                evals.append((job, pool.submit(run_eval, job)))
            _log(seed, f"trained {len(policies)} policies; {len(evals)} evaluations queued so far")
        rows = []
        for i, (job, fut) in enumerate(evals, 1):
            row = fut.result()
            where = Path(job.out).parent.name
            rows.append({**row, "where": where})
            if i % 10 == 0 or i == len(evals):
                say(f"evaluation {i}/{len(evals)}, {time.time() - t0:.0f} s")
    record_part(work, {**part, "wall_s": time.time() - t0})
    return analyse(cfg, work, rows, *parts_wall(work))


def _rows(rows: list[dict], where: str) -> list[dict]:
    return [r for r in rows if r["where"] == where]


def _cells(cfg: StudyConfig, rows: list[dict], wheres: list[str]) -> list[dict]:
    """Each recipe's (and the references') mean figures per place and sensor."""
    cells: list[dict] = []
    for where in wheres:
        sub = _rows(rows, where)
        for sensor, _ in cfg.robots:
            if where.startswith("own-") and where != f"own-{sensor}":
                continue
            for name in (*cfg.recipes, "expert", "straight"):
                sel = [r for r in sub if r["method"] == name and (r["sensor"] in (sensor, "all"))]
                if not sel:
                    continue
                c = {"where": where, "sensor": sensor, "recipe": name, "seeds": len(sel)}
                for metric in ("error_rate_pct", "hit_obstacle_pct", "missed_turns_pct", "straight_mistakes_pct"):
                    v = np.array([r[metric] for r in sel if r[metric] is not None], dtype=float)
                    c[metric] = float(v.mean()) if len(v) else None
                cells.append(c)
    return cells


def _comparisons(cfg: StudyConfig, rows: list[dict], wheres: list[str], base: str) -> list[dict]:
    """Each recipe against the baseline, paired, per place, sensor and challenge kind."""
    comparisons = []
    for where in wheres:
        sub = _rows(rows, where)
        for sensor, _ in cfg.robots:
            if where.startswith("own-") and where != f"own-{sensor}":
                continue
            for name in cfg.recipes[1:]:
                for kind in (None, *KINDS):
                    label = f"{sensor}, {where}: {name} vs {base}" + (f" ({kind}s)" if kind else "")
                    try:
                        comparisons.append(
                            {**compare(sub, name, base, sensor, ("normal",), label, kind), "where": where}
                        )
                    except ValueError as e:  # a kind the family lacks, or too few seeds
                        comparisons.append(
                            {
                                "name": label,
                                "where": where,
                                "sensor": sensor,
                                "arm": name,
                                "kind": kind,
                                "error": str(e),
                            }
                        )
    return comparisons


def _histories(cfg: StudyConfig, work: Path) -> dict:
    """Each recipe's training record per sensor and seed."""
    histories = {}
    for seed in cfg.seeds:
        for name in cfg.recipes:
            for sensor, _ in cfg.robots:
                h = json.loads((work / f"seed-{seed}" / name / f"{sensor}.json").read_text())
                histories.setdefault(name, {}).setdefault(sensor, []).append(
                    {
                        "seed": seed,
                        "best_val_mae": h["best_val_mae"],
                        "mean_baseline_mae": h["mean_baseline_mae"],
                        "train_s": h["wall_s"],
                        "collect_s": h["collect_s"],
                        "frames": h["frames"],
                    }
                )
    return histories


def analyse(cfg: StudyConfig, work: Path, rows: list[dict], wall_s: float, parts: list[dict] | None = None) -> dict:
    """The study's cells and comparisons; ``wall_s``: this machine's time over every part run into ``work``
    (``parts.json``, one entry a part: a recipe's earlier part counts too)."""
    base = cfg.recipes[0]
    wheres = ["validation", *(f"own-{s}" for s, _ in cfg.robots)]
    cells = _cells(cfg, rows, wheres)
    comparisons = _comparisons(cfg, rows, wheres, base)
    histories = _histories(cfg, work)
    return {
        "config": asdict(cfg),
        "recipes": {n: {**asdict(cfg.recipe(n)), "label": cfg.recipe(n).label} for n in cfg.recipes},
        "baseline": base,
        "cells": cells,
        "comparisons": comparisons,
        "histories": histories,
        "wall_s": wall_s,
        "parts": parts or [],
    }
