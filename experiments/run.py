"""Running the experiment: seeds train in worker processes, then their evaluation jobs run in the same
pool, so both cores stay busy; one line per finished step.

A run may be made in parts into one folder (``--seeds 1,2,3,4``, then ``--seeds 5,6,7,8``): the folder's
configuration digest leaves the seeds out, finished seeds and evaluations are reused, every part's wall
time is added to ``parts.json``, and the report covers every finished seed in the folder. The test split
and the validation split share the trained policies and keep their evaluations apart.
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path

from experiments.config import WEATHER_MODEL, ExperimentConfig
from experiments.evaluation import EvalJob, eval_jobs, run_eval
from experiments.models import partial_dir, partial_drop, partial_restore
from experiments.pipeline import load_manifest, run_seed, seed_dir
from experiments.reuse import reuse_independent


def say(msg: str) -> None:
    print(f"[experiment {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


class ConfigMismatchError(ValueError):
    """The work folder holds a run of another configuration."""


def _prepare(cfg: ExperimentConfig, work: Path, fresh: bool) -> None:
    stamp = work / "config.json"
    if fresh and work.exists():
        shutil.rmtree(work)
    if stamp.exists():
        old = json.loads(stamp.read_text())
        if old.get("digest") != cfg.digest():
            raise ConfigMismatchError(f"{work} holds a run of another configuration; use --fresh or another --out")
    work.mkdir(parents=True, exist_ok=True)
    d = cfg.to_dict()
    d.pop("seeds")
    stamp.write_text(json.dumps({"digest": cfg.digest(), "config": d}, indent=1))


def finished_seeds(work: Path) -> list[int]:
    """Seeds whose training finished in ``work`` (a manifest is written last)."""
    return sorted(int(p.parent.name.split("-", 1)[1]) for p in Path(work).glob("seed-*/manifest.json"))


def finished_manifests(work: Path) -> list[dict]:
    return [load_manifest(seed_dir(work, s)) for s in finished_seeds(work)]


def collect_finished(cfg: ExperimentConfig, work: Path, split: str) -> tuple[list[dict], list[dict]]:
    """Manifests and evaluation rows of every seed in ``work`` whose evaluations of ``split`` are all done."""
    manifests, rows = [], []
    for s in finished_seeds(work):
        man = load_manifest(seed_dir(work, s))
        jobs = eval_jobs(cfg, man, seed_dir(work, s), split)
        if not all(Path(j.out).exists() for j in jobs):
            continue
        manifests.append(man)
        rows += [json.loads(Path(j.out).read_text()) for j in jobs]
    return manifests, rows


def record_part(work: Path, part: dict) -> None:
    """Add or update this part's entry in ``parts.json`` (updated as seeds finish, so a stopped part counts)."""
    path = work / "parts.json"
    parts = json.loads(path.read_text()) if path.exists() else []
    parts = [p for p in parts if p.get("started") != part["started"]] + [part]
    path.write_text(json.dumps(parts, indent=1))


def _start(cfg: ExperimentConfig, work: Path, fresh: bool, reuse: Path | None) -> None:
    """Before a part: the weather model must be this checkout's, the folder this config's (or fresh), and
    another run's database-independent work is taken over when asked."""
    if cfg.weather_model != WEATHER_MODEL:
        raise ConfigMismatchError(
            f"this size was run under the weather model {cfg.weather_model!r} and this checkout simulates "
            f"{WEATHER_MODEL!r}: report it with --report-only, or rerun it from the commit that had its model"
        )
    _prepare(cfg, work, fresh)
    if reuse is not None:
        copied = reuse_independent(cfg, work, reuse)
        for seed, n in copied.items():
            say(f"seed {seed}: reused {n} files of database-independent work from {reuse}")


def _partial_restore(cfg: ExperimentConfig, work: Path, keep: Path, fresh: bool) -> None:
    """Before a part: each seed's mirrored model files back into its work folder (dropped when fresh)."""
    for s in cfg.seeds:
        if fresh:
            partial_drop(keep, s)
        elif n := partial_restore(seed_dir(work, s), keep, s):
            say(f"seed {s}: {n} model file(s) of its unfinished work put back from {partial_dir(keep, s)}")


def run_experiment(
    cfg: ExperimentConfig,
    work: Path,
    fresh: bool = False,
    split: str = "test",
    reuse: Path | None = None,
    keep: Path | None = None,
) -> tuple[list[dict], list[dict], float]:
    """Train the config's seeds and evaluate them on ``split``; return (manifests, evaluation rows, wall
    seconds) of every finished seed in ``work``, this part's and earlier parts'. ``reuse``: a finished run
    whose database-independent work the seeds take over (experiments.reuse). ``keep``: the run's
    kept-models folder: an unfinished seed's model files are mirrored under its ``partial/`` as they are
    made and put back from there first (experiments.models), so a part stopped mid-seed goes on in
    another checkout."""
    work = Path(work)
    _start(cfg, work, fresh, reuse)
    if keep is not None:
        _partial_restore(cfg, work, Path(keep), fresh)
    t0 = time.time()
    ctx = multiprocessing.get_context("spawn")  # no forked torch thread pools
    left: dict[int, int] = {}  # seed -> evaluations still running
    seed_done: dict[int, float] = {}
    part = {
        "seeds": list(cfg.seeds),
        "split": split,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "wall_s": 0.0,
        "seed_done_s": {},
    }
    to_train = list(cfg.seeds)
    with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=ctx) as pool:
        pending: dict[Future, tuple[str, object]] = {}

        def train_next() -> None:
            if to_train:
                s = to_train.pop(0)
                pending[pool.submit(run_seed, cfg, work, s, keep)] = ("seed", s)

        for _ in range(min(cfg.workers, len(to_train))):
            train_next()
        total_evals, done_evals = 0, 0
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                kind, what = pending.pop(fut)
                try:
                    result = fut.result()
                except BaseException:  # stop at once; finished seeds and evaluations are kept for a rerun
                    for f in pending:
                        f.cancel()
                    raise
                if kind == "seed":
                    jobs = eval_jobs(cfg, result, seed_dir(work, what), split)
                    total_evals += len(jobs)
                    left[what] = len(jobs)
                    say(f"seed {what} trained ({len(result['policies'])} policies); {len(jobs)} evaluations queued")
                    # evaluations go ahead of seeds still waiting to train: a stopped run keeps whole seeds
                    for job in jobs:
                        pending[pool.submit(run_eval, job)] = ("eval", job)
                    train_next()
                else:
                    job: EvalJob = what
                    done_evals += 1
                    left[job.seed] -= 1
                    c = result["challenges"]
                    say(
                        f"evaluation {done_evals}/{total_evals}: {job.key}: error {result['error_rate_pct']:.1f}% "
                        f"({c['failed']}/{c['total']} challenges); {time.time() - t0:.0f} s"
                    )
                    if left[job.seed] == 0:
                        seed_done[job.seed] = time.time() - t0
                        say(
                            f"seed {job.seed} finished (trained and evaluated) "
                            f"{seed_done[job.seed]:.0f} s into this part"
                        )
                        part.update(wall_s=time.time() - t0, seed_done_s={str(k): v for k, v in seed_done.items()})
                        record_part(work, part)
    wall = time.time() - t0
    part["wall_s"] = wall
    record_part(work, part)
    manifests, rows = collect_finished(cfg, work, split)
    return manifests, rows, wall


def parts_wall(work: Path) -> tuple[float, list[dict]]:
    """Wall time added up over every part run in ``work``, and the parts."""
    path = Path(work) / "parts.json"
    parts = json.loads(path.read_text()) if path.exists() else []
    return sum(p["wall_s"] for p in parts), parts
