"""Guide training (formula 5): a fresh policy per sensor type, trained on the cloud's scenes with the
fused labels, with the same L2-regularised BC trainer the robots use.

θ_i(cloud)* = argmin (1/M) Σ_n L(Me_n, f(scene_in; θ)) + ½ λ ||θ||²
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from fil.dataset import DEFAULT_CACHE_BYTES, DatasetView, ShardDataset
from fil.policy import PolicyNet, policy_build
from fil.presets import DEFAULT_PRESET
from fil.sources import DatasetSource
from fil.train import DEFAULT_TRAIN, EpochRecord, TrainConfig, TrainResult, train_bc

# the segmentation classes that stand on the road to be driven around (sim.classes): what a scene's
# obstacle is, to the cloud, which captured the scene in every sensor
OBSTACLE_CLASSES = ("obstacle", "vehicle", "pedestrian")


def obstacle_repeats(scene_folders: str | Path | list[str | Path], repeat: int, batch_size: int = 1024) -> np.ndarray:
    """How many times each scene (dataset row order) enters a guide's training epoch: ``repeat`` where the
    cloud's own segmentation capture of the scene shows an obstacle class in the lower half of the frame
    (on the road within some tens of metres ahead), else 1.

    Obstacles are the rare, decisive scenes: in the cloud's database about one scene in ten has the expert
    steering off its lane for one, against about one frame in five of a robot's own demonstrations. The
    selection reads no labels, the expert's or the fused: only the scene's segmentation view.
    """
    if repeat < 1:
        raise ValueError(f"repeat must be at least 1; got {repeat}")
    scenes = ShardDataset(scene_folders, ["segmentation"], require_labels=False)
    ids = [scenes.class_names.index(c) for c in OBSTACLE_CLASSES if c in scenes.class_names]
    out = np.ones(len(scenes), dtype=np.int64)
    for b in scenes.all().batches(batch_size):
        seg = b["segmentation"]
        ahead = np.isin(seg[:, seg.shape[1] // 2 :, :], ids).reshape(len(seg), -1).any(axis=1)
        out[b["index"]] = np.where(ahead, repeat, 1)
    return out


def guide_train(
    scene_folders: str | Path | list[str | Path],
    labels: np.ndarray,
    sensor: str,
    preset: str = DEFAULT_PRESET,
    cfg: TrainConfig = DEFAULT_TRAIN,
    *,
    val_fraction: float = 0.2,
    cache_bytes: int = DEFAULT_CACHE_BYTES,
    progress: bool = True,
    on_epoch: Callable[[EpochRecord], None] | None = None,
    repeats: np.ndarray | None = None,
) -> tuple[PolicyNet, TrainResult]:
    """Train the ``sensor`` guide on the scenes (in dataset row order) labelled with ``labels``; with
    ``repeats`` (one count >= 1 per scene, e.g. :func:`obstacle_repeats`) a training scene enters each epoch
    that many times (validation scenes once: their error stays the database's own)."""
    scenes = ShardDataset(scene_folders, [sensor], labels=labels, cache_bytes=cache_bytes)
    train, val = scenes.split(val_fraction, seed=cfg.seed)
    if repeats is not None:
        repeats = np.asarray(repeats)
        if repeats.shape != (len(scenes),) or (repeats < 1).any():
            raise ValueError(f"repeats must hold one count >= 1 per scene ({len(scenes)}); got shape {repeats.shape}")
        train = DatasetView(scenes, np.repeat(train.rows, repeats[train.rows]))
    model = policy_build(sensor, preset, scenes.num_classes, seed=cfg.seed)
    result = train_bc(
        model,
        DatasetSource(train, sensor),
        DatasetSource(val, sensor) if len(val) else None,
        cfg,
        progress=progress,
        desc=f"guide {sensor}",
        on_epoch=on_epoch,
    )
    return model, result
