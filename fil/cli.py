"""``fil``: the learning core from a shell.

    fil train --data DIR [DIR ...] --sensor rgb --out model.safetensors   behavioural cloning
    fil transfer --guide GUIDE --data DIR --out model.safetensors         layer transfer of a guide
    fil fuse --models A B C --scenes DIR --out labels.safetensors         label scenes (median by default;
             [--rule ood_weighted --stats A.json,none,C.json]              a scoring rule reads feature statistics)
    fil guide --scenes DIR --labels labels.safetensors --sensor depth --out guide.safetensors
    fil inspect FILE                                                       check a model file, describe it
    fil bench [--quick]                                                    training, transfer, decoder figures

Every model file is read through the one strict decoder; errors print their code and exit with 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

from fil.clikit import EXIT_FAILED, EXIT_USAGE, comma_list, flatten, interruptible, parse, parser
from fil.dataset import ShardDataset
from fil.errors import DatasetError, FilError, UnknownNameError, WireFormatError
from fil.fusion import FUSION_RULE_NAMES, SCORED_RULES
from fil.fusion.label import fusion_label
from fil.guide import guide_train
from fil.npfile import save_arrays
from fil.ood import FeatureStats, FeatureStatsError
from fil.policy import policy_build, policy_describe
from fil.presets import DEFAULT_PRESET, PRESET_NAMES
from fil.runtime import policy_load, policy_read, policy_save
from fil.sensors import SENSOR_NAMES
from fil.sources import DatasetSource
from fil.train import TrainConfig, mean_baseline_mae, train_bc
from fil.transfer import DEFAULT_FEATURE_LR_SCALE, TRANSFER_LAYERS, transfer
from fil.weighting import WEIGHTINGS


def _cfg(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        l2=args.l2,
        patience=args.patience,
        seed=args.seed,
        threads=args.threads,
        weighting=args.weighting,
    )


def _write_history(args: argparse.Namespace, payload: dict) -> None:
    if args.history:
        Path(args.history).write_text(json.dumps(payload, indent=2))


def _sources(args: argparse.Namespace, sensor: str) -> tuple[DatasetSource, DatasetSource, ShardDataset]:
    ds = ShardDataset(args.data, [sensor])
    train, val = ds.split(args.val_fraction, seed=args.seed)
    return DatasetSource(train, sensor), DatasetSource(val, sensor), ds


def cmd_train(args: argparse.Namespace) -> int:
    train, val, ds = _sources(args, args.sensor)
    model = policy_build(args.sensor, args.preset, ds.num_classes, seed=args.seed)
    print(policy_describe(model), file=sys.stderr)
    res = train_bc(model, train, val, _cfg(args), desc=f"train {args.sensor}")
    sha = policy_save(model, args.out)
    base = mean_baseline_mae(train, val)
    print(
        f"wrote {args.out} (sha256 {sha[:12]}): best validation MAE {res.best_val_mae:.4f} at epoch "
        f"{res.best_epoch} (predicting the mean: {base:.4f}); {len(train)} train / {len(val)} validation frames"
    )
    _write_history(args, {**res.to_dict(), "mean_baseline_mae": base, "sha256": sha})
    return 0


def cmd_transfer(args: argparse.Namespace) -> int:
    guide = policy_load(args.guide)
    train, val, _ = _sources(args, guide.sensor)
    layers = "block" if args.unfreeze_last_block else args.layers
    model, res = transfer(guide, train, val, _cfg(args), layers=layers, feature_lr_scale=args.feature_lr_scale)
    sha = policy_save(model, args.out)
    h = res.train.history
    print(
        f"wrote {args.out} (sha256 {sha[:12]}): validation MAE {h[0].val_mae:.4f} as received -> "
        f"{res.train.best_val_mae:.4f}; {res.trainable_params:,} trained, {res.frozen_params:,} frozen parameters"
    )
    _write_history(args, {**res.to_dict(), "sha256": sha})
    return 0


def _feature_stats(args: argparse.Namespace, models: list) -> list[FeatureStats | None]:
    """Each model's feature statistics (fil.ood), for the rules that score every scene: the files --stats
    names in the models' order (``none`` for none), else a robot's ``NAME.features.json`` beside ``NAME.safetensors``
    where there is one. Each is checked against its model."""
    given = flatten(args.stats) if args.stats else None
    if given is not None and len(given) != len(models):
        raise ValueError(f"--stats names {len(given)} files for {len(models)} models ('none' for a model without)")
    out: list[FeatureStats | None] = []
    for i, (path, model) in enumerate(zip(args.models, models, strict=True)):
        beside = Path(path).with_suffix(".features.json")
        f = Path(given[i]) if given is not None and given[i] != "none" else None
        f = f if given is not None else (beside if beside.exists() else None)
        if f is None:
            out.append(None)
            continue
        try:
            out.append(FeatureStats.from_json(json.loads(f.read_text()), model))
        except (json.JSONDecodeError, FeatureStatsError) as e:
            raise ValueError(f"{f}: not the feature statistics of {path} ({e})") from None
    return out


def cmd_fuse(args: argparse.Namespace) -> int:
    models = [policy_load(m) for m in args.models]
    scenes = ShardDataset(args.scenes, sorted({m.sensor for m in models}), require_labels=False)
    stats = _feature_stats(args, models) if args.rule in SCORED_RULES else None
    if stats is not None:
        print(f"feature statistics for {sum(s is not None for s in stats)} of {len(models)} models", file=sys.stderr)
    res = fusion_label(models, scenes.all().batches(args.batch_size), args.rule, stats=stats)
    save_arrays({"labels": res.labels, "spread": res.spread, "std": res.std}, args.out, metadata={"rule": args.rule})
    sensors = ", ".join(res.sensors)
    print(f"labelled {res.scenes} scenes by {args.rule} of {len(models)} models ({sensors}) -> {args.out}")
    print(json.dumps({"stats": res.stats, "model_mae_to_label": res.model_mae_to_label}, indent=2))
    return 0


def cmd_guide(args: argparse.Namespace) -> int:
    labels = load_file(args.labels)["labels"].astype(np.float32)
    model, res = guide_train(args.scenes, labels, args.sensor, args.preset, _cfg(args), val_fraction=args.val_fraction)
    sha = policy_save(model, args.out)
    print(f"wrote {args.out} (sha256 {sha[:12]}): best validation MAE to the fused labels {res.best_val_mae:.4f}")
    _write_history(args, {**res.to_dict(), "sha256": sha})
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    d = policy_read(args.file)
    print(f"{args.file}: {d.nbytes:,} bytes, sha256 {d.sha256}")
    print(policy_describe(d.to_model()))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from fil.bench import run_bench  # noqa: PLC0415 (only this command needs it)

    res = run_bench(quick=args.quick)
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2))
    if args.json:
        print(json.dumps(res, indent=2))
    return 0


def _train_options(p: argparse.ArgumentParser, epochs: int = 30) -> None:
    p.add_argument("--epochs", type=int, default=epochs)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--l2", type=float, default=1e-5, help="λ of the L2 term ½ λ ||θ||²")
    p.add_argument("--patience", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--weighting", default="none", choices=WEIGHTINGS, help="weight the loss by steering magnitude")
    p.add_argument("--val-fraction", type=float, default=0.2, help="share of episodes held out for validation")
    p.add_argument("--history", help="write the training history (JSON) here")


def build_parser() -> argparse.ArgumentParser:
    ap = parser("fil", "federated imitation learning core")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("train", help="behavioural cloning on demonstration folders")
    p.add_argument("--data", nargs="+", type=comma_list(kind="folder"), required=True, help="comma-separated")
    p.add_argument("--sensor", required=True, choices=SENSOR_NAMES)
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESET_NAMES)
    p.add_argument("--out", required=True)
    _train_options(p)
    p.set_defaults(fn=cmd_train)
    p = sub.add_parser("transfer", help="fine-tune a guide's head on demonstration folders")
    p.add_argument("--guide", required=True)
    p.add_argument("--data", nargs="+", type=comma_list(kind="folder"), required=True, help="comma-separated")
    p.add_argument("--out", required=True)
    p.add_argument("--layers", default="head", choices=TRANSFER_LAYERS, help="head (the paper's), block or all")
    p.add_argument(
        "--feature-lr-scale",
        type=float,
        default=DEFAULT_FEATURE_LR_SCALE,
        help="--layers all: the features' learning rate as a share of the head's",
    )
    p.add_argument("--unfreeze-last-block", action="store_true", help="the same as --layers block")
    _train_options(p)
    p.set_defaults(fn=cmd_transfer)
    p = sub.add_parser("fuse", help="label unlabeled multi-sensor scenes with the fused outputs of models")
    p.add_argument("--models", nargs="+", type=comma_list(kind="model file"), required=True, help="comma-separated")
    p.add_argument("--scenes", nargs="+", type=comma_list(kind="scene folder"), required=True, help="comma-separated")
    p.add_argument("--rule", default="median", choices=FUSION_RULE_NAMES)
    p.add_argument(
        "--stats",
        nargs="+",
        type=comma_list(kind="feature statistics file"),
        help=f"the scoring rules ({', '.join(sorted(SCORED_RULES))}): each model's feature statistics (fil.ood JSON), "
        "in the "
        "models' order, 'none' for none (default: NAME.features.json beside each NAME.safetensors, as robots keep it)",
    )
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--out", required=True)
    p.set_defaults(fn=cmd_fuse)
    p = sub.add_parser("guide", help="train a guide on scenes and fused labels")
    p.add_argument("--scenes", nargs="+", type=comma_list(kind="scene folder"), required=True, help="comma-separated")
    p.add_argument("--labels", required=True)
    p.add_argument("--sensor", required=True, choices=SENSOR_NAMES)
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESET_NAMES)
    p.add_argument("--out", required=True)
    _train_options(p)
    p.set_defaults(fn=cmd_guide)
    p = sub.add_parser("inspect", help="check a model file with the strict decoder and describe it")
    p.add_argument("file")
    p.set_defaults(fn=cmd_inspect)
    p = sub.add_parser("bench", help="training, transfer and decoder throughput")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", action="store_true", help="print the figures as JSON on stdout")
    p.add_argument("--out", help="also write the figures (JSON) to this file")
    p.set_defaults(fn=cmd_bench)
    return ap


@interruptible
def main(argv: list[str] | None = None) -> int:
    args = parse(build_parser(), argv)
    for name in ("data", "models", "scenes"):  # comma-separated, and space-separated as before
        if hasattr(args, name):
            setattr(args, name, flatten(getattr(args, name)))
    try:
        return args.fn(args)
    except WireFormatError as e:
        print(f"error: model refused [{e.code.value}]: {e}", file=sys.stderr)
        return EXIT_FAILED
    except UnknownNameError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (DatasetError, FilError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_FAILED
    except ValueError as e:  # an option value that cannot work
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
