"""From evaluation rows and training histories to the paper's tables and Fig. 10's curves.

A cell is first averaged over the evaluated robots of a seed, then over seeds (mean with a 95% interval,
so the interval is between seeds); challenge counts are pooled over robots and seeds.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from experiments.config import ExperimentConfig
from experiments.evaluation import REFERENCES
from experiments.stats import mean_ci

METHODS = {  # method -> name in the tables, in the order of the rows
    "expert": "expert (ceiling)",
    "straight": "never steers (floor)",
    "local": "local only (general)",
    "guide-median": "FIL guide, median (paper)",
    "guide-mean": "FIL guide, mean",
    "guide-sensor_median": "FIL guide, median per sensor",
    "guide-error_weighted": "FIL guide, error-weighted median",
    "fil-median": "FIL transferred, median (paper)",
    "fil-median-block": "FIL transferred, median, +last block",
    "fil-median-all": "FIL transferred, median, all layers",
    "fil-mean": "FIL transferred, mean",
    "fil-sensor_median": "FIL transferred, median per sensor",
    "fil-error_weighted": "FIL transferred, error-weighted median",
    "fedavg": "FedAvg (same sensor)",
    "oracle": "oracle (pooled raw data)",
}
TABLE1_METHODS = tuple(METHODS)
TABLE2_METHODS = (
    "expert",
    "straight",
    "local",
    "fil-median",
    "fil-median-block",
    "fil-median-all",
    "fil-mean",
    "fil-sensor_median",
    "fil-error_weighted",
    "fedavg",
    "oracle",
)
CURVE_METHODS = tuple(m for m in TABLE2_METHODS if m.startswith(("local", "fil-", "fedavg")))
COLUMNS = {
    "hit_obstacle_pct": "obstacle",
    "missed_turns_pct": "turn",
    "straight_mistakes_pct": "straight",
    "error_rate_pct": None,
}


def _finite(v: object) -> float:
    return float("nan") if v is None else float(v)


def _rows_for(rows: list[dict], method: str, sensor: str, weather: str) -> list[dict]:
    s = None if method in REFERENCES else sensor  # one reference row serves every sensor
    return [r for r in rows if r["method"] == method and r["weather"] == weather and (s is None or r["sensor"] == s)]


def _per_seed(rows: list[dict], metric: str) -> dict[int, float]:
    by_seed: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        by_seed[r["seed"]].append(_finite(r[metric]))
    return {s: float(np.nanmean(v)) if not all(math.isnan(x) for x in v) else float("nan") for s, v in by_seed.items()}


def _cell(rows: list[dict], metric: str) -> dict:
    per_seed = _per_seed(rows, metric)
    kind = COLUMNS.get(metric)
    if kind is None:
        failed = sum(r["challenges"]["failed"] for r in rows)
        total = sum(r["challenges"]["total"] for r in rows)
    else:
        failed = sum(r["counts"][kind]["failed"] for r in rows)
        total = sum(r["counts"][kind]["total"] for r in rows)
    return {**mean_ci(list(per_seed.values())), "per_seed": per_seed, "failed": failed, "total": total}


def table1(cfg: ExperimentConfig, rows: list[dict]) -> dict:
    out: dict = {}
    for sensor in cfg.sensors:
        out[sensor] = {}
        for m in TABLE1_METHODS:
            sel = _rows_for(rows, m, sensor, "normal")
            if sel:
                out[sensor][m] = {metric: _cell(sel, metric) for metric in COLUMNS}
    return out


def table2(cfg: ExperimentConfig, rows: list[dict]) -> dict:
    out: dict = {}
    for sensor in cfg.sensors:
        out[sensor] = {}
        for m in TABLE2_METHODS:
            cells = {
                w: _cell(_rows_for(rows, m, sensor, w), "error_rate_pct")
                for w in cfg.weathers
                if _rows_for(rows, m, sensor, w)
            }
            if len(cells) != len(cfg.weathers):
                continue
            seeds = sorted(set.intersection(*(set(c["per_seed"]) for c in cells.values())))
            mean_per_seed = {s: float(np.mean([cells[w]["per_seed"][s] for w in cfg.weathers])) for s in seeds}
            out[sensor][m] = {
                "weathers": cells,
                "mean": {**mean_ci(list(mean_per_seed.values())), "per_seed": mean_per_seed},
            }
    return out


def _history(path: str) -> dict:
    return json.loads(Path(path).read_text())


def curves(cfg: ExperimentConfig, manifests: list[dict]) -> dict:
    """Fig. 10: validation MAE per epoch (on the robot's own validation split), mean over robots and seeds."""
    out: dict = {}
    for sensor in cfg.sensors:
        out[sensor] = {}
        for m in CURVE_METHODS:
            series, epochs = [], []
            for man in manifests:
                for p in man["policies"]:
                    if p["method"] == m and p["sensor"] == sensor:
                        h = _history(p["history"])["history"]
                        series.append([_finite(e["val_mae"]) for e in h])
                        epochs.append([int(e["epoch"]) for e in h])
            if not series:
                continue
            n = min(len(s) for s in series)
            arr = np.array([s[:n] for s in series])
            out[sensor][m] = {
                "epoch": epochs[0][:n],
                "mean": arr.mean(0).tolist(),
                "min": arr.min(0).tolist(),
                "max": arr.max(0).tolist(),
                "runs": len(series),
            }
    return out


def epochs_to_reach(cfg: ExperimentConfig, manifests: list[dict], method: str = "fil-median") -> dict:
    """Per robot run: the epoch at which the general policy reached its final (best) validation MAE, and
    the first epoch at which the transferred one reached that MAE (0 = as received from the cloud)."""
    out: dict = {}
    for sensor in cfg.sensors:
        runs = []
        for man in manifests:
            by_robot = {(p["method"], p["robot"]): p for p in man["policies"] if p["sensor"] == sensor}
            for r in man["robots"]:
                if r["sensor"] != sensor or ("local", r["name"]) not in by_robot:
                    continue
                g = _history(by_robot[("local", r["name"])]["history"])
                t = _history(by_robot[(method, r["name"])]["history"])
                target = g["best_val_mae"]
                reached = next((e["epoch"] for e in t["history"] if _finite(e["val_mae"]) <= target), None)
                runs.append(
                    {
                        "seed": man["seed"],
                        "robot": r["name"],
                        "general_final_val_mae": target,
                        "general_epochs": g["best_epoch"],
                        "transfer_epochs": reached,
                        "transfer_final_val_mae": t["best_val_mae"],
                    }
                )
        ok = [x for x in runs if x["transfer_epochs"] is not None]
        out[sensor] = {
            "runs": runs,
            "reached": len(ok),
            "general_epochs_mean": float(np.mean([x["general_epochs"] for x in runs])) if runs else None,
            "transfer_epochs_mean": float(np.mean([x["transfer_epochs"] for x in ok])) if ok else None,
        }
    return out
