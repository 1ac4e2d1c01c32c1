"""The experiment's inference: the primary endpoints (declared in the config), every secondary paired
comparison the report makes, which weathers are informative for which sensor, and the paper's mean
relative reduction over the cells where it is defined. Numbers only; ``report`` words and prints them.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from experiments.config import INFORMATIVE_MARGIN_PP, PRIMARY_ENDPOINTS, WEATHER_CHECK_MAX_PCT, ExperimentConfig
from experiments.paired import compare, paired_units
from experiments.tables import METHODS
from sim.track import CHALLENGE_KINDS

KINDS = CHALLENGE_KINDS


def _pooled_pct(rows: list[dict], methods: tuple[str, ...], sensor: str, weather: str) -> float:
    sel = [
        r
        for r in rows
        if r["method"] in methods and r["weather"] == weather and (r["sensor"] == sensor or r["sensor"] == "all")
    ]
    failed = sum(r["challenges"]["failed"] for r in sel)
    total = sum(r["challenges"]["total"] for r in sel)
    return 100.0 * failed / total if total else float("nan")


def informative_weathers(cfg: ExperimentConfig, rows: list[dict]) -> dict[str, dict]:
    """Per sensor and weather: the never-steering floor, the two Table 2 arms pooled, and whether the
    weather is informative. With the config's weather check, a bad weather is informative when the check's
    own-weather policy cleared ``WEATHER_CHECK_MAX_PCT`` (its error is ``check_pct``); without it, when the
    pooled arms beat the floor by ``INFORMATIVE_MARGIN_PP``. Normal weather is informative either way."""
    checked = {(s, w): pct for s, w, pct in cfg.weather_check}
    out: dict[str, dict] = {}
    for sensor in cfg.sensors:
        out[sensor] = {}
        for w in cfg.weathers:
            floor = _pooled_pct(rows, ("straight",), sensor, w)
            arms = _pooled_pct(rows, ("local", "fil-median"), sensor, w)
            cell = {"floor_pct": floor, "arms_pooled_pct": arms}
            if cfg.weather_check and w != "normal":
                pct = checked.get((sensor, w))
                cell["check_pct"] = pct
                cell["informative"] = pct is not None and pct <= WEATHER_CHECK_MAX_PCT
            elif cfg.weather_check:
                cell["informative"] = True
            else:
                cell["informative"] = bool(arms <= floor - INFORMATIVE_MARGIN_PP)
            out[sensor][w] = cell
    return out


def _weathers(spec: str, sensor: str, cfg: ExperimentConfig, info: dict) -> tuple[str, ...]:
    if spec == "normal":
        return ("normal",)
    if spec == "all":
        return tuple(cfg.weathers)
    if spec == "informative":
        return tuple(w for w in cfg.weathers if info[sensor][w]["informative"])
    return (spec,)


def primary_endpoints(cfg: ExperimentConfig, rows: list[dict], info: dict) -> list[dict]:
    out = []
    for ep in PRIMARY_ENDPOINTS:
        if ep["sensor"] not in cfg.sensors:
            continue
        ws = _weathers(ep["weathers"], ep["sensor"], cfg, info)
        if not ws:
            out.append({**ep, "weathers": [], "defined": False, "summary": "not defined: no informative weather"})
            continue
        c = compare(rows, ep["arm"], ep["baseline"], ep["sensor"], ws, ep["name"])
        out.append({**c, "defined": True})
    return out


# (arm, baseline, weathers spec, kind) of every secondary comparison, per sensor
SECONDARY: tuple[tuple[str, str, str, str | None], ...] = (
    *(("guide-median", "local", "normal", k) for k in KINDS),
    ("guide-mean", "local", "normal", None),
    ("guide-mean", "guide-median", "normal", None),
    ("fil-median", "local", "normal", None),
    ("fil-median", "local", "all", None),
    ("fil-median-block", "local", "informative", None),
    ("fil-mean", "local", "informative", None),
    ("fil-median-block", "fil-median", "informative", None),
    ("fil-mean", "fil-median", "informative", None),
    ("fedavg", "local", "informative", None),
    ("oracle", "local", "informative", None),
    ("fil-median", "fedavg", "informative", None),
    ("straight", "local", "normal", None),
    # the competence-aware rules and the deeper transfer (issue 13), where the config ran them
    ("guide-sensor_median", "guide-median", "normal", None),
    ("guide-error_weighted", "guide-median", "normal", None),
    ("guide-sensor_median", "local", "normal", None),
    ("guide-error_weighted", "local", "normal", None),
    ("fil-median-all", "fil-median", "informative", None),
    ("fil-sensor_median", "fil-median", "informative", None),
    ("fil-error_weighted", "fil-median", "informative", None),
    ("fil-median-all", "local", "informative", None),
)


def secondary_comparisons(cfg: ExperimentConfig, rows: list[dict], info: dict) -> list[dict]:
    out = []
    ran = {r["method"] for r in rows}
    for sensor in cfg.sensors:
        for arm, base, spec, kind in SECONDARY:
            ws = _weathers(spec, sensor, cfg, info)
            if not ws or arm not in ran or base not in ran:  # a method this config did not run
                continue
            label = "informative weathers" if spec == "informative" else ("all weathers" if spec == "all" else spec)
            name = f"{sensor}: {METHODS[arm]} vs {METHODS[base]}, {label}" + (f", {kind}s" if kind else "")
            try:
                out.append(compare(rows, arm, base, sensor, ws, name, kind))
            except ValueError as e:  # e.g. a track without obstacles in a small run
                out.append({"name": name, "sensor": sensor, "arm": arm, "baseline": base, "skipped": str(e)})
        for w in cfg.weathers:
            name = f"{sensor}: {METHODS['fil-median']} vs {METHODS['local']}, {w}"
            out.append(compare(rows, "fil-median", "local", sensor, (w,), name))
    return out


def relative_reduction(cfg: ExperimentConfig, rows: list[dict]) -> dict:
    """The paper's secondary figure: (general - transferred) / general per sensor x weather cell, averaged
    over the cells where it is defined (general above 0); the per-cell values are kept."""
    cells: dict[str, float | None] = {}
    for sensor in cfg.sensors:
        for w in cfg.weathers:
            u = paired_units(rows, "fil-median", "local", sensor, (w,))
            gen, tr = u.baseline_pct, u.arm_pct
            cells[f"{sensor}/{w}"] = (gen - tr) / gen if gen > 0 else None
    vals = [v for v in cells.values() if v is not None and math.isfinite(v)]
    return {
        "cells": cells,
        "defined": len(vals),
        "mean": float(np.mean(vals)) if vals else None,
        "paper_pct": 19.8,
    }


def seed_timings(manifests: list[dict], parts: list[dict]) -> dict:
    """Per seed: training seconds (one process) and when its last evaluation finished in its part: the first
    part that finished it (a later part given the same seed finds it done within seconds, which is not when
    it finished)."""
    done: dict[str, float] = {}
    for p in parts:
        for seed, s in p.get("seed_done_s", {}).items():
            done.setdefault(seed, s)
    return {
        str(m["seed"]): {
            "train_s": m["timings"].get("train_total_s", sum(m["timings"].values())),
            "finished_in_part_s": done.get(str(m["seed"])),
        }
        for m in manifests
    }


def _stage(key: str) -> str:
    for prefix in ("guide_", "fedavg_", "oracle_"):
        if key.startswith(prefix):
            return prefix.rstrip("_")
    return key.removesuffix("_s")


def stage_profile(manifests: list[dict], rows: list[dict]) -> dict[str, float]:
    """Mean process-seconds per seed by stage: training steps from the manifests, closed-loop evaluation
    (by kind of policy) from the evaluation rows; evaluation rows from before timing was kept are left out."""
    n = max(len(manifests), 1)
    out: dict[str, float] = defaultdict(float)
    for m in manifests:
        for k, v in m["timings"].items():
            if k != "train_total_s":
                out[_stage(k)] += v / n
    for r in rows:
        if "wall_s" in r:
            kind = "references" if r["method"] in ("expert", "straight") else r["method"]
            out[f"evaluate {kind}"] += r["wall_s"] / n
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))
