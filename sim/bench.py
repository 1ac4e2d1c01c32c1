"""Benchmarks of the world, each measured in 1 and 2 processes in one run, beside its target.

Targets (issue "Foundation and the simulated driving world"): collection at 64×64 with all three sensors
at least 350 labelled frames/s in one process and at least 1.7× that in two; the expert completes at
least 99% of the challenges on every family in normal weather. Beside the 64×64 collection, the full run's
(rgb at 96×96, depth and segmentation at 64×64: two renders a frame) has no target; it is the cost of 96.
"""

from __future__ import annotations

import multiprocessing as mp
import tempfile
import time
from collections.abc import Callable

from sim.camera import CameraConfig
from sim.collect import CollectConfig, collect
from sim.driving import Drive
from sim.env import DrivingEnv
from sim.evaluate import evaluate_policy
from sim.families import FAMILY_NAMES
from sim.generate import track_generate

COLLECT_TARGET_FPS = 350.0
SCALING_TARGET = 1.7
EXPERT_TARGET_PCT = 99.0


def render_fps(seed: int, frames: int = 600, size: int = 64) -> float:
    drive = Drive(track_generate("town", seed), CameraConfig(width=size, height=size))
    try:
        drive.reset(0.0)
        spent = 0.0
        for _ in range(frames):
            t = time.perf_counter()
            drive.world.render()
            spent += time.perf_counter() - t
            drive.step(drive.expert_steer())
            if drive.s > drive.track.length - 10:
                drive.reset(0.0)
        return frames / spent
    finally:
        drive.close()


def collect_fps(seed: int, frames: int = 1500, size: int = 64, sizes: tuple[tuple[str, int], ...] = ()) -> float:
    """Labelled frames/s of every sensor; ``sizes``: sensors at another size (one more render a size)."""
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        cfg = CollectConfig("town", seed, frames, sizes=sizes)
        stats = collect(cfg, tmp, CameraConfig(width=size, height=size), progress=False)
        return stats.frames / (time.perf_counter() - t)


def env_steps_per_s(seed: int, steps: int = 1000, size: int = 64) -> float:
    env = DrivingEnv("town", seed, "rgb", camera=CameraConfig(width=size, height=size))
    try:
        _obs, info = env.reset(seed=seed)
        t = time.perf_counter()
        for _ in range(steps):
            _obs, _r, term, trunc, info = env.step([info["expert_steering"]])
            if term or trunc:
                _obs, info = env.reset()
        return steps / (time.perf_counter() - t)
    finally:
        env.close()


def _worker(fn: Callable[[int], float], seed: int, barrier, queue) -> None:
    barrier.wait()  # all processes start measuring together, so their rates overlap in time
    queue.put(fn(seed))


def _in_processes(fn: Callable[[int], float], n: int) -> float:
    """Aggregate rate of ``n`` processes running ``fn`` at the same time (their rates, summed)."""
    if n == 1:
        return fn(1)
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(fn, seed, barrier, queue)) for seed in range(1, n + 1)]
    for proc in procs:
        proc.start()
    rates = [queue.get(timeout=600) for _ in procs]
    for proc in procs:
        proc.join()
    return float(sum(rates))


def run_bench(quick: bool = False, log: Callable[[str], None] = print) -> dict:
    results: dict = {"size": "64x64", "sensors": "rgb+depth+segmentation"}
    # collect_rgb96_fps: the full run's robots and scenes, rgb at 96x96 beside depth and segmentation at
    # 64x64 (two renders a frame), against collect_labelled_fps, every sensor from one 64x64 render
    for key in ("render_fps", "collect_labelled_fps", "collect_rgb96_fps", "env_steps_per_s"):
        one = _in_processes(_Named(key, quick), 1)
        two = _in_processes(_Named(key, quick), 2)
        results[key] = {"1_process": round(one, 1), "2_processes": round(two, 1), "scaling": round(two / one, 2)}
        log(f"{key:22s} 1 process {one:7.1f}/s   2 processes {two:7.1f}/s   scaling {two / one:.2f}x")
    c = results["collect_labelled_fps"]
    results["collect_targets"] = {
        "1_process_target": COLLECT_TARGET_FPS,
        "1_process_met": c["1_process"] >= COLLECT_TARGET_FPS,
        "scaling_target": SCALING_TARGET,
        "scaling_met": c["scaling"] >= SCALING_TARGET,
    }
    t = results["collect_targets"]
    log(
        f"collection targets: >= {COLLECT_TARGET_FPS:.0f}/s in 1 process "
        f"({'met' if t['1_process_met'] else 'NOT met'}), >= {SCALING_TARGET}x in 2 "
        f"({'met' if t['scaling_met'] else 'NOT met'}); render baseline in DESIGN.md: about 400/s, 760/s in 2"
    )
    expert = {}
    seeds = [1] if quick else [1, 2, 3]
    for fam in FAMILY_NAMES:
        res = evaluate_policy("expert", fam, seeds)
        ch = res.challenges
        done = 100.0 * (ch.total - ch.failed) / ch.total
        expert[fam] = {"completed_pct": round(done, 2), "challenges": ch.total}
        log(f"expert on {fam:12s} completed {done:6.2f}% of {ch.total} challenges (target >= {EXPERT_TARGET_PCT}%)")
    results["expert_completion"] = expert
    results["expert_target_met"] = all(v["completed_pct"] >= EXPERT_TARGET_PCT for v in expert.values())
    return results


class _Named:
    """Picklable wrapper so spawn-started processes can run the benchmark functions."""

    def __init__(self, key: str, quick: bool) -> None:
        self.key, self.quick = key, quick

    def __call__(self, seed: int) -> float:
        n = 300 if self.quick else 1500
        if self.key == "render_fps":
            return render_fps(seed, n // 2 if self.quick else 600)
        if self.key == "collect_labelled_fps":
            return collect_fps(seed, n)
        if self.key == "collect_rgb96_fps":
            return collect_fps(seed, n, sizes=(("rgb", 96),))
        return env_steps_per_s(seed, n)
