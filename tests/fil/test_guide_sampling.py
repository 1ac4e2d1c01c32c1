"""The guide's obstacle sampling: which scenes the cloud repeats (its own segmentation view, no labels),
and that a repeated scene enters each training epoch that many times while validation stays the database's."""

from __future__ import annotations

import numpy as np
import pytest

from fil.dataset import ShardDataset, dataset_write
from fil.guide import OBSTACLE_CLASSES, guide_train, obstacle_repeats
from fil.train import TrainConfig

from .conftest import CLASSES, synthetic_arrays


def _scenes(tmp_path, n: int = 60, size: int = 16):
    """``n`` scenes whose segmentation is all road, except an obstacle class ahead (lower half) in scenes
    0-9, one in the upper half only (far away or off the road ahead) in scenes 10-19."""
    arrays = synthetic_arrays(n, size=size, episode_len=10)
    seg = np.full((n, size, size), CLASSES.index("road"), np.uint8)
    for i in range(10):
        seg[i, size * 3 // 4, size // 2] = CLASSES.index(OBSTACLE_CLASSES[i % len(OBSTACLE_CLASSES)])
    seg[10:20, 2, size // 2] = CLASSES.index("pedestrian")
    arrays["segmentation"] = seg
    return dataset_write(tmp_path / "scenes", arrays, CLASSES, shard_frames=25), arrays


def test_the_scenes_with_an_obstacle_ahead_are_repeated_and_no_others(tmp_path):
    folder, _ = _scenes(tmp_path)
    reps = obstacle_repeats(folder, 4)
    assert reps.dtype.kind == "i" and reps.shape == (60,)
    assert (reps[:10] == 4).all()  # every obstacle class counts
    assert (reps[10:] == 1).all()  # far away / above the horizon, and the plain road, do not
    assert (obstacle_repeats(folder, 1) == 1).all()
    with pytest.raises(ValueError, match="at least 1"):
        obstacle_repeats(folder, 0)


def test_the_selection_reads_no_labels(tmp_path):
    """The cloud's scenes are unlabelled: the selection needs only the segmentation capture."""
    arrays = synthetic_arrays(30, size=16)
    arrays.pop("steering")
    folder = dataset_write(tmp_path / "unlabelled", arrays, CLASSES, shard_frames=25)
    assert obstacle_repeats(folder, 3).shape == (30,)


def test_repeated_scenes_enter_each_epoch_that_often_and_validation_once(tmp_path):
    folder, arrays = _scenes(tmp_path, size=64)  # the policies' input size
    labels = arrays["steering"]
    cfg = TrainConfig(epochs=1, patience=2, batch_size=16, seed=3)
    _, plain = guide_train(folder, labels, "depth", cfg=cfg, progress=False)
    reps = obstacle_repeats(folder, 4)
    _, rep = guide_train(folder, labels, "depth", cfg=cfg, progress=False, repeats=reps)
    train, val = ShardDataset(folder, ["depth"], labels=labels).split(0.2, seed=cfg.seed)
    assert plain.train_samples == len(train) and plain.val_samples == rep.val_samples == len(val)
    assert rep.train_samples == int(reps[train.rows].sum()) > plain.train_samples
    with pytest.raises(ValueError, match="one count >= 1 per scene"):
        guide_train(folder, labels, "depth", cfg=cfg, progress=False, repeats=reps[:-1])
    with pytest.raises(ValueError, match="one count >= 1 per scene"):
        guide_train(folder, labels, "depth", cfg=cfg, progress=False, repeats=np.zeros(60, np.int64))
