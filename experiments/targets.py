"""The targets table: what FIL must show here, each target met or missed with its numbers.

The targets are issue 13's, fixed before the run that measures them; all on the test family with the paired
intervals of :mod:`experiments.paired`:

- own family: every sensor's general policy at most 10% of challenges failed and 10% of obstacles hit;
- Table 1: every sensor's guide below local, rgb's interval excluding 0; no sensor significantly worse;
- Table 2 (informative weathers): the paper's transfer and the best variant below general for every
  sensor, intervals excluding 0 for at least two sensors; mean relative reduction over the informative
  cells at least 30% (the paper: 19.8%);
- Fig. 10: the best transfer variant reaches the general policy's final validation error in at most a
  third of the general policy's epochs (median over robot runs);
- the best FIL variant within 1.25x the centralized oracle's error for each sensor.
"""

from __future__ import annotations

import math

import numpy as np

from experiments.config import ExperimentConfig
from experiments.paired import compare
from experiments.tables import epochs_to_reach


def _fil_methods(rows: list[dict]) -> list[str]:
    return sorted({r["method"] for r in rows if r["method"].startswith("fil-")}, key=lambda m: (m != "fil-median", m))


def _row(target: str, sensor: str, met: bool | None, value: str) -> dict:
    return {"target": target, "sensor": sensor, "met": met, "value": value}


def _own_rows(cfg: ExperimentConfig, own: dict) -> list[dict]:
    out = []
    for sensor in cfg.sensors:
        c = own.get(sensor)
        if c is None:
            out.append(_row("own family: <= 10% failed, <= 10% obstacles hit", sensor, None, "not driven"))
        else:
            e, o = c["error_rate_pct"], c["hit_obstacle_pct"]
            value = f"{e['mean']:.1f}% failed, {o['mean']:.1f}% obstacles hit" if e and o else "n/a"
            out.append(_row("own family: <= 10% failed, <= 10% obstacles hit", sensor, c["meets_target"], value))
    return out


def _table1_rows(cfg: ExperimentConfig, primary: list[dict]) -> list[dict]:
    out, worse = [], []
    prim = {(c["sensor"], c["arm"]): c for c in primary}
    for sensor in cfg.sensors:
        c = prim.get((sensor, "guide-median"))
        if c is None or not c.get("defined"):
            out.append(_row("Table 1: guide below local", sensor, None, "not defined"))
            continue
        need = c["verdict"] == "helps" if sensor == "rgb" else c["diff_pp"] < 0
        out.append(
            _row(
                "Table 1: guide below local" + (" (interval excluding 0)" if sensor == "rgb" else ""),
                sensor,
                need,
                f"{c['diff_pp']:+.1f} pp, {c['verdict']}",
            )
        )
        worse += [sensor] if c["verdict"] == "hurts" else []
    out.append(_row("Table 1: no sensor significantly worse", "all", not worse, ", ".join(worse) or "none"))
    return out


def _table2_rows(cfg: ExperimentConfig, rows: list[dict], info: dict, red: dict) -> tuple[list[dict], dict]:
    """Table 2's targets, and each sensor's best transfer variant (its name and comparison) for the rest."""
    out: list[dict] = []
    sig = {"paper": 0, "best": 0}
    best_by_sensor: dict[str, tuple[str, dict]] = {}
    for sensor in cfg.sensors:
        ws = tuple(w for w, v in info.get(sensor, {}).items() if v["informative"])
        if not ws:
            out.append(_row("Table 2: transferred below general", sensor, None, "no informative weather"))
            continue
        comps = {m: compare(rows, m, "local", sensor, ws, m) for m in _fil_methods(rows)}
        paper = comps["fil-median"]
        best_m, best = min(comps.items(), key=lambda kv: kv[1]["diff_pp"])
        best_by_sensor[sensor] = (best_m, best)
        sig["paper"] += paper["verdict"] == "helps"
        sig["best"] += best["verdict"] == "helps"
        ok = paper["diff_pp"] < 0 and best["diff_pp"] < 0
        out.append(
            _row(
                "Table 2: transferred below general (paper's; best)",
                sensor,
                ok,
                f"paper {paper['diff_pp']:+.1f} pp ({paper['verdict']}); best {best_m} "
                f"{best['diff_pp']:+.1f} pp ({best['verdict']})",
            )
        )
    out.append(
        _row(
            "Table 2: intervals excluding 0 for >= 2 sensors",
            "all",
            sig["best"] >= 2,
            f"paper's transfer {sig['paper']}, best variant {sig['best']} sensor(s)",
        )
    )
    cells = [v for k, v in red.get("cells", {}).items() if v is not None and _informative(info, k)]
    mean = float(np.mean(cells)) if cells else None
    out.append(
        _row(
            "Table 2: mean relative reduction over informative cells >= 30%",
            "all",
            None if mean is None else mean >= 0.30,
            "n/a" if mean is None else f"{100 * mean:.1f}% over {len(cells)} cells",
        )
    )
    return out, best_by_sensor


def _fig10_rows(cfg: ExperimentConfig, manifests: list[dict], best_by_sensor: dict) -> list[dict]:
    out = []
    for sensor in cfg.sensors:
        if sensor not in best_by_sensor:
            continue
        best_m = best_by_sensor[sensor][0]
        runs = epochs_to_reach(cfg, manifests, best_m)[sensor]["runs"]
        ratios = [
            (x["transfer_epochs"] / max(x["general_epochs"], 1)) if x["transfer_epochs"] is not None else math.inf
            for x in runs
        ]
        med = float(np.median(ratios)) if ratios else None
        out.append(
            _row(
                f"Fig. 10: {best_m} reaches general's final error in <= 1/3 of its epochs",
                sensor,
                None if med is None else med <= 1 / 3,
                "n/a"
                if med is None
                else ("never (median run)" if math.isinf(med) else f"{med:.2f} of the epochs (median run)"),
            )
        )
    return out


def _oracle_rows(rows: list[dict], best_by_sensor: dict) -> list[dict]:
    out = []
    for sensor, (best_m, best) in best_by_sensor.items():
        ws = tuple(best["weathers"])
        try:
            oracle = compare(rows, "oracle", "local", sensor, ws, "oracle")
        except ValueError:
            continue
        ok = best["arm_pct"] <= 1.25 * oracle["arm_pct"]
        out.append(
            _row(
                "best FIL within 1.25x the oracle's error",
                sensor,
                ok,
                f"{best_m} {best['arm_pct']:.1f}% vs oracle {oracle['arm_pct']:.1f}%",
            )
        )
    return out


def targets_table(
    cfg: ExperimentConfig,
    rows: list[dict],
    manifests: list[dict],
    info: dict,
    primary: list[dict],
    red: dict,
    own: dict,
) -> list[dict]:
    """Every target of the module's list, in its order, each a row (target, sensor, met, value)."""
    table2, best_by_sensor = _table2_rows(cfg, rows, info, red)
    return [
        *_own_rows(cfg, own),
        *_table1_rows(cfg, primary),
        *table2,
        *_fig10_rows(cfg, manifests, best_by_sensor),
        *_oracle_rows(rows, best_by_sensor),
    ]


def _informative(info: dict, cell: str) -> bool:
    sensor, weather = cell.split("/", 1)
    return bool(info.get(sensor, {}).get(weather, {}).get("informative"))


def targets_md(table: list[dict]) -> list[str]:
    word = {True: "met", False: "**missed**", None: "n/a"}
    lines = [
        "## Targets",
        "",
        "Issue 13's targets, fixed before this run, on the test family with the paired intervals. A missed "
        'target is printed as such, with its numbers. The "best" transfer variant is the one with the '
        "lowest Table 2 error here, a choice made on the test family and so optimistic; the paper's row "
        "(head-only transfer of the median guide) is the one chosen in advance.",
        "",
        "| target | sensor | measured | |",
        "|---|---|---|---|",
    ]
    lines += [f"| {t['target']} | {t['sensor']} | {t['value']} | {word[t['met']]} |" for t in table]
    return [*lines, ""]
