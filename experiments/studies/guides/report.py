"""The guides' study's report: per sensor and arm, the labels' error, the guide's fit, its closed-loop error
on the split's family, paired with the robots' own policies and with the paper's arm; one figure."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.paired import compare
from experiments.stats import finite_json, fmt_ci, mean_ci
from experiments.studies.guides.study import ARMS, AVOID_MIN, GuideStudyConfig

ARM_WORDS = {
    "paper": "the run's database (all weathers), median labels",
    "informative": "only the weathers the sensor sees through, median labels",
    "more": "3x the scenes and tracks (all weathers), median labels",
    "more-informative": "3x the scenes, only the weathers the sensor sees through, median labels",
    "more6": "6x the scenes and tracks (all weathers), median labels",
    "expert": "the run's database with the expert's labels (a diagnostic bound, not FIL)",
    "ood": "the run's database (all weathers), ood_error_weighted labels (the robots' feature statistics)",
    "more-ood": "3x the scenes and tracks (all weathers), ood_error_weighted labels",
    "more-fine": "3x the scenes and tracks (all weathers), median labels, guides with the `fine` preset",
    "more-obstacles": "3x the scenes and tracks (all weathers), median labels, scenes with an obstacle ahead "
    "entered 4x an epoch",
    "more-expert-obstacles": "the same with the expert's labels (a diagnostic bound, not FIL)",
    "more-obstacles-rgb-fine": "`more-obstacles` with the rgb robots retrained with the `fine` preset as uploads",
}


def _per_seed_pct(rows: list[dict], method: str, sensor: str) -> list[float]:
    by: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        if r["method"] == method and r["sensor"] == sensor:
            by[r["seed"]].append(r["error_rate_pct"])
    return [float(np.mean(v)) for _, v in sorted(by.items())]


def _smaller_database(gc: GuideStudyConfig, arm: str) -> str | None:
    """The all-weather median arm with the next smaller database, for an all-weather median arm."""
    a = ARMS[arm]
    if a.weather != "all" or a.labels != "median":
        return None
    below = [n for n in gc.arms if ARMS[n].weather == "all" and ARMS[n].labels == "median" and ARMS[n].scale < a.scale]
    return max(below, key=lambda n: ARMS[n].scale) if below else None


def _twin(gc: GuideStudyConfig, arm: str, differs: str) -> str | None:
    """The arm among the study's that differs from ``arm`` only in ``differs`` (an :class:`Arm` field), at
    that field's plain value: the pair that isolates it. None where ``arm`` is plain there or has no twin."""
    plain = {"labels": "median", "preset": None, "obstacles": None, "uploads": ()}[differs]
    a = ARMS[arm]
    if getattr(a, differs) == plain:
        return None
    fields = ("labels", "scale", "weather", "preset", "obstacles", "uploads")
    same = {f: (plain if f == differs else getattr(a, f)) for f in fields}
    twins = [n for n in gc.arms if all(getattr(ARMS[n], f) == v for f, v in same.items())]
    return twins[0] if twins else None


def _median_twin(gc: GuideStudyConfig, arm: str) -> str | None:
    """For an arm labelled otherwise (another fusion rule, or the expert), the median's arm on the same
    database, weathers and guides: the pair that isolates the labels."""
    return _twin(gc, arm, "labels")


def _preset_twin(gc: GuideStudyConfig, arm: str) -> str | None:
    """For an arm whose guides take another preset, the arm with the run's preset: the guide's net alone."""
    return _twin(gc, arm, "preset")


def _sampling_twin(gc: GuideStudyConfig, arm: str) -> str | None:
    """For an arm whose guides repeat the obstacle scenes, the arm without: the sampling alone."""
    return _twin(gc, arm, "obstacles")


def _uploads_twin(gc: GuideStudyConfig, arm: str) -> str | None:
    """For an arm whose uploads come from retrained robots, the arm with the run's uploads."""
    return _twin(gc, arm, "uploads")


def summarise(gc: GuideStudyConfig, res: dict) -> dict:
    rows, guides = res["rows"], res["guides"]
    out: dict[str, dict] = {}
    for sensor in gc.paper.sensors:
        arms = {}
        for arm in gc.arms:
            mine = [g for g in guides if g["arm"] == arm and g["sensor"] == sensor]
            method = f"guide-{arm}"
            cell = {
                "failed_pct": mean_ci(_per_seed_pct(rows, method, sensor)),
                "scenes": mean_ci([g["scenes"] for g in mine]),
                "label_mae": mean_ci([g["label_mae"] for g in mine]),
                "label_mae_by_weather": {
                    w: mean_ci([g["label_mae_by_weather"][w] for g in mine])
                    for w in sorted({w for g in mine for w in g["label_mae_by_weather"]})
                },
                "best_val_mae": mean_ci([g["best_val_mae"] for g in mine]),
                # where driving is decided (frames the expert steers off its lane for an obstacle) and the rest
                "label_mae_avoid": mean_ci(
                    [g["label_mae_avoid"] for g in mine if g.get("label_mae_avoid") is not None]
                ),
                "label_mae_rest": mean_ci([g["label_mae_rest"] for g in mine if g.get("label_mae_rest") is not None]),
                "same_as": sorted({g["same_as"] for g in mine}),
                "diagnostic": ARMS[arm].diagnostic,
                "vs_local": compare(rows, method, "local", sensor, ("normal",), f"{sensor}: guide {arm} vs local"),
            }
            if arm != "paper":
                cell["vs_paper"] = compare(
                    rows, method, "guide-paper", sensor, ("normal",), f"{sensor}: guide {arm} vs guide paper"
                )
            smaller = _smaller_database(gc, arm)
            if smaller not in (None, "paper"):  # does a larger database keep paying?
                cell["vs_smaller"] = compare(
                    rows, method, f"guide-{smaller}", sensor, ("normal",), f"{sensor}: guide {arm} vs guide {smaller}"
                )
                cell["smaller"] = smaller
            twin = _median_twin(gc, arm)
            if twin not in (None, "paper"):  # the rule alone, on the same database
                cell["vs_median"] = compare(
                    rows, method, f"guide-{twin}", sensor, ("normal",), f"{sensor}: guide {arm} vs guide {twin}"
                )
                cell["median_twin"] = twin
            twin = _preset_twin(gc, arm)
            if twin not in (None, "paper"):  # the guide's net alone, on the same labels
                cell["vs_preset"] = compare(
                    rows, method, f"guide-{twin}", sensor, ("normal",), f"{sensor}: guide {arm} vs guide {twin}"
                )
                cell["preset_twin"] = twin
            twin = _sampling_twin(gc, arm)
            if twin not in (None, "paper"):  # the obstacle scenes' repeats alone, on the same labels
                cell["vs_sampling"] = compare(
                    rows, method, f"guide-{twin}", sensor, ("normal",), f"{sensor}: guide {arm} vs guide {twin}"
                )
                cell["sampling_twin"] = twin
            twin = _uploads_twin(gc, arm)
            if twin not in (None, "paper"):  # the retrained robots' uploads alone, the same guides' recipe
                cell["vs_uploads"] = compare(
                    rows, method, f"guide-{twin}", sensor, ("normal",), f"{sensor}: guide {arm} vs guide {twin}"
                )
                cell["uploads_twin"] = twin
            cell["presets"] = sorted({g.get("preset") or gc.paper.preset for g in mine})
            cell["train_s"] = mean_ci([g["train_s"] for g in mine if g.get("train_s") is not None])
            arms[arm] = cell
        out[sensor] = {"local": mean_ci(_per_seed_pct(rows, "local", sensor)), "arms": arms}
    return out


def _ci(c: dict) -> str:
    t = "n/a" if c["t_ci"] is None else f"[{c['t_ci'][0]:+.1f}, {c['t_ci'][1]:+.1f}]"
    b = c["bootstrap_ci"]
    return f"{c['diff_pp']:+.1f} pp, bootstrap [{b[0]:+.1f}, {b[1]:+.1f}], t {t}: **{c['verdict']}**"


def _plot(gc: GuideStudyConfig, summary: dict, path: Path) -> None:
    sensors = list(summary)
    fig, axes = plt.subplots(1, len(sensors), figsize=(4.2 * len(sensors), 3.8), squeeze=False)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        s = summary[sensor]
        names = ["local", *gc.arms]
        cells = [s["local"], *(s["arms"][a]["failed_pct"] for a in gc.arms)]
        means = [c["mean"] or 0.0 for c in cells]
        errs = [c["ci95"] or 0.0 for c in cells]
        colors = ["C7", *("C3" if ARMS[a].diagnostic else "C0" for a in gc.arms)]
        ax.bar(range(len(names)), means, yerr=errs, color=colors, capsize=3)
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right")
        ax.set_ylim(0, 100)
        ax.set_title(f"{sensor}: guides vs the robots' own")
        ax.set_ylabel(f"challenges failed % ({gc.paper.eval_family(gc.split)})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


RULE_COLUMNS = (
    ("all", "all scenes"),
    ("avoid", "avoidance frames"),
    ("rest", "the rest"),
    ("obstacle_scenes", "obstacle scenes"),
)


def rules_summary(res: dict) -> dict:
    """Mean and 95% interval over seeds of each rule's, each upload's and the bound's label error."""
    tables = list(res.get("rules", {}).values())
    if not tables:
        return {}

    def cells(get) -> dict:
        return {k: mean_ci([v for t in tables if (v := get(t).get(k)) is not None]) for k, _ in RULE_COLUMNS}

    rules = {r: cells(lambda t, r=r: t["rules"][r]) for r in tables[0]["rules"]}
    # uploads by sensor (the robots of a sensor pooled: one row per sensor, a value per robot and seed)
    by_sensor: dict[str, list[dict]] = defaultdict(list)
    for t in tables:
        for name, v in t["uploads"].items():
            by_sensor[name.rsplit("-", 1)[0]].append(v)
    uploads = {
        s: {k: mean_ci([v[k] for v in vs if v.get(k) is not None]) for k, _ in RULE_COLUMNS}
        for s, vs in by_sensor.items()
    }
    shares = {k: mean_ci([t["shares"][k] for t in tables]) for k in tables[0]["shares"]}
    return {"rules": rules, "uploads": uploads, "bound": cells(lambda t: t["best_upload_bound"]), "shares": shares}


def _rules_lines(res: dict) -> list[str]:
    summ = rules_summary(res)
    if not summ:
        return []
    head = " | ".join(w for _, w in RULE_COLUMNS)
    sh = summ["shares"]
    lines = [
        f"## Every rule's labels on the {res['rules_scale']}x database",
        "",
        "Label MAE against the expert, mean ± 95% over seeds, of every fusion rule on the scenes the guides "
        f"train on; avoidance frames: the expert off its lane for an obstacle by more than {AVOID_MIN} "
        f"({fmt_ci(sh['avoid'], 3)} of the scenes); obstacle scenes: the cloud's own segmentation shows an "
        f"obstacle ahead ({fmt_ci(sh['obstacle_scenes'], 3)}; `fil.guide.obstacle_repeats`). Below the rules, "
        "each sensor's uploads alone (their robots pooled), and the best upload scene by scene: a bound on any "
        "choice among the uploads, which needs the expert's labels to make.",
        "",
        f"| labels | {head} |",
        "|---|" + "---|" * len(RULE_COLUMNS),
    ]

    def row(label: str, c: dict) -> str:
        return f"| {label} | " + " | ".join(fmt_ci(c[k], 4) for k, _ in RULE_COLUMNS) + " |"

    lines += [row(f"`{name}`", c) for name, c in summ["rules"].items()]
    lines += [row(f"{name} uploads alone", c) for name, c in summ["uploads"].items()]
    lines.append(row("the best upload, scene by scene (bound)", summ["bound"]))
    return [*lines, ""]


# (the comparison's key in a cell, the key naming the arm it is paired with)
PAIRS = (
    ("vs_smaller", "smaller"),
    ("vs_median", "median_twin"),
    ("vs_preset", "preset_twin"),
    ("vs_uploads", "uploads_twin"),
    ("vs_sampling", "sampling_twin"),
)


def write_report(res: dict, gc: GuideStudyConfig, out: Path, command: str) -> Path:
    out = Path(out)
    summary = summarise(gc, res)
    family = gc.paper.eval_family(gc.split)
    png = f"guides-{gc.split}.png"
    _plot(gc, summary, out / png)
    parts = [p for p in res["parts"] if p["split"] == gc.split]  # the work folder is shared by both splits
    wall = sum(p["wall_s"] for p in parts) / 60
    lines = [
        f"# The guides' study: what a sensor's guide lacks ({gc.split} family: `{family}`)",
        "",
        f"Command: `{command}`. {len(gc.seeds)} seed(s) of the finished `{gc.size}` run in `{gc.source}` "
        f"(its robots' general policies are the uploads); {wall:.1f} min of this machine over "
        f"{len(parts)} part(s). Every guide is trained with the run's guide recipe "
        f"({gc.paper.guide_epochs} epochs, preset `{gc.paper.preset}` unless the arm names another) and driven "
        "in normal weather on the "
        f"seed's {gc.paper.eval_tracks} `{family}` track(s), {gc.paper.eval_starts} starts, beside the robots' "
        "own general policies on the same challenges. Differences: arm minus baseline in points of challenges "
        "failed, with the hierarchical bootstrap and paired-t 95% intervals over seeds; a word other than "
        "*within noise* needs both on the same side of zero.",
        "",
        "Arms: " + "; ".join(f"`{a}`: {ARM_WORDS[a]}" for a in gc.arms) + ".",
        "",
    ]
    if gc.split == "test":
        lines += [
            "This is the test family: read it as the confirmation of a choice made on the validation "
            "family, never as the place to make one.",
            "",
        ]
    for sensor, s in summary.items():
        lines += [
            f"## {sensor}",
            "",
            f"The robots' own general policies: {fmt_ci(s['local'])}% failed.",
            "",
            "| arm | scenes | labels vs expert MAE | guide's preset, train s | guide's best val MAE | failed % "
            "| vs local | vs `paper` |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for arm, c in s["arms"].items():
            note = " (diagnostic)" if c["diagnostic"] else ""
            same = f" (= `{c['same_as'][0]}`'s guide)" if c["same_as"] != [arm] else ""
            lines.append(
                f"| `{arm}`{note}{same} | {c['scenes']['mean']:.0f} | {fmt_ci(c['label_mae'], 4)} | "
                f"{', '.join(c['presets'])}, {fmt_ci(c['train_s'], 0)} | {fmt_ci(c['best_val_mae'], 4)} | "
                f"{fmt_ci(c['failed_pct'])} | {_ci(c['vs_local'])} | "
                f"{_ci(c['vs_paper']) if 'vs_paper' in c else '(baseline)'} |"
            )
        weathers = sorted({w for c in s["arms"].values() for w in c["label_mae_by_weather"]})
        lines += [
            "",
            "Labels' MAE against the expert by the scenes' weather (the scenes each arm's labels cover), and on "
            "the avoidance frames (where the expert steers off its lane for an obstacle by more than "
            f"{AVOID_MIN}) against the rest (n/a: labels kept from before this was measured, their scenes gone):",
            "",
            "| arm | " + " | ".join(weathers) + " | avoidance frames | the rest |",
            "|---|" + "---|" * (len(weathers) + 2),
        ]
        for arm, c in s["arms"].items():
            cells = [fmt_ci(c["label_mae_by_weather"].get(w, {"mean": None}), 4) for w in weathers]
            cells += [fmt_ci(c["label_mae_avoid"], 4), fmt_ci(c["label_mae_rest"], 4)]
            lines.append(f"| `{arm}` | " + " | ".join(cells) + " |")
        lines.append("")
    lines += _rules_lines(res)
    lines += [f"![guides]({png})", "", "## What we found", ""]
    for sensor, s in summary.items():
        for arm, c in s["arms"].items():
            if arm == "paper":
                lines.append(f"- **{sensor}**, `paper` guide vs the robots' own: {c['vs_local']['summary']}.")
            else:
                lines.append(f"- **{sensor}**, `{arm}` vs `paper`: {c['vs_paper']['summary']}.")
            for key, other in PAIRS:  # each arm against the arm it differs from in one respect
                if key in c:
                    lines.append(f"- **{sensor}**, `{arm}` vs `{c[other]}`: {c[key]['summary']}.")
    lines.append("")
    config = {"seeds": list(gc.seeds), "split": gc.split, "arms": list(gc.arms), "source": gc.source}
    results = {
        "config": config,
        "summary": summary,
        "guides": res["guides"],
        "evaluations": res["rows"],
        "rules_labels": rules_summary(res),
        "parts": res["parts"],
    }
    (out / "results.json").write_text(json.dumps(finite_json(results), indent=1, allow_nan=False))
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
