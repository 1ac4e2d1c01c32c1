"""FedAvg with the real trainer on small synthetic data: rounds run and the global model learns."""

from __future__ import annotations

import torch

from experiments.fedavg import fedavg_train
from fil.sources import TensorSource
from fil.train import TrainConfig


def _client(seed: int, n: int = 96) -> tuple[TensorSource, TensorSource]:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 1, 64, 64, generator=g)
    y = (x[:, 0, :, :32].mean((1, 2)) - x[:, 0, :, 32:].mean((1, 2))) * 8  # steer toward the brighter half
    y = y.clamp(-1, 1)
    return TensorSource(x[:64], y[:64]), TensorSource(x[64:], y[64:])


def test_fedavg_rounds_average_two_clients_and_lower_the_validation_error():
    torch.set_num_threads(1)
    clients = [_client(1), _client(2)]
    model, res = fedavg_train(
        "depth", clients, rounds=3, local_epochs=1, cfg=TrainConfig(epochs=3, seed=0, lr=3e-3), progress=False
    )
    assert [h["epoch"] for h in res.history] == [0, 1, 2, 3]
    assert res.clients == 2 and res.rounds == 3
    assert res.history[-1]["val_mae"] < res.history[0]["val_mae"]
    assert model.sensor == "depth" and not model.training
