"""Learning faster, as a new robot feels it (issue 35, item 5; the paper's Fig. 10 in a user's units).

A robot joins a fleet whose guides are published: for every finished seed of a test-bed run, one new
robot per sensor in a fresh home draw (a narrow slice its sensor's fleet did not live in that seed), with
N of its own frames (N = 500, 1,000, 2,000, 4,000). It trains from scratch, or starts from the fleet's
guide (head only, the paper's layer transfer; every layer), or from the label oracle's guide (what perfect
fusion would have served). The target is the error the from-scratch policy reaches with 4,000 frames: its
best validation MAE on frames of the robot's home that no policy trains on (another track of the same
draw). Reported per sensor: the fewest frames each start needs to reach the target (of the N tried),
the epochs and seconds it needs at 4,000 frames, with means over seeds and a plot of error against frames.

Everything is offline (validation error on the robot's own held-out frames): closed-loop driving is the
test bed's. Results go to ``OUT/newcomer/``; each (seed, sensor) is one JSON file, reused on a rerun.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import torch

from experiments.config import ExperimentConfig
from experiments.kit import run_log
from experiments.pipeline import LABEL_ORACLE, seed_dir
from experiments.stats import mean_ci
from fil.dataset import DatasetView, ShardDataset
from fil.policy import policy_build
from fil.runtime import policy_load
from fil.sources import DatasetSource
from fil.train import TrainConfig, mean_baseline_mae, train_bc
from fil.transfer import transfer
from sim.collect import CollectConfig, collect
from sim.prior import RANGES, SLICES, draw_name

FRAMES = (500, 1000, 2000, 4000)
VAL_FRAMES = 1000
STARTS = ("scratch", "guide-head", "guide-all", "label-oracle-all")


say = run_log("newcomer")


def newcomer_home(cfg: ExperimentConfig, seed: int, sensor: str) -> str:
    """A home-narrow draw no robot of ``seed`` lives in, in a slice its sensor's fleet did not have."""
    i = cfg.sensors.index(sensor)
    base = RANGES["home-narrow"][0] + 30 * seed + 12 + 3 * i  # the fleet's homes take 30 s + [0, 9)
    want = (i + seed + 1) % len(SLICES)
    return draw_name(base + (want - base) % len(SLICES))


GUIDES = {"guide": "guide-median", LABEL_ORACLE: LABEL_ORACLE}  # a start's prefix -> the served model's method


def guide_files(work: Path, seed: int, sensor: str) -> dict[str, Path]:
    """The guides a newcomer of ``sensor`` starts from in seed ``seed``, by method: the work folder's, else
    the run's kept copy (``RUN/models``, a fresh checkout's only one), checked against the index's sha256."""
    from experiments.models import _kept_path, _sha256  # noqa: PLC0415

    root = Path(work).parent / "models"
    index_path = root / "index.json"
    index = json.loads(index_path.read_text())["models"] if index_path.exists() else []
    sha = {m["path"]: m.get("sha256") for m in index}
    out = {}
    for method in GUIDES.values():
        name = method if method.startswith("guide-") else f"guide-{method}"  # the cloud's file name
        path = seed_dir(work, seed) / "cloud" / f"{name}-{sensor}.safetensors"
        if not path.exists():
            kept = _kept_path(seed, {"method": method, "robot": None, "sensor": sensor})
            path = root / kept
            if not path.exists():
                raise ValueError(f"seed {seed}'s {method} guide for {sensor} is neither in {work} nor kept in {root}")
            if sha.get(str(kept)) and _sha256(path) != sha[str(kept)]:
                raise ValueError(f"{path} does not match the sha256 that {index_path} records for it")
        out[method] = path
    return out


def _start_model(cfg: ExperimentConfig, seed: int, sensor: str, start: str, guides: dict[str, Path], classes: int):
    if start == "scratch":
        return policy_build(sensor, cfg.preset_of(sensor), classes, seed=seed * 100 + 77)
    method = next(m for prefix, m in GUIDES.items() if start.startswith(prefix))
    return policy_load(guides[method], expected_sensor=sensor)


def run_one(
    cfg: ExperimentConfig,
    work: Path,
    out: Path,
    seed: int,
    sensor: str,
    epochs: int,
    frames: tuple[int, ...] = FRAMES,
    val_frames: int = VAL_FRAMES,
) -> dict:
    """One new robot of ``sensor`` in seed ``seed``'s fleet: every start at every N (JSON, reused)."""
    path = out / f"seed-{seed}-{sensor}.json"
    done = json.loads(path.read_text()) if path.exists() else None
    if done is not None and "mean_mae" in done:
        return done
    torch.set_num_threads(1)
    home = newcomer_home(cfg, seed, sensor)
    tmp = out / "data" / f"seed-{seed}-{sensor}"
    sizes = tuple((s, px) for s, px in cfg.frame_sizes() if s == sensor)
    own, val = tmp / "own", tmp / "val"
    for folder, track, n in ((own, 9000 + seed, max(frames)), (val, 9500 + seed, val_frames)):
        if not (folder / "meta.json").exists():
            collect(CollectConfig(home, track, n, sensors=(sensor,), sizes=sizes), folder, progress=False)
    ds, vds = ShardDataset([own], [sensor]), ShardDataset([val], [sensor])
    vsrc = DatasetSource(vds.all(), sensor)
    # what learning must beat: always predicting the mean steering of the most frames (a row measured before
    # this was recorded gets it from the same frames, collected again: the same home, tracks and seeds)
    mean_mae = mean_baseline_mae(DatasetSource(ds.all(), sensor), vsrc)
    if done is not None:
        done["mean_mae"] = mean_mae
        path.write_text(json.dumps(done, indent=1))
        shutil.rmtree(tmp, ignore_errors=True)
        return done
    guides = guide_files(work, seed, sensor)
    curves: dict[str, dict[str, dict]] = {}
    for start in STARTS:
        curves[start] = {}
        for n in frames:
            tcfg = TrainConfig(epochs=epochs, lr=cfg.lr, l2=cfg.l2, seed=seed, threads=1, patience=epochs + 1)
            src = DatasetSource(DatasetView(ds, np.arange(min(n, len(ds)))), sensor)
            model = _start_model(cfg, seed, sensor, start, guides, ds.num_classes)
            extra = 0.0  # a head-only transfer's one pass of the frozen layers counts in its seconds
            if start == "scratch":
                res = train_bc(model, src, vsrc, tcfg, progress=False)
            else:
                layers = "head" if start.endswith("head") else "all"
                _, tres = transfer(model, src, vsrc, tcfg, layers=layers, progress=False)
                res, extra = tres.train, tres.cache_s
            curves[start][str(n)] = {
                "val_mae": [r.val_mae for r in res.history],
                "wall_s": [r.wall_s + extra for r in res.history],
                "best_val_mae": res.best_val_mae,
            }
        top = curves[start][str(max(frames))]["best_val_mae"]
        say(f"seed {seed} {sensor} ({home}): {start} done, best MAE at {max(frames)} frames {top:.4f}")
    row = {"seed": seed, "sensor": sensor, "home": home, "epochs": epochs, "frames": list(frames), "curves": curves}
    row["mean_mae"] = mean_mae
    row |= reach(curves)
    path.write_text(json.dumps(row, indent=1))
    shutil.rmtree(tmp, ignore_errors=True)
    return row


def reach(curves: dict) -> dict:
    """The target (scratch's best error at the most frames) and, per start, the fewest frames whose best
    error reaches it, and the epochs and seconds to reach it at the most frames (None: not reached)."""
    top = str(max(int(n) for n in curves["scratch"]))
    target = curves["scratch"][top]["best_val_mae"]
    out = {"target_mae": target, "frames_to_target": {}, "epochs_to_target": {}, "seconds_to_target": {}}
    for start, by_n in curves.items():
        ok = [int(n) for n, c in by_n.items() if c["best_val_mae"] <= target + 1e-12]
        out["frames_to_target"][start] = min(ok) if ok else None
        hist = by_n[top]
        first = next((e for e, v in enumerate(hist["val_mae"]) if v <= target + 1e-12), None)
        out["epochs_to_target"][start] = first
        out["seconds_to_target"][start] = None if first is None else hist["wall_s"][first]
    return out


def summarise(rows: list[dict]) -> dict:
    """Per sensor and start: the mean best error at each N with its spread over seeds, and how often each
    start reached the target with at most a third of scratch's frames."""
    out: dict = {}
    frames = rows[0]["frames"]
    for sensor in dict.fromkeys(r["sensor"] for r in rows):
        mine = [r for r in rows if r["sensor"] == sensor]
        top = str(max(frames))
        out[sensor] = {
            "seeds": [r["seed"] for r in mine],
            "frames": frames,
            "starts": {},
            # always predicting the mean steering: a target near it means scratch had not learned yet
            "mean_mae": [r.get("mean_mae") for r in mine],
            # scratch's best epoch at the most frames (the history's epoch 0 is before any training): the last
            # one means it was still improving when it stopped, so its target is an early-training error
            "scratch_best_epoch": [int(np.argmin(r["curves"]["scratch"][top]["val_mae"])) for r in mine],
            "epochs": [r["epochs"] for r in mine],
            "target_mae": [r["target_mae"] for r in mine],
        }
        for start in STARTS:
            by_n = {}
            for n in frames:
                v = np.array([r["curves"][start][str(n)]["best_val_mae"] for r in mine])
                sd = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
                by_n[str(n)] = {"mean": float(v.mean()), "sd": sd}
            served = [r["curves"][start][top]["val_mae"][0] for r in mine]  # before any own frame
            reached = [r["frames_to_target"][start] for r in mine]
            third = sum(1 for f in reached if f is not None and f <= max(frames) / 3)
            out[sensor]["starts"][start] = {
                "best_val_mae": by_n,
                "as_served_mae": served,
                "frames_to_target": reached,
                "epochs_to_target": [r["epochs_to_target"][start] for r in mine],
                "seconds_to_target": [r["seconds_to_target"][start] for r in mine],
                "third_of_the_frames": f"{third}/{len(mine)}",
            }
            if start != "scratch":  # paired with scratch on the same seed's frames: the start's gain, 95% t
                out[sensor]["starts"][start]["vs_scratch"] = {
                    str(n): mean_ci(
                        [
                            r["curves"][start][str(n)]["best_val_mae"] - r["curves"]["scratch"][str(n)]["best_val_mae"]
                            for r in mine
                        ]
                    )
                    for n in frames
                }
    return out


def plot(summary: dict, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, len(summary), figsize=(4.2 * len(summary), 3.4), squeeze=False)
    for ax, (sensor, s) in zip(axes[0], summary.items(), strict=True):
        frames = s["frames"]
        for start, st in s["starts"].items():
            m = np.array([st["best_val_mae"][str(n)]["mean"] for n in frames])
            sd = np.nan_to_num(np.array([st["best_val_mae"][str(n)]["sd"] for n in frames]))
            ax.errorbar(frames, m, yerr=sd, marker="o", capsize=3, label=start)
        ax.set_xscale("log")
        ax.minorticks_off()  # the log axis's minor labels (6x10^2, 3x10^3) would overprint the frame counts
        ax.set_xticks(frames, [str(n) for n in frames])
        ax.set_title(f"{sensor}: a new robot's error")
        ax.set_xlabel("own frames")
        ax.set_ylabel("validation MAE (own home)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mae_mean(values: list) -> str:
    return f"{np.mean(values):.4f}" + (f" ± {np.std(values, ddof=1):.4f}" if len(values) > 1 else "")


def _mae_list(values: list) -> str:
    return ", ".join(f"{v:.4f}" for v in values)


def _diff(stat: dict) -> str:
    if stat["ci95"] is None:
        return f"{stat['mean']:+.4f}"
    lo, hi = stat["mean"] - stat["ci95"], stat["mean"] + stat["ci95"]
    return f"{stat['mean']:+.4f} [{lo:+.4f}, {hi:+.4f}]"


def _cell(values: list) -> str:
    return ", ".join("-" if v is None else (f"{v:.0f}" if isinstance(v, float) else str(v)) for v in values)


def write_report(summary: dict, rows: list[dict], out: Path, command: str) -> Path:
    lines = [
        "# A new robot joins: frames, epochs and seconds to the from-scratch policy's error with the most frames",
        "",
        f"Command: `{command}`. One new robot per sensor and seed in a fresh narrow home draw; the target is "
        "the from-scratch policy's best validation MAE with the most frames (frames of another track of the same "
        "home). Per seed lists: '-' is 'not reached'.",
        "",
    ]
    for sensor, s in summary.items():
        frames, top = s["frames"], max(s["frames"])
        means = ", ".join("-" if m is None else f"{m:.4f}" for m in s["mean_mae"])
        best = ", ".join(f"{b}/{e}" for b, e in zip(s["scratch_best_epoch"], s["epochs"], strict=True))
        lines += [
            f"## {sensor} (seeds {', '.join(map(str, s['seeds']))})",
            "",
            f"Target (scratch's best MAE at {top} frames), per seed: {_mae_list(s['target_mae'])}; predicting the "
            f"mean steering: {means}; scratch's best epoch there (of its epochs; the last: still improving): "
            f"{best}. 'As served': a start's error on the home before any own frame.",
            "",
            "| start | as served | "
            + " | ".join(f"MAE at {n}" for n in frames)
            + f" | frames to target | epochs at {top} | "
            f"seconds at {top} | <= 1/3 of the frames |",
            "|---" * (len(frames) + 6) + "|",
        ]
        for start, st in s["starts"].items():
            maes = " | ".join(
                f"{st['best_val_mae'][str(n)]['mean']:.4f}"
                + ("" if math.isnan(st["best_val_mae"][str(n)]["sd"]) else f" ± {st['best_val_mae'][str(n)]['sd']:.4f}")
                for n in frames
            )
            lines.append(
                f"| {start} | {_mae_mean(st['as_served_mae'])} | {maes} "
                f"| {_cell(st['frames_to_target'])} | {_cell(st['epochs_to_target'])} | "
                f"{_cell(st['seconds_to_target'])} | {st['third_of_the_frames']} |"
            )
        lines += [
            "",
            f"Against scratch on the same seed's frames (best MAE, start minus scratch; mean and 95% t-interval over "
            f"{len(s['seeds'])} seeds; below 0: the start is better):",
            "",
            "| start | " + " | ".join(f"at {n}" for n in frames) + " |",
            "|---" * (len(frames) + 1) + "|",
        ]
        for start, st in s["starts"].items():
            if "vs_scratch" in st:
                lines.append(f"| {start} | " + " | ".join(_diff(st["vs_scratch"][str(n)]) for n in frames) + " |")
        lines.append("")
    lines += ["![curves](newcomer.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def with_finished_rows(rows: list[dict], out: Path, frames: tuple[int, ...], sensors: tuple[str, ...]) -> list[dict]:
    """``rows`` and the study's other finished rows in ``out`` (parts run with other ``--seeds`` or
    ``--sensors``, on the same frame counts), by sensor then seed: the report covers every part."""
    done = {(r["seed"], r["sensor"]) for r in rows}
    rows = list(rows)
    for path in sorted(Path(out).glob("seed-*-*.json")):
        row = json.loads(path.read_text())
        if (row["seed"], row["sensor"]) not in done and "mean_mae" in row and row["frames"] == list(frames):
            rows.append(row)
    order = {s: i for i, s in enumerate(sensors)}
    return sorted(rows, key=lambda r: (order.get(r["sensor"], len(order)), r["seed"]))


def run_newcomer(
    cfg: ExperimentConfig,
    work: Path,
    out: Path,
    seeds: list[int],
    epochs: int | None,
    command: str,
    workers: int = 2,
    frames: tuple[int, ...] = FRAMES,
    val_frames: int = VAL_FRAMES,
    sensors: tuple[str, ...] | None = None,
) -> Path:
    """Every (seed, sensor) newcomer in ``workers`` processes, then the summary, the plot and the report.
    ``epochs`` None: each sensor trains as the run's own robots did (``cfg.epochs_of``)."""
    import multiprocessing  # noqa: PLC0415
    from concurrent.futures import ProcessPoolExecutor  # noqa: PLC0415

    out.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        if not (seed_dir(work, seed) / "manifest.json").exists():
            raise ValueError(f"seed {seed} of {work} has not finished training: its guides are not there")
    unknown = sorted(set(sensors or ()) - set(cfg.sensors))
    if unknown:
        raise ValueError(f"no such sensor in this run: {', '.join(unknown)}; it has {', '.join(cfg.sensors)}")
    jobs = [(seed, sensor) for seed in seeds for sensor in cfg.sensors if not sensors or sensor in sensors]
    for seed, sensor in jobs:  # a row measured otherwise is never reused as if it were this one
        path = out / f"seed-{seed}-{sensor}.json"
        want = epochs or cfg.epochs_of(sensor)
        if path.exists() and json.loads(path.read_text())["epochs"] != want:
            raise ValueError(f"{path} was measured with other epochs than {want}: give another --out")
        guide_files(work, seed, sensor)  # every start's guide is there before any job starts
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [
            pool.submit(run_one, cfg, work, out, seed, sensor, epochs or cfg.epochs_of(sensor), frames, val_frames)
            for seed, sensor in jobs
        ]
        rows = [f.result() for f in futures]
    rows = with_finished_rows(rows, out, frames, cfg.sensors)
    summary = summarise(rows)
    (out / "results.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    plot(summary, out / "newcomer.png")
    return write_report(summary, rows, out, command)
