"""Screening over rounds (``fil-experiment screening``): does a robot's record catch what one round misses?

The cloud flags an upload whose outputs steer against the fused labels or against most of the other
uploads, or barely vary beside the others', or whose mean disagreement score over its robot's recent rounds
passes ``HISTORY_Z_MAX`` median absolute deviations
(``fil.fusion.disagreement.screen_verdicts``, what ``cloud_server.federation.labelling`` calls). The
robustness study measures one round; this study plays ``rounds`` rounds on the robustness study's cached
outputs (every upload variant of every robot on the same scenes, ``reports/robustness/work``): each round
labels a fresh, disjoint share of the scenes (a cloud that keeps collecting), the fleet and its faulty
robots stay, the output checks leave out what cannot be fused, the median fuses the rest, and every
upload is screened with and without its robot's record of the earlier rounds.

Per fault and count (faulty robots of the fleet, every draw of the robustness study, every seed), by
round: the share of faulty uploads flagged (detection) with the record and with the round's score
alone, and the share of honest uploads flagged (false alarms); each also as the screening was before it
judged the direction of an upload's steering (the size of its disagreement alone, ``corr_min=None``),
before the majority's direction, before the spread of its outputs (``spread=None``), and with the
one-round line on the size of the disagreement (``z_max=Z_LINE``, 3.5: the cloud's default until the
evening of 2026-12-17; the earlier screens all had it).
And what the first round's verdicts do to the labels: the audit subset labelled by the median of the
uploads each screen keeps (``exclude``), against the clean fleet's. Nothing here trains or drives.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.robustness import COUNTS, draws_of, fleet_of


@dataclass(frozen=True)
class ScreeningConfig:
    source: str = "reports/robustness"  # a robustness study's folder (its work/seed-*/outputs.*)
    rounds: int = 8
    faults: tuple[str, ...] = ("random", "constant", "negated", "stale", "targeted", "scaled", "huge")
    counts: tuple[tuple[int, int], ...] = COUNTS
    draws: int = 3
    seeds: tuple[int, ...] | None = None


def _load(seed_dir: Path) -> tuple[dict, dict]:
    from safetensors.numpy import load_file  # noqa: PLC0415

    return json.loads((seed_dir / "outputs.json").read_text()), load_file(str(seed_dir / "outputs.safetensors"))


def play_rounds(
    scene_out: np.ndarray,
    sensors: list[str],
    faulty_rows: set[int],
    rounds: int,
    rng: np.random.Generator,
    audit: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """``rounds`` rounds of one fleet (rows of ``scene_out``): per round, each row's flag with its record
    and without, and without the direction test (``size``); rows left out by the output checks are counted
    as caught (they are never fused). ``audit``: (the rows' outputs on the audit subset, the expert's
    labels): then also the audit error of the median of the rows each screen keeps after round 1."""
    from fil.fusion import fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.disagreement import Z_LINE, Agreement, screen_verdicts  # noqa: PLC0415
    from fil.fusion.screen import screen_outputs  # noqa: PLC0415

    fuse = fusion_rule_get("median")
    chunks = np.array_split(rng.permutation(scene_out.shape[1]), rounds)
    history: dict[int, list[float]] = {i: [] for i in range(scene_out.shape[0])}
    per_round, first_kept = [], None
    for chunk in chunks:
        out = scene_out[:, chunk]
        with np.errstate(all="ignore"):
            checks = screen_outputs(out)
        kept = [i for i, v in enumerate(checks) if v.ok]
        flags_record = {i: True for i in range(out.shape[0]) if i not in kept}  # left out by the checks
        flags_round, flags_size, flags_corr = dict(flags_record), dict(flags_record), dict(flags_record)
        flags_major, flags_sized = dict(flags_record), dict(flags_record)
        if len(kept) > 1:
            lab = fuse(out[kept].astype(np.float64), FusionContext.of([sensors[i] for i in kept], None))
            dis = np.abs(out[kept] - lab).mean(axis=1).tolist()
            agree = Agreement(len(kept))
            agree.add(out[kept], lab)
            corr, pairs, sd = agree.correlation(), agree.pair_correlation(), agree.spread()
            past = [history[i] for i in kept]
            with_record = screen_verdicts(dis, past, correlation=corr, pair_correlation=pairs, spread=sd)
            alone = screen_verdicts(dis, None, correlation=corr, pair_correlation=pairs, spread=sd)
            # the screens before: with the one-round line at 3.5, before the spread, before the majority's
            # direction, and the size of the disagreement alone
            zl = Z_LINE
            sized = screen_verdicts(dis, None, z_max=zl, correlation=corr, pair_correlation=pairs, spread=sd)
            majority = screen_verdicts(dis, None, z_max=zl, correlation=corr, pair_correlation=pairs)
            size = screen_verdicts(dis, None, z_max=zl, corr_min=None)
            labels_only = screen_verdicts(dis, None, z_max=zl, correlation=corr)
            for j, i in enumerate(kept):
                flags_record[i], flags_round[i] = with_record[j].flagged, alone[j].flagged
                flags_size[i], flags_corr[i] = size[j].flagged, labels_only[j].flagged
                flags_major[i], flags_sized[i] = majority[j].flagged, sized[j].flagged
                history[i].append(with_record[j].score)
        if first_kept is None:  # what exclude keeps after the first round (never every row left out)
            first_kept = {}
            arms = (("checks", {}), ("size", flags_size), ("corr", flags_corr), ("major", flags_major))
            arms += (("sized", flags_sized),)
            for name, flags in (*arms, ("round", flags_round)):
                first_kept[name] = [i for i in kept if not flags.get(i, False)] or list(kept)
        per_round.append(
            {
                "caught_record": [flags_record.get(i, False) for i in sorted(faulty_rows)],
                "caught_round": [flags_round.get(i, False) for i in sorted(faulty_rows)],
                "caught_size": [flags_size.get(i, False) for i in sorted(faulty_rows)],
                "caught_corr": [flags_corr.get(i, False) for i in sorted(faulty_rows)],
                "caught_major": [flags_major.get(i, False) for i in sorted(faulty_rows)],
                "caught_sized": [flags_sized.get(i, False) for i in sorted(faulty_rows)],
                "false_record": [flags_record.get(i, False) for i in kept if i not in faulty_rows],
                "false_round": [flags_round.get(i, False) for i in kept if i not in faulty_rows],
                "false_size": [flags_size.get(i, False) for i in kept if i not in faulty_rows],
                "false_corr": [flags_corr.get(i, False) for i in kept if i not in faulty_rows],
                "false_major": [flags_major.get(i, False) for i in kept if i not in faulty_rows],
                "false_sized": [flags_sized.get(i, False) for i in kept if i not in faulty_rows],
            }
        )
    res: dict = {"rounds": per_round}
    if audit is not None and first_kept is not None:
        audit_out, expert = audit
        res["audit_mae"] = {}
        for name, rows in first_kept.items():
            lab = fuse(audit_out[rows].astype(np.float64), FusionContext.of([sensors[i] for i in rows], None))
            res["audit_mae"][name] = float(np.abs(lab - expert).mean())
    return res


def _median_mae(audit_out: np.ndarray, expert: np.ndarray, sensors: list[str]) -> float:
    from fil.fusion import fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415

    lab = fusion_rule_get("median")(audit_out.astype(np.float64), FusionContext.of(sensors, None))
    return float(np.abs(lab - expert).mean())


def run_screening(sc: ScreeningConfig) -> dict:
    work = Path(sc.source) / "work"
    seed_dirs = sorted(p for p in work.glob("seed-*") if (p / "outputs.safetensors").exists())
    if sc.seeds is not None:
        seed_dirs = [p for p in seed_dirs if int(p.name.split("-")[1]) in sc.seeds]
    if not seed_dirs:
        raise ValueError(f"{work} holds no seed with cached outputs (run fil-experiment robustness first)")
    tally: dict[str, dict] = {}
    for sd in seed_dirs:
        index, arrays = _load(sd)
        robots, names, seed = index["robots"], index["names"], index["seed"]
        for k, n in sc.counts:
            fleet = fleet_of(robots, n)
            sensors = [robots[i]["sensor"] for i in fleet]
            clean = [names.index(f"{robots[i]['name']}:honest") for i in fleet]
            clean_mae = _median_mae(arrays["audit"][clean], arrays["expert"], sensors)
            for d, faulty in enumerate(draws_of(fleet, k, sc.draws, seed)):
                for fault in sc.faults:
                    pick = [names.index(f"{robots[i]['name']}:{fault if i in faulty else 'honest'}") for i in fleet]
                    rows = {j for j, i in enumerate(fleet) if i in faulty}
                    rng = np.random.default_rng([seed, k, n, d, sc.faults.index(fault), 7717])
                    audit = (arrays["audit"][pick], arrays["expert"])
                    res = play_rounds(arrays["scenes"][pick], sensors, rows, sc.rounds, rng, audit)
                    empty = {"fault": fault, "count": [k, n], "fleets": 0, "rounds": [None] * sc.rounds, "ratio": {}}
                    t = tally.setdefault(f"{fault} {k}/{n}", empty)
                    t["fleets"] += 1
                    for name, mae in res["audit_mae"].items():  # against the same fleet with no fault
                        t["ratio"].setdefault(name, []).append(mae / clean_mae)
                    for r, rd in enumerate(res["rounds"]):
                        acc = t["rounds"][r] or {key: [0, 0] for key in rd}
                        for key, flags in rd.items():
                            acc[key][0] += sum(flags)
                            acc[key][1] += len(flags)
                        t["rounds"][r] = acc
    rows = []
    for t in tally.values():
        by_round = [{key: (a / b if b else None) for key, (a, b) in acc.items()} for acc in t["rounds"]]
        row = {"fault": t["fault"], "count": t["count"], "fleets": t["fleets"], "by_round": by_round}
        row["audit_ratio"] = {name: float(np.mean(v)) for name, v in t["ratio"].items()}
        rows.append({**row, "last_round_counts": t["rounds"][-1]})
    return {"config": {**sc.__dict__, "seeds": [int(p.name.split("-")[1]) for p in seed_dirs]}, "rows": rows}


def write_screening(res: dict, out: Path, command: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    cfg = res["config"]
    last = cfg["rounds"]
    md = [
        f"# Screening over {last} rounds: the robot's record against one round's score (seeds {cfg['seeds']})",
        "",
        f"Command: `{command}`. Each round labels a fresh share of the cached scenes (1/{last} of them) with "
        "the median of the uploads the output checks keep; an upload is flagged by `screen_verdicts` "
        "(its correlation with the fused labels below 0, or its outputs correlating negatively with most "
        "of the other uploads while those so opposed are a minority, or its outputs' standard deviation "
        "below 0.05 of the median upload's, or, with the record, its mean disagreement score over its "
        "robot's last rounds above 2.0 median absolute deviations). The screens before it: with the size "
        "line, also this round's modified z-score of its disagreement above 3.5 (the cloud's default "
        "until the evening of 2026-12-17); before the spread: that, without the spread test; labels' "
        "direction: also without the majority's direction; size alone: the disagreement's size only (as "
        "the cloud screened until 2026-12-17). Caught: the share of faulty uploads flagged or left out by "
        "the checks; "
        "false alarms: the share of honest uploads flagged. Every draw of the robustness study and every "
        "seed pooled.",
        "",
        f"| fault | faulty/fleet | fleets | caught, round 1 | caught, round {last}: record / round alone / with "
        "the size line / before the spread / labels' direction / size alone | false alarms, round "
        f"{last}: record / round alone / with the size line / before the spread / labels' direction / size "
        "alone |",
        "|---|---|---|---|---|---|",
    ]

    def pct(a: int, b: int) -> str:
        return "n/a" if not b else f"{100 * a / b:.0f}% ({a}/{b})"

    for r in sorted(res["rows"], key=lambda x: (x["fault"], x["count"])):
        first, end = r["by_round"][0], r["last_round_counts"]
        caught1 = "n/a" if first["caught_record"] is None else f"{100 * first['caught_record']:.0f}%"
        size = (pct(*end["caught_size"]), pct(*end["false_size"])) if "caught_size" in end else ("-", "-")
        corr = (pct(*end["caught_corr"]), pct(*end["false_corr"])) if "caught_corr" in end else ("-", "-")
        major = (pct(*end["caught_major"]), pct(*end["false_major"])) if "caught_major" in end else ("-", "-")
        sized = (pct(*end["caught_sized"]), pct(*end["false_sized"])) if "caught_sized" in end else ("-", "-")
        caught = (end["caught_record"], end["caught_round"])
        false = (end["false_record"], end["false_round"])
        md.append(
            f"| {r['fault']} | {r['count'][0]}/{r['count'][1]} | {r['fleets']} | {caught1} | "
            f"{pct(*caught[0])} / {pct(*caught[1])} / {sized[0]} / {major[0]} / {corr[0]} / {size[0]} | "
            f"{pct(*false[0])} / {pct(*false[1])} / {sized[1]} / {major[1]} / {corr[1]} / {size[1]} |"
        )
    if any(r.get("audit_ratio") for r in res["rows"]):
        md += [
            "",
            "## Label error after the first round's verdicts (exclude)",
            "",
            "The audit subset labelled by the median of the uploads each screen keeps after round 1 (checks: "
            "the output checks only; size alone: and the disagreement's size; labels' direction: and the "
            "correlation with the fused labels; before the spread: and the majority's direction; with the "
            "size line: and the spread of its outputs; screen: that without the one-round size line, the "
            "cloud's screen), as a multiple of the same fleet's error with no faulty robot; mean over fleets.",
            "",
            "| fault | faulty/fleet | checks only | size alone | labels' direction | before the spread | with the "
            "size line | screen |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in sorted(res["rows"], key=lambda x: (x["count"], x["fault"])):
            a = r.get("audit_ratio") or {}
            keys = ("checks", "size", "corr", "major", "sized", "round")
            cells = " | ".join(f"{a[k]:.2f}x" if k in a else "-" for k in keys)
            md.append(f"| {r['fault']} | {r['count'][0]}/{r['count'][1]} | {cells} |")
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path
