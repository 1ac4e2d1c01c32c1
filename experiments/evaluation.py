"""Closed-loop evaluation jobs: one policy file, one weather, the seed's unseen tracks.

A job reads its policy through the strict decoder (``fil.runtime.policy_load``) and drives it with
``sim.evaluate.evaluate_policy``; its result, with every challenge's outcome, is written to
``evals/<key>.json`` (``evals-validation/`` for the validation split) so that a rerun reuses it. Every
policy of a seed drives the same tracks, starts and weather seeds, so every comparison is paired; the two
reference rows (the expert, and ``straight``, which never steers) bound each table from both sides.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from experiments.config import ExperimentConfig

TABLE1_ONLY = ("guide-median", "guide-mean", "guide-sensor_median", "guide-error_weighted")  # Table 1 only
REFERENCES = ("expert", "straight")  # the ceiling and the floor; they see no sensor, so one row serves all
EVAL_DIRS = {"test": "evals", "validation": "evals-validation"}
OWN_FAMILY = "own-family"  # the method of a local policy driven on unseen tracks of its robot's own family
OWN_DIR = "evals-own"


@dataclass(frozen=True)
class EvalJob:
    seed: int
    policy_id: str  # "<method>/<robot or sensor>", or "expert/<sensor>"
    method: str
    sensor: str
    robot: str | None
    path: str | None  # None for the expert
    weather: str
    severity: float
    family: str
    tracks: tuple[int, ...]
    track_length: float
    starts: int
    out: str
    worlds: tuple[tuple[str, int], ...] = ()  # (family, track seed) of drawn worlds; then family only names them

    @property
    def key(self) -> str:
        return f"seed {self.seed} {self.policy_id} {self.weather}"


def eval_jobs(cfg: ExperimentConfig, manifest: dict, root: Path, split: str = "test") -> list[EvalJob]:
    family = cfg.eval_family(split)
    worlds = cfg.eval_worlds(split, manifest["seed"])
    tracks = tuple(s for _, s in worlds) if worlds else tuple(manifest["eval_tracks"])
    keep = {r["name"] for r in manifest["robots"] if r["index"] < cfg.eval_robots}
    rows = [p for p in manifest["policies"] if p["robot"] is None or p["robot"] in keep]
    # the references drive first: they are cheap and fix the challenge list every other policy must match
    rows = [
        *({"id": f"{m}/all", "method": m, "sensor": "all", "robot": None, "path": None} for m in REFERENCES),
        *rows,
    ]
    jobs = []
    for p in rows:
        for weather in cfg.weathers:
            if weather != "normal" and p["method"] in TABLE1_ONLY:
                continue
            out = root / EVAL_DIRS[split] / f"{p['id'].replace('/', '_')}-{weather}.json"
            jobs.append(
                EvalJob(
                    manifest["seed"],
                    p["id"],
                    p["method"],
                    p["sensor"],
                    p["robot"],
                    p["path"],
                    weather,
                    0.0 if weather == "normal" else cfg.severity,
                    family,
                    tracks,
                    cfg.eval_track_length,
                    cfg.eval_starts,
                    str(out),
                    worlds,
                )
            )
    if cfg.own_family:  # each local policy at home: unseen tracks of its own family, normal weather
        home = {r["name"]: r["family"] for r in manifest["robots"]}
        tracks = own_track_seeds(cfg.eval_tracks, manifest["seed"])
        for p in rows:
            if p["method"] != "local":
                continue
            pid = f"{OWN_FAMILY}/{p['robot']}"
            out = root / OWN_DIR / f"{pid.replace('/', '_')}.json"
            job = EvalJob(
                manifest["seed"],
                pid,
                OWN_FAMILY,
                p["sensor"],
                p["robot"],
                p["path"],
                "normal",
                0.0,
                home[p["robot"]],
                tracks,
                cfg.eval_track_length,
                cfg.eval_starts,
                str(out),
            )
            jobs.append(job)
    return jobs


def own_track_seeds(tracks: int, seed: int) -> tuple[int, ...]:
    """Unseen tracks of a robot's own family: clear of its demonstrations (experiments.pipeline.robot_tracks)
    and of the cloud's scenes."""
    return tuple(3000 + 10 * seed + j for j in range(tracks))


def run_eval(job: EvalJob) -> dict:
    from fil.runtime import SteeringPolicy, policy_load  # noqa: PLC0415 (a fresh worker process)
    from sim.evaluate import EXPERT, evaluate_worlds  # noqa: PLC0415
    from sim.policies import builtin_policy  # noqa: PLC0415

    out = Path(job.out)
    if out.exists():
        return json.loads(out.read_text())
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    if job.method == "expert":
        policy = EXPERT
    elif job.method == "straight":
        policy = builtin_policy("straight")
    else:
        policy = SteeringPolicy(policy_load(job.path), name=job.policy_id)
    worlds = list(job.worlds) or [(job.family, t) for t in job.tracks]
    res = evaluate_worlds(
        policy,
        worlds,
        job.weather,
        job.severity,
        job.starts,
        track_length=job.track_length,
        name=job.policy_id,
        family=job.family,
    ).to_dict()
    row = {
        "seed": job.seed,
        "policy_id": job.policy_id,
        "method": job.method,
        "sensor": job.sensor,
        "robot": job.robot,
        "weather": job.weather,
        "family": job.family,
        "wall_s": time.perf_counter() - t0,
        **{
            k: res[k]
            for k in (
                "hit_obstacle_pct",
                "missed_turns_pct",
                "straight_mistakes_pct",
                "error_rate_pct",
                "counts",
                "challenges",
                "route_completion",
                "collisions_per_km",
                "lane_departures_per_km",
                "km",
                "offline_steering_mae",
                "outcomes",
            )
        },
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(row, indent=1))
    return row
