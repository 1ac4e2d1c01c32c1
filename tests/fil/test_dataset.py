"""Demonstration folders: episode splits, batching, bounded memory, clear errors."""

import json

import numpy as np
import pytest

from fil.dataset import ShardDataset, dataset_write
from fil.errors import DatasetError

from .conftest import CLASSES, synthetic_arrays


def test_split_is_by_episode_and_reproducible(tiny_dataset):
    ds = ShardDataset(tiny_dataset, ["rgb"])
    train, val = ds.split(0.25, seed=0)
    assert len(train) + len(val) == len(ds) == 120
    assert not (train.episodes() & val.episodes())
    assert len(val.episodes()) == 3  # 25 % of 12 episodes, whole episodes only
    _, again_val = ds.split(0.25, seed=0)
    assert np.array_equal(val.rows, again_val.rows)
    assert not np.array_equal(val.rows, ds.split(0.25, seed=1)[1].rows)
    assert len(ds.split(0.0)[1]) == 0


def test_a_small_dataset_still_gets_one_validation_episode(tmp_path):
    folder = dataset_write(tmp_path / "d", synthetic_arrays(20, episode_len=10), CLASSES)
    train, val = ShardDataset(folder, ["depth"]).split(0.1)
    assert len(train.episodes()) == len(val.episodes()) == 1


@pytest.mark.parametrize("shuffle", [False, True])
def test_batches_cover_every_row_once(tiny_dataset, shuffle):
    ds = ShardDataset(tiny_dataset, ["rgb", "segmentation"])
    view = ds.all()
    seen, sizes = [], []
    arrays = synthetic_arrays(120)
    for b in view.batches(32, shuffle=shuffle, seed=4):
        sizes.append(len(b["index"]))
        seen.extend(b["index"].tolist())
        assert np.array_equal(b["rgb"], arrays["rgb"][b["index"]])  # frames and labels stay together
        assert np.array_equal(b["steering"], arrays["steering"][b["index"]])
    assert sorted(seen) == list(range(120))
    assert sizes == [32, 32, 32, 24]
    assert (seen == list(range(120))) is not shuffle


def test_memory_stays_within_the_cache_budget(tiny_dataset):
    ds = ShardDataset(tiny_dataset, ["rgb"], cache_bytes=2 * 25 * 16 * 16 * 3)  # room for two of five shards
    for epoch in range(2):
        n = sum(len(b["index"]) for b in ds.all().batches(16, shuffle=True, seed=epoch))
        assert n == 120
    assert ds.peak_loaded_bytes <= ds.cache_bytes
    assert ds.shard_reads >= 10  # shards had to be re-read each epoch

    roomy = ShardDataset(tiny_dataset, ["rgb"])
    for epoch in range(3):
        list(roomy.all().batches(16, shuffle=True, seed=epoch))
    assert roomy.shard_reads == 5  # everything fits: read once, then served from memory


def test_several_folders_and_label_override(tmp_path):
    a = dataset_write(tmp_path / "a", synthetic_arrays(30, seed=1), CLASSES, shard_frames=10)
    b = dataset_write(tmp_path / "b", synthetic_arrays(20, seed=2), CLASSES, shard_frames=10)
    ds = ShardDataset([a, b], ["depth"])
    assert len(ds) == 50 and ds.num_classes == 9
    train, val = ds.split(0.4, seed=0)
    assert not (train.episodes() & val.episodes())  # episode 0 of a and episode 0 of b are different episodes
    labels = np.linspace(-1, 1, 50, dtype=np.float32)
    relabelled = ShardDataset([a, b], ["depth"], labels=labels)
    assert np.array_equal(relabelled.all().labels(), labels)
    with pytest.raises(DatasetError, match="labels have shape"):
        ShardDataset([a, b], ["depth"], labels=labels[:10])


def test_unlabeled_scenes(tmp_path):
    arrays = synthetic_arrays(20)
    del arrays["steering"]
    folder = dataset_write(tmp_path / "scenes", arrays, CLASSES)
    with pytest.raises(DatasetError, match="has no steering labels"):
        ShardDataset(folder, ["rgb"])
    ds = ShardDataset(folder, ["rgb"], require_labels=False)
    assert "steering" not in next(ds.all().batches(8))


def test_unreadable_folders_have_clear_errors(tmp_path, tiny_dataset):
    with pytest.raises(DatasetError, match=r"meta\.json: missing"):
        ShardDataset(tmp_path, ["rgb"])
    meta = json.loads((tiny_dataset / "meta.json").read_text())
    (tiny_dataset / "meta.json").write_text(json.dumps({**meta, "format_version": 9}))
    with pytest.raises(DatasetError, match="format_version 9"):
        ShardDataset(tiny_dataset, ["rgb"])
    (tiny_dataset / "meta.json").write_text(json.dumps(meta))
    (tiny_dataset / "shard_00002.safetensors").write_bytes(b"not a shard")
    with pytest.raises(DatasetError, match=r"shard_00002\.safetensors: not a readable safetensors shard"):
        ShardDataset(tiny_dataset, ["rgb"])
    with pytest.raises(DatasetError, match="unknown sensor 'lidar'"):
        ShardDataset(tiny_dataset, ["lidar"])


def test_reads_what_the_simulated_world_writes(tmp_path):
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    collect(CollectConfig("rural", 2, 120, sensors=("depth",), episode_frames=40), tmp_path / "c", progress=False)
    ds = ShardDataset(tmp_path / "c", ["depth"])
    assert len(ds) == 120 and ds.num_classes == 9 and ds.image_shape == (64, 64)
    b = next(ds.all().batches(50))
    assert b["depth"].shape == (50, 64, 64) and b["depth"].dtype == np.float32
    with pytest.raises(DatasetError, match="holds no rgb frames"):
        ShardDataset(tmp_path / "c", ["rgb"])
