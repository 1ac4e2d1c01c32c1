"""The robustness study's report: label error per fault, count, rule and mode; who was left out; the
guides' closed-loop error paired with the clean round's; the issue's targets; one figure."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.paired import compare, intervals_text
from experiments.stats import finite_json, mean_ci
from experiments.studies.robustness.study import ABSENT, CLEAN, MODES, RobustnessConfig

MODE_WORDS = {
    "alone": "the rule alone over every upload",
    "checks": "with FIL_FUSION_SCREEN=flag (output checks, then the rule; the screening only flags: the cloud's "
    "default until 2026-12-18)",
    "exclude": "as the cloud runs a round by default (FIL_FUSION_SCREEN=exclude: output checks, the rule, flagged "
    "uploads left out, fused again)",
}


def summarise(rows: list[dict]) -> dict:
    """Per (count, fault, rule, mode): audit MAE over seeds and draws, its ratio to the clean round of the
    same fleet, rule and mode (per seed, then a mean with its 95% interval over seeds), failures,
    degraded rounds, and the share of faulty and honest uploads left out."""
    by: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        by[(tuple(r["count"]), r["fault"], r["rule"], r["mode"])].append(r)
    out = {}
    for (count, fault, rule, mode), rs in by.items():
        clean = by.get((count, CLEAN, rule, mode), [])
        per_seed: dict[int, list[float]] = defaultdict(list)
        clean_seed = {r["seed"]: r["audit_mae"] for r in clean if r.get("audit_mae") is not None}
        ok = [r for r in rs if r.get("audit_mae") is not None]
        for r in ok:
            if r["seed"] in clean_seed:
                per_seed[r["seed"]].append(r["audit_mae"] / clean_seed[r["seed"]])
        ratios = [float(np.mean(v)) for _, v in sorted(per_seed.items())]
        faulty_out = [len([n for n in r["faulty"] if n in r["left_out"]]) / len(r["faulty"]) for r in rs if r["faulty"]]
        n_fleet = count[1]
        honest_out = [
            len([n for n in r["left_out"] if n not in r["faulty"]]) / (n_fleet - len(r["faulty"])) for r in rs
        ]
        out[(count, fault, rule, mode)] = {
            "count": list(count),
            "fault": fault,
            "rule": rule,
            "mode": mode,
            "rounds": len(rs),
            "failed": sum(1 for r in rs if r.get("failed")),
            "failure": next((r["failed"] for r in rs if r.get("failed")), None),
            "degraded": sum(1 for r in ok if r.get("degraded")),
            # over seeds (the independent unit): each seed's mean over its draws
            "audit_mae": mean_ci(_per_seed_means(ok)) if ok else None,
            "ratio": mean_ci(ratios) if ratios else None,
            "faulty_left_out": float(np.mean(faulty_out)) if faulty_out else None,
            "honest_left_out": float(np.mean(honest_out)) if honest_out else None,
        }
    return out


def _per_seed_means(rows: list[dict]) -> list[float]:
    by: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        by[r["seed"]].append(r["audit_mae"])
    return [float(np.mean(v)) for _, v in sorted(by.items())]


def _ratio(c: dict | None) -> str:
    if c is None:
        return "n/a"
    if c["failed"] == c["rounds"]:
        return "fails"
    if c["ratio"] is None or c["audit_mae"] is None:
        return "n/a"
    r, mae = c["ratio"], c["audit_mae"]["mean"]
    ci = f" ± {r['ci95']:.2f}" if r.get("ci95") is not None else ""
    fails = f", {c['failed']} of {c['rounds']} fail" if c["failed"] else ""
    return f"{mae:.4f} ({r['mean']:.2f}×{ci}{fails})"


WHAT = {CLEAN: "clean", ABSENT: "honest rest only"}


def label_table(s: dict, rc: RobustnessConfig, mode: str) -> list[str]:
    lines = ["| faulty | fault | " + " | ".join(rc.rules) + " |", "|---|---|" + "---|" * len(rc.rules)]
    for count in rc.counts:
        for fault in (CLEAN, ABSENT, *rc.faults):
            cells = [_ratio(s.get((tuple(count), fault, rule, mode))) for rule in rc.rules]
            what = {CLEAN: "0", ABSENT: f"{count[0]} of {count[1]} absent"}.get(fault, f"{count[0]} of {count[1]}")
            lines.append(f"| {what} | {WHAT.get(fault, fault)} | " + " | ".join(cells) + " |")
    return lines


def left_out_table(s: dict, rc: RobustnessConfig) -> list[str]:
    lines = [
        "| faulty | fault | faulty left out by the checks | faulty left out, exclude | honest left out, exclude |",
        "|---|---|---|---|---|",
    ]

    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{100 * v:.0f}%"

    for count in rc.counts:
        for fault in (CLEAN, *rc.faults):
            c = s.get((tuple(count), fault, "median", "checks"))
            e = s.get((tuple(count), fault, "median", "exclude"))
            if c is None or e is None:
                continue
            what = "0" if fault == CLEAN else f"{count[0]} of {count[1]}"
            lines.append(
                f"| {what} | {fault if fault != CLEAN else 'clean'} | {pct(c['faulty_left_out'])} | "
                f"{pct(e['faulty_left_out'])} | {pct(e['honest_left_out'])} |"
            )
    return lines


def closed_loop_rows(closed: list[dict]) -> list[dict]:
    """Evaluation rows shaped as the paper run's (``method`` = the condition's name), for ``compare``."""
    out = []
    for c in closed:
        for e in c.get("evals", []):
            out.append({**e, "method": c["name"], "robot": None, "weather": "normal"})
    return out


def closed_loop_comparisons(closed: list[dict], rc: RobustnessConfig) -> list[dict]:
    rows = closed_loop_rows(closed)
    base = next(c.name for c in rc.conditions if c.fault == CLEAN and c.mode == "checks")
    out = []
    for cond in rc.conditions:
        if cond.name == base:
            continue
        failed = [c for c in closed if c["name"] == cond.name and c.get("failed")]
        for sensor in rc.paper.sensors:
            if failed:
                out.append(
                    {
                        "name": f"{sensor}: {cond.name}",
                        "sensor": sensor,
                        "arm": cond.name,
                        "failed": failed[0]["failed"],
                    }
                )
                continue
            try:
                cmp = compare(rows, cond.name, base, sensor, ("normal",), f"{sensor}: {cond.name} vs clean")
            except ValueError as e:
                out.append({"name": f"{sensor}: {cond.name}", "sensor": sensor, "arm": cond.name, "failed": str(e)})
                continue
            out.append({**cmp, "condition": cond.key, "mode": cond.mode, "fault": cond.fault, "rule": cond.rule})
    return out


def closed_loop_table(comps: list[dict], kept: dict[str, str] | None = None) -> list[str]:
    """The closed-loop comparisons as a markdown table; ``kept``: per condition name, how many uploads its
    rounds kept (a column of its own when given)."""
    k_head, k_rule = ("kept | ", "---|") if kept is not None else ("", "")
    lines = [
        f"| sensor | condition | {k_head}error % | clean % | difference (pp) | bootstrap 95% | paired t 95% "
        "| verdict |",
        f"|---|---|{k_rule}---|---|---|---|---|---|",
    ]
    for c in comps:
        k = "" if kept is None else f"{kept.get(c['arm'], '')} | "
        if "diff_pp" not in c:
            lines.append(f"| {c['sensor']} | {c['arm']} | {k}fails: {c['failed']} | | | | | |")
            continue
        b, t = intervals_text(c)
        lines.append(
            f"| {c['sensor']} | {c['arm']} | {k}{c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | "
            f"{c['diff_pp']:+.1f} | {b} | {t} | {c['verdict']} |"
        )
    return lines


def closed_loop_target(comps: list[dict]) -> list[dict]:
    """The closed-loop target (none without an exclude comparison): the worst faulty condition with exclude
    against the clean round, over sensors and faults."""
    excl = [c for c in comps if c.get("mode") == "exclude" and "diff_pp" in c and c.get("fault") != CLEAN]
    if not excl:
        return []
    w = max(excl, key=lambda c: c["diff_pp"])
    return [
        {
            "target": "with exclude, the guides' closed-loop error within +3 points of the clean round's (2 of 6)",
            "measured": f"worst {w['diff_pp']:+.1f} pp ({w['name']})",
            "met": w["diff_pp"] <= 3.0,
        }
    ]


def target_table(rows: list[dict]) -> list[str]:
    lines = ["| target | measured | met |", "|---|---|---|"]
    return lines + [f"| {t['target']} | {t['measured']} | {'yes' if t['met'] else 'no'} |" for t in rows]


def targets(s: dict, comps: list[dict], rc: RobustnessConfig) -> list[dict]:
    """The issue's targets, each with what was measured and whether it was met."""
    out = []
    small = [c for c in rc.counts if tuple(c) in ((1, 3), (2, 6))]
    for mode, words in (("exclude", "cloud's round: exclude, the default"), ("checks", "flag")):
        worst = []
        for count in small:
            for fault in rc.faults:
                c = s.get((tuple(count), fault, "median", mode))
                if c and c["ratio"] and c["ratio"]["mean"] is not None:
                    worst.append((c["ratio"]["mean"], f"{fault} {count[0]} of {count[1]}"))
        if worst:
            w = max(worst)
            out.append(
                {
                    "target": f"median's label error ≤ 1.25× the clean's (1 of 3, 2 of 6, every fault, {words})",
                    "measured": f"worst {w[0]:.2f}× ({w[1]})",
                    "met": w[0] <= 1.25,
                }
            )
    for fault in ("constant", "negated"):
        for count in small:
            c = s.get((tuple(count), fault, "mean", "alone"))
            if c and c["ratio"] and c["ratio"]["mean"] is not None:
                out.append(
                    {
                        "target": f"mean's error ≥ 2× the clean's ({fault}, {count[0]} of {count[1]}, rule alone)",
                        "measured": f"{c['ratio']['mean']:.2f}×",
                        "met": c["ratio"]["mean"] >= 2.0,
                    }
                )
    out += closed_loop_target(comps)
    failed = sum(c["failed"] for k, c in s.items() if k[3] != "alone")
    rounds = sum(c["rounds"] for k, c in s.items() if k[3] != "alone")
    out.append(
        {
            "target": "no fault makes a round fail (as the cloud runs it, with and without exclude)",
            "measured": f"{failed} of {rounds} rounds failed",
            "met": failed == 0,
        }
    )
    return out


def plot(s: dict, rc: RobustnessConfig, path: Path) -> None:
    """Label error against the number of faulty robots of the six, one panel per fault, one line per rule
    (the rule alone); the cloud's median with exclude dashed."""
    faults = list(rc.faults)
    cols = 4
    rows = math.ceil(len(faults) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.8 * rows), layout="constrained", squeeze=False)
    six = sorted(c for c in rc.counts if c[1] == max(n for _, n in rc.counts))
    xs = [0] + [k for k, _ in six]
    for ax, fault in zip(axes.ravel(), faults, strict=False):
        for rule in rc.rules:
            ys = []
            for x, count in zip(xs, [six[0], *six], strict=True):
                c = s.get((tuple(count), CLEAN if x == 0 else fault, rule, "alone"))
                ys.append(c["audit_mae"]["mean"] if c and c["audit_mae"] and c["failed"] < c["rounds"] else np.nan)
            ax.plot(xs, ys, marker="o", label=rule)
        ys = []
        for x, count in zip(xs, [six[0], *six], strict=True):
            c = s.get((tuple(count), CLEAN if x == 0 else fault, "median", "exclude"))
            ys.append(c["audit_mae"]["mean"] if c and c["audit_mae"] else np.nan)
        ax.plot(xs, ys, "k--", marker="s", label="median, cloud, exclude")
        ys = []
        for x, count in zip(xs, [six[0], *six], strict=True):
            c = s.get((tuple(count), CLEAN if x == 0 else ABSENT, "median", "alone"))
            ys.append(c["audit_mae"]["mean"] if c and c["audit_mae"] else np.nan)
        ax.plot(xs, ys, ":", color="#777777", label="median of the honest rest only")
        ax.set_title(fault, fontsize=9)
        ax.set_xticks(xs, [f"{x} of {six[0][1]}" for x in xs], fontsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(faults) :]:
        ax.axis("off")
    axes[0, 0].set_ylabel("fused label MAE vs the expert (audit)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower right", fontsize=7)
    fig.suptitle("label error against faulty robots (rules alone; the cloud's median with exclude dashed)", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(res: dict, rc: RobustnessConfig, out: Path, command: str) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = summarise(res["rows"])
    comps = closed_loop_comparisons(res["closed"], rc)
    tg = targets(s, comps, rc)
    plot(s, rc, out / "robustness.png")
    lines = [
        "# Robustness: broken and poisoned robots against the fusion rules",
        "",
        f"Made with `{command}` from the paper run in `{rc.source}` (size `{rc.size}`): seeds "
        f"{', '.join(map(str, rc.seeds))} for label error, {', '.join(map(str, rc.closed_loop_seeds)) or 'none'} "
        f"driven in closed loop; {rc.draws} draw(s) of which robots are faulty per count; "
        f"{sum(p['wall_s'] for p in res.get('parts') or [res]) / 60:.1f} min of this machine over "
        f"{len(res.get('parts') or [res])} part(s) (`work/parts.json`; a part reuses what earlier parts made).",
        "",
        "Label error is the mean |fused label - expert| over the audit subset (expert-labelled scenes the "
        "guides never train on). In brackets: its ratio to the clean round of the same fleet, rule and mode, "
        "averaged per seed, with a 95% interval over seeds. A faulty upload reports the validation error of "
        "the honest policy it replaces. "
        + (
            "`ood_error_weighted` reads each upload's feature statistics, computed on its robot's own frames "
            "for what it sends; in `ood_error_weighted:home` every faulty upload claims statistics under "
            "which every scene looks like home (full weight everywhere: the most a claim can buy). "
            if any(r.startswith("ood_") for r in rc.rules)
            else ""
        )
        + "One round has no history, so the screening's per-robot record (off by default; what its "
        "line catches over rounds and what it costs: `fil-experiment screening`) plays no part here.",
        "",
        "## Targets",
        "",
        *target_table(tg),
        "",
    ]
    for mode in MODES:
        lines += [f"## Label error, {MODE_WORDS[mode]}", "", *label_table(s, rc, mode), ""]
    lines += ["## Who was left out (median)", "", *left_out_table(s, rc), ""]
    lines += ["## Guides in closed loop (test family, normal weather, 2 of 6 faulty, the first draw)", ""]
    if comps:
        lines += closed_loop_table(comps)
    else:
        lines.append("No closed-loop seeds in this run.")
    lines += ["", "![label error against faulty robots](robustness.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    results = {
        "summary": [v for _, v in sorted(s.items(), key=lambda kv: str(kv[0]))],
        "closed_loop": comps,
        "targets": tg,
        "rows": res["rows"],
        "wall_s": res["wall_s"],
        "parts": res.get("parts"),
    }
    (out / "results.json").write_text(json.dumps(finite_json(results), indent=1, allow_nan=False))
    return out / "report.md"
