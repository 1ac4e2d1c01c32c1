"""``fil-robot``: one robot of the federation, from the shell.

    fil-robot --home robots/car1 --sensor rgb --family town collect
    fil-robot ... train | upload | guide | transfer | evaluate --model transferred --family neighborhood
    fil-robot ... run --mode offline          (collect, train, upload, wait for a round, guide, transfer, evaluate)
    fil-robot ... run --mode online --every 2 --epochs 10          (the paper's Algorithm 1)
    fil-robot ... plot                         (general vs transferred training curves, PNG)

Flags fall back to the environment: FIL_SERVER_URL, FIL_TOKEN, FIL_SENSOR, FIL_FAMILY, FIL_ROBOT_HOME,
FIL_SEEDS (comma-separated), FIL_FRAMES, FIL_TOKEN_FILE (a file holding the token, as a deployment's init
step writes it), FIL_CA_BUNDLE (the CA of a cloud with a private one), FIL_FAULT (a faulty robot's fault).
Log lines go to stdout with time, level and logger (FIL_LOG_FORMAT=json: one JSON object a line, for
containers); -v / -q move the level.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from fil import envvars
from fil.clikit import interruptible, parse, parser
from fil.errors import FilError, UnknownNameError, WireFormatError
from fil.faults import FAULTS
from fil.presets import PRESET_NAMES
from fil.sensors import SENSOR_NAMES
from fil.transfer import TRANSFER_LAYERS
from fil.weighting import WEIGHTINGS
from robot_client.errors import (
    EXIT_DONE,
    EXIT_FAILED,
    EXIT_PENDING,
    EXIT_USAGE,
    RobotError,
    RobotUsageError,
)
from robot_client.http import CloudError, NoGuideYet
from robot_client.plot import plot_curves
from robot_client.robot import MODELS, Robot, RobotConfig
from robot_client.run import run_offline, run_online
from sim.families import family_get  # names only: no world is built by importing it


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be integers separated by commas, got {text!r}") from None


def _models(text: str) -> list[str]:
    names = [m for m in text.split(",") if m]
    bad = [m for m in names if m not in MODELS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown model {bad[0] if bad else text!r}; valid: {', '.join(MODELS)}")
    return names


def _choice(valid: tuple[str, ...]):
    def check(text: str) -> str:
        if text not in valid:
            raise ValueError(f"valid: {', '.join(valid)}")
        return text

    return check


def _env(ap: argparse.ArgumentParser, name: str, cast=str):
    """A flag's default from the environment, else the variable's default in the one table (fil.envvars),
    checked now: a bad value is a usage error naming the variable (exit 2), not a traceback."""
    text = os.environ.get(name)
    try:
        envvars.read(name)
        if text is None:
            text = envvars.VARS[name].shown_default() or None
        return None if text is None else cast(text)
    except (ValueError, argparse.ArgumentTypeError) as e:
        ap.error(f"the environment's {name}={text!r} is not usable: {e}")


def build_parser() -> argparse.ArgumentParser:
    def env(name: str):
        return _env(ap, name)

    ap = parser("fil-robot", "a robot of the FIL federation")
    ap.add_argument("--home", default=env("FIL_ROBOT_HOME"), help="the robot's folder (data, models, ...)")
    ap.add_argument("--server", default=env("FIL_SERVER_URL"), help="the cloud's base URL")
    ap.add_argument("--token", default=env("FIL_TOKEN"), help="the robot's API token")
    ap.add_argument("--token-file", default=env("FIL_TOKEN_FILE"), help="read the token from this file instead")
    ap.add_argument(
        "--ca-bundle",
        default=env("FIL_CA_BUNDLE"),
        help="PEM file of the CA(s) that signed the cloud's TLS certificate, for a cloud with a private CA (a "
        "docker compose cloud's proxy writes its ca.pem to the certs volume); without it the system's trust "
        "store. The certificate is always verified",
    )
    ap.add_argument("--sensor", default=_env(ap, "FIL_SENSOR", _choice(SENSOR_NAMES)), choices=SENSOR_NAMES)
    ap.add_argument(
        "--family",
        default=env("FIL_FAMILY"),
        help="the robot's private environment family: a named one or draw:<seed> (a world drawn from the prior)",
    )
    ap.add_argument("--seeds", type=_seeds, default=_env(ap, "FIL_SEEDS", _seeds), help="track seeds of its data")
    ap.add_argument("--frames", type=int, default=_env(ap, "FIL_FRAMES", int), help="demonstrations per seed")
    ap.add_argument(
        "--preset",
        default=_env(ap, "FIL_PRESET", _choice(PRESET_NAMES)),
        choices=PRESET_NAMES,
        help="the policy's net; frames are collected at its input size (fine96: 96x96). A cloud takes the "
        "presets of its frame size for the sensor (its FIL_FRAME_SIZES) and says so when it refuses one",
    )
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--transfer-epochs", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--weighting", default="none", choices=WEIGHTINGS, help="weight the BC loss by steering magnitude (steer)"
    )
    ap.add_argument(
        "--accept-degraded",
        action="store_true",
        default=_env(ap, "FIL_ACCEPT_DEGRADED", lambda text: text.strip().lower() in envvars.TRUE),
        help="move onto a guide of a degraded round (collapsed labels; refused by default)",
    )
    ap.add_argument(
        "--fault",
        default=env("FIL_FAULT") or None,
        choices=FAULTS,
        help="a faulty or adversarial robot (robustness experiments): it uploads this fault of its policy "
        "(random, constant, negated, stale, targeted, scaled, huge; fil.faults) and keeps the honest one",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("collect", help="demonstrations in the private family (they never leave the robot)")
    sub.add_parser("train", help="BC from scratch: the general policy")
    p = sub.add_parser("upload", help="send a policy's parameters (wire format) to the cloud")
    p.add_argument("--model", default="general", choices=MODELS)
    p = sub.add_parser("guide", help="fetch the newest guide of this sensor (verified; unchanged ones not downloaded)")
    p.add_argument("--round", type=int, default=None)
    p = sub.add_parser("transfer", help="layer transfer of the guide onto the private data")
    p.add_argument(
        "--layers",
        default="head",
        choices=TRANSFER_LAYERS,
        help="how deep: head (the paper's: frozen features), block (the last conv block too), all (features at "
        "a tenth of the learning rate)",
    )
    p.add_argument("--unfreeze-last-block", action="store_true", help="the same as --layers block")
    p = sub.add_parser("evaluate", help="closed-loop metrics of the robot's policies (lists: comma-separated)")
    p.add_argument("--model", default="general", type=_models, help=f"one or more of {', '.join(MODELS)}")
    p.add_argument("--eval-family", default=None, help="default: the robot's own family")
    p.add_argument("--weather", default="normal", help="one or more of normal, rain, snow, fog, dust")
    p.add_argument("--severity", type=float, default=0.6)
    p.add_argument("--eval-seeds", type=_seeds, default=(101, 102))
    p.add_argument("--starts", type=int, default=3)
    p.add_argument("--json", action="store_true")
    p = sub.add_parser("run", help="offline FIL in one go, or online FIL (Algorithm 1)")
    p.add_argument("--mode", choices=["offline", "online"], default="offline")
    p.add_argument("--every", type=int, default=2, help="online: upload every f epochs")
    p.add_argument("--wait", type=float, default=1800, help="offline: seconds to wait for a published round")
    p.add_argument("--no-evaluate", action="store_true")
    p.add_argument("--wait-guide", type=float, default=0.0, help="online: wait this long for a first guide at the end")
    sub.add_parser("outbox", help="send the uploads that are waiting")
    p = sub.add_parser("plot", help="training curves of general vs transferred (PNG)")
    p.add_argument("--out", default=None)
    return ap


def _robot(args: argparse.Namespace) -> Robot:
    if args.token_file and not args.token:
        path = Path(args.token_file)
        for _ in range(120):  # a deployment's init step may still be writing it
            if path.exists() and path.read_text().strip():
                break
            time.sleep(1)
        args.token = path.read_text().strip() if path.exists() else None
    if not args.sensor or not args.family:
        raise RobotUsageError("give --sensor and --family (or FIL_SENSOR, FIL_FAMILY)")
    for fam in (args.family, getattr(args, "eval_family", None)):
        if fam is not None:
            try:
                family_get(fam)
            except ValueError as e:  # an unknown name, or a malformed draw:<seed>
                raise RobotUsageError(str(e)) from None
    cfg = RobotConfig(
        home=Path(args.home),
        sensor=args.sensor,
        family=args.family,
        server_url=args.server,
        token=args.token,
        ca_bundle=args.ca_bundle,
        seeds=args.seeds,
        frames=args.frames,
        preset=args.preset,
        epochs=args.epochs,
        transfer_epochs=args.transfer_epochs,
        threads=args.threads,
        weighting=args.weighting,
        accept_degraded=args.accept_degraded,
        fault=args.fault,
    )
    return Robot(cfg)  # its lines go to the robot_client loggers, which main() configures


def _evaluate(robot: Robot, args: argparse.Namespace) -> int:
    from sim.evaluate import format_result  # noqa: PLC0415 (the world only when a robot evaluates)

    results = [
        robot.evaluate(model, args.eval_family, weather, args.severity, args.eval_seeds, args.starts)
        for model in args.model
        for weather in args.weather.split(",")
    ]
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=2))
    else:
        print("\n".join(format_result(d) for d in results))
    return EXIT_DONE


def _run(robot: Robot, args: argparse.Namespace) -> int:
    if args.mode == "offline":
        run_offline(robot, wait_s=args.wait, evaluate=not args.no_evaluate)
    else:
        run_online(robot, args.every, args.epochs, wait_guide_s=args.wait_guide)
    return EXIT_DONE


def _outbox(robot: Robot, args: argparse.Namespace) -> int:
    robot.outbox.flush(robot.client(), log=robot.log)
    return EXIT_PENDING if robot.outbox.pending() else EXIT_DONE


def _plot(robot: Robot, args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else robot.home / "curves.png"
    print(f"wrote {plot_curves(robot.home / 'history', out, f'{args.sensor} robot in {args.family}')}")
    return EXIT_DONE


def _done(step) -> int:
    step()
    return EXIT_DONE


COMMANDS = {  # subcommand -> (robot, args) -> exit code
    "collect": lambda robot, args: _done(robot.collect),
    "train": lambda robot, args: _done(robot.train),
    "upload": lambda robot, args: EXIT_DONE if robot.upload(args.model) else EXIT_PENDING,  # None: in the outbox
    "guide": lambda robot, args: _done(lambda: robot.fetch_guide(args.round)),
    "transfer": lambda robot, args: _done(
        lambda: robot.transfer(unfreeze_last_block=args.unfreeze_last_block, layers=args.layers)
    ),
    "evaluate": _evaluate,
    "run": _run,
    "outbox": _outbox,
    "plot": _plot,
}


def _dispatch(args: argparse.Namespace) -> int:
    return COMMANDS[args.cmd](_robot(args), args)


@interruptible
def main(argv: list[str] | None = None) -> int:
    """Run one command; the library's typed errors become a line on stderr and an exit code here only."""
    args = parse(build_parser(), argv, stream=sys.stdout)  # the robot's lines on stdout, as it always printed them
    try:
        return _dispatch(args)
    except Exception as e:
        code, line = _failure(e)
        if code is None:
            raise
        print(f"error: {line}", file=sys.stderr)
        return code


def _cloud_said(e: CloudError) -> str:
    hint = {401: " (is the token right? ask an operator for a new one)"}.get(e.status, "")
    return f"the cloud said {e.status} {e.code}: {e.message}{hint}"


# what each error the library raises on purpose means to the shell, most specific first; a RobotError
# carries its own code (CloudUnreachable, a missing step, a round that ended without guides, pending, ...)
FAILURES: tuple[tuple[type[Exception], int | None, Callable[[Exception], str]], ...] = (
    (NoGuideYet, EXIT_PENDING, lambda e: e.message),  # nothing wrong: no round has published it yet
    (CloudError, EXIT_FAILED, _cloud_said),
    (RobotError, None, str),
    (WireFormatError, EXIT_FAILED, lambda e: f"a model was refused [{e.code.value}]: {e}"),
    (UnknownNameError, EXIT_USAGE, str),
    (FilError, EXIT_FAILED, str),
)


def _failure(e: Exception) -> tuple[int | None, str]:
    """The exit code and the line for an error the library raised on purpose; (None, "") for a bug."""
    for cls, code, line in FAILURES:
        if isinstance(e, cls):
            return (e.exit_code if code is None else code), line(e)
    return None, ""


if __name__ == "__main__":
    raise SystemExit(main())
