"""Layer transfer: fine-tune a guide on a robot's own data, from the head only to every layer.

``layers`` says how deep the fine-tuning goes:

- ``head`` (the paper's layer transfer): the guide's ``features`` are frozen and only its ``head`` is
  trained. Frozen layers give the same output for a frame every epoch, so they run once per frame and
  their outputs are cached; the head then trains on the cache, a small fraction of full back-propagation.
- ``block``: the last conv block is trained too (the paper: "if necessary, it can also adjust the relevant
  parameters"); the cache holds the output of the blocks before it.
- ``all``: every layer is trained, the features at ``feature_lr_scale`` times the head's learning rate so
  that what the guide learned from the cloud's scenes is adjusted, not overwritten. Nothing is cached.

The cache holds ``frames × cached size`` float32 values: 256 per frame for the ``fast`` preset's features,
1,024 with the last block unfrozen.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import torch
from torch import nn

from fil.policy import PolicyNet, parameter_count
from fil.sources import BatchSource, TensorSource, frames_check
from fil.train import DEFAULT_TRAIN, TrainConfig, TrainResult, train_bc


@dataclass
class TransferResult:
    train: TrainResult
    cache_s: float  # seconds spent computing the frozen layers' outputs once
    cached_values_per_frame: int
    trainable_params: int
    frozen_params: int
    layers: str  # head, block or all
    feature_lr_scale: float | None = None  # "all": the features' learning rate over the head's

    @property
    def unfrozen_last_block(self) -> bool:
        return self.layers != "head"

    def to_dict(self) -> dict:
        return {
            **self.train.to_dict(),
            "cache_s": self.cache_s,
            "cached_values_per_frame": self.cached_values_per_frame,
            "trainable_params": self.trainable_params,
            "frozen_params": self.frozen_params,
            "layers": self.layers,
            "feature_lr_scale": self.feature_lr_scale,
            "unfrozen_last_block": self.unfrozen_last_block,
        }


TRANSFER_LAYERS = ("head", "block", "all")
DEFAULT_FEATURE_LR_SCALE = 0.1


@torch.no_grad()
def features_cache(frozen: nn.Module, source: BatchSource, batch_size: int = 256) -> TensorSource:
    """Run the frozen layers once over a source; the result trains the rest."""
    frozen.eval()
    xs, ys = [], []
    for x, y in source.batches(batch_size, shuffle=False, seed=0):
        xs.append(frozen(x))
        ys.append(y)
    if not xs:
        raise ValueError("nothing to cache: the source is empty")
    return TensorSource(torch.cat(xs), torch.cat(ys))


def transfer(
    guide: PolicyNet,
    train: BatchSource,
    val: BatchSource | None,
    cfg: TrainConfig = DEFAULT_TRAIN,
    *,
    layers: str = "head",
    feature_lr_scale: float = DEFAULT_FEATURE_LR_SCALE,
    unfreeze_last_block: bool = False,
    progress: bool = True,
) -> tuple[PolicyNet, TransferResult]:
    """A copy of ``guide`` fine-tuned on ``train`` (the guide itself is left untouched).

    ``unfreeze_last_block=True`` is the older spelling of ``layers="block"``.
    """
    if unfreeze_last_block:
        layers = "block"
    if layers not in TRANSFER_LAYERS:
        raise ValueError(f"unknown transfer layers {layers!r}; valid: {', '.join(TRANSFER_LAYERS)}")
    sensor = getattr(train, "sensor", guide.sensor)
    if sensor != guide.sensor:
        raise ValueError(f"a {guide.sensor} guide cannot be fine-tuned on {sensor} frames")
    frames_check(guide, train)
    model = copy.deepcopy(guide)
    if layers == "all":
        return _transfer_all(model, train, val, cfg, feature_lr_scale, progress)
    cut = len(model.features) - 1 if layers == "block" else len(model.features)
    frozen = model.features[:cut]
    trainable = nn.Sequential(model.features[cut:], model.head)
    for p in frozen.parameters():
        p.requires_grad_(False)
    t0 = time.perf_counter()
    train_cache = features_cache(frozen, train)
    val_cache = features_cache(frozen, val) if val is not None and len(val) else None
    cache_s = time.perf_counter() - t0
    result = train_bc(trainable, train_cache, val_cache, cfg, progress=progress, desc=f"transfer {sensor}")
    for p in frozen.parameters():
        p.requires_grad_(True)
    model.eval()
    return model, TransferResult(
        train=result,
        cache_s=cache_s,
        cached_values_per_frame=int(train_cache.x[0].numel()),
        trainable_params=parameter_count(trainable),
        frozen_params=parameter_count(frozen),
        layers=layers,
    )


def _transfer_all(
    model: PolicyNet,
    train: BatchSource,
    val: BatchSource | None,
    cfg: TrainConfig,
    feature_lr_scale: float,
    progress: bool,
) -> tuple[PolicyNet, TransferResult]:
    if not 0 < feature_lr_scale <= 1:
        raise ValueError("feature_lr_scale must be in (0, 1]")
    groups = [
        {"params": list(model.features.parameters()), "lr": cfg.lr * feature_lr_scale},
        {"params": list(model.head.parameters()), "lr": cfg.lr},
    ]
    result = train_bc(
        model, train, val, cfg, progress=progress, desc=f"transfer {model.sensor} (all layers)", param_groups=groups
    )
    model.eval()
    return model, TransferResult(
        train=result,
        cache_s=0.0,
        cached_values_per_frame=0,
        trainable_params=parameter_count(model),
        frozen_params=0,
        layers="all",
        feature_lr_scale=feature_lr_scale,
    )
