from __future__ import annotations

import numpy as np
import pytest

from fil.dataset import dataset_write

CLASSES = ("background", "road", "lane_marking", "curb", "obstacle", "vehicle", "pedestrian", "building", "vegetation")


def synthetic_arrays(frames: int, size: int = 16, episode_len: int = 10, seed: int = 0) -> dict[str, np.ndarray]:
    """Random frames of every sensor whose steering is a simple function of the picture (learnable)."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (frames, size, size, 3), dtype=np.uint8)
    depth = rng.random((frames, size, size), dtype=np.float32)
    seg = rng.integers(0, len(CLASSES), (frames, size, size), dtype=np.uint8)
    steering = np.tanh((rgb[:, :, : size // 2].mean((1, 2, 3)) - rgb[:, :, size // 2 :].mean((1, 2, 3))) / 4.0)
    return {
        "rgb": rgb,
        "depth": depth,
        "segmentation": seg,
        "steering": steering.astype(np.float32),
        "episode": (np.arange(frames) // episode_len).astype(np.int32),
    }


@pytest.fixture
def tiny_dataset(tmp_path):
    """120 frames of 16×16 in shards of 25, 12 episodes of 10 frames."""
    return dataset_write(tmp_path / "tiny", synthetic_arrays(120), CLASSES, shard_frames=25)


@pytest.fixture(scope="session")
def sim_data(tmp_path_factory):
    """Demonstrations collected in the simulated world (64×64, all sensors): 3,000 frames of town and
    2,400 of rural, seed 1 each. Collected once per session (about 12 s)."""
    from sim.collect import CollectConfig, collect  # noqa: PLC0415 (only the learning tests need the world)

    root = tmp_path_factory.mktemp("sim-data")
    out = {}
    for family, frames in (("town", 3000), ("rural", 2400)):
        collect(CollectConfig(family, 1, frames), root / family, progress=False)
        out[family] = root / family
    return out
