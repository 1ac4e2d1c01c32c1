"""The test bed's analysis and report (issue 35): FIL on fresh drawn worlds against two references.

The *label oracle* is a guide trained exactly as FIL's, on the same cloud scenes, with the expert's labels
(what FIL would give with perfect fusion); the *pooled-data oracle* is the robots' own demonstrations pooled
(federated learning's centralised baseline). Every figure is paired on the same challenges and nests as
the run does: seeds (independent fleets), robots within a seed, worlds within a robot (one track on each
fresh draw), challenges within a world (experiments.paired).

- The gate: for every sensor the label oracle fails at most ``GATE_MAX_PCT`` of challenges in normal weather,
  and the sensor's local policy fails at least ``GATE_HEADROOM_PP`` points more. Where it fails, a sensor's
  gap closure is not reported, only differences.
- Gap closure: (local - X) / (local - reference), X the served guide or a transferred policy, against the
  label oracle and against the pooled-data oracle; its interval is the hierarchical bootstrap with both
  differences drawn on the same resamples (a ratio has no paired t).
- Label error by scene kind: the fused labels against the expert's on the cloud's own scenes (obstacle
  ahead, turn, straight), from each seed's fusion statistics.
- Primary endpoints, declared before the sealed exam ran: per sensor, the served guide and the paper's
  head-only transfer against local. Each has a two-sided paired t test over the seeds (the independent unit);
  Holm's step-down adjustment over all of them controls the family-wise error, and a verdict is said only
  where the adjusted p is below ``ALPHA``.
- The targets table: issue 35's targets, each met, missed or not measured here, with its numbers. The gate
  is read from a validation report (``gate_from``): it is checked on validation draws only.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments.config import ExperimentConfig
from experiments.paired import _boot_stat, _draw, compare, paired_units
from experiments.pipeline import LABEL_ORACLE
from experiments.stats import finite_json

GATE_MAX_PCT = 15.0
GATE_HEADROOM_PP = 10.0
HOME_MAX_PCT = 15.0  # a local policy failing more than this at home is flagged beside the gate
ARMS = ("guide-median", "fil-median", "fil-median-all")  # what FIL gives a robot: the guide, its transfers
METHODS = ("local", *ARMS, "fedavg", "oracle", LABEL_ORACLE)
NAMES = {
    "local": "local (one home draw)",
    "guide-median": "FIL guide (median labels)",
    "fil-median": "FIL transferred (head only, the paper's)",
    "fil-median-all": "FIL transferred (every layer)",
    "fedavg": "FedAvg (same-sensor robots)",
    "oracle": "pooled-data oracle",
    LABEL_ORACLE: "label oracle (expert labels, same scenes)",
    "straight": "never steering (floor)",
    "expert": "expert (ceiling)",
}
SHORT = {
    "guide-median": "guide",
    "guide-head": "guide, head",
    "guide-all": "guide, every layer",
    "fil-median": "transfer (head)",
    "fil-median-all": "transfer (all)",
    "oracle": "pooled oracle",
    LABEL_ORACLE: "label oracle",
    "straight": "never steer",
}
SAMPLES = 10_000
ALPHA = 0.05
PRIMARY_ARMS = ("guide-median", "fil-median")  # the served guide and the paper's transfer, per sensor
ARM_FIL = "fil-median"  # "FIL" in the targets: the paper's method, the guide transferred head only
CLOSURE_TARGET = 0.5
ORACLE_RATIO_TARGET = 1.25
REDUCTION_TARGET = 30.0
SEED_MINUTES_TARGET = 60.0
SEEDS_TARGET = 6


def _by_obstacle(rows: list[dict], sensor: str) -> dict:
    """{obstacle kind: {method: [failed, total]}} over every evaluation of ``sensor`` in normal weather (the
    never-steering floor beside them): which obstacles a policy does not avoid, pooled, without intervals."""
    out: dict[str, dict[str, list[int]]] = {}
    for r in rows:
        if r["weather"] != "normal" or r["method"] not in (*METHODS, "straight"):
            continue
        if r["sensor"] != sensor and r["method"] != "straight":
            continue
        for o in r.get("outcomes", ()):
            if o["kind"] == "obstacle":
                cell = out.setdefault(o["detail"] or "?", {}).setdefault(r["method"], [0, 0])
                cell[0] += not o["passed"]
                cell[1] += 1
    return {k: out[k] for k in sorted(out)}


def _level_ci(u, which: str, samples: int = SAMPLES, seed: int = 0) -> tuple[float, float]:
    """95% hierarchical bootstrap interval of one side's failure rate (``fa`` or ``fb``)."""
    idx = _draw(u.fa.shape, samples, np.random.default_rng(seed))
    v = _boot_stat(getattr(u, which), u.n, idx)
    lo, hi = np.percentile(v, [2.5, 97.5])
    return float(lo), float(hi)


def closure(rows: list[dict], arm: str, reference: str, sensor: str, samples: int = SAMPLES, seed: int = 0) -> dict:
    """(local - arm) / (local - reference) with its bootstrap interval, both differences on the same draws."""
    ua = paired_units(rows, arm, "local", sensor, ("normal",))
    ur = paired_units(rows, reference, "local", sensor, ("normal",))
    if ua.fa.shape != ur.fa.shape or not np.array_equal(ua.n, ur.n):
        raise ValueError(f"{arm} and {reference} were not driven on the same challenges for {sensor}")
    gap = ua.baseline_pct - ur.arm_pct
    point = (ua.baseline_pct - ua.arm_pct) / gap if gap > 0 else float("nan")
    idx = _draw(ua.fa.shape, samples, np.random.default_rng(seed))
    local = _boot_stat(ua.fb, ua.n, idx)
    num, den = local - _boot_stat(ua.fa, ua.n, idx), local - _boot_stat(ur.fa, ua.n, idx)
    ok = den > 0
    ratio = num[ok] / den[ok]
    lo, hi = np.percentile(ratio, [2.5, 97.5]) if ok.any() else (float("nan"), float("nan"))
    return {
        "arm": arm,
        "reference": reference,
        "sensor": sensor,
        "gap_pp": gap,
        "closure": point,
        "bootstrap_ci": [float(lo), float(hi)],
        "resamples_without_gap": float(1.0 - ok.mean()),
    }


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given: the k-th smallest is multiplied by (m - k + 1),
    made monotone and capped at 1 (it controls the family-wise error rate at any dependence)."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    out, running = [1.0] * m, 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * pvalues[i]))
        out[i] = running
    return out


def seed_t_p(diffs: np.ndarray) -> float | None:
    """Two-sided p of the paired t test that the mean per-seed difference is zero (None with one seed)."""
    from scipy import stats  # noqa: PLC0415

    if len(diffs) < 2:
        return None
    sd = float(diffs.std(ddof=1))
    if sd == 0.0:  # every seed the same difference: certain if it is not zero
        return 1.0 if float(diffs.mean()) == 0.0 else 0.0
    return float(stats.ttest_1samp(diffs, 0.0).pvalue)


def primary_endpoints(rows: list[dict], sensors: tuple[str, ...]) -> list[dict]:
    """Per sensor and primary arm: the difference against local with its paired-t p over seeds and Holm's
    adjusted p over every endpoint measured; the verdict is the adjusted test's."""
    found = []
    for sensor in sensors:
        for arm in PRIMARY_ARMS:
            try:
                u = paired_units(rows, arm, "local", sensor, ("normal",))
            except ValueError:
                continue
            d = u.per_seed_diff()
            found.append({"sensor": sensor, "arm": arm, "diff_pp": u.diff_pp, "seeds": len(d), "p": seed_t_p(d)})
    tested = [e for e in found if e["p"] is not None]
    for e, adj in zip(tested, holm([e["p"] for e in tested]), strict=True):
        e["p_holm"] = adj
    for e in found:
        adj = e.get("p_holm")
        if adj is None:
            e["p_holm"], e["verdict"] = None, "n/a (one seed)"
        elif adj < ALPHA:
            e["verdict"] = "helps" if e["diff_pp"] < 0 else "hurts"
        else:
            e["verdict"] = "not shown (Holm)"
    return found


def _target(name: str, met: bool | None, value: str) -> dict:
    return {"target": name, "met": met, "value": value}


def _gate_target(gate_from: dict | None) -> dict:
    name = (
        f"gate: label oracle <= {GATE_MAX_PCT:.0f}% and local - label oracle >= {GATE_HEADROOM_PP:.0f} pp, every sensor"
    )
    if not gate_from:
        return _target(name, None, "not given (checked on validation draws: --gate-from)")
    cells = [
        f"{s} {g['label_oracle_pct']:.1f}% / {g['headroom_pp']:+.1f} pp" + ("" if g["met"] else " (missed)")
        for s, g in gate_from.items()
    ]
    return _target(name, all(g["met"] for g in gate_from.values()), "validation: " + "; ".join(cells))


def _newcomer_target(newcomer: dict | None, sensors: list[str] | None = None) -> dict:
    """From a newcomer study's results.json on this run's fleets: per sensor, in how many seeds each of the
    guide's starts reaches scratch's error at the most frames with a third of them or fewer. A sensor of
    ``sensors`` the study has no row for is not measured: the target is then missed if a measured sensor
    missed it, else not decided."""
    name = "a new robot from the guide reaches scratch's 4,000-frame error with <= 1/3 of its frames, every sensor"
    if not newcomer:
        return _target(name, None, "not measured: `fil-experiment newcomer --run` on this folder")
    cells, oks = [], []
    for sensor, s in newcomer["summary"].items():
        counts = {k: s["starts"][k]["third_of_the_frames"] for k in ("guide-head", "guide-all") if k in s["starts"]}
        reached = [c for c in counts.values() if c.split("/")[0] == c.split("/")[1] and c.split("/")[1] != "0"]
        oks.append(bool(reached))
        cells.append(f"{sensor} " + ", ".join(f"{SHORT.get(k, k)} {c}" for k, c in counts.items()))
    missing = [s for s in sensors or () if s not in newcomer["summary"]]
    cells += [f"{s} not measured" for s in missing]
    met = False if not all(oks) else None if missing else True
    return _target(name, met, "seeds that reach it (`newcomer/report.md`): " + "; ".join(cells))


def _weather_target(res: dict, weather: dict | None) -> dict:
    """From ``fil-experiment testbed-weather --run`` on this folder (experiments.testbed_weather): every
    bad weather a sensor sees through, transferred against general; else normal weather only."""
    name = "transferred below general in every weather a sensor can see through"
    if not weather:
        fil = [e for e in res["primary"] if e["arm"] == ARM_FIL]
        normal = [f"{e['sensor']} {e['diff_pp']:+.1f} pp: {e['verdict']}" for e in fil]
        return _target(
            name,
            None,
            "not measured in bad weather (`fil-experiment testbed-weather --run` on this folder); normal weather: "
            + ("; ".join(normal) or "not measured"),
        )
    from experiments.testbed_weather import target_cells  # noqa: PLC0415

    seeds = ", ".join(map(str, weather.get("seeds", [])))
    return _target(name, weather["target"]["met"], f"seeds {seeds}: " + target_cells(weather))


def targets(
    res: dict, meta: dict, gate_from: dict | None, newcomer: dict | None = None, weather: dict | None = None
) -> list[dict]:
    """Issue 35's targets on this report's draws: each met (True), missed (False) or not measured (None)."""
    out = [_gate_target(gate_from)]
    sensors = res["sensors"]
    primary = {(e["sensor"], e["arm"]): e for e in res["primary"]}
    cells, oks = [], []
    for sensor, s in sensors.items():
        open_gate = s["closure_reported"]
        for c in s["closure"]:
            if c["reference"] != LABEL_ORACLE or c["arm"] not in PRIMARY_ARMS:
                continue
            e = primary.get((sensor, c["arm"]))
            if not open_gate:
                cells.append(f"{sensor} {SHORT.get(c['arm'], c['arm'])}: gate missed")
                oks.append(False)
                continue
            ok = (
                c["closure"] is not None
                and c["closure"] >= CLOSURE_TARGET
                and c["bootstrap_ci"][0] is not None
                and c["bootstrap_ci"][0] > 0
                and e is not None
                and e["verdict"] == "helps"
            )
            holm_p = "n/a" if e is None or e["p_holm"] is None else f"{e['p_holm']:.3f}"
            lo = c["bootstrap_ci"][0]
            cells.append(
                f"{sensor} {SHORT.get(c['arm'], c['arm'])} {100 * c['closure']:.0f}% "
                f"(lower {100 * lo:.0f}%, Holm p {holm_p})"
                if c["closure"] is not None and lo is not None
                else f"{sensor} {SHORT.get(c['arm'], c['arm'])}: no gap"
            )
            oks.append(ok)
    out.append(
        _target(
            f"gap closure against the label oracle >= {100 * CLOSURE_TARGET:.0f}%, guide and transfer (head), "
            "every sensor, lower bound > 0 and Holm-adjusted",
            all(oks) if oks else None,
            "; ".join(cells) or "not measured",
        )
    )
    ratio_cells, ratio_ok, fedavg_cells, fedavg_ok, red = [], [], [], [], []
    for sensor, s in sensors.items():
        lv = s["levels"]
        if ARM_FIL in lv and "oracle" in lv:
            fil, orc = lv[ARM_FIL]["pct"], lv["oracle"]["pct"]
            ok = fil <= ORACLE_RATIO_TARGET * orc
            ratio_cells.append(f"{sensor} {fil:.1f}% vs {orc:.1f}%")
            ratio_ok.append(ok)
        d = s.get("fil_vs_fedavg")
        if d is not None:
            fedavg_cells.append(
                f"{sensor} {d['diff_pp']:+.1f} pp {_fmt_ci(d['bootstrap_ci'], signed=True)}: {d['verdict']}"
            )
            fedavg_ok.append(d["verdict"] == "helps")
        if ARM_FIL in lv and "local" in lv and lv["local"]["pct"] > 0:
            red.append((sensor, 100.0 * (lv["local"]["pct"] - lv[ARM_FIL]["pct"]) / lv["local"]["pct"]))
    out.append(
        _target(
            f"FIL (transfer, head) within {ORACLE_RATIO_TARGET}x the pooled-data oracle's error, every sensor",
            all(ratio_ok) if ratio_ok else None,
            "; ".join(ratio_cells) or "not measured",
        )
    )
    out.append(
        _target(
            "FIL (transfer, head) better than FedAvg, every sensor (paired intervals)",
            all(fedavg_ok) if fedavg_ok else None,
            "; ".join(fedavg_cells) or "not measured",
        )
    )
    out.append(_weather_target(res, weather))
    out.append(_newcomer_target(newcomer, list(sensors)))
    mean_red = float(np.mean([r for _, r in red])) if red else None
    out.append(
        _target(
            f"mean relative reduction (local - FIL) / local >= {REDUCTION_TARGET:.0f}% over the sensors "
            "(normal weather)",
            None if mean_red is None else mean_red >= REDUCTION_TARGET,
            "not measured"
            if mean_red is None
            else f"{mean_red:.1f}% (" + ", ".join(f"{s} {r:.1f}%" for s, r in red) + ")",
        )
    )
    per_seed = meta.get("per_seed_min")
    out.append(
        _target(
            f"one seed <= {SEED_MINUTES_TARGET:.0f} min of this machine (both cores)",
            None if per_seed is None else per_seed <= SEED_MINUTES_TARGET,
            "not measured"
            if per_seed is None
            else f"{per_seed:.1f} min of the machine a seed (two seeds a part, one a core; pauses included)",
        )
    )
    n = len(res["seeds"])
    out.append(_target(f"at least {SEEDS_TARGET} seeds", n >= SEEDS_TARGET, f"{n} seed(s)"))
    return out


def analyse(cfg: ExperimentConfig, manifests: list[dict], rows: list[dict], gate_from: dict | None = None) -> dict:  # noqa: PLR0912
    """Every number of the test bed's report (JSON-ready)."""
    out: dict = {"seeds": [m["seed"] for m in manifests], "sensors": {}, "label_error": {}, "homes": {}}
    for m in manifests:
        out["homes"][str(m["seed"])] = {r["name"]: r["family"] for r in m["robots"]}
    for sensor in cfg.sensors:
        levels, diffs = {}, {}
        for method in (*METHODS, "straight", "expert"):
            try:
                u = paired_units(rows, method, "local", sensor, ("normal",))
            except ValueError:
                continue
            side = "fb" if method == "local" else "fa"
            levels[method] = {
                "pct": u.baseline_pct if method == "local" else u.arm_pct,
                "ci": list(_level_ci(u, side)),
                "challenges_per_seed": float(u.n.sum() / len(u.seeds)),
            }
            if method != "local":
                diffs[method] = compare(rows, method, "local", sensor, ("normal",), f"{sensor}: {method} vs local")
        kinds = {}
        for kind in ("obstacle", "turn", "straight"):
            kinds[kind] = {}
            for method in (*METHODS, "straight"):
                try:
                    u = paired_units(rows, method, "local", sensor, ("normal",), kind)
                except ValueError:
                    continue
                kinds[kind][method] = u.baseline_pct if method == "local" else u.arm_pct
        lo, lo_diff = levels.get(LABEL_ORACLE), diffs.get(LABEL_ORACLE)
        obstacles = _by_obstacle(rows, sensor)
        gate = None
        if lo is not None and lo_diff is not None:
            headroom = -lo_diff["diff_pp"]
            gate = {
                "label_oracle_pct": lo["pct"],
                "label_oracle_ci": lo["ci"],
                "headroom_pp": headroom,
                "headroom_bootstrap_ci": [-lo_diff["bootstrap_ci"][1], -lo_diff["bootstrap_ci"][0]],
                "oracle_ok": lo["pct"] <= GATE_MAX_PCT,
                "headroom_ok": headroom >= GATE_HEADROOM_PP,
            }
            gate["met"] = gate["oracle_ok"] and gate["headroom_ok"]
        closures = []
        for ref in (LABEL_ORACLE, "oracle"):
            for arm in ARMS:
                if arm in levels and ref in levels:
                    closures.append(closure(rows, arm, ref, sensor))
        own = [r for r in rows if r["method"] == "own-family" and r["sensor"] == sensor]
        at_home = None
        if own:
            failed = sum(r["challenges"]["failed"] for r in own)
            total = sum(r["challenges"]["total"] for r in own)
            at_home = {"pct": 100.0 * failed / total if total else float("nan"), "challenges": total}
        fil_vs_fedavg = None
        if ARM_FIL in levels and "fedavg" in levels:
            fil_vs_fedavg = compare(rows, ARM_FIL, "fedavg", sensor, ("normal",), f"{sensor}: {ARM_FIL} vs fedavg")
        # closure is reported where the sensor's gate is met: the validation gate where one is given
        if gate_from and sensor in gate_from:
            closure_reported = bool(gate_from[sensor]["met"])
        else:
            closure_reported = bool(gate and gate["met"])
        out["sensors"][sensor] = {
            "closure_reported": closure_reported,
            "fil_vs_fedavg": fil_vs_fedavg,
            "levels": levels,
            "vs_local": diffs,
            "by_kind": kinds,
            "by_obstacle": obstacles,
            "gate": gate,
            "closure": closures,
            "local_at_home": at_home,
        }
    for m in manifests:  # every rule's labels of the same scenes (the run labels its guides with the first)
        by_rule = m.get("rules_by_kind") or {
            rule: st["by_scene_kind"] for rule, st in m.get("fusion", {}).items() if "by_scene_kind" in st
        }
        for rule, kinds in by_rule.items():
            out["label_error"].setdefault(rule, []).append(kinds)
    out["primary"] = primary_endpoints(rows, tuple(cfg.sensors))
    return finite_json(out)


def _fmt_ci(ci: list[float] | None, digits: int = 1, signed: bool = False) -> str:
    if ci is None or any(v is None for v in ci):
        return "n/a"
    f = f"{{:+.{digits}f}}" if signed else f"{{:.{digits}f}}"
    return f"[{f.format(ci[0])}, {f.format(ci[1])}]"


def _mean_kind(entries: list[dict], kind: str) -> str:
    vals = [e[kind]["mae"] for e in entries if e.get(kind, {}).get("mae") is not None]
    scenes = sum(e[kind]["scenes"] for e in entries if kind in e)
    return f"{np.mean(vals):.3f} ({scenes} scenes)" if vals else "n/a"


def _header_md(cfg: ExperimentConfig, res: dict, meta: dict) -> list[str]:
    seeds = res["seeds"]
    stride = f", a scene every {cfg.scene_stride} steps of the car" if cfg.scene_stride > 1 else ""
    return [
        f"# The test bed on drawn worlds: {meta['split']} draws, {len(seeds)} seed(s)",
        "",
        f"Command: `{meta['command']}`  ",
        f"Size `{meta['size']}` (config digest `{cfg.digest()}`), seeds {', '.join(map(str, seeds))}; "
        f"{cfg.eval_draws} fresh {meta['split']} draws a seed, one {cfg.eval_track_length:.0f} m track each, "
        f"{cfg.eval_starts} starts, normal weather. Each seed's fleet: each sensor's {cfg.robots_per_sensor} robots "
        f"at home in one narrow draw ({cfg.frames} frames over {cfg.robot_tracks} tracks of it); the cloud's "
        f"{cfg.cloud_draws} draws x {cfg.scene_frames} scenes{stride}, {cfg.scene_weather_share:.0%} in bad "
        "weather.  ",
        f"Wall time of this machine over every part: {meta['wall_min']:.1f} min "
        f"({meta['per_seed_min']:.1f} min of the machine a seed: two seeds at a time, one on each core).  ",
        f"Commit(s) that ran it: `{meta['commit']}`.",
        "",
        "Intervals: 95% hierarchical bootstrap (seeds, robots, worlds); differences also paired t over seeds. "
        "Percent of challenges failed; differences are arm minus local in points (negative: fewer failures).",
        "",
    ]


def _gate_md(res: dict) -> list[str]:
    lines = [
        "## The gate",
        "",
        f"Label oracle at most {GATE_MAX_PCT:.0f}% and local at least {GATE_HEADROOM_PP:.0f} points above it, "
        "for every sensor.",
        "",
        f"Beside it, the local policies at home (unseen tracks of their own draw): where they fail more than "
        f"{HOME_MAX_PCT:.0f}% there, part of the headroom is a robot that never learned its own world, not a narrow "
        "home, and the sensor's row says so.",
        "",
        "| sensor | label oracle % | local % | headroom (pp) | local at home % | gate |",
        "|---|---|---|---|---|---|",
    ]
    for sensor, s in res["sensors"].items():
        g, loc = s["gate"], s["levels"].get("local")
        if g is None or loc is None:
            lines.append(f"| {sensor} | n/a | n/a | n/a | n/a | not measured |")
            continue
        home = s["local_at_home"]
        home_cell = "n/a" if home is None else f"{home['pct']:.1f}"
        home_note = "" if home is None or home["pct"] <= HOME_MAX_PCT else " (local not competent at home)"
        why = [] if g["oracle_ok"] else [f"label oracle above {GATE_MAX_PCT:.0f}%"]
        why += [] if g["headroom_ok"] else [f"headroom below {GATE_HEADROOM_PP:.0f} pp"]
        lines.append(
            f"| {sensor} | {g['label_oracle_pct']:.1f} {_fmt_ci(g['label_oracle_ci'])} | {loc['pct']:.1f} "
            f"{_fmt_ci(loc['ci'])} | {g['headroom_pp']:+.1f} {_fmt_ci(g['headroom_bootstrap_ci'], signed=True)} | "
            f"{home_cell} | {'**met**' if g['met'] else 'missed: ' + ', '.join(why)}{home_note} |"
        )
    return lines


def _sensor_md(sensor: str, s: dict) -> list[str]:
    """One sensor's every policy against its local one, its robots at home, and the challenge kinds."""
    lines = [
        f"### {sensor}",
        "",
        "| policy | % failed | interval | vs local (pp) | bootstrap | paired t | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, lv in s["levels"].items():
        d = s["vs_local"].get(method)
        cells = (
            ["-", "-", "-", "-"]
            if d is None
            else [
                f"{d['diff_pp']:+.1f}",
                _fmt_ci(d["bootstrap_ci"], signed=True),
                _fmt_ci(d["t_ci"], signed=True),
                d["verdict"],
            ]
        )
        lines.append(
            f"| {NAMES.get(method, method)} | {lv['pct']:.1f} | {_fmt_ci(lv['ci'])} | " + " | ".join(cells) + " |"
        )
    lines += [""]
    if s["local_at_home"]:
        h = s["local_at_home"]
        lines += [
            f"Local policies at home (unseen tracks of their own draw): {h['pct']:.1f}% of "
            f"{h['challenges']} challenges.",
            "",
        ]
    lines += ["By challenge kind (% failed):", "", "| kind | " + " | ".join(s["by_kind"]["obstacle"]) + " |"]
    lines.append("|---" * (1 + len(s["by_kind"]["obstacle"])) + "|")
    for kind, vals in s["by_kind"].items():
        lines.append(f"| {kind} | " + " | ".join(f"{v:.1f}" for v in vals.values()) + " |")
    if s.get("by_obstacle"):
        methods = [m for m in (*METHODS, "straight") if any(m in v for v in s["by_obstacle"].values())]
        lines += [
            "",
            "Obstacles hit by kind (failed / met, every seed, robot and world pooled):",
            "",
            "| obstacle | " + " | ".join(SHORT.get(m, m) for m in methods) + " |",
            "|---" * (1 + len(methods)) + "|",
        ]
        for kind, cells in s["by_obstacle"].items():
            vals = [f"{cells[m][0]}/{cells[m][1]}" if m in cells else "-" for m in methods]
            lines.append(f"| {kind} | " + " | ".join(vals) + " |")
    return [*lines, ""]


def _closure_md(res: dict) -> list[str]:
    lines = [
        "## Gap closure: (local - X) / (local - reference)",
        "",
        "Reported where the sensor's gate is met (the validation gate where the report was given one); "
        "elsewhere the differences above are all there is.",
        "",
        "| sensor | X | reference | gap (pp) | closure | bootstrap |",
        "|---|---|---|---|---|---|",
    ]
    for sensor, s in res["sensors"].items():
        met = s["closure_reported"]
        for c in s["closure"]:
            value = f"{100 * c['closure']:.0f}%" if met and c["closure"] is not None else "(gate missed)"
            ci = _fmt_ci([100 * v for v in c["bootstrap_ci"]], 0) if met and None not in c["bootstrap_ci"] else "-"
            lines.append(
                f"| {sensor} | {NAMES[c['arm']]} | {NAMES[c['reference']]} | {c['gap_pp']:.1f} | {value} | {ci} |"
            )
    return lines


def _primary_md(res: dict) -> list[str]:
    lines = [
        "## Primary endpoints (the guide and the transfer against local, every sensor)",
        "",
        "Declared on 2026-12-24, before any test draw's outcome was read.",
        "",
        f"Paired t over seeds, two-sided; Holm's adjustment over the {len(res['primary'])} endpoints; a verdict "
        f"only where the adjusted p is below {ALPHA}.",
        "",
        "| sensor | arm | vs local (pp) | seeds | p | Holm p | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in res["primary"]:
        p = "n/a" if e["p"] is None else f"{e['p']:.4f}"
        ph = "n/a" if e["p_holm"] is None else f"{e['p_holm']:.4f}"
        lines.append(
            f"| {e['sensor']} | {NAMES[e['arm']]} | {e['diff_pp']:+.1f} | {e['seeds']} | {p} | {ph} | {e['verdict']} |"
        )
    return [*lines, ""]


def _targets_md(res: dict) -> list[str]:
    lines = ["## Targets", "", "| target | met | value |", "|---|---|---|"]
    word = {True: "**met**", False: "missed", None: "not measured here"}
    for t in res["targets"]:
        lines.append(f"| {t['target']} | {word[t['met']]} | {t['value']} |")
    return [*lines, ""]


def _labels_and_homes_md(res: dict) -> list[str]:
    lines = ["", "## The fused labels' error by scene kind (MAE against the expert, mean over seeds)", ""]
    lines += ["| rule | all | obstacle ahead | turn | straight |", "|---|---|---|---|---|"]
    for rule, entries in res["label_error"].items():
        lines.append(
            f"| {rule} | " + " | ".join(_mean_kind(entries, k) for k in ("all", "obstacle", "turn", "straight")) + " |"
        )
    lines += ["", "## Homes", "", "| seed | robots' homes |", "|---|---|"]
    for seed, homes in res["homes"].items():
        lines.append(f"| {seed} | " + ", ".join(f"{k}: {v}" for k, v in homes.items()) + " |")
    return lines


def report_markdown(cfg: ExperimentConfig, res: dict, meta: dict) -> str:
    """The report: the gate first, then the references and every arm, closure, kinds, labels, homes."""
    lines = [
        *_header_md(cfg, res, meta),
        *_targets_md(res),
        *_gate_md(res),
        "",
        *_closure_md(res),
        "",
        "![gap closure](closure.png)",
        "",
        *_primary_md(res),
        "## Every policy against the sensor's local one",
        "",
        *(line for sensor, s in res["sensors"].items() for line in _sensor_md(sensor, s)),
        *_labels_and_homes_md(res),
        "",
        "![levels](levels.png)",
        "",
    ]
    return "\n".join(lines)


def plot_levels(res: dict, path: Path) -> None:
    """Per sensor, every policy's failure rate with its interval (the gate's references drawn as lines)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    sensors = list(res["sensors"])
    fig, axes = plt.subplots(1, len(sensors), figsize=(4.2 * len(sensors), 3.6), sharey=True, squeeze=False)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        lv = res["sensors"][sensor]["levels"]
        names = [m for m in (*METHODS, "straight") if m in lv]
        y = [lv[m]["pct"] for m in names]
        err = np.array([[y[i] - lv[m]["ci"][0], lv[m]["ci"][1] - y[i]] for i, m in enumerate(names)]).T
        colours = ["#888888" if m in ("local", "straight") else "#2b6cb0" if m in ARMS else "#c05621" for m in names]
        ax.bar(range(len(names)), y, yerr=err, color=colours, capsize=3)
        ax.axhline(GATE_MAX_PCT, color="k", lw=0.8, ls=":")
        ax.set_xticks(
            range(len(names)),
            [SHORT.get(m, m) for m in names],
            rotation=60,
            fontsize=7,
        )
        ax.set_title(sensor)
        ax.set_ylabel("% of challenges failed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_closure(res: dict, path: Path) -> None:
    """The headline figure: per sensor, how much of the gap to each reference every FIL arm closes, with its
    bootstrap interval; a sensor whose gate was missed is drawn empty and says so."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    sensors = list(res["sensors"])
    fig, axes = plt.subplots(1, len(sensors), figsize=(4.2 * len(sensors), 3.6), sharey=True, squeeze=False)
    colours = {LABEL_ORACLE: "#2b6cb0", "oracle": "#c05621"}
    for ax, sensor in zip(axes[0], sensors, strict=True):
        s = res["sensors"][sensor]
        ax.set_title(sensor)
        ax.axhline(100 * CLOSURE_TARGET, color="k", lw=0.8, ls=":")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xticks(range(len(ARMS)), [SHORT.get(a, a) for a in ARMS], rotation=30, fontsize=8)
        ax.set_xlim(-0.6, len(ARMS) - 0.4)
        ax.set_ylim(-100, 200)
        if not s["closure_reported"]:
            ax.text(0.5, 0.5, "gate missed:\ndifferences only", transform=ax.transAxes, ha="center", va="center")
            continue
        for j, ref in enumerate((LABEL_ORACLE, "oracle")):
            for c in s["closure"]:
                if c["reference"] != ref or c["closure"] is None or None in c["bootstrap_ci"]:
                    continue
                x = ARMS.index(c["arm"]) + (j - 0.5) * 0.35
                y = 100 * c["closure"]
                lo, hi = (100 * v for v in c["bootstrap_ci"])
                first = c["arm"] == ARMS[0]
                ax.bar(x, y, width=0.35, color=colours[ref], label=SHORT.get(ref, ref) if first else None)
                ax.errorbar(x, y, yerr=[[max(y - lo, 0)], [max(hi - y, 0)]], color="k", capsize=3, lw=0.8)
        ax.legend(fontsize=7, title="reference", title_fontsize=7)
    axes[0][0].set_ylabel("% of the gap closed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(
    cfg: ExperimentConfig,
    manifests: list[dict],
    rows: list[dict],
    out: Path,
    meta: dict,
    gate_from: dict | None = None,
    newcomer: dict | None = None,
    weather: dict | None = None,
) -> dict:
    """report.md, results.json, levels.png and closure.png under ``out``; returns the analysis. ``gate_from``
    is a validation report's gate ({sensor: gate}), which decides where closure is reported; ``newcomer`` a
    newcomer study's results on the same fleets, and ``weather`` the exam's bad-weather drive
    (experiments.testbed_weather), for their targets."""
    out.mkdir(parents=True, exist_ok=True)
    res = analyse(cfg, manifests, rows, gate_from)
    res["targets"] = targets(res, meta, gate_from, newcomer, weather)
    (out / "results.json").write_text(json.dumps({"meta": meta, "config": cfg.to_dict(), **res}, indent=1))
    plot_levels(res, out / "levels.png")
    plot_closure(res, out / "closure.png")
    (out / "report.md").write_text(report_markdown(cfg, res, meta))
    return res
