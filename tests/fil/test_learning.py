"""Learning really happens, on frames collected in the simulated world (see ``sim_data`` in conftest).

Not timed; the module took 317 s beside the rest of the unit tier on 2026-12-24, so it is `slow`.
"""

import numpy as np
import pytest
import torch

from fil.dataset import ShardDataset
from fil.fusion.label import fusion_label
from fil.guide import guide_train
from fil.policy import policy_build
from fil.sources import DatasetSource
from fil.train import TrainConfig, mean_baseline_mae, train_bc
from fil.transfer import transfer

# real training on collected frames (minutes on two cores): CI's `make test` runs it, `make check` does not
pytestmark = pytest.mark.slow


def _sources(folder, sensor: str = "rgb"):
    train, val = ShardDataset(folder, [sensor]).split(0.2, seed=0)
    return DatasetSource(train, sensor), DatasetSource(val, sensor)


@pytest.fixture(scope="module", autouse=True)
def _two_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def town_scratch(sim_data):
    train, val = _sources(sim_data["town"])
    model = policy_build("rgb", seed=0)
    res = train_bc(model, train, val, TrainConfig(epochs=12, patience=4), progress=False)
    return model, res, mean_baseline_mae(train, val)


@pytest.fixture(scope="module")
def rural_guide(sim_data):
    train, val = _sources(sim_data["rural"])
    model = policy_build("rgb", seed=1)
    train_bc(model, train, val, TrainConfig(epochs=8, patience=4), progress=False)
    return model


def test_a_policy_beats_predicting_the_mean_by_more_than_half(town_scratch):
    _, res, baseline = town_scratch
    print(f"validation MAE {res.best_val_mae:.4f} vs predicting the mean {baseline:.4f} ({res.val_samples} frames)")
    assert res.val_samples > 300
    assert res.best_val_mae < 0.5 * baseline


def test_transfer_starts_from_a_lower_error_than_training_from_scratch(sim_data, town_scratch, rural_guide):
    _, scratch, baseline = town_scratch
    train, val = _sources(sim_data["town"])
    _, head_only = transfer(rural_guide, train, val, TrainConfig(epochs=3, patience=3), progress=False)
    t, s = head_only.train.history, scratch.history
    print(
        f"epoch 0: transfer {t[0].val_mae:.4f} vs scratch {s[0].val_mae:.4f}; "
        f"epoch 1: {t[1].val_mae:.4f} vs {s[1].val_mae:.4f}"
    )
    assert t[0].val_mae < s[0].val_mae
    assert head_only.train.best_val_mae < t[0].val_mae  # and fine-tuning the head improves on the guide
    # one guide from one other family leaves the head alone short of a scratch run (rural's rgb features
    # do not see town's look); unfreezing the last conv block closes most of that gap in a few epochs
    _, deeper = transfer(rural_guide, train, val, TrainConfig(epochs=5), unfreeze_last_block=True, progress=False)
    print(
        f"head only {head_only.train.best_val_mae:.4f}, with the last block {deeper.train.best_val_mae:.4f}, "
        f"scratch {scratch.best_val_mae:.4f}, predicting the mean {baseline:.4f}"
    )
    assert deeper.train.best_val_mae < 0.5 * baseline


def test_a_guide_learns_the_fused_labels_of_other_sensors_models(sim_data, town_scratch, rural_guide):
    # three rgb private models label the town scenes; a SEGMENTATION guide is trained on those labels only
    train, val = _sources(sim_data["town"])
    tuned, _ = transfer(rural_guide, train, val, TrainConfig(epochs=3, patience=3), progress=False)
    models = [town_scratch[0], rural_guide, tuned]
    scenes = ShardDataset(sim_data["town"], ["rgb"], require_labels=False)
    fused = fusion_label(models, scenes.all().batches(256), "median")
    assert fused.scenes == len(scenes) and np.isfinite(fused.labels).all()
    cfg = TrainConfig(epochs=6, patience=3)
    guide, res = guide_train(sim_data["town"], fused.labels, "segmentation", cfg=cfg, progress=False)
    labelled = ShardDataset(sim_data["town"], ["segmentation"], labels=fused.labels)
    tr, va = labelled.split(0.2, seed=0)
    baseline = mean_baseline_mae(DatasetSource(tr, "segmentation"), DatasetSource(va, "segmentation"))
    print(f"segmentation guide MAE to the fused labels {res.best_val_mae:.4f} vs predicting their mean {baseline:.4f}")
    assert guide.sensor == "segmentation" and guide.num_classes == 9
    assert res.best_val_mae < 0.5 * baseline
