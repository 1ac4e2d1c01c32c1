"""The sealed exam in bad weather (issue 35's weather target): the exam's kept general and transferred
policies driven on the same test draws in rain, snow, fog and dust.

The exam itself drives normal weather only (its design, fixed on validation draws). This adds, for every
finished seed, each robot's general policy (``local``) and its head-only transfer of the median guide
(``fil-median``, the paper's method), with the never-steering floor and the expert, in each bad weather at
the run's severity, on the seed's own test worlds, tracks and starts: every comparison is paired, challenge
by challenge, as in the exam. The target is "transferred below general in every weather a sensor can see
through"; which weathers a sensor sees through was fixed before this ran, by the weather check of
2026-12-16 (``WEATHER_CHECK_2026_12_16``: a policy trained on that weather's own data cleared at most
``WEATHER_CHECK_MAX_PCT`` of its challenges), never by these outcomes. Each job's result is a JSON file
under ``work/seed-<s>/evals-weather/``, reused by a rerun, so it runs in parts.
"""

from __future__ import annotations

import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

from experiments.config import WEATHER_CHECK_2026_12_16, WEATHER_CHECK_MAX_PCT, ExperimentConfig
from experiments.evaluation import EvalJob, eval_jobs, run_eval
from experiments.kit import run_log
from experiments.paired import compare
from experiments.pipeline import seed_dir
from experiments.stats import finite_json
from sim.weather import WEATHERS

BAD_WEATHERS = tuple(w for w in WEATHERS if w != "normal")
DRIVEN = ("local", "fil-median", "straight", "expert")  # general, the paper's transfer, the references
GENERAL, TRANSFERRED = "local", "fil-median"
DIR = "evals-weather"

say = run_log("testbed-weather")


def weather_jobs(cfg: ExperimentConfig, manifest: dict, root: Path, weathers: tuple[str, ...]) -> list[EvalJob]:
    """The seed's exam jobs of the general and transferred policies and the references, in ``weathers``,
    each written under ``root/evals-weather/`` (the exam's own files stay as they are)."""
    bad = replace(cfg, weathers=("normal", *weathers), own_family=False)  # a config always has normal
    jobs = [j for j in eval_jobs(bad, manifest, root, "test") if j.method in DRIVEN and j.weather != "normal"]
    return [replace(j, out=str(Path(root) / DIR / Path(j.out).name)) for j in jobs]


def sees_through(sensor: str, weather: str) -> tuple[bool, float | None]:
    """Whether the weather check of 2026-12-16 found the sensor can drive in the weather, and its error."""
    pct = {(s, w): p for s, w, p in WEATHER_CHECK_2026_12_16}.get((sensor, weather))
    return (pct is not None and pct <= WEATHER_CHECK_MAX_PCT), pct


def analyse(cfg: ExperimentConfig, rows: list[dict], weathers: tuple[str, ...]) -> dict:
    """Per sensor and weather (normal from the exam's own rows): general, transferred, the floor, the
    paired difference with its intervals, and whether the weather counts; then the target."""
    cells: dict[str, dict] = {}
    for sensor in cfg.sensors:
        cells[sensor] = {}
        for w in ("normal", *weathers):
            try:
                c = compare(rows, TRANSFERRED, GENERAL, sensor, (w,), f"{sensor} {w}: transferred vs general")
            except ValueError:
                continue
            floor = [r for r in rows if r["method"] == "straight" and r["weather"] == w]
            failed = sum(r["challenges"]["failed"] for r in floor)
            total = sum(r["challenges"]["total"] for r in floor)
            ok, check = (True, None) if w == "normal" else sees_through(sensor, w)
            cells[sensor][w] = {
                "general_pct": c["baseline_pct"],
                "transferred_pct": c["arm_pct"],
                "floor_pct": 100.0 * failed / total if total else None,
                "check_pct": check,
                "counts": ok,
                "comparison": c,
            }
    counted = [(s, w, c) for s, ws in cells.items() for w, c in ws.items() if c["counts"] and w != "normal"]
    met = all(c["comparison"]["verdict"] == "helps" for _, _, c in counted) if counted else None
    return finite_json({"weathers": list(weathers), "cells": cells, "target": {"met": met, "cells": len(counted)}})


def target_cells(res: dict) -> str:
    """One line of the exam's targets table: every counted bad-weather cell's difference and verdict."""
    out = []
    for sensor, ws in res["cells"].items():
        for w, c in ws.items():
            if w != "normal" and c["counts"]:
                d = c["comparison"]
                lo, hi = d["bootstrap_ci"]
                out.append(f"{sensor} {w} {d['diff_pp']:+.1f} pp [{lo:+.1f}, {hi:+.1f}]: {d['verdict']}")
    return "; ".join(out) or "no weather a sensor sees through was driven"


def report_markdown(res: dict, seeds: list[int], command: str) -> str:
    lines = [
        "# The sealed exam in bad weather: transferred against general on the exam's test draws",
        "",
        f"Command: `{command}`. Seeds {', '.join(map(str, seeds))}; each seed's general policies (its robots' "
        f"own) and their head-only transfers of the median guide, driven on the seed's {res['draws']} test draws, the "
        "exam's tracks and starts, in each weather at the run's severity. Normal weather is the exam's own "
        "row. A weather counts for a sensor where the weather check of 2026-12-16 found a policy trained on "
        f"that weather's data fails at most {WEATHER_CHECK_MAX_PCT:.0f}% of its challenges (fixed before this "
        "ran). Differences are transferred minus general, bootstrap over seeds, worlds and challenges, and the "
        "paired t over seeds.",
        "",
    ]
    t = res["target"]
    word = {True: "**met**", False: "**missed**", None: "not measured"}[t["met"]]
    lines += [f"Target, transferred below general in every weather a sensor can see through: {word}.", ""]
    for sensor, ws in res["cells"].items():
        lines += [
            f"## {sensor}",
            "",
            "| weather | counts (check's error) | never steering | general | transferred | difference | bootstrap "
            "| paired t | verdict |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for w, c in ws.items():
            d = c["comparison"]
            check = "yes (normal)" if w == "normal" else f"{'yes' if c['counts'] else 'no'} ({c['check_pct']}%)"
            floor = "n/a" if c["floor_pct"] is None else f"{c['floor_pct']:.1f}%"
            boot = f"[{d['bootstrap_ci'][0]:+.1f}, {d['bootstrap_ci'][1]:+.1f}]"
            tci = "n/a" if d["t_ci"] is None else f"[{d['t_ci'][0]:+.1f}, {d['t_ci'][1]:+.1f}]"
            lines.append(
                f"| {w} | {check} | {floor} | {c['general_pct']:.1f}% | {c['transferred_pct']:.1f}% | "
                f"{d['diff_pp']:+.1f} | {boot} | {tci} | {d['verdict']} |"
            )
        lines.append("")
    lines += ["![general and transferred in each weather](weather.png)", ""]
    return "\n".join(lines)


def plot(res: dict, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    sensors = list(res["cells"])
    fig, axes = plt.subplots(1, len(sensors), figsize=(4.2 * len(sensors), 3.4), squeeze=False)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        ws = list(res["cells"][sensor])
        x = range(len(ws))
        cells = [res["cells"][sensor][w] for w in ws]
        ax.bar([i - 0.2 for i in x], [c["general_pct"] for c in cells], 0.4, label="general", color="#999999")
        ax.bar([i + 0.2 for i in x], [c["transferred_pct"] for c in cells], 0.4, label="transferred", color="#1f77b4")
        for i, c in enumerate(cells):
            if not c["counts"]:
                ax.axvspan(i - 0.5, i + 0.5, color="#eeeeee", zorder=0)
        ax.set_xticks(list(x), ws)
        ax.set_title(f"{sensor} (grey: cannot see through)", fontsize=9)
        ax.set_ylabel("% of challenges failed")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_weather(
    cfg: ExperimentConfig,
    run: Path,
    weathers: tuple[str, ...],
    command: str,
    seeds: list[int] | None = None,
    workers: int = 2,
) -> Path:
    """Drive the exam's finished seeds (or ``seeds``) in ``weathers``; write ``RUN/weather/``."""
    from experiments.models import models_missing, models_restore  # noqa: PLC0415
    from experiments.run import collect_finished  # noqa: PLC0415

    unknown = sorted(set(weathers) - set(BAD_WEATHERS))
    if unknown:
        raise ValueError(f"no such bad weather: {', '.join(unknown)}; they are {', '.join(BAD_WEATHERS)}")
    work = Path(run) / "work"
    manifests, normal_rows = collect_finished(cfg, work, "test")
    if seeds:
        missing = sorted(set(seeds) - {m["seed"] for m in manifests})
        if missing:
            raise ValueError(f"seed(s) {missing} of {work} have not finished the exam")
        manifests = [m for m in manifests if m["seed"] in seeds]
        normal_rows = [r for r in normal_rows if r["seed"] in seeds]
    if not manifests:
        raise ValueError(f"{work} holds no seed whose exam is done")
    models_restore(manifests, Path(run) / "models")
    if msg := models_missing(
        [{**m, "policies": [p for p in m["policies"] if p["method"] in DRIVEN]} for m in manifests],
        Path(run) / "models",
    ):
        raise ValueError(msg)
    jobs = [j for m in manifests for j in weather_jobs(cfg, m, seed_dir(work, m["seed"]), weathers)]
    todo = [j for j in jobs if not Path(j.out).exists()]
    say(f"{len(jobs)} evaluations over seeds {[m['seed'] for m in manifests]}, {len(jobs) - len(todo)} done before")
    rows = [json.loads(Path(j.out).read_text()) for j in jobs if Path(j.out).exists()]
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_eval, j): j for j in todo}
        for i, f in enumerate(as_completed(futures), 1):
            row = f.result()
            rows.append(row)
            say(f"{i}/{len(todo)} {futures[f].key}: {row['error_rate_pct']:.1f}% failed ({row['wall_s']:.0f} s)")
    res = analyse(cfg, [r for r in normal_rows if r["method"] in DRIVEN] + rows, tuple(weathers))
    out = Path(run) / "weather"
    out.mkdir(parents=True, exist_ok=True)
    res["seeds"] = [m["seed"] for m in manifests]
    res["draws"] = cfg.eval_draws
    res["command"] = command
    (out / "results.json").write_text(json.dumps(res, indent=1))
    plot(res, out / "weather.png")
    (out / "report.md").write_text(report_markdown(res, res["seeds"], command))
    return out / "report.md"
