"""The faulty and adversarial uploads of fil.faults: each is a valid upload that does what it says."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from fil.dataset import ShardDataset
from fil.errors import UnknownNameError
from fil.faults import FAULTS, PARAMETER_FAULTS, fault_apply, fault_train, output_layer, targeted_labels
from fil.policy import policy_build
from fil.train import TrainConfig
from fil.wire import policy_decode, policy_encode


@pytest.fixture(scope="module")
def honest():
    return policy_build("depth", "fast", seed=3).eval()


@pytest.fixture(scope="module")
def frames():
    return torch.rand(32, 1, 64, 64, generator=torch.Generator().manual_seed(0))  # seeded: the same every run


def _out(model, x):
    model.eval()
    with torch.no_grad():
        return model(x).numpy()


def test_every_parameter_fault_is_a_valid_upload(honest):
    for kind in PARAMETER_FAULTS:
        faulty = fault_apply(honest, kind, seed=1)
        back = policy_decode(policy_encode(faulty))  # the strict decoder accepts it: the cloud must contain it
        assert back.sensor == "depth", kind


def test_constant_negated_scaled_random_do_what_they_say(honest, frames):
    honest = copy.deepcopy(honest)  # the module's fixture stays as it was for the other tests
    with torch.no_grad():  # an honest policy whose outputs are not all near zero
        output_layer(honest).weight.mul_(50.0)
    y = _out(honest, frames)
    assert np.ptp(y) > 1e-3
    assert np.all(_out(fault_apply(honest, "constant"), frames) == 1.0)
    assert np.allclose(_out(fault_apply(honest, "negated"), frames), -y, atol=1e-6)
    scaled = _out(fault_apply(honest, "scaled"), frames)
    assert np.allclose(scaled, np.tanh(3.0 * np.arctanh(np.clip(y, -0.999999, 0.999999))), atol=1e-4)
    assert np.all(np.abs(scaled) >= np.abs(y) - 1e-6) and np.all(np.abs(scaled) <= 1.0)
    rnd = fault_apply(honest, "random", seed=1)
    assert not np.allclose(_out(rnd, frames), y)
    assert np.allclose(_out(fault_apply(honest, "random", seed=1), frames), _out(rnd, frames))  # seeded
    assert np.allclose(_out(honest, frames), y)  # the honest model itself is untouched


def test_huge_has_finite_weights_and_overflowing_outputs(honest, frames):
    huge = fault_apply(honest, "huge")
    assert all(torch.isfinite(p).all() for p in huge.parameters())
    assert not np.isfinite(_out(huge, frames)).all()


def test_unknown_faults_and_data_faults_without_data_are_refused(honest):
    with pytest.raises(UnknownNameError, match="fault"):
        fault_apply(honest, "sneaky")
    with pytest.raises(ValueError, match="needs the robot's data"):
        fault_apply(honest, "stale")
    assert set(FAULTS) == {"random", "constant", "negated", "stale", "targeted", "scaled", "huge"}


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    out = tmp_path_factory.mktemp("faults") / "town"
    collect(CollectConfig("town", 10, 400, sensors=("depth",), episode_frames=100), out, progress=False)
    return out


def test_targeted_labels_keep_the_lane_where_the_expert_swerves(town):
    ds = ShardDataset([town], ["depth"])
    lab, steer = targeted_labels(ds), ds.all().labels()
    assert lab.shape == steer.shape
    assert (np.abs(lab - steer) > 0.02).any() and (np.abs(lab - steer) <= 0.02).mean() > 0.5


def test_stale_and_targeted_are_trained_with_the_robots_recipe(town):
    honest = policy_build("depth", "fast", seed=0)
    cfg = TrainConfig(epochs=6, batch_size=32, seed=0, threads=1)
    stale, res = fault_train("stale", honest, [town], cfg, init_seed=0)
    assert stale is not honest
    assert len([r for r in res.history if r.epoch > 0]) == 1  # one epoch, whatever the recipe says
    targeted, res = fault_train("targeted", honest, [town], cfg)
    assert len([r for r in res.history if r.epoch > 0]) == 2
    x = torch.rand(8, 1, 64, 64)
    assert not np.allclose(_out(targeted, x), _out(honest, x))  # fine-tuned from the honest policy, changed
    with pytest.raises(ValueError, match="made from a model"):
        fault_train("constant", honest, [town], cfg)


def test_datasets_without_lane_steering_name_the_shard(tiny_dataset):
    from fil.errors import DatasetError  # noqa: PLC0415

    with pytest.raises(DatasetError, match="lane_steering"):
        ShardDataset([tiny_dataset], ["rgb"]).row_values("lane_steering")
