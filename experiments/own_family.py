"""The "own family" row: each robot's general policy driven on unseen tracks of the family it trained in.

Training alone is a fair baseline only if a robot is competent at home; this row says whether it is,
against the targets of issue 13 (at most 10% of challenges failed and at most 10% of obstacles hit).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from experiments.evaluation import OWN_FAMILY
from experiments.stats import fmt_ci, mean_ci

TARGET_ERROR_PCT = 10.0
TARGET_OBSTACLE_PCT = 10.0
METRICS = ("error_rate_pct", "hit_obstacle_pct", "missed_turns_pct", "straight_mistakes_pct")


def split_rows(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(the rows of the paper's tables, the own-family rows): they drive different challenges."""
    return [r for r in rows if r["method"] != OWN_FAMILY], [r for r in rows if r["method"] == OWN_FAMILY]


def own_family_summary(rows: list[dict]) -> dict:
    """Per sensor: each metric averaged over a seed's robots, then mean and 95% interval over seeds."""
    out: dict[str, dict] = {}
    by_sensor: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_sensor[r["sensor"]].append(r)
    for sensor, rs in by_sensor.items():
        cell: dict[str, object] = {"family": sorted({r["family"] for r in rs}), "evaluations": len(rs)}
        for m in METRICS:
            per_seed: dict[int, list[float]] = defaultdict(list)
            for r in rs:
                if r[m] is not None:
                    per_seed[r["seed"]].append(float(r[m]))
            cell[m] = mean_ci([float(np.mean(v)) for _, v in sorted(per_seed.items())]) if per_seed else None
        fails = sum(r["challenges"]["failed"] for r in rs)
        total = sum(r["challenges"]["total"] for r in rs)
        cell["failed_total"] = [fails, total]
        err, obs = cell["error_rate_pct"], cell["hit_obstacle_pct"]
        known = all(c is not None and c["mean"] is not None for c in (err, obs))
        cell["meets_target"] = known and err["mean"] <= TARGET_ERROR_PCT and obs["mean"] <= TARGET_OBSTACLE_PCT
        out[sensor] = cell
    return out


def own_family_md(summary: dict) -> list[str]:
    if not summary:
        return []
    lines = [
        "## Own family: each general policy at home",
        "",
        "The robots' own policies on unseen tracks of the family they trained in (normal weather). Target: at "
        f"most {TARGET_ERROR_PCT:.0f}% of challenges failed and at most {TARGET_OBSTACLE_PCT:.0f}% of obstacles "
        "hit. Mean ± 95% half-width over seeds.",
        "",
        "| sensor | family | all challenges % | hit the obstacle % | missed turns % | mistakes in straight % "
        "| failed/total | target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sensor, c in summary.items():
        cells = [fmt_ci(c[m]) if c[m] else "n/a" for m in METRICS]
        f, t = c["failed_total"]
        lines.append(
            f"| {sensor} | {', '.join(c['family'])} | {' | '.join(cells)} | {f}/{t} | "
            f"{'met' if c['meets_target'] else 'missed'} |"
        )
    return [*lines, ""]
