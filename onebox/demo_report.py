"""The demo's results: the paper's Table 1 (local vs cloud guide, beside the label oracle) and Table 2
(general vs transferred, per weather) for this run, with challenge counts, the gap closure against the
label oracle, and Fig. 10 (training curves), as Markdown and PNG."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib
import numpy as np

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


def _outcomes(e: dict) -> dict[tuple, bool]:
    return {(o["track_seed"], o["route"], o["index"], o["kind"], o["detail"]): o["passed"] for o in e["outcomes"]}


def gap_closure(local: dict, arm: dict, oracle: dict, samples: int = 2000, seed: int = 0) -> dict:
    """How much of the gap between the local policy and the label oracle ``arm`` closes,
    (local - arm) / (local - label oracle) in failed challenges, from three evaluations on the same
    challenges (paired by each challenge's key), with a percentile bootstrap over the challenges. Without
    headroom (the label oracle fails as often as local or more) there is no ratio: ``closure`` is None."""
    a, b, c = _outcomes(local), _outcomes(arm), _outcomes(oracle)
    if not (a.keys() == b.keys() == c.keys()) or not a:
        raise ValueError("the local policy, the arm and the label oracle were not driven on the same challenges")
    keys = sorted(a)
    fail = np.array([[not d[k] for k in keys] for d in (a, b, c)], dtype=float)  # (3, n)
    n = len(keys)
    pct = 100.0 * fail.mean(axis=1)
    gap = pct[0] - pct[2]
    out = {
        "challenges": n,
        "local_pct": float(pct[0]),
        "arm_pct": float(pct[1]),
        "oracle_pct": float(pct[2]),
        "gap_pp": float(gap),
        "closure": None,
        "bootstrap_ci": None,
    }
    if gap <= 0:
        return out
    out["closure"] = float((pct[0] - pct[1]) / gap)
    idx = np.random.default_rng(seed).integers(0, n, size=(samples, n))
    boot = fail[:, idx].mean(axis=2)  # (3, samples)
    num, den = boot[0] - boot[1], boot[0] - boot[2]
    ok = den > 0
    if ok.any():
        lo, hi = np.percentile(num[ok] / den[ok], [2.5, 97.5])
        out["bootstrap_ci"] = [float(lo), float(hi)]
    out["resamples_without_gap"] = float(1.0 - ok.mean())
    return out


def closures(robots: list[dict], results: dict, oracles: dict) -> dict[str, dict]:
    """Every robot's gap closure for its guide and its transferred policy (normal weather), where its
    sensor's label oracle was driven."""
    out: dict[str, dict] = {}
    for r in robots:
        oracle = oracles.get(r["sensor"])
        ev = results[r["name"]]["evaluations"]
        local = _find(ev, "general", "normal")
        if oracle is None or local is None:
            continue
        out[r["name"]] = {
            arm: gap_closure(local, e, oracle)
            for arm in ("guide", "transferred")
            if (e := _find(ev, arm, "normal")) is not None
        }
    return out


def _closure_text(c: dict) -> str:
    ci = c["bootstrap_ci"]
    interval = f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else ""
    return f"{100 * c['closure']:.0f}%{interval} of the gap ({c['arm_pct']:.1f}% failed)"


def closure_lines(robots: list[dict], found: dict[str, dict]) -> list[str]:
    """One line a robot: how much of its gap to the label oracle its guide and transferred policy close,
    or that there is no gap to close (the label oracle fails as often as the robot's own policy, or more)."""
    lines = []
    for r in robots:
        if r["name"] not in found:
            continue
        arms = found[r["name"]]
        c0 = next(iter(arms.values()))
        head = (
            f"{r['name']} ({r['sensor']}): local fails {c0['local_pct']:.1f}%, the label oracle "
            f"{c0['oracle_pct']:.1f}% of {c0['challenges']} challenges"
        )
        if c0["closure"] is None:
            lines.append(head + ": no gap to close, so no closure (the differences are in Table 1)")
        else:
            lines.append(head + "; " + ", ".join(f"{arm} closes {_closure_text(c)}" for arm, c in arms.items()))
    return lines


def table1(robots: list[dict], results: dict, oracles: dict | None = None) -> str:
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
        e = (oracles or {}).get(r["sensor"])
        if e is not None:
            rows.append(
                f"| {r['name']} ({r['sensor']}) | label oracle (expert labels, same scenes) | "
                f"{_cell(e, 'hit_obstacle_pct', 'obstacle')} | {_cell(e, 'missed_turns_pct', 'turn')} | "
                f"{_cell(e, 'straight_mistakes_pct', 'straight')} | {_cell(e, 'error_rate_pct')} |"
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


def write_report(
    out: Path, robots: list[dict], results: dict, round_detail: dict, url: str, oracles: dict | None = None
) -> dict:
    oracles = oracles or {}
    weathers = tuple(w for w in WEATHERS if any(_find(v["evaluations"], "general", w) for v in results.values()))
    heldout = next(iter(results.values()))["evaluations"][0]["family"] if results else "-"
    t1, t2 = table1(robots, results, oracles), table2(robots, results, weathers)
    found = closures(robots, results, oracles)
    gap = closure_lines(robots, found)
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
        *(
            [
                "## Gap closure against the label oracle (normal weather)",
                "",
                "(local - policy) / (local - label oracle) in failed challenges, paired challenge by challenge; "
                "95% percentile bootstrap over the challenges of this one run. The label oracle is the guides' "
                "training on the expert's labels of the same cloud scenes: perfect fusion. The sealed exam over "
                "six seeds and many worlds is `reports/testbed-exam`.",
                "",
                *(f"- {line}" for line in gap),
                "",
            ]
            if gap
            else []
        ),
        "## Fig. 10",
        "",
        "![training curves](curves.png)",
        "",
        f"Admin: {url}/admin/federation/fusionround/{round_detail['id']}/change/",
    ]
    (out / "results.md").write_text("\n".join(md) + "\n")
    data = {"round": round_detail, "results": results, "label_oracle": oracles, "gap_closure": found}
    (out / "results.json").write_text(json.dumps(data, indent=2, default=str))
    tables = f"\nTable 1: local vs cloud guide ({heldout}, normal)\n{t1}\n\n"
    tables += f"Table 2: error rate %, general vs transferred\n{t2}\n"
    if gap:
        tables += "\nGap closed against the label oracle (normal weather; bootstrap 95% over challenges):\n"
        tables += "\n".join(f"  {line}" for line in gap) + "\n"
    return {"tables": tables, "gap_closure": found}
