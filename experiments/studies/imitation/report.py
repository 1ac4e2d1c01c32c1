"""The imitation study's report: tables of challenges failed, paired differences, and one figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments.studies.imitation.study import KINDS


def _time_here(res: dict) -> str:
    """This machine's time over every part run into the folder (a study from before parts were recorded
    has only its last invocation's)."""
    parts = res.get("parts") or []
    if len(parts) > 1:
        return f"{res['wall_s'] / 60:.1f} min here over {len(parts)} parts."
    return f"{res['wall_s'] / 60:.1f} min here."


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1f}"


def _cell_table(res: dict, where: str) -> list[str]:
    lines = [
        "| sensor | recipe | error % | obstacles hit % | missed turns % | straight mistakes % |",
        "|---|---|---|---|---|---|",
    ]
    for c in res["cells"]:
        if c["where"] != where:
            continue
        lines.append(
            f"| {c['sensor']} | {c['recipe']} | {_pct(c['error_rate_pct'])} | {_pct(c['hit_obstacle_pct'])} | "
            f"{_pct(c['missed_turns_pct'])} | {_pct(c['straight_mistakes_pct'])} |"
        )
    return lines


def _comparison_table(res: dict, where: str) -> list[str]:
    lines = [
        "| comparison | arm % | baseline % | difference (pp) | bootstrap 95% | paired t 95% | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in res["comparisons"]:
        if c["where"] != where:
            continue
        if "error" in c:
            lines.append(f"| {c['name']} | | | | | | n/a ({c['error']}) |")
            continue
        b, t = c["bootstrap_ci"], c["t_ci"]
        ts = "n/a" if t is None else f"[{t[0]:+.1f}, {t[1]:+.1f}]"
        lines.append(
            f"| {c['name']} | {c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | {c['diff_pp']:+.1f} | "
            f"[{b[0]:+.1f}, {b[1]:+.1f}] | {ts} | {c['verdict']} |"
        )
    return lines


def _mean(values: list[float | None]) -> str:
    v = [x for x in values if x is not None]
    return f"{np.mean(v):.4f}" if v else "n/a"


def _history_table(res: dict) -> list[str]:
    lines = [
        "| recipe | sensor | frames | validation MAE (mean over seeds) | predicting the mean | train s | collect s |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, per in res["histories"].items():
        for sensor, hs in per.items():
            m = _mean([h["best_val_mae"] for h in hs])
            b = _mean([h["mean_baseline_mae"] for h in hs])
            lines.append(
                f"| {name} | {sensor} | {hs[0]['frames']:,} | {m} | {b} | "
                f"{np.mean([h['train_s'] for h in hs]):.0f} | {np.mean([h['collect_s'] for h in hs]):.0f} |"
            )
    return lines


def plot_study(res: dict, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    recipes = list(res["recipes"])
    sensors = list(dict.fromkeys(c["sensor"] for c in res["cells"]))
    wheres = ["validation", "own"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    width = 0.8 / len(recipes)
    for ax, where in zip(axes, wheres, strict=True):
        for i, name in enumerate(recipes):
            ys = []
            for s in sensors:
                w = "validation" if where == "validation" else f"own-{s}"
                c = [c for c in res["cells"] if c["where"] == w and c["sensor"] == s and c["recipe"] == name]
                ys.append(c[0]["error_rate_pct"] if c else np.nan)
            ax.bar(np.arange(len(sensors)) + i * width, ys, width, label=name)
        ax.set_xticks(np.arange(len(sensors)) + width * (len(recipes) - 1) / 2, sensors)
        ax.set_title("validation family" if where == "validation" else "own family (unseen tracks)")
        ax.set_ylabel("challenges failed (%)")
    axes[0].legend(fontsize=8)
    fig.suptitle("The robots' own policies by recipe (normal weather, mean over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_study_report(res: dict, out: Path, command: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    plot_study(res, out / "imitation.png")
    cfg = res["config"]
    lines = [
        "# The imitation study: the robots' own policies, by recipe",
        "",
        f"Command: `{command}`. Seeds {', '.join(map(str, cfg['seeds']))}; one robot per sensor and seed; "
        f"{cfg['eval_tracks']} unseen tracks of {cfg['eval_track_length']:.0f} m, {cfg['eval_starts']} starts "
        f"each, normal weather. Driven in the validation family `{cfg['family']}` and in each robot's own "
        f"family (unseen tracks); never in the test family. {_time_here(res)}",
        "",
        "Recipes (the first is the baseline of every comparison):",
        "",
        *(f"- `{n}`: {r['label']}" for n, r in res["recipes"].items()),
        "",
        "![recipes](imitation.png)",
        "",
        "## Validation family",
        "",
        *_cell_table(res, "validation"),
        "",
        *_comparison_table(res, "validation"),
        "",
        "## Own family (unseen tracks of the family each robot trained in)",
        "",
    ]
    for where in dict.fromkeys(c["where"] for c in res["cells"] if c["where"].startswith("own-")):
        lines += [f"### {where[4:]}", "", *_cell_table(res, where), "", *_comparison_table(res, where), ""]
    lines += [
        "## Offline: validation steering error and cost",
        "",
        *_history_table(res),
        "",
        "Differences are arm minus baseline in points of challenges failed (negative: the recipe fails "
        f"fewer); kinds: {', '.join(KINDS)}. Verdicts come only from the two intervals agreeing.",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
