"""Where a trainer's batches come from: a dataset view of one sensor, or tensors already in memory.

Both give ``(x, y)`` float32 batches, shuffled reproducibly from a seed, and know their targets (for
baselines). Layer transfer uses :class:`TensorSource` over cached features.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Protocol

import numpy as np
import torch

from fil.dataset import DatasetView
from fil.sensors import sensor_get

Batch = tuple[torch.Tensor, torch.Tensor]


class BatchSource(Protocol):
    def __len__(self) -> int: ...

    def batches(self, batch_size: int, shuffle: bool, seed: int) -> Iterator[Batch]: ...

    def targets(self) -> np.ndarray: ...


class DatasetSource:
    """Frames of ``sensor`` from a dataset view, preprocessed batch by batch (memory stays raw-sized)."""

    def __init__(self, view: DatasetView, sensor: str) -> None:
        if sensor not in view.dataset.keys:
            raise ValueError(f"the dataset was opened without {sensor!r} frames (keys {view.dataset.keys})")
        self.view, self.sensor = view, sensor
        self._sensor = sensor_get(sensor)
        self.num_classes = view.dataset.num_classes

    def __len__(self) -> int:
        return len(self.view)

    def targets(self) -> np.ndarray:
        return self.view.labels()

    def batches(self, batch_size: int, shuffle: bool, seed: int) -> Iterator[Batch]:
        for b in self.view.batches(batch_size, shuffle=shuffle, seed=seed):
            x = self._sensor.preprocess(b[self.sensor], self.num_classes)
            yield x, torch.from_numpy(np.ascontiguousarray(b["steering"]))

    @property
    def frame_size(self) -> tuple[int, int]:
        return self.view.dataset.frame_size_of(self.sensor)


def frames_check(model: object, source: object, what: str = "training") -> None:
    """Refuse, before any work, a source of frames of another size than the policy's preset takes (the
    net would fail only at its first batch, with a shape). Models without a preset and sources without a
    frame size (cached features) pass."""
    preset = getattr(model, "preset", None)
    have = getattr(source, "frame_size", None)
    if preset is None or have is None or tuple(have) == (0, 0):
        return
    want = (preset.image_size, preset.image_size)
    if tuple(have) != want:
        raise ValueError(
            f"the {what} frames of {getattr(source, 'sensor', 'the sensor')} are {have[0]}x{have[1]}, but preset "
            f"{preset.name!r} takes {want[0]}x{want[1]}: collect frames at that size or choose a preset of theirs"
        )


class TensorSource:
    """Inputs and targets held as tensors (e.g. cached features)."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor | np.ndarray) -> None:
        y = torch.as_tensor(y, dtype=torch.float32)
        if len(x) != len(y):
            raise ValueError(f"{len(x)} inputs but {len(y)} targets")
        self.x, self.y = x, y

    def __len__(self) -> int:
        return len(self.x)

    def targets(self) -> np.ndarray:
        return self.y.numpy()

    def batches(self, batch_size: int, shuffle: bool, seed: int) -> Iterator[Batch]:
        n = len(self.x)
        rng = np.random.default_rng([seed, 32452843])
        order = torch.from_numpy(rng.permutation(n)) if shuffle else torch.arange(n)
        for i in range(0, n, batch_size):
            idx = order[i : i + batch_size]
            yield self.x[idx], self.y[idx]
