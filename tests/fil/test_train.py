"""The BC trainer: it learns, stops early, restores the best weights, is seeded, regularises."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from fil.sources import TensorSource
from fil.train import TrainConfig, evaluate_errors, mean_baseline_mae, train_bc


def _linear_problem(n: int, seed: int, noise: float = 0.0) -> TensorSource:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 8, generator=g)
    w = torch.linspace(-0.3, 0.3, 8)
    y = torch.tanh(x @ w) + noise * torch.randn(n, generator=g)
    return TensorSource(x, y)


def _net(seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(8, 16), nn.Tanh(), nn.Linear(16, 1), nn.Tanh())


def test_it_learns_and_keeps_a_full_history():
    train, val = _linear_problem(512, 0), _linear_problem(256, 1)
    res = train_bc(_net(), train, val, TrainConfig(epochs=15, lr=1e-2, patience=15), progress=False)
    h = res.history
    assert [r.epoch for r in h] == list(range(16))  # epoch 0 is before training
    assert math.isnan(h[0].train_loss) and not math.isnan(h[0].val_mae)
    assert h[-1].train_loss < h[1].train_loss
    assert res.best_val_mae < 0.5 * mean_baseline_mae(train, val)
    assert all(r.samples_per_s > 0 and r.wall_s > 0 for r in h[1:])
    assert [r.wall_s for r in h] == sorted(r.wall_s for r in h)
    d = res.to_dict()
    assert d["history"][0]["train_loss"] is None and d["best_epoch"] == res.best_epoch


def test_early_stopping_and_best_weights_restored():
    train = _linear_problem(256, 0)
    noise = TensorSource(torch.randn(128, 8), torch.rand(128) * 2 - 1)  # validation targets unrelated to x
    model = _net()
    res = train_bc(model, train, noise, TrainConfig(epochs=50, lr=1e-2, patience=3), progress=False)
    assert res.stopped_early and len(res.history) < 51
    assert len(res.history) - 1 - res.best_epoch == 3  # stopped exactly `patience` epochs after the best
    assert evaluate_errors(model, noise)[0] == pytest.approx(res.best_val_mae, rel=1e-6)


def test_training_is_reproducible_from_its_seed():
    def run(seed: int) -> list[float]:
        model = nn.Sequential(nn.Dropout(0.2), *_net())  # dropout draws from the trainer's seeded stream
        cfg = TrainConfig(epochs=3, seed=seed, patience=3)
        return [
            r.val_mae
            for r in train_bc(model, _linear_problem(200, 0), _linear_problem(50, 1), cfg, progress=False).history
        ]

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_l2_shrinks_the_weights():
    def norm(l2: float) -> float:
        model = _net()
        train_bc(
            model, _linear_problem(256, 0, noise=0.3), None, TrainConfig(epochs=20, lr=1e-2, l2=l2), progress=False
        )
        return float(sum((p.detach() ** 2).sum() for p in model.parameters()))

    assert norm(0.1) < 0.7 * norm(0.0)


def test_only_trainable_parameters_move():
    model = _net()
    frozen = model[0].weight.detach().clone()
    model[0].weight.requires_grad_(False)
    train_bc(model, _linear_problem(128, 0), None, TrainConfig(epochs=2), progress=False)
    assert torch.equal(model[0].weight, frozen)


def test_bad_calls_are_refused():
    with pytest.raises(ValueError, match="empty"):
        train_bc(_net(), TensorSource(torch.zeros(0, 8), torch.zeros(0)), None, progress=False)
    with pytest.raises(ValueError, match="epochs and batch_size"):
        TrainConfig(epochs=0)
    with pytest.raises(ValueError, match="3 inputs but 2 targets"):
        TensorSource(torch.zeros(3, 8), np.zeros(2))


def test_progress_prints_a_line_per_epoch(capsys):
    train_bc(_net(), _linear_problem(64, 0), _linear_problem(32, 1), TrainConfig(epochs=3, patience=3), desc="demo")
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("demo epoch")]
    assert len(lines) == 3 and "val MAE" in lines[0]
