"""``fil-experiment``: the paper's experiment (``paper``) and the studies beside it.

fil-experiment paper [--quick | --size smoke|quick|full|paper-2026-12] --out reports/fil [--seeds 1,2,3,4] [--fresh]
                     [--split test|validation] [--report-only] [--reuse RUN]
fil-experiment imitation [--smoke] --out reports/imitation [--seeds 1,2,3,4] [--recipes one-track,six-tracks]
fil-experiment robustness [--from reports/fil] [--size SIZE] --out reports/robustness [--seeds 1,2,3,4]
                          [--closed-loop-seeds 1,2] [--faults random,constant,...] [--smoke]
fil-experiment guides [--from reports/fil] [--size SIZE] --out reports/guides [--seeds 1,2,3,4]
                      [--split validation|test] [--arms paper,informative,more,more-informative,expert] [--smoke]
fil-experiment testbed [--size testbed|testbed-smoke] --out reports/testbed [--seeds 1,2] [--split validation]
                       [--split test --sealed] [--report-only]
fil-experiment newcomer --run reports/testbed [--size testbed] [--seeds 1,2] [--sensors depth] [--epochs 8]
fil-experiment testbed-weather --run reports/testbed-exam [--size testbed] [--seeds 1,2] [--weathers fog,dust]
fil-experiment compare --run reports/full --baseline-run reports/fil --out reports/full/compare-fil

A run may be made in parts into one folder (``--seeds 1,2,3,4`` then ``--seeds 5,6,7,8``); the report
covers every seed finished there. ``--split validation`` drives the policies in the validation family
(for design choices) and reports into OUT/validation; the test family is driven only for the reported
tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path

from experiments.config import SIZES, SPLITS, config_for
from experiments.studies import STUDIES
from fil.clikit import UsageError, interruptible, parse, parser

# The paper's Table 1 and Table 2 as printed (a copy of the shared record), printed beside ours.
PAPER_TABLES = Path(__file__).with_name("paper_tables.json")


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(x for x in text.split(",") if x)


def _kinds(text: str) -> tuple[str | None, ...]:
    """``all,obstacle`` -> (None, "obstacle"): the challenges a comparison counts, ``all`` for every kind."""
    from sim.track import CHALLENGE_KINDS  # noqa: PLC0415

    kinds = [k for k in text.split(",") if k]
    bad = [k for k in kinds if k != "all" and k not in CHALLENGE_KINDS]
    if bad or not kinds or len(set(kinds)) != len(kinds):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated kinds, each once, of all, {', '.join(CHALLENGE_KINDS)}; got {text!r}"
        )
    return tuple(None if k == "all" else k for k in kinds)


def _command_line() -> str:
    """This invocation as a shell line, for a report's ``Command:``."""
    return "fil-experiment " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def run_size(work: Path, size: str | None):
    """(size name, configuration) of the paper run in ``work``: the size whose configuration's digest
    its stamp records, or ``size`` if given and it matches."""
    stamp = work / "config.json"
    if not stamp.exists():
        raise ValueError(f"{work} holds no paper run (no config.json)")
    digest = json.loads(stamp.read_text()).get("digest")
    names = [size] if size else list(SIZES)
    for name in names:
        cfg = config_for(name)
        if cfg.digest() == digest:
            return name, cfg
    what = f"of size {size!r}" if size else f"of any size this checkout knows ({', '.join(SIZES)})"
    raise ValueError(f"{work} holds no paper run {what}")


def finished_run(work: Path, size: str | None, seeds: tuple[int, ...] | None):
    """A finished paper run that a study reads: (size, configuration, finished manifests, the seeds asked
    for, all finished ones by default); ValueError with the reason when it is not there."""
    from experiments.run import finished_manifests  # noqa: PLC0415

    size, paper = run_size(work, size)
    manifests = finished_manifests(work)
    done = [m["seed"] for m in manifests]
    seeds = seeds or tuple(done)
    missing = sorted(set(seeds) - set(done))
    if missing or not seeds:
        raise ValueError(f"{work} has no finished seed {', '.join(map(str, missing)) or 'at all'}")
    return size, paper, manifests, tuple(seeds)


def cmd_paper(args: argparse.Namespace) -> int:
    from experiments.models import models_keep, models_restore, partial_drop  # noqa: PLC0415
    from experiments.report import write_report  # noqa: PLC0415 (matplotlib only when reporting)
    from experiments.retire import retired_hint  # noqa: PLC0415
    from experiments.reuse import ReuseError  # noqa: PLC0415
    from experiments.run import (  # noqa: PLC0415
        ConfigMismatchError,
        collect_finished,
        finished_manifests,
        parts_wall,
        run_experiment,
        say,
    )

    size = "quick" if args.quick else args.size
    try:
        cfg = config_for(size, seeds=args.seeds, workers=args.workers, keep_data=args.keep_data or None)
        cfg.eval_family(args.split)
    except ValueError as e:
        raise UsageError(str(e)) from None
    paper_path = Path(args.paper) if args.paper else PAPER_TABLES
    paper = json.loads(paper_path.read_text())
    out = Path(args.out)
    work = Path(args.work) if args.work else out / "work"
    report_dir = out if args.split == "test" else out / "validation"
    if args.report_only:
        manifests, rows = collect_finished(cfg, work, args.split)
        if not manifests:
            gone = retired_hint(work)
            raise SystemExit(f"error: {work} holds no seed whose {args.split} evaluations are all done{gone}")
    else:
        restored = models_restore(finished_manifests(work), out / "models")
        if restored:
            say(f"restored {restored} kept models into {work} (a checkout without the work folder's models)")
        say(
            f"{size} run, {args.split} split: seeds {','.join(map(str, cfg.seeds))}, "
            f"{cfg.robots_per_sensor} robots per sensor, results in {report_dir}"
        )
        try:
            reuse = Path(args.reuse) if args.reuse else None
            manifests, rows, wall = run_experiment(
                cfg, work, fresh=args.fresh, split=args.split, reuse=reuse, keep=out / "models"
            )
        except (ConfigMismatchError, ReuseError) as e:
            raise SystemExit(f"error: {e}") from None
        say(f"this part took {wall / 60:.1f} min for {len(cfg.seeds)} seed(s)")
    total_wall, parts = parts_wall(work)
    command = _command_line() if args.command is None else args.command
    if args.split == "test":
        models_keep(manifests, out / "models")
        for man in manifests:  # kept whole now: an unfinished seed's mirror is no longer needed
            partial_drop(out / "models", man["seed"])
    reused_path = work / "reused.json"
    reused = json.loads(reused_path.read_text()) if reused_path.exists() else None
    res = write_report(
        cfg, size, manifests, rows, total_wall, report_dir, command, paper, parts, args.split, reused=reused
    )
    print((report_dir / "report.md").read_text())
    say(
        f"{len(manifests)} seed(s) reported, {total_wall / 60:.1f} min over {len(parts)} part(s): "
        f"{report_dir / 'report.md'}, results.json and the figures"
    )
    for ep in res["primary"]:
        say(f"primary: {ep['name']}: {ep['summary']}")
    return 0


def cmd_imitation(args: argparse.Namespace) -> int:
    from experiments.studies.imitation.report import write_study_report  # noqa: PLC0415
    from experiments.studies.imitation.study import RECIPES, SMOKE_RECIPES, StudyConfig, run_study  # noqa: PLC0415

    table = SMOKE_RECIPES if args.smoke else RECIPES
    recipes = tuple(args.recipes.split(",")) if args.recipes else tuple(table)[: 2 if args.smoke else 3]
    robots = StudyConfig.robots
    if args.sensors:
        wanted = args.sensors.split(",")
        unknown = sorted(set(wanted) - {s for s, _ in robots})
        if unknown:
            raise UsageError(f"no robot of sensor {', '.join(unknown)}; valid: {', '.join(s for s, _ in robots)}")
        robots = tuple(r for r in robots if r[0] in wanted)
    try:
        cfg = StudyConfig(
            **({"seeds": args.seeds} if args.seeds else {"seeds": (1, 2)} if args.smoke else {}),
            recipes=recipes,
            robots=robots,
            smoke=args.smoke,
            **({"eval_tracks": 1, "eval_track_length": 300.0, "eval_starts": 1} if args.smoke else {}),
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    res = run_study(cfg, Path(args.out), workers=args.workers or 2)
    path = write_study_report(res, Path(args.out), _command_line())
    print(path.read_text())
    return 0


def cmd_weather(args: argparse.Namespace) -> int:
    from experiments.studies.weather.study import WeatherCheckConfig, run_check, write_report  # noqa: PLC0415

    small = {"frames": 400, "epochs": 1, "train_tracks": 1, "eval_tracks": 1, "eval_track_length": 300.0}
    try:
        cfg = WeatherCheckConfig(
            **({"seeds": args.seeds} if args.seeds else {"seeds": (1,)} if args.smoke else {}),
            **({"weathers": tuple(args.weathers.split(","))} if args.weathers else {}),
            **({**small, "eval_starts": 1, "weathers": ("normal", "fog")} if args.smoke else {}),
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    res = run_check(cfg, Path(args.out), workers=args.workers or 2)
    path = write_report(res, Path(args.out), _command_line())
    print(path.read_text())
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    from experiments.models import models_missing, models_restore  # noqa: PLC0415
    from experiments.studies.robustness.report import write_report  # noqa: PLC0415
    from experiments.studies.robustness.study import Condition, RobustnessConfig, default_conditions, run_robustness  # noqa: PLC0415

    source = Path(args.source)
    work = source / "work"
    try:
        args.size, paper, manifests, seeds = finished_run(work, args.size, args.seeds)
        closed = args.closed_loop_seeds if args.closed_loop_seeds is not None else seeds[:2]
        faults = tuple(args.faults.split(",")) if args.faults else RobustnessConfig.faults
        rules = tuple(r for r in args.rules.split(",") if r) if args.rules else RobustnessConfig.rules
        conds = default_conditions(faults)
        if args.smoke:  # the smallest real form: the clean round and two faults in closed loop
            conds = (Condition("none"), Condition("constant", mode="exclude"), Condition("negated"))
        rc = RobustnessConfig(
            paper=paper,
            size=args.size,
            source=str(source),
            seeds=tuple(seeds),
            closed_loop_seeds=tuple(closed),
            faults=faults,
            rules=rules,
            draws=args.draws,
            conditions=conds,
            workers=args.workers or 2,
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    restored = models_restore(manifests, source / "models")
    if restored:
        print(f"restored {restored} kept models into {work}", file=sys.stderr)
    if missing := models_missing(manifests, source / "models"):
        raise SystemExit(f"error: {source}: {missing}")
    res = run_robustness(rc, Path(args.out))
    path = write_report(res, rc, Path(args.out), _command_line())
    print(path.read_text())
    return 0


def cmd_guides(args: argparse.Namespace) -> int:
    from experiments.models import models_missing, models_restore  # noqa: PLC0415
    from experiments.studies.guides.report import write_report  # noqa: PLC0415
    from experiments.studies.guides.study import ARMS, GuideStudyConfig, run_guide_study, smoke_config  # noqa: PLC0415

    source = Path(args.source)
    work = source / "work"
    try:
        args.size, paper, manifests, seeds = finished_run(work, args.size, args.seeds)
        arms = tuple(args.arms.split(",")) if args.arms else tuple(ARMS)
        gc = GuideStudyConfig(
            paper=paper,
            size=args.size,
            source=str(source),
            seeds=tuple(seeds),
            split=args.split,
            arms=arms,
            workers=args.workers or 2,
        )
        if args.smoke:
            gc = smoke_config(gc)
    except ValueError as e:
        raise UsageError(str(e)) from None
    restored = models_restore(manifests, source / "models")
    if restored:
        print(f"restored {restored} kept models into {work}", file=sys.stderr)
    if missing := models_missing(manifests, source / "models"):
        raise SystemExit(f"error: {source}: {missing}")
    res = run_guide_study(gc, Path(args.out))  # one work folder for both splits: guides trained once
    out = Path(args.out) / gc.split
    out.mkdir(parents=True, exist_ok=True)
    path = write_report(res, gc, out, _command_line())
    print(path.read_text())
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from experiments.compare_runs import compare_runs, write_compare  # noqa: PLC0415

    runs = []
    for folder in (args.run, args.baseline_run):
        work = Path(folder) / "work" if (Path(folder) / "work" / "config.json").exists() else Path(folder)
        try:
            runs.append((run_size(work, None)[1], work))
        except ValueError as e:
            raise UsageError(str(e)) from None
    methods = tuple(m for m in args.methods.split(",") if m)
    try:
        res = compare_runs(runs[0], runs[1], methods, args.split, args.seeds, args.kinds)
    except ValueError as e:
        raise UsageError(str(e)) from None
    path = write_compare(res, Path(args.out), _command_line())
    print(path.read_text())
    return 0


def cmd_screening(args: argparse.Namespace) -> int:
    from experiments.studies.screening.study import ScreeningConfig, run_screening, write_screening  # noqa: PLC0415

    faults = tuple(args.faults.split(",")) if args.faults else ScreeningConfig.faults
    try:
        res = run_screening(ScreeningConfig(source=args.source, rounds=args.rounds, faults=faults, seeds=args.seeds))
    except ValueError as e:
        raise UsageError(str(e)) from None
    path = write_screening(res, Path(args.out), _command_line())
    print(path.read_text())
    return 0


def cmd_ood(args: argparse.Namespace) -> int:
    from experiments.studies.ood.study import OodConfig, run_ood, write_ood  # noqa: PLC0415

    cfg = OodConfig(run=args.source, data=args.data, seeds=args.seeds, keep_data=args.keep_data)
    if args.choose_on:
        cfg = dataclasses.replace(cfg, choose_on=args.choose_on)
    if args.smoke:
        cfg = dataclasses.replace(cfg, powers=(1.0,), boot=200)
    try:
        _, paper = run_size(Path(args.source) / "work", None)
        res = run_ood(cfg, paper, Path(args.out))
    except ValueError as e:
        raise UsageError(str(e)) from None
    path = write_ood(res, Path(args.out), _command_line())
    print(path.read_text())
    return 0


def cmd_teachers(args: argparse.Namespace) -> int:
    from experiments.studies.teachers.study import (  # noqa: PLC0415
        TeachersConfig,
        collect_drives,
        run_drives,
        run_study,
        write_report,
    )

    cfg = TeachersConfig(
        run=args.run,
        size=args.size,
        data=args.data,
        seeds=args.seeds,
        guide_weathers=args.guide_weathers or None,
        fleets=args.fleets,
    )
    if args.smoke:
        cfg = dataclasses.replace(cfg, reference=200, epochs=1, powers=(1.0,))
    out = Path(args.out)
    try:
        seeds = run_study(cfg, out)
        if args.drive:
            run_drives(cfg, args.drive, args.sensors, out)
        drives = collect_drives(cfg, out)
    except ValueError as e:
        raise UsageError(str(e)) from None
    path = write_report(cfg, seeds, drives, out, _command_line())
    print(path.read_text())
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = parser("fil-experiment", __doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    _paper_parser(sub)
    _testbed_parser(sub)
    _study_parsers(sub)
    _screening_parser(sub)
    _ood_parser(sub)
    _teachers_parser(sub)
    return ap


def _teachers_parser(sub) -> None:
    t = sub.add_parser("teachers", help=STUDIES["teachers"].question)
    t.add_argument("--run", default="reports/testbed-gate-4", help="a test-bed run's folder (its seeds' robots)")
    t.add_argument("--size", default="testbed", help="that run's size (to recapture its frames)")
    t.add_argument("--data", default=None, help="a folder with the seeds' frames (laid out as the run's work)")
    t.add_argument("--seeds", type=_ints, default=(1, 2), help="seeds of that run (default 1,2)")
    t.add_argument(
        "--drive",
        type=_names,
        default=(),
        help="comma-separated rules whose labels train guides that are then driven",
    )
    t.add_argument(
        "--sensors",
        type=_names,
        default=("segmentation", "depth"),
        help="the guides' sensors with --drive",
    )
    t.add_argument(
        "--guide-weathers",
        type=_names,
        default=(),
        help="with --drive: train the guides on the scenes of these weathers only (default all)",
    )
    t.add_argument(
        "--fleets",
        type=_ints,
        default=(),
        help="other seeds of the run whose robots also label each seed's scenes (a fleet twice as large)",
    )
    t.add_argument("--smoke", action="store_true", help="a small reference and one epoch (CI)")
    t.add_argument("--out", default="reports/teachers")
    t.set_defaults(fn=cmd_teachers)


def _ood_parser(sub) -> None:
    o = sub.add_parser("ood", help=STUDIES["ood"].question)
    o.add_argument("--from", dest="source", default="reports/full", help="a paper run's folder")
    o.add_argument("--data", default=None, help="a folder with the seeds' frames (laid out as the run's work)")
    o.add_argument("--seeds", type=_ints, default=None, help="seeds of that run (default all with robots)")
    o.add_argument("--choose-on", type=_ints, default=None, help="the seeds the rule is chosen on (default 3,4)")
    o.add_argument("--keep-data", action="store_true", help="keep recaptured frames")
    o.add_argument("--smoke", action="store_true", help="one power, a small bootstrap (CI)")
    o.add_argument("--out", default="reports/ood")
    o.set_defaults(fn=cmd_ood)


def _screening_parser(sub) -> None:
    s = sub.add_parser("screening", help=STUDIES["screening"].question)
    s.add_argument("--from", dest="source", default="reports/robustness", help="a robustness study's folder")
    s.add_argument("--rounds", type=int, default=8, help="rounds, each on a fresh share of the scenes")
    s.add_argument("--faults", default=None, help="comma-separated faults (default all)")
    s.add_argument("--seeds", type=_ints, default=None, help="seeds of that study (default all with outputs)")
    s.add_argument("--out", default="reports/screening")
    s.set_defaults(fn=cmd_screening)


def _paper_parser(sub) -> None:
    p = sub.add_parser("paper", help="Table 1, Table 2 and Fig. 10 over seeds, with baselines")
    p.add_argument("--size", default="full", choices=list(SIZES))
    p.add_argument("--quick", action="store_true", help="the same as --size quick (about 16 minutes here)")
    p.add_argument("--out", default="reports/paper")
    p.add_argument("--work", default=None, help="where models and evaluations go (default OUT/work)")
    p.add_argument("--seeds", type=_ints, default=None, help="experiment seeds, e.g. 1,2,3")
    p.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    p.add_argument("--fresh", action="store_true", help="discard what an earlier run in --work left")
    p.add_argument("--keep-data", action="store_true", help="keep the robots' frames and the cloud's scenes")
    p.add_argument("--paper", default=None, help="JSON with the paper's numbers (default: the copy in experiments/)")
    p.add_argument("--split", default="test", choices=SPLITS, help="drive in the test or the validation family")
    p.add_argument("--report-only", action="store_true", help="report the finished seeds in the folder, run nothing")
    p.add_argument(
        "--reuse",
        default=None,
        metavar="RUN",
        help="a finished run's folder whose config differs only in the cloud's database (and maybe some "
        "sensors' presets): its local, FedAvg and oracle policies and their evaluations are copied, not "
        "retrained, for every sensor whose preset is the same (experiments/reuse.py)",
    )
    p.add_argument("--command", default=None, help=argparse.SUPPRESS)
    p.set_defaults(fn=cmd_paper)


def _testbed_parser(sub) -> None:
    t = sub.add_parser("testbed", help="FIL on fresh drawn worlds against the label oracle and the pooled oracle")
    t.add_argument("--size", default="testbed", choices=[k for k in SIZES if k.startswith("testbed")])
    t.add_argument("--out", default="reports/testbed")
    t.add_argument("--seeds", type=_ints, default=None, help="experiment seeds, e.g. 1,2 (default the size's)")
    t.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    t.add_argument("--fresh", action="store_true", help="discard what an earlier run in OUT/work left")
    t.add_argument("--split", default="validation", choices=SPLITS, help="which draws to drive (test: --sealed)")
    t.add_argument(
        "--sealed",
        action="store_true",
        help="drive the test draws: the sealed exam, once every design choice is fixed (its commit is recorded)",
    )
    t.add_argument("--report-only", action="store_true", help="report the finished seeds in the folder, run nothing")
    t.add_argument(
        "--gate-from",
        default=None,
        metavar="DIR",
        help="a validation report's folder (its results.json) whose gate decides where gap closure is reported "
        "and fills the targets table's gate row (for the test draws, default OUT/validation where it exists)",
    )
    t.add_argument(
        "--gate",
        action="store_true",
        help="train only the gate's references (local, label oracle, pooled-data oracle); a later part without "
        "it trains the rest into the same folder",
    )
    t.add_argument(
        "--reuse",
        default=None,
        metavar="RUN",
        help="a test-bed run's folder whose config differs only in the cloud's database (and maybe some "
        "sensors' presets): its robots' policies, FedAvg, the pooled-data oracle and their evaluations are "
        "copied, not retrained (experiments/reuse.py)",
    )
    t.set_defaults(fn=cmd_testbed)
    w = sub.add_parser(
        "testbed-weather", help="the sealed exam's general and transferred policies driven on its draws in bad weather"
    )
    w.add_argument("--run", default="reports/testbed-exam", help="a test-bed run whose sealed exam has seeds done")
    w.add_argument("--size", default="testbed", choices=[k for k in SIZES if k.startswith("testbed")])
    w.add_argument("--seeds", type=_ints, default=None, help="its seeds (default every one whose exam is done)")
    w.add_argument(
        "--weathers", type=_names, default=("rain", "snow", "fog", "dust"), help="bad weathers (default all four)"
    )
    w.add_argument("--workers", type=int, default=2)
    w.set_defaults(fn=cmd_testbed_weather)
    n = sub.add_parser("newcomer", help="a new robot joins a test-bed fleet: frames and epochs to competence")
    n.add_argument("--run", default="reports/testbed", help="a test-bed run whose seeds have trained")
    n.add_argument("--size", default="testbed", choices=[k for k in SIZES if k.startswith("testbed")])
    n.add_argument("--seeds", type=_ints, default=None, help="its seeds (default every finished one)")
    n.add_argument(
        "--epochs", type=int, default=None, help="every start's epochs (default: the size's epochs of each sensor)"
    )
    n.add_argument("--sensors", type=_names, default=None, help="the sensors whose newcomers run (default all)")
    n.add_argument("--frames", type=_ints, default=None, help="own frames tried (default 500,1000,2000,4000)")
    n.add_argument("--val-frames", type=int, default=1000, help="held-out frames of the robot's home")
    n.add_argument("--workers", type=int, default=2)
    n.add_argument("--out", default=None, help="default RUN/newcomer")
    n.set_defaults(fn=cmd_newcomer)


def cmd_testbed_weather(args: argparse.Namespace) -> int:
    from experiments.testbed_weather import run_weather  # noqa: PLC0415

    try:
        cfg = config_for(args.size)
        path = run_weather(cfg, Path(args.run), tuple(args.weathers), _command_line(), args.seeds, args.workers)
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(path.read_text())
    return 0


def cmd_newcomer(args: argparse.Namespace) -> int:
    from experiments.newcomer import run_newcomer  # noqa: PLC0415

    run = Path(args.run)
    try:
        cfg = config_for(args.size)
        seeds = list(args.seeds) if args.seeds else None
        if seeds is None:
            from experiments.run import finished_seeds  # noqa: PLC0415

            seeds = finished_seeds(run / "work")
        if not seeds:
            raise ValueError(f"{run / 'work'} has no finished seed")
        out = Path(args.out) if args.out else run / "newcomer"
        frames = args.frames or (500, 1000, 2000, 4000)
        path = run_newcomer(
            cfg,
            run / "work",
            out,
            seeds,
            args.epochs,
            _command_line(),
            args.workers,
            frames,
            args.val_frames,
            sensors=args.sensors,
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(path.read_text())
    return 0


def _git_commit() -> str:
    import subprocess  # noqa: PLC0415

    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, check=True
        )
        return head + (" (with uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"


def _added_studies(out: Path, split: str) -> tuple[dict | None, dict | None]:
    """The newcomer study's results on these fleets (`fil-experiment newcomer --run OUT`) and the exam's
    bad-weather drive (`fil-experiment testbed-weather --run OUT`, the test split's only), where present."""
    newcomer_path, weather_path = out / "newcomer" / "results.json", out / "weather" / "results.json"
    newcomer = json.loads(newcomer_path.read_text()) if newcomer_path.exists() else None
    weather = json.loads(weather_path.read_text()) if weather_path.exists() and split == "test" else None
    return newcomer, weather


def cmd_testbed(args: argparse.Namespace) -> int:
    from experiments.models import models_keep, partial_drop  # noqa: PLC0415
    from experiments.retire import retired_hint  # noqa: PLC0415
    from experiments.reuse import ReuseError  # noqa: PLC0415
    from experiments.run import ConfigMismatchError, collect_finished, parts_wall, run_experiment, say  # noqa: PLC0415
    from experiments.testbed import write_report  # noqa: PLC0415

    if args.split == "test" and not args.sealed:
        raise UsageError("the test draws are the sealed exam: give --sealed once every design choice is fixed")
    if args.sealed and args.split != "test":
        raise UsageError("--sealed drives the test draws: give --split test")
    try:
        cfg = config_for(args.size, seeds=args.seeds, workers=args.workers, gate_only=args.gate or None)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.gate and args.split == "test":
        raise UsageError("the gate is checked on validation draws only")
    out = Path(args.out)
    work = out / "work"
    report_dir = out / args.split
    ranges_path = out / "ranges.json"
    ranges = json.loads(ranges_path.read_text()) if ranges_path.exists() else {"driven": []}
    if not args.report_only:
        say(f"{args.size}: seeds {','.join(map(str, cfg.seeds))} on {args.split} draws, results in {report_dir}")
        # an unfinished seed's models are mirrored under OUT/models/partial/ as they are trained (and put
        # back first), so a part stopped mid-seed goes on in another checkout; a gate-only seed keeps its
        # mirror for the part that completes it, a finished one drops it
        keep = out / "models"
        try:
            reuse = Path(args.reuse) if args.reuse else None
            manifests, rows, wall = run_experiment(
                cfg, work, fresh=args.fresh, split=args.split, keep=keep, reuse=reuse
            )
        except (ConfigMismatchError, ReuseError) as e:
            raise SystemExit(f"error: {e}") from None
        for man in manifests:
            if not man.get("gate_only"):
                partial_drop(keep, man["seed"])
        say(f"this part took {wall / 60:.1f} min for {len(cfg.seeds)} seed(s)")
        entry = {
            "split": args.split,
            "seeds": list(cfg.seeds),
            "gate_only": cfg.gate_only,
            "commit": _git_commit(),
            "command": _command_line(),
        }
        ranges["driven"] = [*ranges["driven"], entry]
        out.mkdir(parents=True, exist_ok=True)
        ranges_path.write_text(json.dumps(ranges, indent=1))
    else:
        manifests, rows = collect_finished(cfg, work, args.split)
    if not manifests:
        gone = retired_hint(work)
        raise SystemExit(f"error: {work} holds no seed whose {args.split} evaluations are all done{gone}")
    if args.split == "test" and not args.report_only:
        # the sealed exam is the headline: every policy it drove is kept, with OUT/models/index.json
        # naming each one's role, seed, robot and home draw (the validation parts keep none: the tree's budget)
        models_keep(manifests, out / "models")
    total_wall, parts = parts_wall(work)
    seeds_run = sum(len(p["seeds"]) for p in parts) or 1
    meta = {
        "size": args.size,
        "split": args.split,
        # the commands that drove this split into the folder (a report-only call runs nothing)
        "command": "; ".join(e["command"] for e in ranges["driven"] if e["split"] == args.split and "command" in e)
        or _command_line(),
        "commit": "; ".join(dict.fromkeys(e["commit"] for e in ranges["driven"] if e["split"] == args.split))
        or _git_commit(),
        "wall_min": total_wall / 60,
        # minutes of the whole machine a seed: a part runs two seeds at once, one on each core, so its wall
        # time over its seeds (a part paused by hand, SIGSTOP, counts its pause: parts.json cannot tell)
        "per_seed_min": total_wall / 60 / seeds_run,
        "ranges_driven": ranges["driven"],
    }
    gate_from = _validation_gate(args, out, meta)
    write_report(cfg, manifests, rows, report_dir, meta, gate_from, *_added_studies(out, args.split))
    print((report_dir / "report.md").read_text())
    return 0


def _validation_gate(args: argparse.Namespace, out: Path, meta: dict) -> dict | None:
    """{sensor: gate} from ``--gate-from``'s results.json (for the test draws, OUT/validation's by default);
    None where there is none. An error where that report is not of validation draws: the gate is never
    checked on the test draws. The folder read is recorded in ``meta``."""
    if not args.gate_from and args.split != "test":
        return None
    folder = Path(args.gate_from) if args.gate_from else out / "validation"
    path = folder / "results.json"
    if not path.exists():
        if args.gate_from:
            raise UsageError(f"{path} does not exist: --gate-from takes a validation report's folder")
        return None
    meta["gate_from"] = str(folder)
    data = json.loads(path.read_text())
    if data.get("meta", {}).get("split") != "validation":
        raise UsageError(f"{path} is not a validation report: the gate is checked on validation draws only")
    return {sensor: s["gate"] for sensor, s in data["sensors"].items() if s.get("gate")}


def _study_parsers(sub) -> None:
    m = sub.add_parser("imitation", help=STUDIES["imitation"].question)
    m.add_argument("--out", default="reports/imitation")
    m.add_argument("--seeds", type=_ints, default=None, help="study seeds (default 1,2,3,4)")
    m.add_argument("--recipes", default=None, help="comma-separated recipe names; the first is the baseline")
    m.add_argument("--sensors", default=None, help="comma-separated sensors whose robots train (default: all)")
    m.add_argument("--smoke", action="store_true", help="the smallest real run, for CI")
    m.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    m.set_defaults(fn=cmd_imitation)
    w = sub.add_parser("weather", help=STUDIES["weather"].question)
    w.add_argument("--out", default="reports/weather")
    w.add_argument("--seeds", type=_ints, default=None, help="study seeds (default 1,2)")
    w.add_argument(
        "--weather",
        dest="weathers",
        default=None,
        help="comma-separated weathers (default all, normal the control)",
    )
    w.add_argument("--smoke", action="store_true", help="the smallest real run, for CI")
    w.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    w.set_defaults(fn=cmd_weather)
    r = sub.add_parser("robustness", help=STUDIES["robustness"].question)
    r.add_argument("--from", dest="source", default="reports/fil", help="the finished paper run's folder")
    r.add_argument("--size", default=None, choices=list(SIZES), help="that run's size (default: from its stamp)")
    r.add_argument("--out", default="reports/robustness")
    r.add_argument("--seeds", type=_ints, default=None, help="seeds of that run (default: all finished)")
    r.add_argument("--closed-loop-seeds", type=_ints, default=None, help="seeds whose guides drive (default: 2)")
    r.add_argument("--faults", default=None, help="comma-separated faults (default: all of fil.faults.FAULTS)")
    r.add_argument(
        "--rules",
        default=None,
        help="comma-separated fusion rules (default: every rule of experiments.studies.robustness.study.RULES; the "
        "ood rules need each upload's feature statistics, made from its robot's recollected frames)",
    )
    r.add_argument("--draws", type=int, default=3, help="draws of which robots are faulty, per count")
    r.add_argument("--smoke", action="store_true", help="two closed-loop conditions besides the clean round, for CI")
    r.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    r.set_defaults(fn=cmd_robustness)
    g = sub.add_parser("guides", help=STUDIES["guides"].question)
    g.add_argument("--from", dest="source", default="reports/fil", help="the finished paper run's folder")
    g.add_argument("--size", default=None, choices=list(SIZES), help="that run's size (default: from its stamp)")
    g.add_argument("--out", default="reports/guides", help="the report goes into OUT/SPLIT")
    g.add_argument("--seeds", type=_ints, default=None, help="seeds of that run (default: all finished)")
    g.add_argument("--split", default="validation", choices=SPLITS, help="drive in the validation or the test family")
    g.add_argument("--arms", default=None, help="comma-separated arms (default all; 'paper' is the baseline)")
    g.add_argument("--smoke", action="store_true", help="two arms, for CI")
    g.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    g.set_defaults(fn=cmd_guides)
    c = sub.add_parser("compare", help="two finished paper runs, method by method, paired on their common seeds")
    c.add_argument("--run", required=True, help="the run whose change is measured (its folder)")
    c.add_argument("--baseline-run", required=True, help="the run it is measured against")
    c.add_argument("--methods", default="guide-median,fil-median,local,own-family", help="comma-separated methods")
    c.add_argument(
        "--kinds",
        type=_kinds,
        default=_kinds("all,obstacle"),
        help="comma-separated challenges each comparison counts: all, obstacle, turn, straight (a row each)",
    )
    c.add_argument("--seeds", type=_ints, default=None, help="seeds to pair (default: all finished in both)")
    c.add_argument("--split", default="test", choices=SPLITS)
    c.add_argument("--out", required=True, help="where compare.md and compare.json go")
    c.set_defaults(fn=cmd_compare)


@interruptible
def main(argv: list[str] | None = None) -> int:
    args = parse(build_parser(), argv)
    return args.fn(args)


if __name__ == "__main__":
    raise SystemExit(main())
