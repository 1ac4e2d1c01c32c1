"""``fil-sim demo``: what the world looks like and how reference policies score in it.

Until the federated pipeline lands (deployment issue), this is the README's main command: it renders
every family (and the held-out family in every weather) to PNG, checks the expert on every family, and
scores two bad built-in policies on the held-out family, writing a Markdown summary and a JSON of every
number to the output folder.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim.driving import Drive
from sim.evaluate import evaluate_policy, format_result
from sim.families import FAMILY_NAMES, HELDOUT_FAMILIES, family_get
from sim.generate import track_generate
from sim.policies import builtin_policy
from sim.visualise import render_png
from sim.weather import WEATHERS, apply_weather


def _render(family: str, seed: int, weather: str, out: Path) -> Path:
    track = track_generate(family, seed)
    drive = Drive(track)
    try:
        s = next((o.s - 14.0 for o in track.obstacles if o.on_road), 30.0)
        drive.reset(s)
        frame = apply_weather(drive.world.render(), weather, 0.6, np.random.default_rng(seed), 50.0)
        w = drive.world
        title = f"{family} ({family_get(family).role}) seed {seed}, {weather}"
        return render_png(frame, track, (w.x, w.y, w.yaw), out / f"{family}_{weather}.png", title)
    finally:
        drive.close()


def _plot_scores(results: list[dict], path: Path) -> None:
    """Grouped bars: failed % of each challenge kind, one group per (policy, family), counts on top."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    kinds = (("obstacle", "hit obstacle"), ("turn", "missed turns"), ("straight", "straight mistakes"))
    fig, ax = plt.subplots(figsize=(11, 4), dpi=100)
    width = 0.27
    for k, (kind, label) in enumerate(kinds):
        xs = [i + (k - 1) * width for i in range(len(results))]
        pct = [100.0 * d["counts"][kind]["failed"] / max(1, d["counts"][kind]["total"]) for d in results]
        bars = ax.bar(xs, pct, width, label=label)
        for bar, d in zip(bars, results, strict=True):
            ax.annotate(
                str(d["counts"][kind]["total"]),
                (bar.get_x() + width / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize=6,
            )
    ax.set_xticks(range(len(results)), [f"{d['policy']}\n{d['family']}" for d in results], fontsize=7)
    ax.set_ylabel("failed challenges, %  (numbers: challenges)")
    ax.set_ylim(0, 110)
    ax.legend(fontsize=8)
    ax.set_title("fil-sim demo: Table 1 measures, normal weather")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run_demo(out: Path, quick: bool = False) -> int:
    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    heldout = HELDOUT_FAMILIES[0]
    jobs = [(f, "normal") for f in FAMILY_NAMES] + [(heldout, w) for w in WEATHERS if w != "normal"]
    print(f"[1/3] rendering {len(jobs)} views to {out}/")
    for family, weather in tqdm(jobs, unit="png"):
        _render(family, 1, weather, out)
    seeds = [1] if quick else [1, 2, 3]
    print(f"[2/3] the expert on every family, seeds {seeds}")
    results = []
    for family in FAMILY_NAMES:
        d = evaluate_policy("expert", family, seeds).to_dict()
        results.append(d)
        print("  " + format_result(d))
    print(f"[3/3] built-in bad policies on the held-out family {heldout}")
    for name in ("always-left", "straight"):
        d = evaluate_policy(builtin_policy(name), heldout, seeds).to_dict()
        results.append(d)
        print("  " + format_result(d))
    (out / "results.json").write_text(json.dumps(results, indent=2))
    _plot_scores(results, out / "scores.png")
    lines = [
        "# fil-sim demo",
        "",
        f"Seeds {seeds}; 3 routes per track; metrics as in the paper's Table 1 (failed % of challenges).",
        "",
        "| policy | family | hit obstacle % (n) | missed turns % (n) | straight mistakes % (n) | error % "
        "| completion |",
        "|---|---|---|---|---|---|---|",
    ]
    for d in results:
        c = d["counts"]
        lines.append(
            f"| {d['policy']} | {d['family']} | {d['hit_obstacle_pct']:.1f} ({c['obstacle']['total']}) | "
            f"{d['missed_turns_pct']:.1f} ({c['turn']['total']}) | {d['straight_mistakes_pct']:.1f} "
            f"({c['straight']['total']}) | {d['error_rate_pct']:.1f} | {100 * d['route_completion']:.0f}% |"
        )
    lines += ["", "![scores](scores.png)", "", "Views: " + ", ".join(f"`{f}_{w}.png`" for f, w in jobs)]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out}/summary.md, results.json, scores.png and {len(jobs)} views in {time.time() - t0:.0f} s")
    return 0
