"""The weather check: can each sensor see through each weather at all? Measured on the validation family.

A Table 2 cell compares policies that never saw a weather with policies that learned of it through the
cloud. That comparison means something only where the weather leaves the sensor something to steer by.
This study trains, for every weather at the experiment's severity, one policy per sensor ON that
weather's own data (demonstrations over several tracks of the VALIDATION family, never the test family),
and drives it in that weather on unseen tracks of the same family. A sensor-weather cell whose own-data
policy fails at most ``threshold_pct`` of challenges (averaged over seeds) is informative; a cell that even
such a policy cannot clear measures the weather model, not FIL, and is named uninformative with its error.
``normal`` is the control row: the same recipe in clear weather.

Everything lands in ``OUT/work/seed-<s>/<weather>/`` (data, models, histories, evaluations) and is reused by
a rerun, so the study runs in parts; ``OUT/report.md``, ``results.json`` and ``weather.png`` cover every
finished seed.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from experiments.config import SIZES
from experiments.evaluation import EvalJob, run_eval
from experiments.kit import run_log
from sim.sensors import SENSORS
from sim.track import CHALLENGE_KINDS
from sim.weather import WEATHERS, conditions

KINDS = CHALLENGE_KINDS


@dataclass(frozen=True)
class WeatherCheckConfig:
    seeds: tuple[int, ...] = (1, 2)
    weathers: tuple[str, ...] = WEATHERS
    severity: float = SIZES["full"].severity
    family: str = SIZES["full"].validation
    sensors: tuple[str, ...] = SENSORS
    train_tracks: int = 4
    frames: int = 8000
    epochs: int = 8
    eval_tracks: int = 2
    eval_track_length: float = 900.0
    eval_starts: int = 3
    preset: str = "fast"
    lr: float = 1e-3
    l2: float = 1e-5
    threshold_pct: float = 25.0

    def __post_init__(self) -> None:
        if self.family == SIZES["full"].heldout:
            raise ValueError("the weather check makes a design choice: it must not drive in the test family")
        for w in self.weathers:
            conditions(w, self.severity)
        if not self.seeds or not self.weathers or not self.sensors:
            raise ValueError("give at least one seed, weather and sensor")
        if self.frames < 2 * self.train_tracks:
            raise ValueError("give at least two frames per training track")

    def train_track_seeds(self, seed: int) -> list[int]:
        return [6000 + 10 * seed + j for j in range(self.train_tracks)]  # clear of every other track seed

    def eval_track_seeds(self, seed: int) -> list[int]:
        return [100 + 10 * seed + j for j in range(self.eval_tracks)]  # the validation split's tracks

    def severity_of(self, weather: str) -> float:
        return 0.0 if weather == "normal" else self.severity


_log = run_log("studies.weather")


def collect_weather(cfg: WeatherCheckConfig, root: Path, seed: int, weather: str) -> list[str]:
    """Demonstrations in ``weather`` over the seed's training tracks, every sensor from one render."""
    from sim.collect import CollectConfig, collect  # noqa: PLC0415 (a fresh worker process)

    per_track = cfg.frames // cfg.train_tracks
    folders = []
    for track in cfg.train_track_seeds(seed):
        folder = root / "data" / f"{cfg.family}-{track}-{per_track}"
        if not (folder / "meta.json").exists():
            cc = CollectConfig(
                cfg.family, track, per_track, cfg.sensors, weather=weather, severity=cfg.severity_of(weather)
            )
            collect(cc, folder, progress=False)
        folders.append(str(folder))
    return folders


def train_weather(cfg: WeatherCheckConfig, root: Path, seed: int, sensor: str, folders: list[str]) -> str:
    """One policy of ``sensor`` on the weather's own data; its history next to it. Returns its path."""
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.policy import policy_build  # noqa: PLC0415
    from fil.runtime import policy_save  # noqa: PLC0415
    from fil.sources import DatasetSource  # noqa: PLC0415
    from fil.train import TrainConfig, mean_baseline_mae, train_bc  # noqa: PLC0415

    path = root / "models" / f"{sensor}.safetensors"
    hist_path = path.with_suffix(".json")
    if hist_path.exists():
        return str(path)
    torch.set_num_threads(1)
    ds = ShardDataset([Path(f) for f in folders], [sensor])
    train, val = ds.split(0.2, seed=seed)
    tr, va = DatasetSource(train, sensor), DatasetSource(val, sensor)
    model = policy_build(sensor, cfg.preset, ds.num_classes, seed=seed * 100 + SENSORS.index(sensor))
    tc = TrainConfig(epochs=cfg.epochs, lr=cfg.lr, l2=cfg.l2, seed=seed, threads=1, patience=cfg.epochs + 1)
    res = train_bc(model, tr, va, tc, progress=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    policy_save(model, path)
    hist = {**res.to_dict(), "mean_baseline_mae": mean_baseline_mae(tr, va), "frames": len(ds)}
    hist_path.write_text(json.dumps(hist, indent=1))
    _log(f"seed {seed} {root.name} {sensor}: {len(ds)} frames, val MAE {res.best_val_mae:.4f} ({res.wall_s:.0f} s)")
    return str(path)


def _job(cfg: WeatherCheckConfig, root: Path, seed: int, weather: str, method: str, sensor: str, path) -> EvalJob:
    return EvalJob(
        seed,
        f"{method}/{sensor}",
        method,
        sensor,
        None if path is None else sensor,
        path,
        weather,
        cfg.severity_of(weather),
        cfg.family,
        tuple(cfg.eval_track_seeds(seed)),
        cfg.eval_track_length,
        cfg.eval_starts,
        str(root / "evals" / f"{method}_{sensor}.json"),
    )


def run_check(cfg: WeatherCheckConfig, out: Path, workers: int = 2) -> dict:
    work = out / "work"
    work.mkdir(parents=True, exist_ok=True)
    (work / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    ctx = multiprocessing.get_context("spawn")
    t0 = time.time()
    cells = [(s, w) for s in cfg.seeds for w in cfg.weathers]
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        evals: list[Future] = []
        for s, w in cells:  # the references first: cheap, and they fix the challenge lists
            root = work / f"seed-{s}" / w
            for ref in ("expert", "straight"):
                evals.append(pool.submit(run_eval, _job(cfg, root, s, w, ref, "all", None)))
        collects = {(s, w): pool.submit(collect_weather, cfg, work / f"seed-{s}" / w, s, w) for s, w in cells}
        trains = {}
        for s, w in cells:
            folders = collects[(s, w)].result()
            for sensor in cfg.sensors:
                trains[(s, w, sensor)] = pool.submit(train_weather, cfg, work / f"seed-{s}" / w, s, sensor, folders)
        for (s, w, sensor), fut in trains.items():
            job = _job(cfg, work / f"seed-{s}" / w, s, w, "own-weather", sensor, fut.result())
            evals.append(pool.submit(run_eval, job))
        rows = []
        for i, fut in enumerate(evals, 1):
            rows.append(fut.result())
            if i % 10 == 0 or i == len(evals):
                _log(f"evaluation {i}/{len(evals)}, {time.time() - t0:.0f} s")
    return analyse(cfg, work, rows, time.time() - t0)


def analyse(cfg: WeatherCheckConfig, work: Path, rows: list[dict], wall_s: float) -> dict:
    cells = []
    for w in cfg.weathers:
        floor = [r["error_rate_pct"] for r in rows if r["weather"] == w and r["method"] == "straight"]
        expert = [r["error_rate_pct"] for r in rows if r["weather"] == w and r["method"] == "expert"]
        for sensor in cfg.sensors:
            sel = sorted(
                (r for r in rows if r["weather"] == w and r["method"] == "own-weather" and r["sensor"] == sensor),
                key=lambda r: r["seed"],
            )
            hist = [json.loads((work / f"seed-{r['seed']}" / w / "models" / f"{sensor}.json").read_text()) for r in sel]
            err = [r["error_rate_pct"] for r in sel]
            mean = float(np.mean(err))
            c = {
                "weather": w,
                "severity": cfg.severity_of(w),
                "conditions": conditions(w, cfg.severity_of(w)).describe(),
                "sensor": sensor,
                "seeds": [r["seed"] for r in sel],
                "error_rate_pct": err,
                "mean_error_pct": mean,
                "floor_pct": float(np.mean(floor)),
                "expert_pct": float(np.mean(expert)),
                "informative": bool(mean <= cfg.threshold_pct),
                "val_mae": [h["best_val_mae"] for h in hist],
                "mean_baseline_mae": [h["mean_baseline_mae"] for h in hist],
            }
            for kind in KINDS:
                v = [r[f"{_METRIC[kind]}"] for r in sel if r[_METRIC[kind]] is not None]
                c[f"{kind}_pct"] = float(np.mean(v)) if v else None
            cells.append(c)
    return {"config": asdict(cfg), "cells": cells, "wall_s": wall_s}


_METRIC = {"obstacle": "hit_obstacle_pct", "turn": "missed_turns_pct", "straight": "straight_mistakes_pct"}


def informative_cells(res: dict) -> dict[str, list[str]]:
    """Per sensor, the weathers (normal excluded) whose own-data policy cleared the threshold."""
    out: dict[str, list[str]] = {}
    for c in res["cells"]:
        if c["weather"] != "normal" and c["informative"]:
            out.setdefault(c["sensor"], []).append(c["weather"])
    return out


def write_report(res: dict, out: Path, command: str) -> Path:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    cfg = res["config"]
    lines = [
        "# Weather check: can a sensor see through each weather? (validation family)",
        "",
        f"Command: `{command}`. Family `{cfg['family']}` (the validation family), severity {cfg['severity']}; "
        f"each policy trained on {cfg['frames']:,} frames of its weather over {cfg['train_tracks']} tracks, "
        f"{cfg['epochs']} epochs, preset `{cfg['preset']}`; driven in that weather on {cfg['eval_tracks']} unseen "
        f"tracks × {cfg['eval_starts']} starts; seeds {', '.join(map(str, cfg['seeds']))}; "
        f"{res['wall_s'] / 60:.1f} min of machine for what this run computed.",
        "",
        f"A cell is informative when the policy trained on that weather's own data fails at most "
        f"{cfg['threshold_pct']:.0f}% of challenges (mean over seeds). `normal` is the control.",
        "",
        "| weather | conditions | sensor | error % (per seed) | mean | obstacles hit % | missed turns % | "
        "straight mistakes % | val MAE (mean predictor) | floor % | informative |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def pct(v):
        return "n/a" if v is None else f"{v:.1f}"

    for c in res["cells"]:
        per = ", ".join(f"{e:.1f}" for e in c["error_rate_pct"])
        lines.append(
            f"| {c['weather']} | {c['conditions']} | {c['sensor']} | {per} | {c['mean_error_pct']:.1f} | "
            f"{pct(c['obstacle_pct'])} | {pct(c['turn_pct'])} | {pct(c['straight_pct'])} | "
            f"{np.mean(c['val_mae']):.4f} ({np.mean(c['mean_baseline_mae']):.4f}) | {c['floor_pct']:.1f} | "
            f"{'yes' if c['informative'] else '**no**'} |"
        )
    bad = [c for c in res["cells"] if not c["informative"]]
    lines += ["", "## Uninformative cells", ""]
    if not bad:
        lines.append("None: every sensor clears every weather when it has that weather's data.")
    for c in bad:
        lines.append(
            f"- {c['sensor']} in {c['weather']} ({c['conditions']}): {c['mean_error_pct']:.1f}% of challenges "
            f"failed even when trained on {cfg['frames']:,} frames of that weather (floor {c['floor_pct']:.1f}%)."
        )
    out.mkdir(parents=True, exist_ok=True)
    weathers = list(dict.fromkeys(c["weather"] for c in res["cells"]))
    sensors = list(dict.fromkeys(c["sensor"] for c in res["cells"]))
    grid = np.array(
        [
            [
                next(c["mean_error_pct"] for c in res["cells"] if c["weather"] == w and c["sensor"] == s)
                for w in weathers
            ]
            for s in sensors
        ]
    )
    fig, ax = plt.subplots(figsize=(1.3 * len(weathers) + 1.5, 0.8 * len(sensors) + 1.2))
    im = ax.imshow(grid, cmap="RdYlGn_r", vmin=0, vmax=60)
    for i in range(len(sensors)):
        for j in range(len(weathers)):
            ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=9)
    ax.set_xticks(range(len(weathers)), weathers)
    ax.set_yticks(range(len(sensors)), sensors)
    ax.set_title(
        f"% of challenges failed, trained on the weather's own data\n({cfg['family']}, severity {cfg['severity']})"
    )
    fig.colorbar(im, ax=ax, label="% failed")
    fig.tight_layout()
    fig.savefig(out / "weather.png", dpi=110)
    plt.close(fig)
    lines += ["", "![error per sensor and weather](weather.png)", ""]
    (out / "results.json").write_text(json.dumps(res, indent=1))
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
