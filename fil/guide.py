"""Guide training (formula 5): a fresh policy per sensor type, trained on the cloud's scenes with the
fused labels, with the same L2-regularised BC trainer the robots use.

θ_i(cloud)* = argmin (1/M) Σ_n L(Me_n, f(scene_in; θ)) + ½ λ ||θ||²
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from fil.dataset import DEFAULT_CACHE_BYTES, ShardDataset
from fil.policy import PolicyNet, policy_build
from fil.presets import DEFAULT_PRESET
from fil.sources import DatasetSource
from fil.train import DEFAULT_TRAIN, EpochRecord, TrainConfig, TrainResult, train_bc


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
) -> tuple[PolicyNet, TrainResult]:
    """Train the ``sensor`` guide on the scenes (in dataset row order) labelled with ``labels``."""
    scenes = ShardDataset(scene_folders, [sensor], labels=labels, cache_bytes=cache_bytes)
    train, val = scenes.split(val_fraction, seed=cfg.seed)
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
