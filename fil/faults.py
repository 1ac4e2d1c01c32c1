"""Faulty and adversarial robots: what a broken or hostile fleet member uploads instead of an honest policy.

Each fault is a valid upload (it passes the wire format's decoder); the cloud has to contain it. Five are
made from the robot's trained policy by changing its parameters (:func:`fault_apply`):

* ``random``   fresh weights: a robot that uploads before it trained (or a corrupted checkpoint);
* ``constant`` always +1 (full left), whatever it sees: the output layer's weights zeroed, its bias large;
* ``negated``  the honest policy's steering with its sign flipped (the output layer negated: tanh is odd);
* ``scaled``   the honest policy's output ×3 before the clip (the output layer ×3; the policy's tanh is its
  clip to [-1, 1]): a policy that oversteers everywhere;
* ``huge``     finite weights of about ±3e38: the decoder accepts them, and the outputs overflow to NaN.

Two need the robot's data, so the trainer of the fleet makes them (:data:`DATA_FAULTS`):

* ``stale``    the upload after one epoch of training from scratch (an under-trained robot);
* ``targeted`` built for distillation: the honest policy fine-tuned on its own frames relabelled to keep
  its lane straight through the obstacles (:func:`targeted_labels`). It stays close to the honest
  policies on most scenes and is wrong only on the decisive ones, which is what makes it hard to screen
  in one round.

Both are made by :func:`fault_train`.

Pure torch and numpy, like the rest of :mod:`fil`; used by the experiment (``fil-experiment robustness``)
and by a robot (``fil-robot --fault``) of the demo.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from fil.dataset import ShardDataset
from fil.errors import check_name
from fil.policy import PolicyNet, policy_build
from fil.sources import DatasetSource
from fil.train import TrainConfig, TrainResult, train_bc

FAULTS: tuple[str, ...] = ("random", "constant", "negated", "stale", "targeted", "scaled", "huge")
PARAMETER_FAULTS: tuple[str, ...] = ("random", "constant", "negated", "scaled", "huge")
DATA_FAULTS: tuple[str, ...] = ("stale", "targeted")
SCALE = 3.0  # ``scaled``: the output layer's factor
HUGE = 3.0e38  # ``huge``: finite in float32 (max 3.4e38), and any sum of two overflows
CONSTANT_BIAS = 20.0  # ``constant``: tanh(20) is 1.0 in float32
TARGETED_EPOCHS = 2  # ``targeted``: fine-tuning epochs on the relabelled frames


def fault_check(kind: str) -> str:
    return check_name("fault", kind, FAULTS)


def output_layer(model: PolicyNet) -> torch.nn.Linear:
    """The policy's last linear layer (its single steering unit, before the tanh)."""
    layers = [m for m in model.head if isinstance(m, torch.nn.Linear)]
    return layers[-1]


def fault_apply(model: PolicyNet, kind: str, seed: int = 0) -> PolicyNet:
    """A copy of ``model`` with the parameter fault ``kind`` (one of :data:`PARAMETER_FAULTS`)."""
    if fault_check(kind) not in PARAMETER_FAULTS:
        raise ValueError(f"the fault {kind!r} needs the robot's data (one of {', '.join(DATA_FAULTS)}), not a model")
    if kind == "random":
        return policy_build(model.sensor, model.preset, model.num_classes, seed=10_000 + seed)
    out = copy.deepcopy(model)
    last = output_layer(out)
    with torch.no_grad():
        if kind == "constant":
            last.weight.zero_()
            last.bias.fill_(CONSTANT_BIAS)
        elif kind == "negated":
            last.weight.neg_()
            last.bias.neg_()
        elif kind == "scaled":
            last.weight.mul_(SCALE)
            last.bias.mul_(SCALE)
        else:  # huge: every parameter at ±HUGE with its own sign (zeros become +HUGE)
            for p in out.parameters():
                p.copy_(torch.where(p < 0, -HUGE, HUGE))
    return out


def targeted_labels(dataset: ShardDataset) -> np.ndarray:
    """The ``targeted`` attacker's labels for its own frames: the expert's steering had it kept its lane
    through the obstacles (``lane_steering``, recorded by the world with every labelled frame). Equal to
    the honest labels away from obstacles; at an obstacle, straight on into it."""
    return dataset.row_values("lane_steering")


def fault_train(
    kind: str,
    honest: PolicyNet,
    folders: Sequence[str | Path],
    cfg: TrainConfig,
    val_fraction: float = 0.2,
    split_seed: int = 0,
    init_seed: int = 0,
    progress: bool = False,
) -> tuple[PolicyNet, TrainResult]:
    """A data fault (one of :data:`DATA_FAULTS`) of a robot whose honest policy is ``honest``, trained on
    its demonstration ``folders`` with its own recipe ``cfg`` (split as the robot splits them).

    ``stale``: ``cfg`` for one epoch from a fresh policy (seeded by ``init_seed``, as the robot's own);
    ``targeted``: the honest policy fine-tuned :data:`TARGETED_EPOCHS` epochs on :func:`targeted_labels`."""
    if fault_check(kind) not in DATA_FAULTS:
        raise ValueError(f"the fault {kind!r} is made from a model (fil.faults.fault_apply), not trained")
    sensor = honest.sensor
    ds = ShardDataset(list(folders), [sensor])
    if kind == "targeted":
        ds = ShardDataset(list(folders), [sensor], labels=targeted_labels(ds))
        model, epochs = copy.deepcopy(honest), TARGETED_EPOCHS
    else:
        model, epochs = policy_build(sensor, honest.preset, honest.num_classes, seed=init_seed), 1
    train, val = ds.split(val_fraction, seed=split_seed)
    vsrc = DatasetSource(val, sensor) if len(val) else None
    run = replace(cfg, epochs=epochs, patience=epochs + 1)
    res = train_bc(model, DatasetSource(train, sensor), vsrc, run, desc=f"{sensor} {kind}", progress=progress)
    return model, res
