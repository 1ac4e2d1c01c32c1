"""Layer transfer: frozen features are cached once, the head (optionally the last block) is trained."""

import numpy as np
import pytest
import torch

from fil.dataset import ShardDataset, dataset_write
from fil.policy import policy_build
from fil.sources import DatasetSource
from fil.train import TrainConfig
from fil.transfer import features_cache, transfer

from .conftest import CLASSES


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    rng = np.random.default_rng(0)
    n = 160
    rgb = rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8)
    steering = np.tanh((rgb[:, :, :32].mean((1, 2, 3)) - rgb[:, :, 32:].mean((1, 2, 3))) / 2).astype(np.float32)
    folder = dataset_write(
        tmp_path_factory.mktemp("t") / "d",
        {"rgb": rgb, "steering": steering, "episode": (np.arange(n) // 20).astype(np.int32)},
        CLASSES,
        shard_frames=50,
    )
    train, val = ShardDataset(folder, ["rgb"]).split(0.25)
    return DatasetSource(train, "rgb"), DatasetSource(val, "rgb")


def _copy(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


def test_features_stay_frozen_and_the_guide_is_untouched(sources):
    guide = policy_build("rgb", seed=0)
    before = _copy(guide)
    # no validation set: the training loss picks the best epoch, so the head surely moves
    model, res = transfer(guide, sources[0], None, TrainConfig(epochs=3, patience=3), progress=False)
    assert all(torch.equal(v, guide.state_dict()[k]) for k, v in before.items())  # the guide is a different object
    after = model.state_dict()
    for k, v in before.items():
        assert torch.equal(after[k], v) == k.startswith("features."), k
    assert res.frozen_params + res.trainable_params == sum(p.numel() for p in model.parameters())
    assert res.cached_values_per_frame == 256
    assert all(p.requires_grad for p in model.parameters())  # a normal model again afterwards


def test_unfreezing_the_last_block_trains_it_too(sources):
    guide = policy_build("rgb", seed=0)
    cfg = TrainConfig(epochs=2, patience=2)
    model, res = transfer(guide, sources[0], None, cfg, unfreeze_last_block=True, progress=False)
    last = f"features.{len(guide.features) - 1}."
    for k, v in guide.state_dict().items():
        changed = not torch.equal(model.state_dict()[k], v)
        assert changed == (k.startswith(("head.", last))), k
    assert res.cached_values_per_frame == 64 * 4 * 4
    assert res.unfrozen_last_block


def test_the_cache_holds_exactly_the_frozen_outputs(sources):
    guide = policy_build("rgb", seed=0).eval()
    train, _ = sources
    cache = features_cache(guide.features, train)
    x, _ = next(train.batches(len(train), shuffle=False, seed=0))
    with torch.no_grad():
        assert torch.allclose(cache.x, guide.features(x))
    assert np.array_equal(cache.targets(), train.targets())


def test_epoch_zero_is_the_guide_on_local_data(sources):
    guide = policy_build("rgb", seed=0)
    _, res = transfer(guide, *sources, TrainConfig(epochs=1), progress=False)
    from fil.train import evaluate_errors  # noqa: PLC0415

    assert res.train.history[0].val_mae == pytest.approx(evaluate_errors(guide, sources[1])[0], rel=1e-5)


def test_a_guide_of_another_sensor_is_refused(sources):
    with pytest.raises(ValueError, match="a depth guide cannot be fine-tuned on rgb frames"):
        transfer(policy_build("depth"), *sources, progress=False)


def test_a_guide_of_another_input_size_is_refused_before_any_work(sources):
    """A fine96 guide (96x96 frames) on a robot's 64x64 frames: refused with both sizes named, for every
    depth of transfer and for plain training, not at the first batch with a tensor shape."""
    from fil.train import train_bc  # noqa: PLC0415

    for layers in ("head", "block", "all"):
        with pytest.raises(ValueError, match=r"frames of rgb are 64x64, but preset 'fine96' takes 96x96"):
            transfer(policy_build("rgb", "fine96"), *sources, layers=layers, progress=False)
    with pytest.raises(ValueError, match=r"validation frames of rgb are 64x64, but preset 'fine96'"):
        train_bc(
            policy_build("rgb", "fine96"), features_cache(torch.nn.Identity(), sources[0]), sources[1], progress=False
        )
    assert sources[0].frame_size == (64, 64)


def test_all_layers_train_with_a_smaller_learning_rate_for_the_features(sources):
    guide = policy_build("rgb", seed=0)
    cfg = TrainConfig(epochs=1, patience=1, lr=1e-3)
    model, res = transfer(guide, sources[0], None, cfg, layers="all", feature_lr_scale=0.1, progress=False)
    changed = {k: not torch.equal(model.state_dict()[k], v) for k, v in guide.state_dict().items()}
    assert all(changed.values())  # every layer moved
    assert res.layers == "all" and res.feature_lr_scale == 0.1
    assert res.frozen_params == 0 and res.trainable_params == sum(p.numel() for p in model.parameters())
    assert res.to_dict()["layers"] == "all"
    # the features' first step is ten times smaller than the head's: Adam's first update is lr * sign(g),
    # so each parameter moves by about its group's learning rate
    one, _ = transfer(
        guide, sources[0], None, TrainConfig(epochs=1, patience=1, batch_size=10_000), layers="all", progress=False
    )
    feat = max(
        float((one.state_dict()[k] - v).abs().max()) for k, v in guide.state_dict().items() if k.startswith("features.")
    )
    head = max(
        float((one.state_dict()[k] - v).abs().max()) for k, v in guide.state_dict().items() if k.startswith("head.")
    )
    assert feat == pytest.approx(1e-4, rel=0.05) and head == pytest.approx(1e-3, rel=0.05)


def test_unknown_transfer_layers_are_refused(sources):
    with pytest.raises(ValueError, match="unknown transfer layers 'deep'"):
        transfer(policy_build("rgb", seed=0), sources[0], None, layers="deep", progress=False)
    with pytest.raises(ValueError, match="feature_lr_scale"):
        transfer(policy_build("rgb", seed=0), sources[0], None, layers="all", feature_lr_scale=0.0, progress=False)
