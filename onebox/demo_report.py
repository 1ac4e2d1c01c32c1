"""The demo's results: the paper's Table 1 (local vs cloud guide) and Table 2 (general vs transferred,
per weather) for this run, with challenge counts, and Fig. 10 (training curves), as Markdown and PNG."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from fil import names

WEATHERS = names.WEATHERS


def _find(evals: list[dict], model: str, weather: str) -> dict | None:
    return next((e for e in evals if e["policy"] == model and e["weather"] == weather), None)


def _cell(e: dict | None, key: str, count: str | None = None) -> str:
    if e is None:
        return "-"
    v = e[key]
    text = "-" if v is None or math.isnan(v) else f"{v:.1f}"
    if count:
        c = e["counts"][count]
        text += f" ({c['failed']}/{c['total']})"
    return text


def table1(robots: list[dict], results: dict) -> str:
    rows = [
        "| robot (sensor) | policy | hit obstacle % | missed turns % | mistakes in straight % | error % (all) |",
        "|---|---|---|---|---|---|",
    ]
    for r in robots:
        ev = results[r["name"]]["evaluations"]
        for model, label in (("general", "local (general)"), ("guide", "cloud guide")):
            e = _find(ev, model, "normal")
            rows.append(
                f"| {r['name']} ({r['sensor']}) | {label} | {_cell(e, 'hit_obstacle_pct', 'obstacle')} | "
                f"{_cell(e, 'missed_turns_pct', 'turn')} | {_cell(e, 'straight_mistakes_pct', 'straight')} | "
                f"{_cell(e, 'error_rate_pct')} |"
            )
    return "\n".join(rows)


def table2(robots: list[dict], results: dict, weathers: tuple[str, ...]) -> str:
    head = "| robot (sensor) | policy | " + " | ".join(weathers) + " | mean |"
    rows = [head, "|---|---|" + "---|" * (len(weathers) + 1)]
    for r in robots:
        ev = results[r["name"]]["evaluations"]
        for model in ("general", "transferred"):
            cells = [_find(ev, model, w) for w in weathers]
            vals = [c["error_rate_pct"] for c in cells if c is not None]
            mean = f"{sum(vals) / len(vals):.1f}" if vals else "-"
            rows.append(
                f"| {r['name']} ({r['sensor']}) | {model} | "
                + " | ".join(_cell(c, "error_rate_pct") for c in cells)
                + f" | {mean} |"
            )
    total = next(iter(results.values()))["evaluations"][0]["counts"] if results else None
    note = f"\n\nError rate: failed challenges of all kinds, per route set ({_count(total)} per cell)." if total else ""
    return "\n".join(rows) + note


def _count(counts: dict) -> str:
    return f"{sum(c['total'] for c in counts.values())} challenges"


def plot_curves(robots: list[dict], path: Path) -> None:
    fig, axes = plt.subplots(1, len(robots), figsize=(4.2 * len(robots), 3.2), squeeze=False)
    for ax, r in zip(axes[0], robots, strict=True):
        for name, style, label in (("general", "-o", "general (scratch)"), ("transfer", "-s", "transferred")):
            f = Path(r["home"]) / "history" / f"{name}.json"
            if f.exists():
                h = json.loads(f.read_text())["history"]
                ax.plot([x["epoch"] for x in h], [x["val_mae"] for x in h], style, markersize=3, label=label)
        ax.set_title(f"{r['name']} ({r['sensor']})", fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation MAE")
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 10: general vs transferred training", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(out: Path, robots: list[dict], results: dict, round_detail: dict, url: str) -> dict:
    weathers = tuple(w for w in WEATHERS if any(_find(v["evaluations"], "general", w) for v in results.values()))
    heldout = next(iter(results.values()))["evaluations"][0]["family"] if results else "-"
    t1, t2 = table1(robots, results), table2(robots, results, weathers)
    plot_curves(robots, out / "curves.png")
    stats = round_detail.get("stats", {})
    md = [
        "# FIL demo results",
        "",
        f"Round {round_detail['id']} ({round_detail['rule']}) fused {len(round_detail['participants'])} private "
        f"models on {stats.get('scenes', '?')} cloud scenes; guides for "
        f"{', '.join(g['sensor'] for g in round_detail['guides'])}. Evaluation in the held-out family {heldout!r}.",
        "",
        "## Table 1: local policy vs cloud guide (normal weather; failed/total challenges)",
        "",
        t1,
        "",
        "## Table 2: error rate %, general vs transferred, per weather",
        "",
        t2,
        "",
        "## Fig. 10",
        "",
        "![training curves](curves.png)",
        "",
        f"Admin: {url}/admin/federation/fusionround/{round_detail['id']}/change/",
    ]
    (out / "results.md").write_text("\n".join(md) + "\n")
    (out / "results.json").write_text(json.dumps({"round": round_detail, "results": results}, indent=2, default=str))
    tables = f"\nTable 1: local vs cloud guide ({heldout}, normal)\n{t1}\n\n"
    tables += f"Table 2: error rate %, general vs transferred\n{t2}\n"
    return {"tables": tables}
