"""Steering-magnitude weights: rare, hard-steering frames weigh more; the weights average 1."""

import numpy as np
import pytest
import torch

from fil.sources import TensorSource
from fil.train import TrainConfig, train_bc
from fil.weighting import steering_weights


def _targets():
    # 900 frames near straight, 90 moderate, 10 hard turns: the shape of a demonstration set
    return np.concatenate([np.full(900, 0.02), np.full(90, 0.35), np.full(10, -0.9)]).astype(np.float32)


def test_none_gives_no_weights():
    assert steering_weights(_targets(), "none") is None


def test_rare_magnitudes_weigh_more_and_the_mean_weight_is_one():
    y = _targets()
    w = steering_weights(y, "steer", bins=10, power=0.5)
    per = w(torch.from_numpy(y)).numpy()
    assert per.mean() == pytest.approx(1.0, abs=1e-5)
    straight, moderate, hard = per[0], per[900], per[-1]
    assert straight < moderate < hard
    # square-root inverse frequency: a bin 90x rarer weighs sqrt(90)x more (no cap reached here)
    assert hard / straight == pytest.approx(np.sqrt(900 / 10), rel=1e-4)
    assert per[-1] == w(torch.tensor([0.9]))[0]  # the sign does not matter, only the magnitude


def test_the_cap_bounds_a_single_frame():
    y = np.concatenate([np.zeros(10_000), [1.0]]).astype(np.float32)
    w = steering_weights(y, "steer", power=1.0, cap=5.0)
    per = w(torch.from_numpy(y)).numpy()
    assert per.mean() == pytest.approx(1.0, abs=1e-5)
    assert per[-1] / per[0] <= 5.0 / 0.999  # capped (then renormalised)


def test_power_zero_is_no_weighting():
    w = steering_weights(_targets(), "steer", power=0.0)
    assert torch.allclose(w.table, torch.ones_like(w.table))


@pytest.mark.parametrize("bad", [np.array([]), np.array([0.1, np.nan])])
def test_bad_targets_are_refused(bad):
    with pytest.raises(ValueError, match="finite and not empty"):
        steering_weights(bad, "steer")


def test_unknown_scheme_is_refused():
    with pytest.raises(ValueError, match="unknown weighting 'obstacles'"):
        steering_weights(_targets(), "obstacles")
    with pytest.raises(ValueError, match="unknown weighting"):
        TrainConfig(weighting="obstacles")


def test_weighted_training_fits_the_rare_frames_better():
    # a constant predictor cannot fit every frame, so the weights decide where its error goes: its
    # optimum is the weighted mean of the targets, pulled towards the rare hard turns
    y = np.concatenate([np.zeros(900), np.full(100, 0.8)]).astype(np.float32)
    x = torch.ones(len(y), 1)
    src = TensorSource(x, y)
    errs = {}
    for scheme in ("none", "steer"):
        model = torch.nn.Sequential(torch.nn.Linear(1, 1, bias=False))
        torch.nn.init.zeros_(model[0].weight)
        train_bc(
            model,
            src,
            None,
            TrainConfig(epochs=400, batch_size=len(y), lr=0.005, l2=0.0, patience=400, weighting=scheme),
            progress=False,
        )
        with torch.no_grad():
            pred = model(x).reshape(-1).numpy()
        errs[scheme] = float(np.abs(pred[-100:] - y[-100:]).mean())
        w = steering_weights(y, scheme)
        w = np.ones_like(y) if w is None else w(torch.from_numpy(y)).numpy()
        assert pred[0] == pytest.approx(float((w * y).sum() / w.sum()), abs=0.01)  # the (weighted) mean
    assert errs["steer"] < errs["none"] - 0.05  # about 0.60 against 0.72
