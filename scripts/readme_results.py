"""Print the README's "Full run" block (numbers only) from an experiment's results.json.

    python scripts/readme_results.py reports/paper/results.json

The prose under "What we found" is written by a person from these numbers; this script keeps the
tables in the README equal to the report's.
"""

from __future__ import annotations

import json
import sys


def ci(v: list[float] | None) -> str:
    return "n/a" if v is None else f"[{v[0]:+.1f}, {v[1]:+.1f}]"


def main(path: str) -> None:
    with open(path) as f:
        r = json.load(f)
    seeds = r["config"]["seeds"]
    parts = r["parts"]
    wall = sum(p["wall_s"] for p in parts)
    st = r["seed_timings"]
    train = sum(t["train_s"] for t in st.values()) / len(st)
    evals = len([e for e in r["evaluations"] if e["seed"] == seeds[0]])
    print(
        f"### Full run ({len(seeds)} seeds, {wall / 60:.0f} min of this machine in {len(parts)} part(s), "
        f"{wall / len(seeds) / 60:.1f} min per seed; `{r['command']}`)"
    )
    print()
    print(
        f"Seeds {seeds}; each seed's training took {train / 60:.1f} min in one process and its {evals} closed-loop "
        "evaluations about as much again in the other. [reports/paper/report.md](reports/paper/report.md) has "
        "every table, comparison and figure; `results.json` every number and every challenge's outcome; "
        "`models/` every trained policy."
    )
    print()
    print(
        "**Primary endpoints** (arm minus baseline, points of challenges failed; MDD: the smallest true "
        "difference the paired t test detects with 80% power at these seeds):"
    )
    print()
    print(
        "| endpoint | weathers | arm % | baseline % | difference | bootstrap 95% | paired t 95% | verdict | MDD 80% "
        "| seeds for a 20% reduction |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for c in r["primary"]:
        if not c.get("defined"):
            print(f"| {c['name']} | none | | | | | | {c['summary']} | | |")
            continue
        mdd = "n/a" if c["mdd80_pp"] is None else f"{c['mdd80_pp']:.1f}"
        need = "n/a" if c["seeds_for_20pct"] is None else str(c["seeds_for_20pct"])
        print(
            f"| {c['name']} | {', '.join(c['weathers'])} | {c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | "
            f"{c['diff_pp']:+.1f} | {ci(c['bootstrap_ci'])} | {ci(c['t_ci'])} | **{c['verdict']}** | {mdd} | {need} |"
        )
    print()
    print("![Primary endpoints](reports/paper/endpoints.png)")
    print()
    sec = [c for c in r["comparisons"] if "verdict" in c]
    agree = [c for c in sec if c["verdict"] in ("helps", "hurts")]
    print(f"**Secondary comparisons whose two intervals agree** ({len(agree)} of {len(sec)}):")
    print()
    print("| comparison | arm % | baseline % | difference | bootstrap 95% | paired t 95% | verdict |")
    print("|---|---|---|---|---|---|---|")
    for c in agree:
        print(
            f"| {c['name']} | {c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | {c['diff_pp']:+.1f} | "
            f"{ci(c['bootstrap_ci'])} | {ci(c['t_ci'])} | {c['verdict']} |"
        )
    print()
    info = r["informative_weathers"]
    print(
        "Informative weathers: "
        + "; ".join(f"{s} {', '.join(w for w, c in v.items() if c['informative'])}" for s, v in info.items())
        + "."
    )
    red = r["relative_reduction"]
    fusion = r["fusion"]
    print(
        f"Mean relative reduction (secondary) over the {red['defined']} cells where defined: {100 * red['mean']:.1f}% "
        f"(the paper: 19.8%). Label quality on the audit scenes: "
        + ", ".join(f"{k} {v['audit_fused_mae']:.4f}" for k, v in fusion.items())
        + "."
    )


if __name__ == "__main__":
    main(sys.argv[1])
