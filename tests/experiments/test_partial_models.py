"""An unfinished seed's model files mirrored beside the report (experiments.models.partial_*), so that a
part stopped mid-seed goes on in a checkout that has the work folder's JSON but none of its models."""

from __future__ import annotations

import numpy as np
from safetensors.numpy import load_file, save_file

from experiments.config import config_for
from experiments.models import partial_dir, partial_drop, partial_keep, partial_restore
from experiments.pipeline import seed_dir
from experiments.run import _partial_restore


def _write(path, value: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file({"w": np.full(4, value, dtype=np.float32)}, str(path))


def _seed(root):
    """A seed's work folder part-way: two models, a robot's frames, the cloud's scenes, a queued upload."""
    _write(root / "robots" / "rgb-1" / "models" / "general.safetensors", 1.0)
    _write(root / "cloud" / "guide-median-rgb.safetensors", 2.0)
    _write(root / "robots" / "rgb-1" / "data" / "town-3" / "shard_00000.safetensors", 3.0)
    _write(root / "scenes" / "town-1" / "shard_00000.safetensors", 4.0)
    _write(root / "scenes-x2" / "town-1" / "shard_00000.safetensors", 5.0)
    _write(root / "robots" / "rgb-1" / "outbox" / "general.safetensors", 6.0)


def test_models_are_mirrored_frames_are_not_and_a_fresh_checkout_gets_them_back(tmp_path):
    work, keep = tmp_path / "work", tmp_path / "models"
    root = seed_dir(work, 3)
    _seed(root)
    assert partial_keep(root, keep, 3) == 2
    mirrored = sorted(p.relative_to(partial_dir(keep, 3)).as_posix() for p in partial_dir(keep, 3).rglob("*"))
    assert [m for m in mirrored if m.endswith(".safetensors")] == [
        "cloud/guide-median-rgb.safetensors",
        "robots/rgb-1/models/general.safetensors",
    ]
    assert partial_keep(root, keep, 3) == 0  # nothing new: nothing copied
    _write(root / "cloud" / "guide-median-rgb.safetensors", 7.0)  # a step trained again
    assert partial_keep(root, keep, 3) == 1
    # another checkout: the JSON came with git, the models did not
    other = seed_dir(tmp_path / "other", 3)
    other.mkdir(parents=True)
    assert partial_restore(other, keep, 3) == 2
    assert load_file(str(other / "cloud" / "guide-median-rgb.safetensors"))["w"][0] == 7.0
    assert not (other / "scenes").exists() and not (other / "robots" / "rgb-1" / "data").exists()
    _write(other / "robots" / "rgb-1" / "models" / "general.safetensors", 9.0)
    assert partial_restore(other, keep, 3) == 0  # what a work folder has is never overwritten
    assert load_file(str(other / "robots" / "rgb-1" / "models" / "general.safetensors"))["w"][0] == 9.0
    assert partial_restore(other, keep, 4) == 0  # no mirror of seed 4
    assert partial_drop(keep, 3) and not (keep / "partial").exists() and not partial_drop(keep, 3)


def test_a_part_puts_its_seeds_mirrors_back_and_a_fresh_one_drops_them(tmp_path):
    work, keep = tmp_path / "work", tmp_path / "models"
    cfg = config_for("smoke", seeds=(1, 2))
    for s in (1, 2):
        _seed(seed_dir(tmp_path / "old", s))
        partial_keep(seed_dir(tmp_path / "old", s), keep, s)
    _partial_restore(cfg, work, keep, fresh=False)
    assert (seed_dir(work, 1) / "cloud" / "guide-median-rgb.safetensors").exists()
    assert (seed_dir(work, 2) / "robots" / "rgb-1" / "models" / "general.safetensors").exists()
    _partial_restore(config_for("smoke", seeds=(2,)), work, keep, fresh=True)
    assert partial_dir(keep, 1).is_dir() and not partial_dir(keep, 2).exists()
