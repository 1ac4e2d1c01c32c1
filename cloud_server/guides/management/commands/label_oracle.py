"""``manage.py label_oracle --out DIR``: the label oracle, the reference of perfect fusion.

    manage.py label_oracle --out DIR [--sensors rgb,depth,segmentation] [--round N | --seed 1]

One policy per sensor, trained exactly as a round's guide (``guide_fit``: the same scene database, the
sensor's guide preset, the round's epochs and L2, the obstacle scenes repeated) but on the expert's own
labels instead of the fused ones: what FIL would give if fusion were perfect. A guide closes
(local - guide) / (local - label oracle) of the gap (the test bed's headline, experiments.testbed).

It needs a scene database captured with ``collect_scenes --expert-labels``, which only simulation can
give: a real cloud has no expert. Nothing of it enters the database, is published or served; it writes
``DIR/label-oracle-<sensor>.safetensors`` (a policy ``fil-sim evaluate --policy`` drives) and its record
``DIR/label-oracle-<sensor>.json``. With ``--round N`` it copies round N's training (epochs, L2, presets,
seed and scenes); without, what a new round would take from the settings, seeded with ``--seed``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from django.conf import settings
from django.core.management.base import BaseCommand, CommandError

from cloud_server.federation.models import FusionRound
from cloud_server.federation.selectors import scene_folders
from cloud_server.guides.services import guide_fit
from fil.dataset import ShardDataset
from fil.runtime import policy_save
from fil.sensors import SENSOR_NAMES
from fil.train import TrainConfig


def _unlabelled(folders: list[str]) -> list[str]:
    """The scene folders captured without the expert's labels (their meta.json says so)."""
    out = []
    for f in folders:
        meta = Path(f) / "meta.json"
        if not meta.exists() or not json.loads(meta.read_text()).get("labelled", False):
            out.append(Path(f).name)
    return out


class Command(BaseCommand):
    help = "Train the label oracle (a guide on the expert's labels of the cloud's scenes): perfect fusion's reference."

    def add_arguments(self, parser) -> None:
        parser.add_argument("--out", required=True, help="folder for label-oracle-<sensor>.safetensors and .json")
        parser.add_argument("--sensors", default=None, help="comma-separated (default FIL_GUIDE_SENSORS)")
        parser.add_argument("--round", type=int, default=None, help="train as round N's guides were trained")
        parser.add_argument("--seed", type=int, default=1, help="without --round: the initialisation's seed")

    def handle(self, *args, **o) -> None:
        sensors = [s for s in (o["sensors"] or ",".join(settings.FIL_GUIDE_SENSORS)).split(",") if s]
        for s in sensors:
            if s not in SENSOR_NAMES:
                raise CommandError(f"unknown sensor {s!r}; valid: {', '.join(SENSOR_NAMES)}")
        if o["round"] is not None:
            r = FusionRound.objects.filter(id=o["round"]).first()
            if r is None:
                raise CommandError(f"no fusion round {o['round']}")
            folders = r.stats.get("scene_folders") or scene_folders()
            cfg = TrainConfig(epochs=r.epochs, l2=r.l2, seed=r.id)
            presets = {s: r.preset_of(s) for s in sensors}
        else:
            folders = scene_folders()
            cfg = TrainConfig(epochs=settings.FIL_GUIDE_EPOCHS, l2=settings.FIL_FUSION_L2, seed=o["seed"])
            presets = {s: settings.FIL_GUIDE_SENSOR_PRESETS.get(s, settings.FIL_GUIDE_PRESET) for s in sensors}
        if not folders:
            raise CommandError("the cloud has no scene database yet: run manage.py collect_scenes --expert-labels")
        if missing := _unlabelled(folders):
            shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            raise CommandError(
                f"{len(missing)} of {len(folders)} scene collections have no expert labels ({shown}): recapture them "
                "with manage.py collect_scenes --expert-labels --replace"
            )
        out = Path(o["out"])
        out.mkdir(parents=True, exist_ok=True)
        for sensor in sensors:
            labels = ShardDataset(folders, [sensor]).all().labels().astype(np.float32)
            model, result, metrics = guide_fit(folders, labels, sensor, presets[sensor], cfg)
            path = out / f"label-oracle-{sensor}.safetensors"
            policy_save(model, path)
            record = {
                "sensor": sensor,
                "preset": presets[sensor],
                "scenes": len(labels),
                "scene_folders": len(folders),
                "epochs": cfg.epochs,
                "l2": cfg.l2,
                "seed": cfg.seed,
                "round": o["round"],
                "metrics": {("val_mae_to_expert" if k == "val_mae_to_fused" else k): v for k, v in metrics.items()},
                "history": result.to_dict(),
            }
            (out / f"label-oracle-{sensor}.json").write_text(json.dumps(record, indent=1))
            mae = metrics["val_mae_to_fused"]
            self.stdout.write(
                f"label oracle {sensor}: {len(labels)} scenes, {cfg.epochs} epochs, validation MAE to the expert "
                f"{'-' if mae is None else f'{mae:.4f}'}, {metrics['train_s']:.0f} s -> {path}"
            )
