"""Benchmark of the cloud against its production setup (gunicorn, PostgreSQL, Redis, a Celery worker).

    python -m onebox.cloud_bench [--quick] [--out results/bench-cloud]

* Uploads: 1, 10 and 50 robots uploading real wire-format models at the same time over loopback;
  throughput and latency p50/p95, beside the time the same work takes without HTTP and the database:
  the strict decoder plus writing the file, in one process.
* Rounds: the time of a round split into labelling and guide training, for 1k and 10k scenes.
* Fleet: a round with 100 uploads (mixed sensors, every tenth faulty) on 10,000 scenes: labelling
  throughput (model-scenes/s) beside the raw batched inference rate of the same models in one process
  (the limit), the guides' time, and the worker's peak memory.
* Curve: rounds of 10, 30, 100 and 300 uploads on the same 10,000 scenes, labelled in chunks by 1 and then 2
  worker processes (one core each), beside the one-task labelling of the 100-upload round: each round's
  labelling and guide time and each worker process's peak memory, a plot, and a projection from the
  measured per-chunk cost to 1,000 robots x 100,000 scenes on 1, 8 and 32 workers.

PostgreSQL and Redis come from ``FIL_TEST_POSTGRES_URL``/``FIL_TEST_REDIS_URL`` or are started with
scripts/services.sh. Prints a table, writes ``bench.json`` and ``bench.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import subprocess
import tempfile
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import requests

from fil.policy import policy_build
from fil.sensors import SENSOR_NAMES
from fil.wire import policy_decode, policy_encode
from onebox.cloud import ROOT, LocalCloud

SENSORS = SENSOR_NAMES
FLEET_MODELS, FLEET_SCENES = 100, 10_000  # issue 16's fleet round
FLEET_TOTAL_TARGET_S, FLEET_RATIO_TARGET, FLEET_RSS_TARGET_MB = 120.0, 0.8, 2048.0


def _services(tmp: Path) -> dict[str, str]:
    if os.environ.get("FIL_TEST_POSTGRES_URL") and os.environ.get("FIL_TEST_REDIS_URL"):
        return {k: os.environ[k] for k in ("FIL_TEST_POSTGRES_URL", "FIL_TEST_REDIS_URL")}
    out = subprocess.run(
        [str(ROOT / "scripts" / "services.sh"), "start", str(tmp)], capture_output=True, text=True, check=True
    ).stdout
    return dict(line.removeprefix("export ").split("=", 1) for line in out.splitlines() if "=" in line)


def _database(base: str) -> str:
    import psycopg  # noqa: PLC0415

    name = f"fil_bench_{secrets.token_hex(4)}"
    with psycopg.connect(base, autocommit=True) as c:
        c.execute(f"CREATE DATABASE {name}")
    return f"{base.rsplit('/', 1)[0]}/{name}"


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def bench_uploads(cloud: LocalCloud, robots: int, per_robot: int, models: dict[str, bytes]) -> dict:
    staff = cloud.staff_client()
    tokens = []
    for i in range(robots):
        sensor = SENSORS[i % 3]
        tokens.append((staff.robot_create(f"bench-{robots}-{i}", sensor)["token"], sensor))

    def robot(job: tuple[str, str]) -> list[float]:
        token, sensor = job
        s = requests.Session()
        lat = []
        for _ in range(per_robot):
            t = time.perf_counter()
            r = s.post(
                f"{cloud.url}/api/v1/uploads/",
                headers={"Authorization": f"Bearer {token}", "Idempotency-Key": str(uuid.uuid4())},
                files={"file": ("m.safetensors", models[sensor], "application/octet-stream")},
                data={"sensor": sensor, "preset": "fast"},
                timeout=300,
            )
            lat.append(time.perf_counter() - t)
            r.raise_for_status()
        return lat

    t0 = time.perf_counter()
    with ThreadPoolExecutor(robots) as pool:
        lats = [x for xs in pool.map(robot, tokens) for x in xs]
    wall = time.perf_counter() - t0
    return {
        "robots": robots,
        "uploads": len(lats),
        "uploads_per_s": len(lats) / wall,
        "p50_ms": 1000 * _pct(lats, 50),
        "p95_ms": 1000 * _pct(lats, 95),
    }


def bench_decode_write(models: dict[str, bytes], n: int = 50) -> dict:
    """The same work without HTTP and the database: decode with the strict decoder, write the file."""
    lat = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            data = models[SENSORS[i % 3]]
            t = time.perf_counter()
            d = policy_decode(data)
            path = Path(tmp) / f"{d.sha256}-{i}.safetensors"
            with open(path, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            lat.append(time.perf_counter() - t)
    return {"uploads_per_s": n / sum(lat), "p50_ms": 1000 * _pct(lat, 50), "p95_ms": 1000 * _pct(lat, 95)}


def bench_round(cloud: LocalCloud, scenes: int, epochs: int) -> dict:
    # the same collection names each time, recaptured: the round sees exactly `scenes` scenes
    cloud.manage(
        "collect_scenes", "--families", "industrial,coast", "--frames", str(scenes // 2), "--seed", "3000", "--replace"
    )
    # one private model per sensor type, as in the paper's experiments (the upload phase left many robots)
    staff = cloud.staff_client()
    listed = staff.uploads(limit=50)
    pick = {u["sensor"]: u["id"] for u in listed}
    rid = staff.round_start(epochs=epochs, uploads=sorted(pick.values()))["id"]
    d = staff.round_wait(rid)
    if d["state"] != "published":
        raise RuntimeError(f"round {rid} {d['state']}: {d['error'] or d['degraded_reason']}")
    guides = {g["sensor"]: g["metrics"]["train_s"] for g in d["guides"]}
    return {
        "scenes": d["stats"]["scenes"],
        "participants": d["stats"]["participants"],
        "labelling_s": d["stats"]["timings"]["labelling_s"],
        "guide_train_s": guides,
        "total_s": d["stats"]["timings"]["total_s"],
        "timings": d["stats"]["timings"],
        "epochs": epochs,
    }


FLEET_FAULTS = ("constant", "huge", "negated", "scaled", "random")  # every tenth robot of the fleet is faulty


def fleet_models(n: int) -> list[tuple[str, bytes, str | None]]:
    """``n`` uploads of mixed sensors, (sensor, wire bytes, fault or None); every tenth one faulty."""
    from fil.faults import fault_apply  # noqa: PLC0415

    out = []
    for i in range(n):
        sensor = SENSORS[i % 3]
        model = policy_build(sensor, num_classes=9, seed=100 + i)
        fault = FLEET_FAULTS[(i // 10) % len(FLEET_FAULTS)] if i % 10 == 9 else None
        out.append((sensor, policy_encode(fault_apply(model, fault, seed=i) if fault else model), fault))
    return out


def raw_inference_rate(
    uploads: list[tuple[str, bytes, str | None]],
    folders: list[str],
    scenes: int,
    channels_last: bool = True,
    threads: int = 1,
    label_threads: int = 1,
) -> dict:
    """The limit: the same models in one process, with the worker's torch threads and the labelling
    task's model threads, over ``scenes`` of the round's scenes already in memory, preprocessed once per
    sensor and batch as labelling does. ``channels_last=False, label_threads=1``: the rate labelling had
    before it ran channels-last copies several at once."""
    import torch  # noqa: PLC0415

    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.fusion.label import model_outputs  # noqa: PLC0415

    torch.set_num_threads(threads)
    models = [policy_decode(b).to_model() for _, b, _ in uploads]
    ds = ShardDataset(folders, list(SENSORS), require_labels=False)
    batches = []
    for b in ds.all().batches(256):
        batches.append(b)
        if sum(len(x["rgb"]) for x in batches) >= scenes:
            break
    n = sum(len(x["rgb"]) for x in batches)
    t = time.perf_counter()
    with np.errstate(all="ignore"):
        for _ in model_outputs(models, batches, channels_last=channels_last, threads=label_threads):
            pass
    wall = time.perf_counter() - t
    return {"models": len(models), "scenes": n, "model_scenes_per_s": len(models) * n / wall}


def bench_fleet(
    cloud: LocalCloud, n_models: int, scenes: int, epochs: int, threads: int = 1, label_threads: int = 1
) -> dict:
    """A round with ``n_models`` uploads (mixed sensors, every tenth faulty) on ``scenes`` scenes: its
    labelling throughput beside the raw inference rate of the same models in one process, the guides'
    time and the worker's peak memory."""
    uploads = fleet_models(n_models)
    staff = cloud.staff_client()
    ids = _upload_all(cloud, uploads, "fleet")
    cloud.manage(
        "collect_scenes", "--families", "industrial,coast", "--frames", str(scenes // 2), "--seed", "3000", "--replace"
    )
    rss_before = worker_peak_rss_mb(cloud)
    rid = staff.round_start(epochs=epochs, uploads=ids)["id"]
    d = staff.round_wait(rid)
    if d["state"] != "published":
        raise RuntimeError(f"the fleet round {rid} {d['state']}: {d['error'] or d['degraded_reason']}")
    st = d["stats"]
    t = st["timings"]
    raw = raw_inference_rate(uploads, st["scene_folders"], min(scenes, 2048), True, threads, label_threads)
    contiguous = raw_inference_rate(uploads, st["scene_folders"], min(scenes, 2048), False, threads, 1)
    return {
        "models": n_models,
        "faulty": sum(1 for *_, f in uploads if f),
        "left_out": len(st["excluded"]),
        "scenes": st["scenes"],
        "labelling_s": t["labelling_s"],
        "inference_s": t["inference_s"],
        "labelling_model_scenes_per_s": n_models * st["scenes"] / t["labelling_s"],
        "raw_model_scenes_per_s": raw["model_scenes_per_s"],
        "raw": raw,
        "raw_contiguous_model_scenes_per_s": contiguous["model_scenes_per_s"],
        "guide_train_s": {g["sensor"]: g["metrics"]["train_s"] for g in d["guides"]},
        "total_s": t["total_s"],
        "epochs": epochs,
        "torch_threads": threads,
        "label_threads": label_threads,
        "worker_peak_rss_mb_before": round(rss_before, 1),
        "worker_peak_rss_mb": round(worker_peak_rss_mb(cloud), 1),
    }


CURVE_FLEETS, CURVE_WORKERS, CURVE_SCENES = (10, 30, 100, 300), (1, 2), 10_000  # issue 38's curve
CURVE_SPEEDUP_TARGET, CURVE_SPEEDUP_AT = 1.7, 100  # 2 workers against 1 on the 100 x 10,000 round
PROJECT_MODELS, PROJECT_SCENES, PROJECT_WORKERS = 1000, 100_000, (1, 8, 32)


def _vmhwm_mb(pid: int) -> float | None:
    """A process's peak resident memory (VmHWM) in MB, from /proc; None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _pool_pids(cloud: LocalCloud) -> list[int]:
    """The worker's pool processes (children of its main process: the ones that run tasks), from /proc."""
    root, out = cloud.procs["worker"].pid, []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == root:
                out.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            continue
    return out


def worker_process_peaks_mb(cloud: LocalCloud) -> list[float]:
    """The peak resident memory of each of the worker's pool processes; the main process (which only
    dispatches) is left out."""
    return sorted(round(m, 1) for m in map(_vmhwm_mb, _pool_pids(cloud)) if m is not None)


def _upload_all(cloud: LocalCloud, uploads: list[tuple[str, bytes, str | None]], prefix: str) -> list[int]:
    staff = cloud.staff_client()
    ids = []
    for i, (sensor, data, _) in enumerate(uploads):
        token = staff.robot_create(f"{prefix}-{i}", sensor)["token"]
        up = requests.post(
            f"{cloud.url}/api/v1/uploads/",
            headers={"Authorization": f"Bearer {token}", "Idempotency-Key": str(uuid.uuid4())},
            files={"file": ("m.safetensors", data, "application/octet-stream")},
            data={"sensor": sensor, "preset": "fast"},
            timeout=300,
        )
        up.raise_for_status()
        ids.append(up.json()["id"])
    return ids


def _curve_round(
    cloud: LocalCloud, ids: list[int], workers: int, chunk: int, epochs: int, label_threads: int = 1
) -> dict:
    """One round of the curve on a freshly started worker of ``workers`` processes (so each process's peak
    memory is this round's), labelled in chunks of ``chunk`` scenes (0: one task), ``label_threads`` models
    at once in a task."""
    cloud.restart_worker(
        workers,
        {"FIL_LABEL_CHUNK_SCENES": str(chunk), "FIL_LABEL_THREADS": str(label_threads), "FIL_TORCH_THREADS": "1"},
    )
    staff = cloud.staff_client()
    rid = staff.round_start(epochs=epochs, uploads=ids)["id"]
    d = staff.round_wait(rid, timeout=7200)
    if d["state"] != "published":
        raise RuntimeError(f"the curve's round {rid} {d['state']}: {d['error'] or d['degraded_reason']}")
    t = d["stats"]["timings"]
    chunks = int(t.get("chunks", 1))
    size = int(t.get("chunk_scenes", d["stats"]["scenes"]))
    guides = {g["sensor"]: g["metrics"]["train_s"] for g in d["guides"]}
    return {
        "uploads": len(ids),
        "workers": workers,
        "label_threads": label_threads,
        "chunked": bool(chunk),
        "scenes": d["stats"]["scenes"],
        "participants": d["stats"]["participants"],
        "chunks": chunks,
        "chunk_scenes": size,
        "chunk_models": int(t.get("chunk_models", len(ids))),
        "labelling_s": t["labelling_s"],
        "inference_s": t["inference_s"],  # the chunks' own seconds, summed over the workers
        "fusion_s": t["fusion_s"],
        "assemble_s": t.get("assemble_s"),
        "chunks_by": t.get("chunks_by"),  # the merge's assembly of the blocks and its output checks
        # what one model on one scene costs inside a chunk (loading the models included)
        "chunk_s_per_model_scene": t["inference_s"] / (len(ids) * d["stats"]["scenes"]),
        "guide_train_s": guides,
        "guides_s": t["total_s"] - t["labelling_s"],
        "total_s": t["total_s"],
        "process_peak_rss_mb": worker_process_peaks_mb(cloud),
    }


def bench_curve(
    cloud: LocalCloud,
    fleets: tuple[int, ...],
    scenes: int,
    workers: tuple[int, ...],
    chunk: int,
    epochs: int = 1,
    baseline_at: int | None = None,
) -> dict:
    """The fleet-size curve: the same uploads (mixed sensors, every tenth faulty) and scenes, rounds of each
    fleet size labelled in chunks by each number of worker processes (one core and one torch thread each),
    and the one-task labelling of the ``baseline_at`` round (the one worker process, its default two models
    at once) beside it. Each row is printed as it is measured."""
    uploads = fleet_models(max(fleets))
    ids = _upload_all(cloud, uploads, "curve")
    cloud.manage(
        "collect_scenes", "--families", "industrial,coast", "--frames", str(scenes // 2), "--seed", "3000", "--replace"
    )
    rows = []
    for w in workers:
        for n in fleets:
            row = _curve_round(cloud, ids[:n], w, chunk, epochs)
            rows.append(row)
            print(
                f"curve: {n:4d} uploads, {w} worker process(es): {row['chunks']} chunks of {row['chunk_scenes']} "
                f"scenes x {row['chunk_models']} models; labelling {row['labelling_s']:7.1f} s "
                f"(chunks {row['inference_s']:.1f} s of work, "
                f"fusion {row['fusion_s']:.1f} s), guides {row['guides_s']:5.1f} s, total {row['total_s']:7.1f} s; "
                f"peak memory per process {', '.join(f'{m:.0f}' for m in row['process_peak_rss_mb'])} MB",
                flush=True,
            )
    baseline = None
    if baseline_at:
        baseline = _curve_round(cloud, ids[:baseline_at], 1, 0, epochs, label_threads=2)
        print(
            f"curve baseline: {baseline_at} uploads in one labelling task (one worker process, two models at "
            f"once on the two cores): labelling {baseline['labelling_s']:.1f} s, total {baseline['total_s']:.1f} s",
            flush=True,
        )
    return {"rows": rows, "baseline": baseline, "projection": curve_projection(rows, scenes)}


def curve_projection(rows: list[dict], scenes: int) -> dict:
    """On paper, from the measured rounds: labelling 1,000 robots x 100,000 scenes with 1, 8 and 32 workers.

    Chunk work is the largest fleet's measured cost per model and scene (one worker process, so no
    contention); it divides over the workers. The merge and fusion run in one task: their cost per model and
    scene is that fleet's (labelling time less the chunks' wall time), scaled to the projected matrix. The
    guides: the measured guide phase scaled by scenes (one task per sensor, so at most three in parallel).
    """
    one = [r for r in rows if r["workers"] == min(x["workers"] for x in rows)]
    big = max(one, key=lambda r: r["uploads"])
    per_ms = big["chunk_s_per_model_scene"]
    serial_per_ms = max(big["labelling_s"] - big["inference_s"] / big["workers"], 0.0) / (
        big["uploads"] * big["scenes"]
    )
    work = PROJECT_MODELS * PROJECT_SCENES
    scale = PROJECT_SCENES / scenes
    guide_s = list(big["guide_train_s"].values())
    out = {
        "models": PROJECT_MODELS,
        "scenes": PROJECT_SCENES,
        "from": {"uploads": big["uploads"], "scenes": big["scenes"], "workers": big["workers"]},
        "chunk_s_per_model_scene": per_ms,
        "serial_s_per_model_scene": serial_per_ms,
        "workers": {},
    }
    for w in PROJECT_WORKERS:
        lab = work * per_ms / w + work * serial_per_ms
        loads = [0.0] * w  # the guide tasks, longest first, each to the least loaded worker
        for g in sorted(guide_s, reverse=True):
            loads[loads.index(min(loads))] += g
        guides = scale * max(loads)
        out["workers"][str(w)] = {"labelling_s": lab, "guides_s": guides, "total_s": lab + guides}
    return out


def worker_peak_rss_mb(cloud: LocalCloud) -> float:
    """The largest peak resident memory (VmHWM) among the Celery worker's processes, its main one included."""
    pids = [cloud.procs["worker"].pid, *_pool_pids(cloud)]
    return max((m for m in map(_vmhwm_mb, pids) if m is not None), default=0.0)


def _plot(res: dict, path: Path) -> None:
    """One panel per part that ran: upload latency, a round's time, the fleet round's rates."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    panels = [p for p in ("uploads", "rounds", "fleet") if res.get(p)]
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(5 * max(len(panels), 1), 3.5), squeeze=False)
    for ax, part in zip(axes[0], panels, strict=False):
        if part == "uploads":
            rows, base = res["uploads"], res["decode_write"]
            x = np.arange(len(rows) + 1)
            ax.bar(x - 0.2, [r["p50_ms"] for r in rows] + [base["p50_ms"]], 0.4, label="p50")
            ax.bar(x + 0.2, [r["p95_ms"] for r in rows] + [base["p95_ms"]], 0.4, label="p95")
            ax.set_xticks(x, [f"{r['robots']} robots" for r in rows] + ["decode+write"])
            ax.set_ylabel("latency per upload (ms)")
            ax.set_yscale("log")
            ax.set_title("uploads over HTTP (gunicorn, PostgreSQL)")
        elif part == "rounds":
            rounds = res["rounds"]
            x = np.arange(len(rounds))
            lab = [r["labelling_s"] for r in rounds]
            ax.bar(x, lab, 0.5, label="labelling")
            ax.bar(
                x,
                [r["total_s"] - r["labelling_s"] for r in rounds],
                0.5,
                bottom=lab,
                label="guide training and publishing",
            )
            ax.set_xticks(x, [f"{r['scenes']} scenes" for r in rounds])
            ax.set_ylabel("seconds")
            ax.set_title("a fusion round")
        else:
            f = res["fleet"]
            rates = [
                f["labelling_model_scenes_per_s"],
                f["raw_model_scenes_per_s"],
                f["raw_contiguous_model_scenes_per_s"],
            ]
            ax.bar(range(3), rates, 0.5, color=["C0", "C1", "C7"])
            names = ["labelling\n(the round)", "raw, the same\nthreads", "raw, default layout\none at a time"]
            ax.set_xticks(range(3), names)
            ax.set_ylabel("model-scenes per second")
            ax.set_title(f"fleet round: {f['models']} models x {f['scenes']:,} scenes, {f['total_s']:.0f} s")
        if part != "fleet":
            ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_curve(curve: dict, path: Path) -> None:
    """The curve: labelling time against fleet size for each number of worker processes (the one-task
    baseline as a point), and each round's largest per-process peak memory."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    rows, base = curve["rows"], curve.get("baseline")
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, w in enumerate(sorted({r["workers"] for r in rows})):
        mine = sorted((r for r in rows if r["workers"] == w), key=lambda r: r["uploads"])
        x = [r["uploads"] for r in mine]
        a.plot(x, [r["labelling_s"] for r in mine], "o-", color=f"C{i}", label=f"labelling, {w} worker(s)")
        a.plot(x, [r["total_s"] for r in mine], "s--", color=f"C{i}", alpha=0.6, label=f"whole round, {w} worker(s)")
        b.plot(x, [max(r["process_peak_rss_mb"], default=0) for r in mine], "o-", color=f"C{i}", label=f"{w} worker(s)")
    if base:
        a.plot([base["uploads"]], [base["labelling_s"]], "k*", ms=11, label="one task, 2 models at once")
        b.plot([base["uploads"]], [max(base["process_peak_rss_mb"], default=0)], "k*", ms=11, label="one task")
    scenes = rows[0]["scenes"] if rows else 0
    a.set(xscale="log", yscale="log", xlabel="uploads in the round", ylabel="seconds")
    a.set_title(f"a round on {scenes:,} scenes")
    b.set(xscale="log", xlabel="uploads in the round", ylabel="MB", ylim=(0, None))
    b.set_title("peak memory of a worker process")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _measure(cloud: LocalCloud, args: argparse.Namespace, parts: set[str], models: dict[str, bytes]) -> dict:
    """The parts asked for, against a started cloud, each printed as it is measured."""
    res: dict = {"setup": "gunicorn 2 workers, PostgreSQL, Redis, 1 Celery worker (2 processes), loopback"}
    plan = [(1, 20), (10, 5), (50, 2)] if args.quick else [(1, 60), (10, 12), (50, 4)]
    res["uploads"] = []
    for robots, per in plan if "uploads" in parts or "rounds" in parts else []:
        row = bench_uploads(cloud, robots, per, models)
        res["uploads"].append(row)
        print(
            f"uploads, {robots:2d} robots at once: {row['uploads_per_s']:6.1f} uploads/s  "
            f"p50 {row['p50_ms']:7.1f} ms  p95 {row['p95_ms']:7.1f} ms  ({row['uploads']} uploads)"
        )
    base = bench_decode_write(models)
    res["decode_write"] = base
    print(
        f"baseline, decode + write in one process: {base['uploads_per_s']:6.1f} uploads/s  "
        f"p50 {base['p50_ms']:7.1f} ms  p95 {base['p95_ms']:7.1f} ms"
    )
    res["rounds"] = []
    for scenes in ([1000] if args.quick else [1000, 10000]) if "rounds" in parts else []:
        row = bench_round(cloud, scenes, epochs=2)
        row["worker_peak_rss_mb"] = round(worker_peak_rss_mb(cloud), 1)  # since the worker started
        res["rounds"].append(row)
        guides = ", ".join(f"{k} {v:.1f} s" for k, v in sorted(row["guide_train_s"].items()))
        print(
            f"round on {row['scenes']} scenes, {row['participants']} private models, "
            f"{len(row['guide_train_s'])} guides of {row['epochs']} epochs: "
            f"labelling {row['labelling_s']:.1f} s, guide training {guides} (in parallel), "
            f"total {row['total_s']:.1f} s; worker peak memory {row['worker_peak_rss_mb']:.0f} MB"
        )
    if "fleet" in parts:
        n = args.fleet or (12 if args.quick else FLEET_MODELS)
        scenes = args.fleet_scenes or (1000 if args.quick else FLEET_SCENES)
        f = bench_fleet(cloud, n, scenes, 1, args.torch_threads, args.label_threads)
        res["fleet"] = f
        ratio = f["labelling_model_scenes_per_s"] / f["raw_model_scenes_per_s"]
        guides = ", ".join(f"{k} {v:.1f} s" for k, v in f["guide_train_s"].items())
        rss, rss0 = f["worker_peak_rss_mb"], f["worker_peak_rss_mb_before"]
        print(
            f"fleet round: {f['models']} models ({f['faulty']} faulty, {f['left_out']} left out) on "
            f"{f['scenes']} scenes ({f['label_threads']} models at once, "
            f"{f['torch_threads']} torch thread(s) each): "
            f"labelling {f['labelling_s']:.1f} s = "
            f"{f['labelling_model_scenes_per_s']:,.0f} model-scenes/s, {ratio:.2f}x the raw rate of the "
            f"same models in one process ({f['raw_model_scenes_per_s']:,.0f}/s channels-last; target >= "
            f"{FLEET_RATIO_TARGET}x; baseline, the default layout one model at a time: "
            f"{f['raw_contiguous_model_scenes_per_s']:,.0f}/s); guides {guides}; "
            f"total {f['total_s']:.1f} s (target <= {FLEET_TOTAL_TARGET_S:.0f} s at 100 x 10k); worker peak "
            f"memory {rss:.0f} MB (before the round {rss0:.0f} MB; "
            f"target < {FLEET_RSS_TARGET_MB:.0f})"
        )
    if "curve" in parts:
        fleets = tuple(args.curve_fleets) if args.curve_fleets else ((12,) if args.quick else CURVE_FLEETS)
        scenes = args.curve_scenes or (1000 if args.quick else CURVE_SCENES)
        chunk = 256 if args.quick else args.curve_chunk
        at = max(f for f in fleets if f <= CURVE_SPEEDUP_AT) if min(fleets) <= CURVE_SPEEDUP_AT else None
        res["curve"] = c = bench_curve(cloud, fleets, scenes, CURVE_WORKERS, chunk, epochs=1, baseline_at=at)
        for line in curve_summary(c):
            print(line, flush=True)
    return res


def curve_summary(c: dict) -> list[str]:
    """The curve's verdicts: the speedup of 2 workers at the 100-upload round, memory, the projection."""
    rows = {(r["uploads"], r["workers"]): r for r in c["rows"]}
    out = []
    at = max((n for n, w in rows if n <= CURVE_SPEEDUP_AT), default=None)
    if at is not None and (at, 1) in rows and (at, 2) in rows:
        sp = rows[at, 1]["labelling_s"] / rows[at, 2]["labelling_s"]
        c["speedup"] = {"uploads": at, "labelling": sp, "total": rows[at, 1]["total_s"] / rows[at, 2]["total_s"]}
        verdict = "met" if sp >= CURVE_SPEEDUP_TARGET else "missed"
        out.append(
            f"curve: 2 workers label the {at}-upload round {sp:.2f}x faster than 1 "
            f"(target >= {CURVE_SPEEDUP_TARGET}x at {CURVE_SPEEDUP_AT} uploads: {verdict}); the whole round "
            f"{c['speedup']['total']:.2f}x"
        )
    peaks = {n: max(r["process_peak_rss_mb"], default=0) for (n, w), r in rows.items() if w == 1}
    if peaks:
        lo, hi = min(peaks), max(peaks)
        c["memory"] = {
            "smallest_fleet_mb": peaks[lo],
            "largest_fleet_mb": peaks[hi],
            "growth_mb": peaks[hi] - peaks[lo],
        }
        out.append(
            f"curve: peak memory of a worker process {peaks[lo]:.0f} MB at {lo} uploads, {peaks[hi]:.0f} MB at {hi} "
            f"({peaks[hi] - peaks[lo]:+.0f} MB for {hi - lo} more models)"
        )
    p = c["projection"]
    cells = ", ".join(f"{w} worker(s) {v['total_s'] / 3600:.2f} h" for w, v in p["workers"].items())
    out.append(
        f"curve: projected on paper, {p['models']:,} robots x {p['scenes']:,} scenes (from {p['from']['uploads']} "
        f"uploads x {p['from']['scenes']:,} scenes, {1e6 * p['chunk_s_per_model_scene']:.1f} us a model-scene in "
        f"chunks, {1e6 * p['serial_s_per_model_scene']:.2f} us in the merge): {cells}"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer uploads and scenes (a smoke run)")
    ap.add_argument("--out", default="results/bench-cloud")
    ap.add_argument(
        "--parts", default="uploads,rounds,fleet,curve", help="comma-separated: uploads, rounds, fleet, curve"
    )
    ap.add_argument("--fleet", type=int, default=None, help="models in the fleet round (default 100; quick 12)")
    ap.add_argument("--fleet-scenes", type=int, default=None, help="scenes of the fleet round (default 10000)")
    ap.add_argument(
        "--curve-fleets",
        type=lambda v: [int(x) for x in v.split(",")],
        default=None,
        help="the curve's fleet sizes, comma-separated (default 10,30,100,300; quick 12)",
    )
    ap.add_argument("--curve-scenes", type=int, default=None, help="the curve's scenes (default 10000; quick 1000)")
    ap.add_argument(
        "--curve-chunk", type=int, default=1024, help="the curve's FIL_LABEL_CHUNK_SCENES (default 1024, the default)"
    )
    ap.add_argument("--torch-threads", type=int, default=1, help="the worker's FIL_TORCH_THREADS (default 1)")
    ap.add_argument("--label-threads", type=int, default=2, help="the worker's FIL_LABEL_THREADS (default 2)")
    args = ap.parse_args(argv)
    parts = set(args.parts.split(","))
    if not parts <= {"uploads", "rounds", "fleet", "curve"}:
        ap.error(f"--parts takes uploads, rounds, fleet, curve; got {args.parts!r}")
    if args.curve_fleets and min(args.curve_fleets) < 1:
        ap.error("--curve-fleets takes positive fleet sizes")
    if args.torch_threads < 1 or args.label_threads < 1:
        ap.error("--torch-threads and --label-threads must be at least 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    models = {s: policy_encode(policy_build(s, num_classes=9, seed=1)) for s in SENSORS}
    with tempfile.TemporaryDirectory() as tmp:
        svc = Path(tempfile.mkdtemp(prefix="fil-services-"))  # its own folder: PostgreSQL runs as another user
        urls = _services(svc)
        db = _database(urls["FIL_TEST_POSTGRES_URL"])
        settings = {
            "FIL_GUIDE_EPOCHS": "2",
            "FIL_TORCH_THREADS": str(args.torch_threads),
            "FIL_LABEL_THREADS": str(args.label_threads),
            "FIL_UPLOAD_MAX_BYTES": str(8 << 20),
            "FIL_THROTTLE_UPLOADS": "1000000/min",  # it measures the server, not the rate limit
            # its models are untrained (it measures the server, not learning): no collapse check
            "FIL_DEGRADED_LABEL_STD": "0",
            "FIL_DEGRADED_MODEL_STD": "0",
        }
        cloud = LocalCloud(
            Path(tmp) / "cloud", database_url=db, broker_url=urls["FIL_TEST_REDIS_URL"] + "/3", settings=settings
        )
        try:
            cloud.setup()
            cloud.start()
            res = _measure(cloud, args, set(parts), models)
        finally:
            cloud.stop()
            if "FIL_TEST_POSTGRES_URL" not in os.environ:
                subprocess.run([str(ROOT / "scripts" / "services.sh"), "stop", str(svc)], check=False)
            shutil.rmtree(svc, ignore_errors=True)
    (out / "bench.json").write_text(json.dumps(res, indent=2))
    _plot(res, out / "bench.png")
    if res.get("curve"):
        plot_curve(res["curve"], out / "curve.png")
    print(f"wrote {out / 'bench.json'} and {out / 'bench.png'}" + (" and curve.png" if res.get("curve") else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
