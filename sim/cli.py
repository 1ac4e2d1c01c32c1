"""``fil-sim``: render, collect, evaluate and benchmark the simulated world from the command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fil.clikit import interruptible, parse, parser  # the one CLI convention (standard library only)
from sim.camera import CameraConfig
from sim.errors import UnknownNameError, check_name
from sim.families import FAMILY_NAMES, family_get
from sim.policies import BUILTIN_POLICIES, builtin_policy
from sim.sensors import SENSORS
from sim.weather import WEATHERS


def _camera(args: argparse.Namespace) -> CameraConfig:
    size = DEFAULT_SIZE if args.size is None else args.size
    return CameraConfig(width=size, height=size)


DEFAULT_SIZE = 64


def _seeds(text: str) -> list[int]:
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be integers separated by commas, got {text!r}") from None


def cmd_render(args: argparse.Namespace) -> int:
    import numpy as np  # noqa: PLC0415

    from sim.driving import Drive  # noqa: PLC0415
    from sim.generate import track_generate  # noqa: PLC0415
    from sim.visualise import render_png  # noqa: PLC0415
    from sim.weather import apply_weather, conditions  # noqa: PLC0415

    track = track_generate(args.family, args.seed)
    drive = Drive(track, _camera(args))
    try:
        drive.reset(args.s)
        frame = drive.world.render()
        frame = apply_weather(
            frame, args.weather, args.severity, np.random.default_rng(args.seed), drive.world.camera.depth_max
        )
        w = drive.world
        physical = conditions(args.weather, args.severity).describe()
        title = f"{args.family} seed {args.seed}, s = {args.s:.0f} m, {args.weather} ({physical})"
        path = render_png(frame, track, (w.x, w.y, w.yaw), args.out, title)
    finally:
        drive.close()
    print(f"wrote {path}")
    return 0


def cmd_collect(args: argparse.Namespace) -> int:
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    sensors = tuple(s.strip() for s in args.sensors.split(",") if s.strip())
    for s in sensors:
        check_name("sensor", s, SENSORS)
    sizes = []
    for item in filter(None, (t.strip() for t in args.sizes.split(","))):
        sensor, _, px = item.partition("=")
        if not px.isdigit():
            raise ValueError(f"--sizes takes sensor=pixels pairs, e.g. rgb=96; got {item!r}")
        sizes.append((check_name("sensor", sensor, SENSORS), int(px)))
    cfg = CollectConfig(
        args.family, args.seed, args.frames, sensors, args.unlabeled, args.weather, args.severity, sizes=tuple(sizes)
    )
    stats = collect(cfg, args.out, _camera(args))
    print(
        f"wrote {stats.frames} frames in {stats.shards} shards to {args.out} "
        f"({stats.episodes} episodes, {stats.dropped} frames dropped after {stats.expert_failures} expert failures)"
    )
    return 0


def _load_policy(name: str):
    if name in BUILTIN_POLICIES:
        return "expert" if name == "expert" else builtin_policy(name)
    if Path(name).exists():
        # a learned policy in the fil core's wire format; the world itself does not need the core
        from fil.errors import WireFormatError  # noqa: PLC0415
        from fil.runtime import SteeringPolicy  # noqa: PLC0415

        try:
            return SteeringPolicy.from_file(name)
        except WireFormatError as e:
            raise SystemExit(f"error: {name}: not a usable policy file: {e}") from None
    raise UnknownNameError("policy", name, (*BUILTIN_POLICIES, "a policy file"))


def cmd_evaluate(args: argparse.Namespace) -> int:
    from sim.evaluate import evaluate_policy, format_result  # noqa: PLC0415

    policy = _load_policy(args.policy)
    own = getattr(policy, "image_size", None)  # a learned policy takes frames of its preset's size
    if own is not None and args.size is not None and args.size != own:
        raise ValueError(
            f"{args.policy} takes {own}x{own} frames; --size {args.size} cannot feed it (leave --size out)"
        )
    res = evaluate_policy(
        policy,
        args.family,
        args.seeds,
        args.weather,
        args.severity,
        args.starts,
        None if own is not None else _camera(args),
        track_length=args.track_length,
        name=args.policy,
        progress=not args.json,
    )
    d = res.to_dict()
    print(json.dumps(d, indent=2) if args.json else format_result(d))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from sim.bench import run_bench  # noqa: PLC0415

    res = run_bench(quick=args.quick, log=(lambda _m: None) if args.json else print)
    if args.json:
        print(json.dumps(res, indent=2))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from sim.demo import run_demo  # noqa: PLC0415

    return run_demo(Path(args.out), quick=args.quick)


def build_parser() -> argparse.ArgumentParser:
    ap = parser("fil-sim", __doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser, weather: bool = True) -> None:
        p.add_argument("--family", default="town", help=f"one of {', '.join(FAMILY_NAMES)}, or draw:<seed> (sim.prior)")
        p.add_argument(
            "--size",
            type=int,
            default=None,
            help=f"camera width and height in pixels (default {DEFAULT_SIZE}; evaluate: a policy file's own size)",
        )
        if weather:
            p.add_argument("--weather", default="normal", help=f"one of {', '.join(WEATHERS)}")
            p.add_argument("--severity", type=float, default=0.6, help="weather severity in [0, 1]")

    p = sub.add_parser("render", help="one PNG: RGB, depth, segmentation and a top-down map")
    common(p)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--s", type=float, default=30.0, help="where on the track the car stands, metres")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("collect", help="expert demonstrations (DART) or unlabeled scenes")
    common(p)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--frames", type=int, required=True)
    p.add_argument("--sensors", default=",".join(SENSORS))
    p.add_argument("--unlabeled", action="store_true", help="scenes without steering labels")
    p.add_argument(
        "--sizes", default="", help="sensor=pixels pairs of sensors not at --size (e.g. rgb=96), one render a size"
    )
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("evaluate", help="closed-loop challenge metrics of a policy")
    common(p)
    p.add_argument("--policy", default="expert", help=f"{', '.join(BUILTIN_POLICIES)} or a policy file")
    p.add_argument("--seeds", type=_seeds, default=[1, 2, 3])
    p.add_argument("--starts", type=int, default=3, help="start points (routes) per track")
    p.add_argument("--track-length", type=float, default=900.0, help="metres of scored track per seed")
    p.add_argument("--json", action="store_true", help="print every number, each challenge's outcome included")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("bench", help="frames/s of render, collection and env, in 1 and 2 processes")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="render every family and evaluate reference policies")
    p.add_argument("--out", default="results/sim-demo")
    p.add_argument("--quick", action="store_true")
    p.set_defaults(func=cmd_demo)
    return ap


@interruptible
def main(argv: list[str] | None = None) -> int:
    args = parse(build_parser(), argv)
    try:
        if hasattr(args, "family"):
            family_get(args.family)
        if getattr(args, "weather", None) is not None:
            check_name("weather", args.weather, WEATHERS)
        return int(args.func(args))
    except (UnknownNameError, ValueError) as exc:
        print(f"fil-sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
