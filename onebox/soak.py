"""``fil-bench soak --minutes M``: the real stack under a steady load for M minutes, watched for leaks.

K robots (real HTTP) upload their models in a loop and fetch their sensor's guide after each upload; the
cloud runs an online round every ``--every`` uploads (the paper's Algorithm 1). Every few seconds the
bench samples, for the web (gunicorn, every process of its tree) and the worker (Celery, every process of
its tree): resident memory and open files; and the database's rows. Loopback only; it stops by itself.

At the end it waits for the last round, then checks what a soak must show: no 5xx answer, no round left
unfinished, every upload stored exactly once (one row per upload the robots saw accepted), and the web's and
worker's memory growth after the warm-up (the first fifth of the run, at most five minutes) at most
``RSS_GROWTH_TARGET``; growth per hour is the slope of a line fitted to the samples after the warm-up.
Writes ``soak.json``, ``soak.md`` and ``soak.png``. A two-minute run (CI's) checks the first three; memory
growth means something only over a long one.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import psutil
import requests

from fil.policy import policy_build
from fil.sensors import SENSOR_NAMES
from fil.wire import policy_encode
from onebox.cloud import ROOT, LocalCloud
from onebox.cloud_bench import _database, _services

RSS_GROWTH_TARGET = 0.10  # after warm-up, over a 30-minute run
SAMPLE_S = 5.0
WARMUP_MAX_S = 300.0
ROWS = {"uploads": "federation_upload", "rounds": "federation_fusionround", "guides": "guides_guide"}


def _tree(pid: int) -> list[psutil.Process]:
    try:
        p = psutil.Process(pid)
        return [p, *p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _usage(pid: int) -> dict:
    rss = files = 0
    procs = _tree(pid)
    for p in procs:
        try:
            rss += p.memory_info().rss
            files += p.num_fds()
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return {"rss_mb": rss / 2**20, "open_files": files, "processes": len(procs)}


def _rows(db_url: str) -> dict:
    import psycopg  # noqa: PLC0415

    with psycopg.connect(db_url) as c:
        return {k: c.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for k, t in ROWS.items()}


class _Load:
    """The robots: each uploads, then asks for its guide, until told to stop; every answer is counted."""

    def __init__(self, cloud: LocalCloud, robots: list[tuple[str, str]], models: dict[str, bytes]) -> None:
        self.cloud, self.robots, self.models = cloud, robots, models
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.status: dict[str, int] = {}
        self.accepted: list[str] = []  # idempotency keys of the uploads the cloud accepted (201)

    def _count(self, what: str, code: int) -> None:
        with self.lock:
            key = f"{what} {code}"
            self.status[key] = self.status.get(key, 0) + 1

    def robot(self, token: str, sensor: str) -> None:
        s = requests.Session()
        h = {"Authorization": f"Bearer {token}"}
        while not self.stop.is_set():
            key = str(uuid.uuid4())
            try:
                r = s.post(
                    f"{self.cloud.url}/api/v1/uploads/",
                    headers={**h, "Idempotency-Key": key},
                    files={"file": ("model.safetensors", self.models[sensor], "application/octet-stream")},
                    data={"sensor": sensor, "preset": "fast", "metrics": '{"val_mae": 0.1}'},
                    timeout=60,
                )
                self._count("upload", r.status_code)
                if r.status_code == 201:
                    with self.lock:
                        self.accepted.append(key)
                g = s.get(f"{self.cloud.url}/api/v1/guides/{sensor}/weights/", headers=h, timeout=60)
                self._count("guide", g.status_code)
            except requests.RequestException as e:
                self._count(f"error {type(e).__name__}", 0)
            self.stop.wait(0.5)


def _growth(samples: list[dict], key: str, warmup_s: float) -> dict:
    t = np.array([s["t"] for s in samples])
    v = np.array([s[key]["rss_mb"] for s in samples])
    after = t >= warmup_s
    if after.sum() < 2:
        return {"warm_mb": None, "end_mb": float(v[-1]) if len(v) else None, "growth": None, "per_hour_mb": None}
    warm, end = float(v[after][0]), float(v[after][-1])
    slope = float(np.polyfit(t[after], v[after], 1)[0]) * 3600.0
    return {"warm_mb": warm, "end_mb": end, "growth": (end - warm) / warm if warm else None, "per_hour_mb": slope}


def _stop_on_sigterm() -> None:
    """SIGTERM (kill, a CI timeout) unwinds like Ctrl-C, so the cloud's processes are stopped, not orphaned
    (an orphaned worker would go on taking the next run's messages from the broker)."""

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)


def run_soak(minutes: float, robots: int, every: int, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    _stop_on_sigterm()
    models = {s: policy_encode(policy_build(s, num_classes=9, seed=1)) for s in SENSOR_NAMES}
    with tempfile.TemporaryDirectory() as tmp:
        svc = Path(tempfile.mkdtemp(prefix="fil-services-"))
        urls = _services(svc)
        db = _database(urls["FIL_TEST_POSTGRES_URL"])
        settings = {
            "FIL_ONLINE_EVERY": str(every),
            "FIL_GUIDE_EPOCHS": "1",
            "FIL_TORCH_THREADS": "1",
            "FIL_THROTTLE_UPLOADS": "1000000/min",  # it measures the system, not the rate limit
            "FIL_DEGRADED_LABEL_STD": "0",  # untrained models: their labels would be judged collapsed
            "FIL_DEGRADED_MODEL_STD": "0",
        }
        broker = urls["FIL_TEST_REDIS_URL"].rstrip("/") + "/4"  # the soak's own database of the broker
        _flush(broker)  # a message an earlier run left (its rounds unfinished) is not this run's work
        cloud = LocalCloud(Path(tmp) / "cloud", database_url=db, broker_url=broker, settings=settings)
        try:
            cloud.setup()
            cloud.manage("collect_scenes", "--families", "industrial,coast", "--frames", "150")
            cloud.start()
            res = _soak(cloud, db, minutes, robots, models)
        finally:
            cloud.stop()
            _flush(broker)
            if "FIL_TEST_POSTGRES_URL" not in os.environ:
                subprocess.run([str(ROOT / "scripts" / "services.sh"), "stop", str(svc)], check=False)
            shutil.rmtree(svc, ignore_errors=True)
    res["config"] = {"minutes": minutes, "robots": robots, "every": every}
    (out / "soak.json").write_text(json.dumps(res, indent=1))
    (out / "soak.md").write_text(_markdown(res))
    _plot(res, out / "soak.png")
    print(_markdown(res))
    print(f"wrote {out / 'soak.json'}, {out / 'soak.md'} and {out / 'soak.png'}", flush=True)
    return res


def _flush(broker_url: str) -> None:
    import redis  # noqa: PLC0415 (Celery's Redis transport's own client)

    redis.Redis.from_url(broker_url).flushdb()


def _soak(cloud: LocalCloud, db: str, minutes: float, robots: int, models: dict[str, bytes]) -> dict:
    staff = cloud.staff_client()
    fleet = [
        (staff.robot_create(f"soak-{i}", SENSOR_NAMES[i % 3])["token"], SENSOR_NAMES[i % 3]) for i in range(robots)
    ]
    load = _Load(cloud, fleet, models)
    threads = [threading.Thread(target=load.robot, args=r, daemon=True) for r in fleet]
    t0 = time.time()
    for th in threads:
        th.start()
    samples: list[dict] = []
    duration = 60.0 * minutes
    while time.time() - t0 < duration:
        samples.append(
            {
                "t": time.time() - t0,
                "web": _usage(cloud.procs["web"].pid),
                "worker": _usage(cloud.procs["worker"].pid),
                "rows": _rows(db),
            }
        )
        print(
            f"[soak {samples[-1]['t']:5.0f} s] {samples[-1]['rows']}  web {samples[-1]['web']['rss_mb']:.0f} MB  "
            f"worker {samples[-1]['worker']['rss_mb']:.0f} MB",
            flush=True,
        )
        time.sleep(SAMPLE_S)
    load.stop.set()
    for th in threads:
        th.join(timeout=120)
    # the last rounds finish: nothing may stay pending, labelling or training
    deadline, unfinished = time.time() + 600, []
    while time.time() < deadline:
        unfinished = [r for r in staff.rounds() if r["state"] in ("pending", "labelling", "training")]
        if not unfinished:
            break
        time.sleep(2)
    rounds = staff.rounds()
    warmup = min(WARMUP_MAX_S, duration / 5)
    rows = _rows(db)
    keys = _keys(db)
    return {
        "samples": samples,
        "status": load.status,
        "accepted_uploads": len(load.accepted),
        "rows_at_end": rows,
        "upload_keys_once": len(keys) == len(set(keys)) and set(load.accepted) <= set(keys),
        "rounds": {s: sum(r["state"] == s for r in rounds) for s in sorted({r["state"] for r in rounds})},
        "unfinished_rounds": [r["id"] for r in unfinished],
        "five_xx": sum(n for k, n in load.status.items() if k.split()[-1].startswith("5")),
        "warmup_s": warmup,
        "growth": {k: _growth(samples, k, warmup) for k in ("web", "worker")},
    }


def _keys(db: str) -> list[str]:
    import psycopg  # noqa: PLC0415

    with psycopg.connect(db) as c:
        return [k for (k,) in c.execute("SELECT idempotency_key FROM federation_upload").fetchall()]


def targets(res: dict) -> list[tuple[str, bool | None, str]]:
    long_enough = res["config"]["minutes"] >= 30
    out = [
        ("no 5xx answer", res["five_xx"] == 0, f"{res['five_xx']}"),
        ("no round left unfinished", not res["unfinished_rounds"], f"{len(res['unfinished_rounds'])} unfinished"),
        (
            "every upload stored once",
            res["upload_keys_once"] and res["rows_at_end"]["uploads"] == res["accepted_uploads"],
            f"{res['accepted_uploads']} accepted, {res['rows_at_end']['uploads']} rows",
        ),
    ]
    for k in ("web", "worker"):
        g = res["growth"][k]
        met = None if g["growth"] is None or not long_enough else g["growth"] <= RSS_GROWTH_TARGET
        value = "n/a" if g["growth"] is None else f"{100 * g['growth']:+.1f}% ({g['per_hour_mb']:+.0f} MB/h)"
        out.append((f"{k} memory growth after warm-up <= {RSS_GROWTH_TARGET:.0%} (30-minute run)", met, value))
    return out


def _markdown(res: dict) -> str:
    word = {True: "met", False: "**missed**", None: "n/a (a run under 30 minutes)"}
    c = res["config"]
    lines = [
        f"# Soak: {c['robots']} robots, an online round every {c['every']} uploads, {c['minutes']:g} minutes",
        "",
        f"Answers: {json.dumps(res['status'], sort_keys=True)}; rounds: {json.dumps(res['rounds'])}; rows at the "
        f"end: {json.dumps(res['rows_at_end'])}.",
        "",
        "| process | after warm-up | at the end | growth | per hour (fitted) |",
        "|---|---|---|---|---|",
    ]
    for k, g in res["growth"].items():
        cells = [g["warm_mb"], g["end_mb"]]
        lines.append(
            f"| {k} | "
            + " | ".join("n/a" if x is None else f"{x:.0f} MB" for x in cells)
            + " | "
            + ("n/a" if g["growth"] is None else f"{100 * g['growth']:+.1f}%")
            + " | "
            + ("n/a" if g["per_hour_mb"] is None else f"{g['per_hour_mb']:+.0f} MB")
            + " |"
        )
    lines += ["", "| target | measured | |", "|---|---|---|"]
    lines += [f"| {name} | {value} | {word[met]} |" for name, met, value in targets(res)]
    return "\n".join(lines) + "\n"


def _plot(res: dict, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    s = res["samples"]
    t = [x["t"] / 60 for x in s]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for k in ("web", "worker"):
        axes[0].plot(t, [x[k]["rss_mb"] for x in s], label=k)
        axes[1].plot(t, [x[k]["open_files"] for x in s], label=k)
    for k in ROWS:
        axes[2].plot(t, [x["rows"][k] for x in s], label=k)
    for ax, title in zip(axes, ("resident memory, MB", "open files", "rows"), strict=True):
        ax.axvline(res["warmup_s"] / 60, color="k", lw=0.8, ls=":")
        ax.set_title(title)
        ax.set_xlabel("minutes")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_parser(sub) -> None:
    p = sub.add_parser("soak", help="the real stack under a steady load for M minutes, watched for leaks")
    p.add_argument("--minutes", type=float, default=30.0, help="how long the load runs (default 30)")
    p.add_argument("--robots", type=int, default=6, help="robots uploading in a loop (default 6)")
    p.add_argument("--every", type=int, default=12, help="an online round every this many uploads (default 12)")
    p.add_argument("--out", default="reports/soak", help="where soak.json, soak.md and soak.png go")


def check_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if not 0 < args.minutes <= 24 * 60:
        ap.error("--minutes must lie in (0, 1440]")
    if args.robots < 1 or args.every < 1:
        ap.error("--robots and --every must be at least 1")
