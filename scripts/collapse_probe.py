"""How much training keeps a round's labels from collapsing (the figures in fil/fusion/collapse.py and the
README): three robots (rgb in town, depth in rural, segmentation in highway) collect and train with
``fil-robot`` at the given sizes; their outputs on 300 industrial scenes give each model's standard
deviation across the scenes and that of their median (the fused label), beside the expert's.

    .venv/bin/python scripts/collapse_probe.py --frames 400 --epochs 3
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

BIN = Path(sys.executable).parent
ROBOTS = (("rgb", "town"), ("depth", "rural"), ("segmentation", "highway"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, required=True)
    ap.add_argument("--epochs", type=int, required=True)
    ap.add_argument("--scenes", type=int, default=300)
    args = ap.parse_args(argv)

    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.fusion.collapse import label_collapse  # noqa: PLC0415
    from fil.fusion.label import model_outputs  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        models = []
        for sensor, family in ROBOTS:
            base = [
                str(BIN / "fil-robot"),
                "--home",
                str(root / sensor),
                "--sensor",
                sensor,
                "--family",
                family,
                "--frames",
                str(args.frames),
                "--epochs",
                str(args.epochs),
                "--threads",
                "1",
            ]
            for step in ("collect", "train"):
                subprocess.run([*base, step], check=True, capture_output=True)
            models.append(policy_load(root / sensor / "models" / "general.safetensors"))
            print(f"trained {sensor} ({family}): {args.frames} frames, {args.epochs} epochs", flush=True)
        collect(CollectConfig("industrial", 1001, args.scenes, episode_frames=40), root / "scenes", progress=False)
        ds = ShardDataset([str(root / "scenes")], [s for s, _ in ROBOTS], require_labels=True)
        outs = np.concatenate(list(model_outputs(models, ds.all().batches(64))), axis=1)
        expert = np.concatenate([b["steering"] for b in ds.all().batches(64)])
    stds = outs.std(axis=1)
    label_std = float(np.median(outs, axis=0).std())
    print(
        f"frames {args.frames}, epochs {args.epochs}: model output std "
        + ", ".join(f"{s:.4f}" for s in stds)
        + f"; median label std {label_std:.4f}; expert label std {expert.std():.3f}"
    )
    print(f"collapse check: {label_collapse(label_std, stds.tolist()) or 'not degraded'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
