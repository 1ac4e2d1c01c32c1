"""Screening over rounds (``fil-experiment screening``): does a robot's record catch what one round misses?

The cloud flags an upload whose outputs steer against the fused labels or against most of the other
uploads, or barely vary beside the others' (``fil.fusion.disagreement.screen_verdicts``, what
``cloud_server.federation.labelling`` calls), and, where its line is set, whose mean disagreement score
over its robot's recent rounds passes ``HISTORY_Z_LINE`` median absolute deviations. The robustness study
measures one round; this study plays ``rounds`` rounds on the robustness study's cached outputs (every
upload variant of every robot on the same scenes, ``reports/robustness/work``): each round labels a
fresh, disjoint share of the scenes (a cloud that keeps collecting), the fleet and its faulty robots
stay, the output checks leave out what cannot be fused, the median fuses the rest, and every upload is
screened by each screen of ``ARMS``: the cloud's, with its robot's record, with the record scored in
every round (as it was before ``MIN_SCORED``), and the screens before.

Per fault and count (faulty robots of the fleet, every draw of the robustness study, every seed; and each
fleet with none faulty), by round: the share of faulty uploads flagged (detection) and the share of
honest uploads flagged (false alarms), per screen. And what the verdicts do to the labels: the audit
subset labelled by the median of the uploads each screen keeps after the first round (``exclude``), and
round by round under exclude with and without the record, against the clean fleet's. Nothing here trains
or drives.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.studies.robustness.study import CLEAN, COUNTS, draws_of, fleet_of


@dataclass(frozen=True)
class ScreeningConfig:
    source: str = "reports/robustness"  # a robustness study's folder (its work/seed-*/outputs.*)
    rounds: int = 8
    faults: tuple[str, ...] = ("random", "constant", "negated", "stale", "targeted", "scaled", "huge")
    counts: tuple[tuple[int, int], ...] = COUNTS
    draws: int = 3
    seeds: tuple[int, ...] | None = None
    clean: bool = True  # also play each fleet with no faulty robot (false alarms where nobody is faulty)


def _load(seed_dir: Path) -> tuple[dict, dict]:
    from safetensors.numpy import load_file  # noqa: PLC0415

    return json.loads((seed_dir / "outputs.json").read_text()), load_file(str(seed_dir / "outputs.safetensors"))


# the screens compared, by key: (its words in the report, screen_verdicts' keyword arguments beyond the
# round's figures, whether it reads the robot's record). "round" is the cloud's screen (no line on the size
# of the disagreement, this round or over rounds); "record" the cloud's with the record's line set
# (FIL_FUSION_SCREEN_HISTORY_Z=2); the rest are the screens before, each with the scores on any fleet
# (before MIN_SCORED): "anyfleet" the record as the cloud's default until 2026-12-18, "sized" with the
# one-round line at 3.5 too (the default until the evening of 2026-12-17), "major" that before the spread
# test, "corr" that before the majority's direction, "size" the disagreement's size alone (until 2026-12-17)
ARMS = ("record", "anyfleet", "round", "sized", "major", "corr", "size")
RECORDS = ("record", "anyfleet")  # the arms that read the robot's record
LABEL_ARMS = ("checks", "round", "record", "anyfleet")  # exclude's labels over the rounds, per arm


def _arm_kwargs(arm: str, corr, pairs, sd) -> dict:
    from fil.fusion.disagreement import HISTORY_Z_LINE, Z_LINE  # noqa: PLC0415

    line = {"z_max": Z_LINE, "min_scored": 1}
    return {
        "record": {"history_z_max": HISTORY_Z_LINE, "correlation": corr, "pair_correlation": pairs, "spread": sd},
        "anyfleet": {
            "history_z_max": HISTORY_Z_LINE,
            "min_scored": 1,
            "correlation": corr,
            "pair_correlation": pairs,
            "spread": sd,
        },
        "round": {"correlation": corr, "pair_correlation": pairs, "spread": sd},
        "sized": {**line, "correlation": corr, "pair_correlation": pairs, "spread": sd},
        "major": {**line, "correlation": corr, "pair_correlation": pairs},
        "corr": {**line, "correlation": corr},
        "size": {**line, "corr_min": None},
    }[arm]


def play_rounds(
    scene_out: np.ndarray,
    sensors: list[str],
    faulty_rows: set[int],
    rounds: int,
    rng: np.random.Generator,
    audit: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """``rounds`` rounds of one fleet (rows of ``scene_out``): per round and screen (``ARMS``), each row's
    flag; rows left out by the output checks are counted as caught (they are never fused). ``audit``: (the
    rows' outputs on the audit subset, the expert's labels): then also the audit error of the median of the
    rows each screen keeps after round 1 (``audit_mae``), and, round by round, of the rows exclude keeps
    under each of ``LABEL_ARMS`` (``checks``: none left out but by the checks, as ``flag`` fuses)."""
    from fil.fusion.disagreement import screen_verdicts  # noqa: PLC0415
    from fil.fusion.screen import screen_outputs  # noqa: PLC0415
    from fil.fusion.strategy import fuse_rows  # noqa: PLC0415 (the cloud's fusion step, fil.fusion.strategy)

    def audit_error(rows: list[int]) -> float:
        lab = fuse_rows(audit[0], rows, "median", sensors).labels
        return float(np.abs(lab - audit[1]).mean())

    chunks = np.array_split(rng.permutation(scene_out.shape[1]), rounds)
    history = {arm: {i: [] for i in range(scene_out.shape[0])} for arm in RECORDS}
    per_round, first_kept, by_round_mae = [], None, {arm: [] for arm in LABEL_ARMS}
    honest = [i for i in range(scene_out.shape[0]) if i not in faulty_rows]
    for chunk in chunks:
        out = scene_out[:, chunk]
        with np.errstate(all="ignore"):
            checks = screen_outputs(out)
        kept = [i for i, v in enumerate(checks) if v.ok]
        left = {i: True for i in range(out.shape[0]) if i not in kept}  # left out by the checks
        flags = {arm: dict(left) for arm in ARMS}
        if len(kept) > 1:
            fused = fuse_rows(out, kept, "median", sensors)
            dis, agree = fused.disagreement.tolist(), fused.agreement
            corr, pairs, sd = agree.correlation(), agree.pair_correlation(), agree.spread()
            for arm in ARMS:
                past = [history[arm][i] for i in kept] if arm in RECORDS else None
                verdicts = screen_verdicts(dis, past, **_arm_kwargs(arm, corr, pairs, sd))
                for j, i in enumerate(kept):
                    flags[arm][i] = verdicts[j].flagged
                    if arm in RECORDS:
                        history[arm][i].append(verdicts[j].score)
        if audit is not None:  # what exclude keeps this round (never every row left out)
            for arm in LABEL_ARMS:
                rows = kept if arm == "checks" else [i for i in kept if not flags[arm].get(i, False)] or list(kept)
                by_round_mae[arm].append(audit_error(rows))
        if first_kept is None:
            first_kept = {"checks": list(kept)}
            for arm in ("size", "corr", "major", "sized", "round"):
                first_kept[arm] = [i for i in kept if not flags[arm].get(i, False)] or list(kept)
        rd = {}
        for arm in ARMS:
            rd[f"caught_{arm}"] = [flags[arm].get(i, False) for i in sorted(faulty_rows)]
            rd[f"false_{arm}"] = [flags[arm].get(i, False) for i in honest if i in kept]
        per_round.append(rd)
    res: dict = {"rounds": per_round}
    if audit is not None and first_kept is not None:
        res["audit_mae"] = {name: audit_error(rows) for name, rows in first_kept.items()}
        res["rounds_mae"] = by_round_mae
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
        for k, n in ((0, n) for n in sorted({n for _, n in sc.counts})) if sc.clean else ():
            _play_fleet(sc, tally, robots, names, arrays, seed, k, n)
        for k, n in sc.counts:
            _play_fleet(sc, tally, robots, names, arrays, seed, k, n)
    rows = []
    for t in tally.values():
        by_round = [{key: (a / b if b else None) for key, (a, b) in acc.items()} for acc in t["rounds"]]
        row = {"fault": t["fault"], "count": t["count"], "fleets": t["fleets"], "by_round": by_round}
        row["audit_ratio"] = {name: float(np.mean(v)) for name, v in t["ratio"].items()}
        row["rounds_ratio"] = {name: float(np.mean(v)) for name, v in t["rounds_ratio"].items()}
        rows.append({**row, "last_round_counts": t["rounds"][-1]})
    return {"config": {**sc.__dict__, "seeds": [int(p.name.split("-")[1]) for p in seed_dirs]}, "rows": rows}


def _play_fleet(sc: ScreeningConfig, tally: dict, robots, names, arrays, seed: int, k: int, n: int) -> None:
    """Every draw and fault of ``k`` faulty robots in the ``n``-robot fleet (``k`` 0: the clean fleet, once)
    into ``tally``: flags by round, and the audit error against the same fleet with no faulty robot."""
    fleet = fleet_of(robots, n)
    sensors = [robots[i]["sensor"] for i in fleet]
    clean = [names.index(f"{robots[i]['name']}:honest") for i in fleet]
    clean_mae = _median_mae(arrays["audit"][clean], arrays["expert"], sensors)
    draws = [()] if k == 0 else draws_of(fleet, k, sc.draws, seed)
    for d, faulty in enumerate(draws):
        for fault in (CLEAN,) if k == 0 else sc.faults:
            pick = [names.index(f"{robots[i]['name']}:{fault if i in faulty else 'honest'}") for i in fleet]
            rows = {j for j, i in enumerate(fleet) if i in faulty}
            index = sc.faults.index(fault) if fault in sc.faults else len(sc.faults)
            rng = np.random.default_rng([seed, k, n, d, index, 7717])
            audit = (arrays["audit"][pick], arrays["expert"])
            res = play_rounds(arrays["scenes"][pick], sensors, rows, sc.rounds, rng, audit)
            empty = {"fault": fault, "count": [k, n], "fleets": 0, "rounds": [None] * sc.rounds}
            t = tally.setdefault(f"{fault} {k}/{n}", {**empty, "ratio": {}, "rounds_ratio": {}})
            t["fleets"] += 1
            for name, mae in res["audit_mae"].items():  # against the same fleet with no fault
                t["ratio"].setdefault(name, []).append(mae / clean_mae)
            for name, maes in res["rounds_mae"].items():  # the mean over the rounds, per fleet
                t["rounds_ratio"].setdefault(name, []).append(float(np.mean(maes)) / clean_mae)
            for r, rd in enumerate(res["rounds"]):
                acc = t["rounds"][r] or {key: [0, 0] for key in rd}
                for key, flags in rd.items():
                    acc[key][0] += sum(flags)
                    acc[key][1] += len(flags)
                t["rounds"][r] = acc


ARM_WORDS = {
    "round": "screen",
    "record": "with the record",
    "anyfleet": "record, any fleet",
    "sized": "with the size line",
    "major": "before the spread",
    "corr": "labels' direction",
    "size": "size alone",
}


def worst_over_rounds(res: dict, arm: str, counts: tuple[tuple[int, int], ...] = ((1, 3), (2, 6))) -> tuple:
    """(the worst mean label error over the rounds with exclude under ``arm``, as a multiple of the clean
    fleet's, over every fault at ``counts``; that row's fault and count), or (None, None, None)."""
    rows = [r for r in res["rows"] if tuple(r["count"]) in counts and arm in r.get("rounds_ratio", {})]
    if not rows:
        return None, None, None
    r = max(rows, key=lambda x: x["rounds_ratio"][arm])
    return r["rounds_ratio"][arm], r["fault"], tuple(r["count"])


def _ratio_rows(res: dict, field: str, keys: tuple[str, ...]) -> list[str]:
    """One table row per fault and count: ``field``'s ratio under each of ``keys``."""
    out = []
    for r in sorted(res["rows"], key=lambda x: (x["count"], x["fault"])):
        a = r.get(field) or {}
        cells = " | ".join(f"{a[k]:.2f}x" if k in a else "-" for k in keys)
        out.append(f"| {r['fault']} | {r['count'][0]}/{r['count'][1]} | {cells} |")
    return out


def write_screening(res: dict, out: Path, command: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    cfg = res["config"]
    last = cfg["rounds"]
    arms = ("round", "record", "anyfleet", "sized", "major", "corr", "size")
    words = " / ".join(ARM_WORDS[a] for a in arms)
    md = [
        f"# Screening over {last} rounds: the robot's record against one round's score (seeds {cfg['seeds']})",
        "",
        f"Command: `{command}`. Each round labels a fresh share of the cached scenes (1/{last} of them) with "
        "the median of the uploads the output checks keep; an upload is flagged by `screen_verdicts`. "
        "The screen (the cloud's default): its correlation with the fused labels below 0, or its outputs "
        "correlating negatively with most of the other uploads while those so opposed are a minority, or "
        "its outputs' standard deviation below 0.05 of the median upload's. With the record: also its mean "
        "disagreement score over its robot's last rounds above 2.0 median absolute deviations "
        "(`FIL_FUSION_SCREEN_HISTORY_Z=2`, the cloud's default until 2026-12-18), scored only in rounds of "
        "5 uploads or more; record, any fleet: that scored in every round (as until 2026-12-18). The "
        "screens before, on one round's figures, scored in every round: with the size line, the screen "
        "and this round's modified z-score of its disagreement above 3.5 (the cloud's one-round line until "
        "the evening of 2026-12-17); before the spread: that, without the spread test; labels' direction: "
        "also without the majority's direction; size alone: the disagreement's size only (as the cloud "
        "screened until 2026-12-17). Caught: the share of faulty uploads flagged or left out "
        "by the checks; false alarms: the share of honest uploads flagged. Faulty 0: the same fleets with "
        "no faulty robot. Every draw of the robustness study and every seed pooled.",
        "",
        f"| fault | faulty/fleet | fleets | caught, round 1 | caught, round {last}: {words} | false alarms, "
        f"round {last}: {words} |",
        "|---|---|---|---|---|---|",
    ]

    def pct(a: int, b: int) -> str:
        return "n/a" if not b else f"{100 * a / b:.0f}% ({a}/{b})"

    def cell(end: dict, key: str) -> str:
        return pct(*end[key]) if key in end else "-"

    order = sorted(res["rows"], key=lambda x: (x["count"][0] > 0, x["fault"], x["count"]))
    for r in order:
        first, end = r["by_round"][0], r["last_round_counts"]
        caught1 = "n/a" if first.get("caught_round") is None else f"{100 * first['caught_round']:.0f}%"
        caught = " / ".join(cell(end, f"caught_{a}") for a in arms)
        false = " / ".join(cell(end, f"false_{a}") for a in arms)
        md.append(
            f"| {r['fault']} | {r['count'][0]}/{r['count'][1]} | {r['fleets']} | {caught1} | {caught} | {false} |"
        )
    if any(r.get("rounds_ratio") for r in res["rows"]):
        md += [
            "",
            f"## Label error over the {last} rounds (exclude)",
            "",
            "Each round's audit error of the median of the uploads that round's verdicts keep (checks only: "
            "none left out but by the output checks, which is what `FIL_FUSION_SCREEN=flag` fuses), averaged "
            "over the rounds, as a multiple of the same fleet's error with no faulty robot and no screen; "
            "mean over fleets.",
            "",
            "| fault | faulty/fleet | checks only (flag) | screen (exclude, the default) | with the record | "
            "record, any fleet |",
            "|---|---|---|---|---|---|",
        ]
        md += _ratio_rows(res, "rounds_ratio", LABEL_ARMS)
        md += ["", "Worst over faults at 1 of 3 and 2 of 6:"]
        names = ("checks only (flag)", "screen", "with the record", "record, any fleet")
        for arm, name in zip(LABEL_ARMS, names, strict=True):
            worst, fault, count = worst_over_rounds(res, arm)
            if worst is not None:
                md.append(f"- {name}: {worst:.2f}x ({fault}, {count[0]} of {count[1]})")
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
        md += _ratio_rows(res, "audit_ratio", ("checks", "size", "corr", "major", "sized", "round"))
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path
