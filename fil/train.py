"""Behavioural cloning (the paper's formulas 1-2), one trainer for local policies, guides and transfer.

The objective is the empirical risk of the steering plus L2 regularisation over the trained parameters,
``mean(w(y) (f(x) - y)^2) + ½ λ ||θ||²`` (w = 1 unless ``weighting`` names a scheme of
:mod:`fil.weighting`, whose weights average 1 over the training set), minimised with Adam (its coupled
weight decay is that term's gradient). Training is seeded (initial weights come from
:func:`fil.policy.policy_build`; shuffling and dropout from ``TrainConfig.seed``), stops early when the
validation steering error has not improved for ``patience`` epochs, and restores the best weights.
The history holds one record per epoch, with epoch 0 the validation error before any training.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from fil.sources import BatchSource, frames_check
from fil.weighting import WEIGHTINGS, steering_weights


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-3
    l2: float = 1e-5  # λ of formula 2: the loss adds ½ λ ||θ||² over the trained parameters
    patience: int = 5  # epochs without validation improvement before stopping
    min_delta: float = 1e-4  # an improvement smaller than this does not count
    seed: int = 0
    threads: int | None = None  # torch intra-op threads (None: leave torch's setting alone)
    weighting: str = "none"  # sample weights of the data loss (fil.weighting): none, or steer
    channels_last: bool = True  # the layout trained in (False: the default one, the benchmark's baseline)

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be at least 1")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"unknown weighting {self.weighting!r}; valid: {', '.join(WEIGHTINGS)}")
        if self.lr <= 0 or self.l2 < 0 or self.patience < 1:
            raise ValueError("lr must be positive, l2 non-negative and patience at least 1")


DEFAULT_TRAIN = TrainConfig()


@dataclass
class EpochRecord:
    epoch: int
    train_loss: float  # mean data loss (MSE, weighted if the config says so) over the epoch; NaN for epoch 0
    l2_penalty: float  # ½ λ ||θ||² at the end of the epoch (the objective is train_loss + l2_penalty)
    val_mae: float  # mean absolute steering error on the validation set
    val_rmse: float
    wall_s: float  # seconds since training started
    samples_per_s: float  # training throughput of this epoch; NaN for epoch 0


@dataclass
class TrainResult:
    history: list[EpochRecord] = field(default_factory=list)
    best_epoch: int = 0
    stopped_early: bool = False
    train_samples: int = 0
    val_samples: int = 0

    @property
    def best_val_mae(self) -> float:
        return self.history[self.best_epoch].val_mae if self.history else float("nan")

    @property
    def wall_s(self) -> float:
        return self.history[-1].wall_s if self.history else 0.0

    def to_dict(self) -> dict:
        def clean(v: object) -> object:
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return {
            "history": [{k: clean(v) for k, v in asdict(r).items()} for r in self.history],
            "best_epoch": self.best_epoch,
            "best_val_mae": clean(self.best_val_mae),
            "stopped_early": self.stopped_early,
            "train_samples": self.train_samples,
            "val_samples": self.val_samples,
            "wall_s": self.wall_s,
        }


def l2_penalty(params: list[nn.Parameter], l2: float) -> float:
    with torch.no_grad():
        return 0.5 * l2 * float(sum((p * p).sum() for p in params)) if params and l2 else 0.0


@torch.no_grad()
def evaluate_errors(model: nn.Module, source: BatchSource, batch_size: int = 256) -> tuple[float, float]:
    """(MAE, RMSE) of the model's steering on a source, in eval mode."""
    was = model.training
    model.eval()
    abs_sum = sq_sum = 0.0
    n = 0
    try:
        for x, y in source.batches(batch_size, shuffle=False, seed=0):
            err = model(x).reshape(-1) - y
            abs_sum += float(err.abs().sum())
            sq_sum += float((err * err).sum())
            n += len(y)
    finally:
        model.train(was)
    return (abs_sum / n, math.sqrt(sq_sum / n)) if n else (float("nan"), float("nan"))


def mean_baseline_mae(train: BatchSource, val: BatchSource) -> float:
    """The validation MAE of always predicting the mean training steering: what learning must beat."""
    if not len(val) or not len(train):
        return float("nan")
    return float(np.abs(val.targets() - float(np.mean(train.targets()))).mean())


def _sources_check(model: nn.Module, train: BatchSource, val: BatchSource | None) -> None:
    if len(train) == 0:
        raise ValueError("the training set is empty")
    frames_check(model, train)
    if val is not None:
        frames_check(model, val, "validation")


def train_bc(
    model: nn.Module,
    train: BatchSource,
    val: BatchSource | None,
    cfg: TrainConfig = DEFAULT_TRAIN,
    *,
    progress: bool = True,
    desc: str = "train",
    on_epoch: Callable[[EpochRecord], None] | None = None,
    param_groups: list[dict] | None = None,
) -> TrainResult:
    """Train the parameters of ``model`` that require grad; return the history (best weights restored).

    Without a validation source, the training loss decides early stopping and the best epoch. With
    ``progress``, one line per epoch goes to stderr; ``on_epoch`` receives every record (epoch 0 included).
    ``param_groups`` (Adam's groups, e.g. a smaller learning rate for some layers) replaces the one group
    of every trainable parameter at ``cfg.lr``.
    """
    _sources_check(model, train, val)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    # trained laid out channels-last (its 4-d weights and every batch): oneDNN's small convolutions on CPU run
    # 1.3-1.6x faster so, forward and backward (2026-12-25, one thread, batch 64, the real input pipeline:
    # `fast` depth 1,599 -> 2,364 samples/s, `fine` rgb 355 -> 549); the model is handed back in the default
    # layout. The module moves in place: its parameters stay the same objects, so the caller's
    # ``param_groups`` still name them.
    layout = torch.channels_last if cfg.channels_last else torch.contiguous_format
    model.to(memory_format=layout)
    try:
        return _train(model, train, val, cfg, progress, desc, on_epoch, param_groups, layout)
    finally:
        model.to(memory_format=torch.contiguous_format)


def _train(model, train, val, cfg, progress, desc, on_epoch, param_groups, layout) -> TrainResult:
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise ValueError("the model has no trainable parameters")
    # Adam's (coupled) weight_decay adds λθ to each gradient: exactly the gradient of ½ λ ||θ||², so the
    # optimiser minimises formula 2 without the penalty being built into the graph of every batch.
    opt = torch.optim.Adam(param_groups or params, lr=cfg.lr, weight_decay=cfg.l2)
    weights = steering_weights(train.targets(), cfg.weighting)
    result = TrainResult(train_samples=len(train), val_samples=len(val) if val is not None else 0)
    t0 = time.perf_counter()

    def record(epoch: int, loss: float, sps: float) -> EpochRecord:
        mae, rmse = evaluate_errors(model, val) if val is not None else (float("nan"), float("nan"))
        rec = EpochRecord(epoch, loss, l2_penalty(params, cfg.l2), mae, rmse, time.perf_counter() - t0, sps)
        result.history.append(rec)
        if on_epoch:
            on_epoch(rec)
        return rec

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)  # dropout masks
        first = record(0, float("nan"), float("nan"))
        best = first.val_mae if val is not None else math.inf
        best_state = copy.deepcopy(model.state_dict())
        stale = 0
        for epoch in range(1, cfg.epochs + 1):
            model.train()
            te = time.perf_counter()
            loss_sum, seen = 0.0, 0
            for batch, y in train.batches(cfg.batch_size, shuffle=True, seed=cfg.seed * 100003 + epoch):
                x = batch.contiguous(memory_format=layout) if batch.ndim == 4 else batch
                opt.zero_grad(set_to_none=True)
                sq = (model(x).reshape(-1) - y) ** 2
                data_loss = (sq * weights(y)).mean() if weights is not None else sq.mean()
                data_loss.backward()
                opt.step()
                loss_sum += data_loss.item() * len(y)
                seen += len(y)
            rec = record(epoch, loss_sum / seen, seen / (time.perf_counter() - te))
            if progress:
                print(
                    f"{desc} epoch {epoch:3d}/{cfg.epochs}  loss {rec.train_loss:.4f}  val MAE {rec.val_mae:.4f}  "
                    f"{rec.samples_per_s:,.0f} samples/s  {rec.wall_s:.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
            score = rec.val_mae if val is not None else rec.train_loss
            if score < best - cfg.min_delta:
                best, stale = score, 0
                result.best_epoch = epoch
                best_state = copy.deepcopy(model.state_dict())
            else:
                stale += 1
                if stale >= cfg.patience:
                    result.stopped_early = epoch < cfg.epochs
                    break
    model.load_state_dict(best_state)
    model.eval()
    return result
