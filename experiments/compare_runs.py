"""Two paper runs, paired on the seeds they share (``fil-experiment compare``).

Two runs of one seed drive the same challenges (tracks, starts and weather seeds follow the seed alone), so
a method of one run can be paired with the same method of the other, challenge by challenge, exactly as
two methods of one run are (experiments.paired). That measures what a change of configuration did: for
example ``reports/full`` (the cloud's database 3x) against ``reports/fil`` (the database before) on their
common seeds, with the robots' own policies identical in both (``--reuse``), so that only the cloud's side
can differ. A challenge list that differs between the runs stops the comparison (ChallengeMismatchError).

Writes ``compare.md`` and ``compare.json`` into ``--out``; the verdict words are the report's (both
intervals on one side of zero, else *within noise* or *unclear*).
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments.config import ExperimentConfig
from experiments.outcomes import ChallengeMismatchError
from experiments.paired import compare
from experiments.report import _ci
from experiments.run import collect_finished

RUN_B = "@baseline"  # suffix of the baseline run's methods once both runs' rows are pooled


def _rows(cfg: ExperimentConfig, work: Path, split: str, seeds: set[int], suffix: str = "") -> list[dict]:
    _, rows = collect_finished(cfg, work, split)
    return [{**r, "method": r["method"] + suffix} for r in rows if r["seed"] in seeds]


def _weathers_driven(rows: list[dict], method: str) -> set[str]:
    return {r["weather"] for r in rows if r["method"] in (method, method + RUN_B)}


def compare_runs(
    a: tuple[ExperimentConfig, Path],
    b: tuple[ExperimentConfig, Path],
    methods: tuple[str, ...],
    split: str = "test",
    seeds: tuple[int, ...] | None = None,
    kinds: tuple[str | None, ...] = (None,),
) -> dict:
    """Each of ``methods`` in run ``a`` against the same method in run ``b``, per sensor, in normal weather
    and over the weathers both runs drove (a method driven in normal weather alone, such as a guide or the
    own-family row, has the normal row only), on the seeds both finished (or ``seeds``). ``kinds``: the
    challenges each comparison counts, ``None`` for all of them, or one kind (``obstacle``, ``turn``,
    ``straight``) for a row of that kind alone."""
    (cfg_a, work_a), (cfg_b, work_b) = a, b
    done_a = {m["seed"] for m in collect_finished(cfg_a, work_a, split)[0]}
    done_b = {m["seed"] for m in collect_finished(cfg_b, work_b, split)[0]}
    common = done_a & done_b if seeds is None else set(seeds)
    missing = common - (done_a & done_b)
    if missing or not common:
        raise ValueError(f"seeds {sorted(missing) or 'none'} are not finished in both runs ({split} split)")
    rows = _rows(cfg_a, work_a, split, common) + _rows(cfg_b, work_b, split, common, RUN_B)
    weathers = tuple(w for w in cfg_a.weathers if w in cfg_b.weathers)
    sets = [("normal",)] + ([weathers] if weathers != ("normal",) else [])
    out = []
    for method in methods:
        driven = _weathers_driven(rows, method)
        for sensor in cfg_a.sensors:
            for ws, kind in ((ws, k) for ws in sets for k in kinds):
                if ws != ("normal",) and driven <= {"normal"}:
                    continue  # guides and the own-family row drive in normal weather only
                label = f"{sensor}: {method}, {'normal' if ws == ('normal',) else 'all weathers'}"
                label += f", {kind} challenges" if kind else ""
                try:
                    out.append(compare(rows, method, method + RUN_B, sensor, ws, label, kind))
                except ChallengeMismatchError:
                    raise  # the runs did not drive the same challenges: nothing of them pairs
                except ValueError as e:  # a method one of the runs does not have
                    out.append({"name": label, "sensor": sensor, "arm": method, "error": str(e)})
    return {"run": str(work_a), "baseline_run": str(work_b), "split": split, "seeds": sorted(common), "rows": out}


def write_compare(res: dict, out: Path, command: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps(res, indent=1))
    md = [
        f"# `{res['run']}` against `{res['baseline_run']}`, paired on seeds {res['seeds']} ({res['split']} split)",
        "",
        f"Command: `{command}`. Each row pairs a method of the first run with the same method of the second on "
        "the same challenges; the difference is the first minus the second in points of challenges failed "
        "(negative: the first run's fails fewer). Intervals: the hierarchical bootstrap and the paired t over "
        "seeds (experiments/paired.py); a word other than *within noise* needs both on one side of zero.",
        "",
        "| comparison | first % | second % | difference (pp) | bootstrap 95% | paired t 95% | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in res["rows"]:
        if "error" in c:
            md.append(f"| {c['name']} | | | | | | {c['error']} |")
            continue
        md.append(
            f"| {c['name']} | {c['arm_pct']:.1f} | {c['baseline_pct']:.1f} | {c['diff_pp']:+.1f} | "
            f"{_ci(c['bootstrap_ci'])} | {_ci(c['t_ci'])} | **{c['verdict']}** |"
        )
    path = out / "compare.md"
    path.write_text("\n".join(md) + "\n")
    return path
