"""``fil-demo``: the whole offline FIL pipeline on this machine, as separate processes talking HTTP.

1. the cloud (gunicorn and a real Celery worker, embedded default: SQLite and the filesystem broker)
   builds its scene database on ten worlds drawn from the prior's cloud range (sim.prior), a scene every
   third step of the car, captured with the expert's labels for the label oracle only;
2. three robots, each a ``fil-robot`` process at home in a narrow draw of its own (the sealed exam's
   layout, reports/testbed-exam: one slice of the prior's geometry each, fleet slot 0, which no
   experiment takes), collect, train their general policies and upload their parameters; meanwhile the
   cloud trains the label oracle (``manage.py label_oracle``), the reference of perfect fusion;
3. the operator (this script) starts a fusion round (median) that publishes one guide per sensor;
4. the robots fetch their guides, transfer, and evaluate general, guide and transferred policies on a
   fresh draw (the validation range's first, never trained on), in normal weather and in rain, snow, fog
   and dust; the label oracle is driven on the same challenges in normal weather;
5. the paper's Table 1 and Table 2 for this run, with challenge counts, the gap-closure line (how much of
   the gap between a robot's own policy and the label oracle the guide and the transferred policy close)
   and the training curves (Fig. 10) are printed and written to the results folder; the admin stays up
   until Ctrl-C (or ``--no-serve``). The named families of the first runs stay options (``--fleet
   rgb:town,...``, ``--scene-families``, ``--heldout neighborhood``).

Every process it starts is stopped on exit or Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from fil import names
from fil.clikit import EXIT_INTERRUPTED, UsageError, interruptible, parse, parser
from fil.faults import FAULTS
from fil.fusion import FUSION_RULE_NAMES
from fil.presets import FRAME_SIZE, PRESET_NAMES, preset_get
from fil.sensors import SENSOR_NAMES
from fil.weighting import WEIGHTINGS
from onebox.cloud import BIN, ROOT, LocalCloud
from onebox.demo_report import write_report
from robot_client.staff import StaffClient
from sim.prior import draw_name, draw_seeds, narrow_home

WEATHERS = names.WEATHERS
# the sealed exam's layout (issue 35) in fleet slot 0, which no experiment's seed takes: each sensor's robot
# at home in a narrow draw of its own slice, the cloud's scenes on draws of the cloud range, the test on the
# validation range's first draw (experiments take validation draws from 30100 on)
DEMO_SENSORS = ("rgb", "depth", "segmentation")
DEFAULT_ROBOTS = ",".join(f"{s}:{narrow_home(0, i)}" for i, s in enumerate(DEMO_SENSORS))
DEMO_CLOUD_DRAWS = 10
DEFAULT_SCENE_FAMILIES = ",".join(draw_name(s) for s in draw_seeds("cloud", DEMO_CLOUD_DRAWS))
DEFAULT_HELDOUT = draw_name(draw_seeds("validation", 1)[0])
ORACLE_NICE = 10
DEMO_SCENE_STRIDE = 3  # the test bed's: a scene every third step (more encounters for the same scenes)
# the robots' recipe, from the imitation study on the validation family (reports/imitation: more tracks of
# the robot's family is the lever; steering-weighted loss did not help), scaled to the demo's time budget
DEMO_TRACKS = 6
DEMO_WEIGHTING = "none"
# sensor=preset pairs of the robots and guides whose preset is not `fast`: rgb's robots and guide with the
# stride-1 `fine` preset (the guides' study, 2026-12-17; the full run of reports/full-fine). The full run's
# newer choice, `fine96` on 96x96 frames, is an option (--presets rgb=fine96: its cloud captures rgb at 96),
# not the default: each of its convolutions does 2.25 times fine's work and the demo has a 6-minute budget
DEMO_PRESETS = "rgb=fine"


def say(msg: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", flush=True)


class Fleet:
    """The robot processes, their output streamed with a prefix."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, cmd: list[str], log: Path) -> subprocess.Popen:
        p = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

        def pump() -> None:
            with open(log, "a") as f:
                for raw in p.stdout:
                    f.write(raw)
                    line = raw.rstrip()
                    if line and not line.startswith(("collect ", "pybullet build")):
                        print(f"  [{name}] {line}", flush=True)

        threading.Thread(target=pump, daemon=True).start()
        self.procs.append((name, p))
        return p

    def wait(self, procs: list[tuple[str, subprocess.Popen]]) -> None:
        for name, p in procs:
            if p.wait() != 0:
                raise SystemExit(f"error: robot {name} failed (exit {p.returncode}); see its log")

    def stop(self) -> None:
        for _, p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for _, p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def _parse_robots(text: str, per_sensor: int, first_seed: int = 1, tracks: int = 1) -> list[dict]:
    """``sensor:family`` pairs (the family may be a drawn world, ``rgb:draw:50001``); robot i of a pair
    demonstrates on ``tracks`` tracks of its family, seeds ``first_seed + 10 i + t``."""
    out = []
    for item in text.split(","):
        sensor, sep, family = item.partition(":")
        if not sep or not sensor or not family:
            raise UsageError(f"--fleet takes sensor:family pairs, got {item!r}")
        for i in range(per_sensor):
            seeds = ",".join(str(first_seed + 10 * i + t) for t in range(tracks))
            name = f"{sensor}-{family.replace(':', '-')}-{i + 1}"
            out.append({"name": name, "sensor": sensor, "family": family, "seed": seeds})
    return out


def _faulty(text: str) -> tuple[str, int]:
    """``FAULT:COUNT``, e.g. ``constant:1``."""
    kind, _, count = text.partition(":")
    if kind not in FAULTS or not count.isdigit() or int(count) < 1:
        raise argparse.ArgumentTypeError(f"expected FAULT:COUNT with FAULT one of {', '.join(FAULTS)}, got {text!r}")
    return kind, int(count)


def cloud_settings(args: argparse.Namespace) -> dict[str, str]:
    """The demo cloud's settings from its options; a sensor whose preset takes other frames than 64x64
    (fine96) has its scenes captured, and its uploads and guide taken, at that size (FIL_FRAME_SIZES)."""
    sizes = ((s, preset_get(p).image_size) for s, p in args.presets.items())
    return {
        "FIL_GUIDE_EPOCHS": str(args.guide_epochs),
        "FIL_FUSION_RULE": args.rule,
        # one thread a task: with two on each of the worker's two processes the round's guides took 208, 273
        # and 494 s against 115, 108 and 321 s on one (2026-12-24 evening: four OpenMP threads on two cores)
        "FIL_TORCH_THREADS": "1",
        "FIL_FUSION_SCREEN": args.screen,
        "FIL_GUIDE_SENSOR_PRESETS": ",".join(f"{s}={p}" for s, p in args.presets.items()),
        "FIL_FRAME_SIZES": ",".join(f"{s}={px}" for s, px in sizes if px != FRAME_SIZE),
    }


def _presets(text: str) -> dict[str, str]:
    """``sensor=preset`` pairs, comma-separated (empty: every sensor `fast`)."""
    out: dict[str, str] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        sensor, _, preset = item.partition("=")
        if sensor not in SENSOR_NAMES or preset not in PRESET_NAMES or sensor in out:
            raise argparse.ArgumentTypeError(
                f"expected sensor=preset pairs, each sensor once, sensors {', '.join(SENSOR_NAMES)}, presets "
                f"{', '.join(PRESET_NAMES)}; got {item!r}"
            )
        out[sensor] = preset
    return out


def robot_threads(preset: str) -> int:
    """Torch threads of one robot's training run (collect, train, upload, transfer): one for a `fast` robot,
    so that the fleet shares the cores, and two for a robot of a heavier preset (rgb's `fine` by default),
    the demo's long pole, which on one thread left a core idle once the others had finished: its general
    policy took 447 s on one thread and 303 s on two, with the same losses (2026-12-24 evening). Evaluation
    stays on one thread: it alternates the world's rendering with small forward passes, and there a second
    OpenMP thread only spins (the evaluations took over 8 minutes against 5 with it)."""
    return 1 if preset == "fast" else 2


def _robot_cmd(args: argparse.Namespace, cloud: LocalCloud, r: dict, threads: int = 1) -> list[str]:
    """The ``fil-robot`` command line of one demo robot, up to its subcommand, on ``threads`` torch threads."""
    return [
        str(BIN / "fil-robot"),
        "--home",
        str(r["home"]),
        "--server",
        cloud.url,
        "--token",
        r["token"],
        "--sensor",
        r["sensor"],
        "--family",
        r["family"],
        "--seeds",
        r["seed"],
        "--frames",
        str(args.frames // args.tracks),
        "--epochs",
        str(args.epochs),
        "--transfer-epochs",
        str(args.transfer_epochs),
        "--threads",
        str(threads),
        "--weighting",
        args.weighting,
        "--preset",
        args.presets.get(r["sensor"], "fast"),
        *(["--fault", r["fault"]] if r.get("fault") else []),
    ]


def _cloud_up(args: argparse.Namespace, cloud: LocalCloud) -> None:
    """Step 1: the embedded cloud, its scene database captured, web and worker started."""
    say(f"step 1/5: the cloud, embedded default, data in {cloud.data_dir}")
    cloud.setup()
    families = args.scene_families
    say(f"step 1/5: capturing the scene database: {args.scene_frames} scenes x {families} (all sensors)")
    captured = cloud.manage(
        "collect_scenes",
        "--families",
        families,
        "--frames",
        str(args.scene_frames),
        "--audit-frames",
        str(args.audit_frames),
        "--tracks",
        str(args.scene_tracks),
        "--weather-share",
        str(args.weather_share),
        "--stride",
        str(args.scene_stride),
        *(["--expert-labels"] if args.label_oracle else []),
    )
    for line in captured.splitlines():
        if line.startswith("scene database:"):
            say(f"step 1/5: {line}")
    cloud.start()
    say(f"step 1/5: cloud up at {cloud.url} (web: gunicorn, worker: celery)")


def _label_oracle_start(args: argparse.Namespace, cloud: LocalCloud, fleet: Fleet, out: Path):
    """Step 2, beside the robots: the cloud's label oracle (the guides' training on the expert's labels of
    the same scenes), at a lower priority, so that it takes what the robots leave of the cores."""
    if not args.label_oracle:
        return None
    folder = out / "label-oracle"
    # niced: it takes what the robots leave of the cores. A kernel that schedules by session (autogroup,
    # as this machine's) shares the cores between sessions whatever a process's nice value, so the oracle
    # runs in a session of its own whose autogroup is niced too; else it took a robot's share (2026-12-25)
    cmd = ["nice", "-n", str(ORACLE_NICE), sys.executable, "manage.py", "label_oracle", "--out", str(folder)]
    cmd += ["--sensors", ",".join(_sensors(args))]
    say("step 2/5: the cloud trains the label oracle (the expert's labels of its scenes: perfect fusion's reference)")
    p = subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=cloud.env,
        stdout=open(out / "label-oracle.log", "w"),  # noqa: SIM115 (the process's lifetime)
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own group (Fleet.stop signals it) and its own autogroup
    )
    with contextlib.suppress(OSError):  # no autogroup here (or not ours to change): nice alone does it
        Path(f"/proc/{p.pid}/autogroup").write_text(str(ORACLE_NICE))
    fleet.procs.append(("label-oracle", p))
    return p


def _sensors(args: argparse.Namespace) -> list[str]:
    return list(dict.fromkeys(r.partition(":")[0] for r in args.robots.split(",") if r))


def _robots_register(args: argparse.Namespace, staff: StaffClient, out: Path) -> list[dict]:
    """The demo's robots, the last ``COUNT`` of ``--faulty`` made faulty, each registered with a token."""
    robots = _parse_robots(args.robots, args.robots_per_sensor, args.seed, args.tracks)
    fault, n_faulty = args.faulty
    if n_faulty >= len(robots):
        raise UsageError(f"--faulty asks for {n_faulty} faulty robots of {len(robots)}: leave one honest")
    for r in robots[len(robots) - n_faulty :]:  # the last ones: the first robot of each sensor stays honest
        r["fault"] = fault
    for r in robots:
        r["token"] = staff.robot_create(r["name"], r["sensor"])["token"]
        r["home"] = out / "robots" / r["name"]
    return robots


def _round(args: argparse.Namespace, staff: StaffClient, robots: list[dict], runs, out: Path, cloud=None) -> dict:
    """Step 3: once every robot has uploaded, the operator's round; it must publish guides."""
    while staff.uploads_count() < len(robots):
        for name, p in runs:
            if p.poll() not in (None, 0):
                raise SystemExit(f"error: robot {name} failed before uploading; see {out / (name + '.log')}")
        time.sleep(1)
    rid = staff.round_start(rule=args.rule)["id"]
    say(f"step 3/5: fusion round {rid} ({args.rule} of {len(robots)} private models) started")

    def cloud_alive() -> None:
        if cloud is not None:
            try:
                cloud.check_alive()
            except RuntimeError as e:
                raise SystemExit(f"error: round {rid} cannot finish: {e}") from None

    d = staff.round_wait(rid, on_change=lambda line: say(f"step 3/5: {line}"), check=cloud_alive)
    if d["state"] == "failed":
        raise SystemExit(f"error: round {rid} failed: {d['error']}")
    if d["state"] == "degraded":
        raise SystemExit(
            f"error: round {rid} is degraded and published no guide: {d['degraded_reason']}. The robots' "
            "models are too little trained to teach anything: give them more --frames or --epochs"
        )
    for e in d.get("participants") or []:
        if e.get("excluded"):
            say(f"step 3/5: round {rid} left out upload {e['upload']} of {e['robot']}: {e['excluded']}")
    return d


def _evaluate(
    args: argparse.Namespace, cloud: LocalCloud, robots: list[dict], fleet: Fleet, oracle_files: dict | None = None
) -> tuple[dict, dict]:
    """Step 4, after the transfers: every robot's general, guide and transferred policies, and each
    sensor's label oracle (normal weather) on the same challenges, all at once."""
    say(
        f"step 4/5: evaluating general, guide and transferred policies in {args.heldout} "
        f"({', '.join(args.weathers.split(','))})"
    )
    evals = []
    for r in robots:
        cmd = [
            *_robot_cmd(args, cloud, r),
            "evaluate",
            "--model",
            "general,guide,transferred",
            "--eval-family",
            args.heldout,
            "--weather",
            args.weathers,
            "--eval-seeds",
            args.eval_seeds,
            "--starts",
            str(args.starts),
            "--json",
        ]
        evals.append(
            (
                r,
                subprocess.Popen(
                    cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True
                ),
            )
        )
        fleet.procs.append((r["name"] + "-eval", evals[-1][1]))
    oracles = []
    for sensor, path in (oracle_files or {}).items():
        cmd = [str(BIN / "fil-sim"), "evaluate", "--policy", str(path), "--family", args.heldout]
        cmd += ["--seeds", args.eval_seeds, "--starts", str(args.starts), "--weather", "normal", "--json"]
        p = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True
        )
        oracles.append((sensor, p))
        fleet.procs.append((f"label-oracle-{sensor}-eval", p))
    results = {}
    for r, p in evals:
        stdout, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"error: evaluating {r['name']} failed")
        rows = json.loads(stdout)
        results[r["name"]] = {
            "robot": {k: v for k, v in r.items() if k not in ("token", "home")},
            "evaluations": rows if isinstance(rows, list) else [rows],
        }
        say(f"step 4/5: {r['name']} evaluated ({len(results[r['name']]['evaluations'])} runs)")
    oracle_results = {}
    for sensor, p in oracles:
        stdout, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"error: evaluating the {sensor} label oracle failed")
        oracle_results[sensor] = {**json.loads(stdout), "policy": "label-oracle"}
    if oracle_results:
        say(f"step 4/5: the label oracle evaluated for {', '.join(oracle_results)} (normal weather)")
    return results, oracle_results


def _label_oracle_wait(p: subprocess.Popen | None, out: Path) -> dict[str, Path]:
    """The label oracle's policy files, once its process has finished (it fails the demo if it failed)."""
    if p is None:
        return {}
    if p.poll() is None:
        say("step 4/5: waiting for the label oracle")
    if p.wait() != 0:
        raise SystemExit(f"error: the label oracle failed (exit {p.returncode}); see {out / 'label-oracle.log'}")
    for line in (out / "label-oracle.log").read_text().splitlines():
        if line.startswith("label oracle "):
            say(f"step 4/5: {line.split(' -> ')[0]}")
    folder = out / "label-oracle"
    return {f.stem.removeprefix("label-oracle-"): f for f in sorted(folder.glob("label-oracle-*.safetensors"))}


def run(args: argparse.Namespace) -> int:
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    cloud = LocalCloud(
        out / "cloud",
        port=args.port,
        settings=cloud_settings(args),
    )
    fleet = Fleet()
    finished = False

    def on_signal(signum, frame):  # Ctrl-C or a kill: stop everything we started
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    try:
        _cloud_up(args, cloud)
        staff = cloud.staff_client()
        robots = _robots_register(args, staff, out)
        who = [
            f"{r['name']} ({r['sensor']} in {r['family']}" + (f", FAULTY: {r['fault']})" if r.get("fault") else ")")
            for r in robots
        ]
        say(f"step 2/5: {len(robots)} robots collect, train and upload: " + ", ".join(who))
        offline = ["run", "--mode", "offline", "--no-evaluate", "--wait", "3600"]
        runs = [
            (
                r["name"],
                fleet.start(
                    r["name"],
                    [*_robot_cmd(args, cloud, r, robot_threads(args.presets.get(r["sensor"], "fast"))), *offline],
                    out / f"{r['name']}.log",
                ),
            )
            for r in robots
        ]
        oracle = _label_oracle_start(args, cloud, fleet, out)
        d = _round(args, staff, robots, runs, out, cloud)
        say(f"step 4/5: guides published for {', '.join(g['sensor'] for g in d['guides'])}; robots transfer")
        fleet.wait(runs)
        oracle_files = _label_oracle_wait(oracle, out)
        results, oracle_results = _evaluate(args, cloud, robots, fleet, oracle_files)

        say("step 5/5: tables and figures")
        report = write_report(out, robots, results, d, cloud.url, oracle_results)
        print(report["tables"], flush=True)
        say(f"done in {time.time() - t0:.0f} s; results in {out} (results.md, results.json, curves.png)")
        finished = True
        say(
            f"admin: {cloud.url}/admin/federation/fusionround/{d['id']}/change/  login {cloud.staff[0]} / "
            f"{cloud.staff[1]}"
        )
        if not args.no_serve:
            say("the cloud stays up for you to look around; Ctrl-C stops everything")
            while True:
                time.sleep(3600)
    except KeyboardInterrupt:  # after the results, Ctrl-C is how the admin is closed: done; before, interrupted
        say("stopping")
        if not finished:
            return EXIT_INTERRUPTED
    finally:
        fleet.stop()
        cloud.stop()
        say("every process stopped")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = parser("fil-demo", "the whole offline FIL pipeline on this machine")
    ap.add_argument("--out", default="results/demo")
    ap.add_argument("--quick", action="store_true", help="small sizes: a few minutes")
    ap.add_argument(
        "--fleet",
        dest="robots",
        default=DEFAULT_ROBOTS,
        help="the fleet as comma-separated sensor:family pairs (init_cloud's --robots are name:sensor identities)",
    )
    ap.add_argument("--robots-per-sensor", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1, help="first track seed of the robots' private data")
    ap.add_argument("--tracks", type=int, default=DEMO_TRACKS, help="tracks each robot demonstrates on")
    ap.add_argument("--weighting", default=DEMO_WEIGHTING, choices=WEIGHTINGS, help="BC loss weighting")
    ap.add_argument(
        "--presets",
        type=_presets,
        default=_presets(DEMO_PRESETS),
        help=f"sensor=preset pairs of the robots and guides not `fast` (default {DEMO_PRESETS}; '' for none)",
    )
    ap.add_argument("--scene-tracks", type=int, default=1, help="tracks per family in the cloud's scenes")
    ap.add_argument("--weather-share", type=float, default=0.0, help="share of cloud scenes in bad weather")
    ap.add_argument("--rule", default="median", choices=FUSION_RULE_NAMES)
    ap.add_argument(
        "--faulty",
        type=_faulty,
        default=(None, 0),
        metavar="FAULT:COUNT",
        help="make the last COUNT robots faulty (fil.faults: random, constant, negated, stale, "
        "targeted, scaled, huge), e.g. constant:1",
    )
    ap.add_argument(
        "--screen",
        default="exclude",
        choices=["off", "flag", "exclude"],
        help="the cloud's disagreement screening (FIL_FUSION_SCREEN)",
    )
    ap.add_argument(
        "--scene-families",
        default=DEFAULT_SCENE_FAMILIES,
        help=f"the cloud's scene families (default the cloud range's first {DEMO_CLOUD_DRAWS} draws)",
    )
    ap.add_argument("--scene-stride", type=int, default=DEMO_SCENE_STRIDE, help="a cloud scene every N steps")
    ap.add_argument(
        "--heldout", default=DEFAULT_HELDOUT, help="the family the policies are tested on (default a fresh draw)"
    )
    ap.add_argument(
        "--label-oracle",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="train and drive the label oracle (the guides' training on the expert's labels) and print the gap "
        "closure against it",
    )
    ap.add_argument(
        "--weather",
        dest="weathers",
        default=",".join(WEATHERS),
        help="comma-separated weathers the policies drive in",
    )
    ap.add_argument("--scene-frames", type=int, default=None, help="cloud scenes per family")
    ap.add_argument("--audit-frames", type=int, default=None)
    ap.add_argument("--frames", type=int, default=None, help="demonstrations per robot")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--transfer-epochs", type=int, default=None)
    ap.add_argument("--guide-epochs", type=int, default=None)
    ap.add_argument("--eval-seeds", default="101")
    ap.add_argument("--starts", type=int, default=None)
    ap.add_argument("--port", type=int, default=None)
    ap.add_argument("--no-serve", action="store_true", help="exit when done instead of keeping the admin up")
    return ap


@interruptible
def main(argv: list[str] | None = None) -> int:
    args = parse(build_parser(), argv)
    sizes = {  # (quick, default)
        "scene_frames": (100, 400),
        "audit_frames": (60, 200),
        "frames": (1200, 6000),
        "epochs": (4, 8),
        "transfer_epochs": (4, 10),
        "guide_epochs": (3, 8),
        "starts": (1, 2),
    }
    for k, (quick, full) in sizes.items():
        if getattr(args, k) is None:
            setattr(args, k, quick if args.quick else full)
    if not args.no_serve and not sys.stdin.isatty():
        args.no_serve = True  # nobody to press Ctrl-C: do not hang a script or CI
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
