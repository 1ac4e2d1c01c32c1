"""The report: ``report.md`` (the primary endpoints first, then the paper's tables beside the paper's
numbers, the secondary paired comparisons, what we found in words taken from the intervals),
``results.json`` (every number, with per-challenge outcomes) and the PNG figures, in one folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

from experiments.analysis import (
    informative_weathers,
    primary_endpoints,
    relative_reduction,
    secondary_comparisons,
    seed_timings,
    stage_profile,
)
from experiments.config import CHOICES, INFORMATIVE_MARGIN_PP, WEATHER_CHECK_MAX_PCT, WEATHER_MODEL, ExperimentConfig
from experiments.outcomes import compact
from experiments.own_family import own_family_md, own_family_summary, split_rows
from experiments.plots import plot_differences, plot_fig10, plot_table1, plot_table2
from experiments.stats import fmt_ci
from experiments.tables import METHODS, curves, epochs_to_reach, table1, table2
from experiments.targets import targets_md, targets_table

# the paper's rows that match ours: Table 1 compares local and cloud (guide) controllers, Table 2
# general and transferred ones
PAPER_ROWS = {
    "table1": {"local": "local", "guide-median": "cloud"},
    "table2": {"local": "general", "fil-median": "transferred"},
}
TABLE1_HEAD = "| policy | hit the obstacle % | missed turns % | mistakes in straight % | all challenges % |"
FUSION_HEAD = "| rule | scenes | label std | spread between models (mean / p95) | fused vs expert MAE (audit) |"


def _clean(v: object) -> object:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def _cell(c: dict, counts: bool = True) -> str:
    s = fmt_ci(c)
    return f"{s} ({c['failed']}/{c['total']})" if counts else s


def _paper(paper: dict | None, table: str, sensor: str, method: str, column: str) -> str:
    """The paper's number for a cell, as " [paper x]", where the paper has that row and column."""
    if not paper or method not in PAPER_ROWS[table]:
        return ""
    t = paper.get(table, {})
    cols = t.get("columns") if table == "table1" else t.get("weathers")
    row = t.get(sensor, {}).get(PAPER_ROWS[table][method])
    if not cols or row is None or column not in cols:
        return ""
    return f" [paper {row[cols.index(column)]:g}]"


def _ci(ci: list | None) -> str:
    return "n/a" if ci is None else f"[{ci[0]:+.1f}, {ci[1]:+.1f}]"


def _mdd(c: dict) -> str:
    m, n = c.get("mdd80_pp"), c.get("seeds_for_20pct")
    return ("n/a" if m is None else f"{m:.1f}") + " / " + ("n/a" if n is None else str(n))


COMPARE_HEAD = (
    "| comparison | arm % | baseline % | difference (pp) | bootstrap 95% | paired t 95% | McNemar p | verdict |"
)


def _compare_row(c: dict) -> str:
    if "skipped" in c:
        return f"| {c['name']} | | | | | | | not computed: {c['skipped']} |"
    return (
        f"| {c['name']} | {c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | {c['diff_pp']:+.1f} | "
        f"{_ci(c['bootstrap_ci'])} | {_ci(c['t_ci'])} | {c['mcnemar_p']:.3g} | {c['verdict']} |"
    )


def _weather_line(cfg: ExperimentConfig) -> str:
    """What the bad weathers of Table 2 are, in physical units (the weather model of this checkout)."""
    if cfg.weather_model != WEATHER_MODEL:
        return f"Weather model `{cfg.weather_model}` (an earlier one), severity {cfg.severity}."
    from sim.weather import conditions  # noqa: PLC0415 (the world only where a report names its weather)

    bad = [w for w in cfg.weathers if w != "normal"]
    parts = "; ".join(f"{w}: {conditions(w, cfg.severity).describe()}" for w in bad)
    return f"Weather model `{cfg.weather_model}`, severity {cfg.severity}: {parts}."


def _check_text(cell: dict) -> str:
    pct = cell.get("check_pct")
    return "not checked" if pct is None else f"{pct:.1f}% failed when trained on it"


def _findings(primary: list[dict], secondary: list[dict], info: dict, red: dict, fusion: dict) -> list[str]:
    """Sentences whose words ("helps", "hurts", "within noise") come only from the paired intervals."""
    out = []
    for c in primary:
        if not c.get("defined"):
            out.append(f"- **{c['name']}**: {c['summary']}.")
            continue
        out.append(
            f"- **{c['name']}** ({', '.join(c['weathers'])}; {c['seeds']} seeds): {c['summary']}. With these "
            f"seeds the paired t test would detect a true difference of {_mdd(c).split(' / ')[0]} pp with 80% power."
        )
    by_verdict: dict[str, list[str]] = {}
    for c in secondary:
        if "verdict" in c:
            by_verdict.setdefault(c["verdict"], []).append(f"{c['name']} ({c['diff_pp']:+.1f} pp)")
    for v in ("helps", "hurts"):
        if v in by_verdict:
            word = "fails fewer challenges (both intervals below 0)" if v == "helps" else "fails more (both above 0)"
            out.append(f"- Secondary comparisons where the arm {word}: " + "; ".join(by_verdict[v]) + ".")
    n_noise = len(by_verdict.get("within noise", [])) + len(by_verdict.get("unclear (the intervals disagree)", []))
    out.append(f"- {n_noise} secondary comparisons are within noise or their two intervals disagree.")
    for sensor, ws in info.items():
        bad = [w for w, v in ws.items() if not v["informative"]]
        if bad and any("check_pct" in v for v in ws.values()):
            why = ", ".join(f"{w} ({_check_text(ws[w])})" for w in bad)
            out.append(
                f"- **{sensor}**: {why} left out of the headline: on the validation family even a policy trained "
                f"on that weather's own data failed more than {WEATHER_CHECK_MAX_PCT:g}% of challenges, so those "
                "cells measure the weather model, not FIL."
            )
        elif bad:
            out.append(
                f"- **{sensor}**: in {', '.join(bad)} the local and transferred policies together do no better "
                f"than {INFORMATIVE_MARGIN_PP:g} points under never steering: those cells measure the weather "
                "model, not FIL."
            )
    if red["mean"] is not None:
        out.append(
            f"- Mean relative reduction (transferred vs general) over the {red['defined']} cells where it is "
            f"defined: {100 * red['mean']:.1f}% (the paper: {red['paper_pct']}%). A secondary figure, unstable "
            "where a cell is near 0."
        )
    if "mean" in fusion and "audit_fused_mae" in fusion.get("median", {}):
        out.append(
            f"- Label quality on the expert-labelled audit scenes: median labels MAE "
            f"{fusion['median']['audit_fused_mae']:.4f}, mean labels {fusion['mean']['audit_fused_mae']:.4f} "
            "(mean over seeds)."
        )
    return out


def _fusion_summary(manifests: list[dict]) -> dict:
    out: dict = {}
    for rule in manifests[0]["fusion"]:
        keys = [k for k, v in manifests[0]["fusion"][rule].items() if isinstance(v, int | float)]
        out[rule] = {k: sum(m["fusion"][rule][k] for m in manifests) / len(manifests) for k in keys}
        # label quality against the audit subset, per private model (by robot role) and per scene family
        if all("audit_model_mae" in m["fusion"][rule] for m in manifests):
            robots = list(manifests[0]["fusion"][rule]["audit_model_mae"])
            out[rule]["audit_model_mae"] = {
                r: sum(m["fusion"][rule]["audit_model_mae"][r] for m in manifests) / len(manifests) for r in robots
            }
        if all("audit_by_family" in m["fusion"][rule] for m in manifests):
            fams = list(manifests[0]["fusion"][rule]["audit_by_family"])
            out[rule]["audit_by_family"] = {
                f: {
                    "fused_mae": sum(m["fusion"][rule]["audit_by_family"][f]["fused_mae"] for m in manifests)
                    / len(manifests),
                    "model_mae": {
                        r: sum(m["fusion"][rule]["audit_by_family"][f]["model_mae"][r] for m in manifests)
                        / len(manifests)
                        for r in manifests[0]["fusion"][rule]["audit_by_family"][f]["model_mae"]
                    },
                }
                for f in fams
            }
    return out


def _label_quality_md(fusion: dict) -> list[str]:
    """Audit MAE of the fused labels and of every private model, per scene family (mean over seeds)."""
    rules = [r for r, f in fusion.items() if "audit_by_family" in f]
    if not rules:
        return []
    first = fusion[rules[0]]["audit_by_family"]
    robots = list(next(iter(first.values()))["model_mae"])
    lines = [
        "",
        "Label quality per scene family: MAE against the expert on the audit subset (never trained on), of "
        "the fused labels of each rule and of each private model on its own sensor's view (mean over seeds).",
        "",
        "| scene family | " + " | ".join(f"fused, {r}" for r in rules) + " | " + " | ".join(robots) + " |",
        "|---|" + "---|" * (len(rules) + len(robots)),
    ]
    for fam in first:
        fused = [f"{fusion[r]['audit_by_family'][fam]['fused_mae']:.4f}" for r in rules]
        models = [f"{first[fam]['model_mae'][rb]:.4f}" for rb in robots]
        lines.append(f"| {fam} | " + " | ".join(fused + models) + " |")
    return lines


def _figures(out: Path, cfg: ExperimentConfig, primary: list[dict], t1: dict, t2: dict, cv: dict) -> None:
    """The report's figures: the primary endpoints, Table 1, Table 2 and Fig. 10."""
    plot_differences([c for c in primary if c.get("defined")], out / "endpoints.png", "Primary endpoints")
    plot_table1(t1, out / "table1.png")
    plot_table2(t2, cfg.weathers, out / "table2.png")
    plot_fig10(cv, out / "fig10.png")


def _table1_md(cfg: ExperimentConfig, t1: dict, paper: dict | None) -> list[str]:
    """Table 1 per sensor: each method's challenge failures by kind, with the paper's number beside."""
    md: list[str] = []
    for sensor in cfg.sensors:
        md += [f"### {sensor}", "", TABLE1_HEAD, "|---|---|---|---|---|"]
        for m, row in t1[sensor].items():
            md.append(
                f"| {METHODS[m]} | "
                + " | ".join(
                    _cell(row[k]) + _paper(paper, "table1", sensor, m, k)
                    for k in ("hit_obstacle_pct", "missed_turns_pct", "straight_mistakes_pct", "error_rate_pct")
                )
                + " |"
            )
        md.append("")
    return md


def _table2_md(cfg: ExperimentConfig, t2: dict, paper: dict | None) -> list[str]:
    """Table 2 per sensor: each policy's error rate by weather, with the paper's number beside."""
    md: list[str] = []
    for sensor in cfg.sensors:
        md += [
            f"### {sensor}",
            "",
            "| policy | " + " | ".join(cfg.weathers) + " | mean |",
            "|---|" + "---|" * (len(cfg.weathers) + 1),
        ]
        for m, row in t2[sensor].items():
            md.append(
                f"| {METHODS[m]} | "
                + " | ".join(_cell(row["weathers"][w]) + _paper(paper, "table2", sensor, m, w) for w in cfg.weathers)
                + f" | {fmt_ci(row['mean'])} |"
            )
        md.append("")
    return md


def _reused_lines(reused: dict | None, seeds: list[int]) -> list[str]:
    """The report's note on work taken from another run (``fil-experiment paper --reuse``)."""
    mine = sorted(int(s) for s in (reused or {}).get("from", {}) if int(s) in seeds)
    if not mine:
        return []
    runs = sorted({reused["from"][str(s)]["run"] for s in mine})
    # a record written before reuse could leave a sensor out names none trained afresh
    fresh = sorted({x for s in mine for x in reused["from"][str(s)].get("fresh", [])})
    kept = sorted({x for s in mine for x in reused["from"][str(s)].get("sensors", [])})
    which = f" of {', '.join(kept)}" if fresh else ""
    why = (
        f"in the cloud's database and in the preset of {', '.join(fresh)}, whose policies this run trains itself"
        if fresh
        else "in the cloud's database"
    )
    return [
        f"Seeds {', '.join(map(str, mine))} reuse the local, FedAvg and oracle policies{which} and every "
        f"evaluation of them and of the references from `{'`, `'.join(runs)}` ({len(reused['files'])} files, "
        f"listed with their SHA-256 in the work folder's `reused.json`): that run's configuration differs from "
        f"this one only {why} (`experiments/reuse.py`), and training is deterministic, so these are the "
        "policies this run would have trained. The wall time counts only this run's own work.",
        "",
    ]


def _obstacle_words(cfg) -> str:
    """The guides' obstacle sampling, where the run has one."""
    n = cfg.guide_obstacle_repeat
    return f" (a scene with an obstacle ahead {n}x an epoch)" if n > 1 else ""


def _sensor_presets(cfg) -> str:
    """The sensors whose policies take another preset, as the setup sentence names them."""
    sizes = dict(cfg.frame_sizes())
    return "".join(
        f" (`{p}` for {s}" + (f", its frames {sizes[s]}x{sizes[s]}" if s in sizes else "") + ")"
        for s, p in cfg.sensor_presets
    )


def _header_md(cfg: ExperimentConfig, size: str, seeds: list[int], family: str, run: dict) -> list[str]:
    """The title and what was run: command, wall time, robots, scenes, evaluation, training."""
    per_seed_machine = run["wall_s"] / len(seeds) if seeds else float("nan")
    return [
        f"# FIL experiments: the paper's tables over {len(seeds)} seeds ({size}, {run['split']} split: `{family}`)",
        "",
        f"Command: `{run['command']}`. Wall time {run['wall_s'] / 60:.1f} min on this machine over "
        f"{len(run['parts'])} part(s) ({cfg.workers} processes), {per_seed_machine / 60:.1f} min of the machine "
        "per seed.",
        "",
        *_reused_lines(run["reused"], seeds),
        f"Robots: {cfg.robots_per_sensor} per sensor ({', '.join(f'{s} in {f}' for s, f in cfg.robots)}), "
        f"{cfg.frames} demonstrations each over {cfg.robot_tracks} track(s) of its family (loss weighting "
        f"{cfg.weighting}); cloud scenes: {cfg.scene_frames} per family over {cfg.scene_tracks} track(s), "
        f"{cfg.scene_weather_share:.0%} in rain/snow/fog/dust at graded severities, from "
        f"{', '.join(cfg.scene_families)}; fusion rules {', '.join(cfg.rules)}; transfers "
        f"{', '.join(cfg.transfers)}; evaluation in the unseen `{family}` family, "
        f"{cfg.eval_tracks} track(s) of {cfg.eval_track_length:.0f} m per seed, {cfg.eval_starts} starts, "
        f"severity {cfg.severity} for rain/snow/fog/dust. Preset `{cfg.preset}`{_sensor_presets(cfg)}, "
        f"{cfg.epochs} epochs local and FedAvg "
        f"({cfg.fedavg_local_epochs} per round), {cfg.oracle_epochs} oracle, "
        f"{cfg.guide_epochs} guide{_obstacle_words(cfg)}, "
        f"{cfg.transfer_epochs} transfer. Seeds {seeds} (tracks, scenes and training seeds all change with the seed). "
        "Every policy of a seed drives the same challenges (same tracks, starts and weather seeds).",
        "",
    ]


def _primary_md(primary: list[dict]) -> list[str]:
    md = [
        "## Primary endpoints",
        "",
        "Declared in `experiments/config.py` before the run; differences are arm minus baseline in points of "
        "challenges failed (negative: the arm fails fewer). Intervals: hierarchical bootstrap (seeds, robots "
        "within a seed, tracks within a robot; 10,000 draws) and Student's t over the per-seed differences; a "
        "word other than *within noise* needs both intervals on the same side of zero. MDD: the smallest true "
        "difference the paired t test detects with 80% power at these seeds, from the measured spread; then "
        "the seeds needed to detect a 20% relative reduction of the baseline.",
        "",
        "| endpoint | weathers | arm % | baseline % | difference (pp) | bootstrap 95% | paired t 95% | verdict "
        "| MDD 80% (pp) / seeds for 20% |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in primary:
        if not c.get("defined"):
            md.append(f"| {c['name']} | none | | | | | | {c['summary']} | |")
            continue
        md.append(
            f"| {c['name']} | {', '.join(c['weathers'])} | {c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | "
            f"{c['diff_pp']:+.1f} | {_ci(c['bootstrap_ci'])} | {_ci(c['t_ci'])} | **{c['verdict']}** | {_mdd(c)} |"
        )
    return [*md, "", "![Primary endpoints](endpoints.png)", ""]


def _methods_md(cfg: ExperimentConfig) -> list[str]:
    return [
        "Cells below: mean ± half-width of the 95% interval over seeds (Student's t), then (failed/total) "
        f"challenges pooled over seeds and the {cfg.eval_robots} evaluated robot(s) per sensor; "
        "[paper x] is the paper's number for that cell (its Table 1 and Table 2 as printed; one run, no "
        "intervals; AirSim, not this world). These marginal intervals are not the comparison: the paired "
        "ones above and under *Secondary comparisons* are. Methods: *expert* = the privileged driver "
        "(ceiling); *never steers* = constant steering 0 (floor); *local only* = the robot's general policy "
        "from scratch; *FIL guide* = the cloud's guide of the sensor (trained on the cloud's scenes labelled "
        "by the fused private models); *FIL transferred* = the guide after layer transfer on the robot's data "
        "(head only, the paper; or with the last conv block); *FedAvg* = federated averaging among the robots "
        "of the sensor; *oracle* = one model trained on every robot's raw frames pooled (privacy-violating).",
        "",
    ]


def _tables_md(cfg: ExperimentConfig, family: str, t1: dict, t2: dict, paper: dict | None) -> list[str]:
    """Table 1, Table 2 and Fig. 10, each with its figure."""
    return [
        f"## Table 1: local vs cloud, normal weather, `{family}`",
        "",
        *_table1_md(cfg, t1, paper),
        "![Table 1](table1.png)",
        "",
        f"## Table 2: general vs transferred, error rate % by weather, `{family}`",
        "",
        _weather_line(cfg),
        "",
        *_table2_md(cfg, t2, paper),
        "![Table 2](table2.png)",
        "",
        "## Fig. 10: validation error per epoch, general vs transferred",
        "",
        "![Fig. 10](fig10.png)",
        "",
    ]


def _secondary_md(secondary: list[dict]) -> list[str]:
    return [
        "## Secondary comparisons (paired)",
        "",
        "Every other comparison the report makes, the same way as the primary endpoints. Table 1's kinds are "
        "the guide against the local policy on obstacles, turns and straights alone.",
        "",
        COMPARE_HEAD,
        "|---|---|---|---|---|---|---|---|",
        *(_compare_row(c) for c in secondary),
        "",
    ]


def _informative_md(cfg: ExperimentConfig, info: dict) -> list[str]:
    """Which weathers count for each sensor's Table 2 endpoint, and why."""
    if cfg.weather_check:
        rule = (
            "A bad weather counts for a sensor's Table 2 endpoint when the weather check (`fil-experiment "
            "weather`, on the validation family, declared in the config before this run) found that a policy "
            f"trained on that weather's own data fails at most {WEATHER_CHECK_MAX_PCT:g}% of its challenges; "
            "normal weather always counts. Each cell: the arms pooled vs the never-steering floor here, and "
            "the check's error."
        )
    else:
        rule = (
            "A weather counts for a sensor's Table 2 endpoint when its two arms (local and transferred, pooled "
            f"so that the choice favours neither) fail at least {INFORMATIVE_MARGIN_PP:g} points fewer "
            "challenges than never steering."
        )
    md = [
        "## Informative weathers",
        "",
        rule,
        "",
        "| sensor | " + " | ".join(cfg.weathers) + " |",
        "|---|" + "---|" * len(cfg.weathers),
    ]
    for sensor, ws in info.items():
        cells = (
            f"{v['arms_pooled_pct']:.1f} vs floor {v['floor_pct']:.1f}"
            + ("" if v.get("check_pct") is None else f", check {v['check_pct']:.1f}")
            + f": {'yes' if v['informative'] else 'no'}"
            for v in ws.values()
        )
        md.append(f"| {sensor} | " + " | ".join(cells) + " |")
    return md


def _fusion_md(fusion: dict) -> list[str]:
    md = ["## Fusion", "", FUSION_HEAD, "|---|---|---|---|---|"]
    for rule, f in fusion.items():
        md.append(
            f"| {rule} | {f['scenes']:.0f} | {f['label_std']:.3f} | {f['spread_mean']:.3f} / {f['spread_p95']:.3f} "
            f"| {f.get('audit_fused_mae', float('nan')):.4f} |"
        )
    return md + _label_quality_md(fusion)


def _timing_md(timing: dict, profile: dict) -> list[str]:
    md = ["", "## Time per seed", "", "| seed | training (one process) | trained and evaluated, into its part |"]
    md.append("|---|---|---|")
    for s_, t in timing.items():
        fin = "n/a" if t["finished_in_part_s"] is None else f"{t['finished_in_part_s'] / 60:.1f} min"
        md.append(f"| {s_} | {t['train_s'] / 60:.1f} min | {fin} |")
    total = sum(profile.values()) or 1.0
    return [
        *md,
        "",
        "Where a seed's time goes (process-seconds per seed, mean over seeds; two processes share the machine):",
        "",
        "| stage | s per seed | share |",
        "|---|---|---|",
        *(f"| {k} | {v:.0f} | {100 * v / total:.0f}% |" for k, v in profile.items()),
    ]


def _choices_md() -> list[str]:
    return [
        "",
        "## Design choices and their split",
        "",
        "| choice | split | note |",
        "|---|---|---|",
        *(f"| {k} | {v['split']} | {v['note']} |" for k, v in CHOICES.items()),
    ]


def _kept_md(cfg: ExperimentConfig, family: str, manifests: list[dict]) -> list[str]:
    return [
        "",
        "## Kept models",
        "",
        "Every trained policy is kept in `models/` (`models/index.json` lists path, sensor, family, seed, robot "
        "and role); re-drive one with `fil-sim evaluate --policy models/seed-1/rgb-1/general.safetensors "
        f"--family {family} --seeds {','.join(map(str, manifests[0]['eval_tracks']))} --starts {cfg.eval_starts} "
        f"--track-length {cfg.eval_track_length:.0f}`.",
    ]


def write_report(
    cfg: ExperimentConfig,
    size: str,
    manifests: list[dict],
    rows: list[dict],
    wall_s: float,
    out: Path,
    command: str,
    paper: dict | None = None,
    parts: list[dict] | None = None,
    split: str = "test",
    reused: dict | None = None,
) -> dict:
    """``reused``: the work folder's ``reused.json`` (experiments.reuse), when seeds reused another run's.
    Writes ``report.md`` (one section function each, in order), ``results.json`` and the figures."""
    out.mkdir(parents=True, exist_ok=True)
    parts = parts or []
    rows, own_rows = split_rows(rows)
    own = own_family_summary(own_rows)
    seeds = sorted(m["seed"] for m in manifests)
    family = cfg.eval_family(split)
    t1, t2 = table1(cfg, rows), table2(cfg, rows)
    cv, reach = curves(cfg, manifests), epochs_to_reach(cfg, manifests)
    info = informative_weathers(cfg, rows)
    primary = primary_endpoints(cfg, rows, info)
    secondary = secondary_comparisons(cfg, rows, info)
    red = relative_reduction(cfg, rows)
    timing = seed_timings(manifests, parts)
    profile = stage_profile(manifests, rows)
    fusion = _fusion_summary(manifests)
    targets = targets_table(cfg, rows, manifests, info, primary, red, own)
    _figures(out, cfg, primary, t1, t2, cv)

    run = {"wall_s": wall_s, "split": split, "command": command, "parts": parts, "reused": reused}
    md = [
        *_header_md(cfg, size, seeds, family, run),
        *_primary_md(primary),
        *targets_md(targets),
        *own_family_md(own),
        *_methods_md(cfg),
        *_tables_md(cfg, family, t1, t2, paper),
        *_secondary_md(secondary),
        *_informative_md(cfg, info),
        *["", "## What we found", "", *_findings(primary, secondary, info, red, fusion), ""],
        *_fusion_md(fusion),
        *_timing_md(timing, profile),
        *_choices_md(),
        *(_kept_md(cfg, family, manifests) if split == "test" else []),
    ]
    (out / "report.md").write_text("\n".join(md) + "\n")
    challenges, compact_rows = compact(rows)
    result = _clean(
        {
            "size": size,
            "split": split,
            "family": family,
            "command": command,
            "config": {**cfg.to_dict(), "seeds": seeds},
            "wall_s": wall_s,
            "parts": parts,
            "primary": primary,
            "comparisons": secondary,
            "informative_weathers": info,
            "table1": t1,
            "table2": t2,
            "fig10": cv,
            "epochs_to_reach": reach,
            "relative_reduction": red,
            "fusion": fusion,
            "paper": paper,
            "timings": {m["seed"]: m["timings"] for m in manifests},
            "seed_timings": timing,
            "stage_profile_s": profile,
            "choices": CHOICES,
            "challenges": challenges,
            "evaluations": compact_rows,
            "targets": targets,
            "own_family": {
                "summary": own,
                "evaluations": [{k: v for k, v in r.items() if k != "outcomes"} for r in own_rows],
            },
        }
    )
    (out / "results.json").write_text(json.dumps(result, indent=1, allow_nan=False))
    return result
