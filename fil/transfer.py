"""Layer transfer: fine-tune a guide on a robot's own data with the conv features frozen.

The guide's ``features`` are frozen and only its ``head`` is trained (the paper's layer transfer). Since
frozen layers give the same output for a frame every epoch, they run once per frame and their outputs are
cached; the head then trains on the cache, which costs a small fraction of full back-propagation. With
``unfreeze_last_block`` the last conv block is trained too (the paper: "if necessary, it can also adjust
the relevant parameters"); the cache then holds the output of the blocks before it.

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
from fil.sources import BatchSource, TensorSource
from fil.train import DEFAULT_TRAIN, TrainConfig, TrainResult, train_bc


@dataclass
class TransferResult:
    train: TrainResult
    cache_s: float  # seconds spent computing the frozen layers' outputs once
    cached_values_per_frame: int
    trainable_params: int
    frozen_params: int
    unfrozen_last_block: bool

    def to_dict(self) -> dict:
        return {
            **self.train.to_dict(),
            "cache_s": self.cache_s,
            "cached_values_per_frame": self.cached_values_per_frame,
            "trainable_params": self.trainable_params,
            "frozen_params": self.frozen_params,
            "unfrozen_last_block": self.unfrozen_last_block,
        }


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
    unfreeze_last_block: bool = False,
    progress: bool = True,
) -> tuple[PolicyNet, TransferResult]:
    """A copy of ``guide`` fine-tuned on ``train`` (the guide itself is left untouched)."""
    sensor = getattr(train, "sensor", guide.sensor)
    if sensor != guide.sensor:
        raise ValueError(f"a {guide.sensor} guide cannot be fine-tuned on {sensor} frames")
    model = copy.deepcopy(guide)
    cut = len(model.features) - 1 if unfreeze_last_block else len(model.features)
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
        unfrozen_last_block=unfreeze_last_block,
    )
