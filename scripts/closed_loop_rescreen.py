"""Drive the robustness study's closed-loop conditions again under this checkout's screening.

The robustness study (``fil-experiment robustness``) keeps, per closed-loop condition, which uploads its
round kept and the guides' evaluations. When the screening changes (the correlation test of 2026-12-17),
a condition may keep other uploads. This script recomputes each condition's round on the study's cached
output matrices (``reports/robustness/work/seed-N/outputs.*``, remade where missing by the study), and
drives guides only for a set of kept uploads never driven before: the study's ``closed/by-uploads`` cache
(the same uploads and rule give the same guides) is copied first. It writes into
``reports/robustness/work/rescreen/`` (the study's own rows stay as they were made) and prints the
report's closed-loop table: each condition against the clean round, paired, per sensor.

    python scripts/closed_loop_rescreen.py [--seeds 1,2]
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from experiments.config import config_for
from experiments.studies.robustness.report import (
    closed_loop_comparisons,
    closed_loop_table,
    closed_loop_target,
    target_table,
)
from experiments.studies.robustness.study import RobustnessConfig, closed_loop, default_conditions

STUDY = Path("reports/robustness")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2", help="the study's closed-loop seeds")
    ap.add_argument("--out", default=str(STUDY / "rescreen.md"))
    args = ap.parse_args()
    seeds = tuple(int(s) for s in args.seeds.split(","))
    paper = config_for("full-2026-12-16")  # the study's source run (reports/fil)
    rc = RobustnessConfig(
        paper=paper, size="full-2026-12-16", source="reports/fil", seeds=seeds, closed_loop_seeds=seeds
    )
    conds = tuple(c for c in default_conditions(rc.faults) if c.rule == "median")
    rc = replace(rc, conditions=conds)
    work = STUDY / "work" / "rescreen"
    closed = []
    for seed in seeds:
        src, dst = STUDY / "work" / f"seed-{seed}", work / f"seed-{seed}"
        (dst / "closed" / "by-uploads").mkdir(parents=True, exist_ok=True)
        for f in ("outputs.json", "outputs.safetensors"):
            if not (dst / f).exists():
                shutil.copyfile(src / f, dst / f)
        for f in (src / "closed" / "by-uploads").glob("*.json"):
            if not (dst / "closed" / "by-uploads" / f.name).exists():
                shutil.copyfile(f, dst / "closed" / "by-uploads" / f.name)
        closed += [closed_loop(rc, work, seed, c) for c in conds]
    comps = closed_loop_comparisons(closed, rc)
    lines = [
        "# The robustness study's closed loop under the screening with the correlation test",
        "",
        f"Command: `python scripts/closed_loop_rescreen.py --seeds {args.seeds}`. Each median condition of the "
        "study (2 of 6 faulty, the first draw) fused again on the study's cached outputs with this checkout's "
        "screening; guides driven only where the kept uploads were never driven before (the study's cache). "
        "Test family, normal weather, paired with the clean round (`none, median, checks`).",
        "",
    ]
    kept = {
        c["name"]: "/".join(map(str, sorted({len(x["kept"]) for x in closed if x["name"] == c["name"]})))
        for c in closed
    }
    lines += ["## Target", "", *target_table(closed_loop_target(comps)), "", "## Conditions", ""]
    lines += closed_loop_table(comps, kept)
    Path(args.out).write_text("\n".join(lines) + "\n")
    (work / "closed.json").write_text(json.dumps(closed, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
