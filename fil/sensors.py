"""The sensor registry: which sensors a policy can look through and how their raw arrays become tensors.

The raw arrays are what the simulated world (or a real robot) delivers, in batches:

* ``rgb``: (N, H, W, 3) uint8, scaled to [-1, 1], 3 channels;
* ``depth``: (N, H, W) float32 in [0, 1] (normalised range), scaled to [-1, 1], 1 channel;
* ``segmentation``: (N, H, W) integer class ids in [0, K), one-hot, K channels. K comes from the class
  table of whoever made the data (``classes`` in a dataset's ``meta.json``); it is passed in, never
  imported, so the core does not depend on the world.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fil.errors import check_name
from fil.names import SENSORS

if TYPE_CHECKING:
    import torch

SENSOR_NAMES: tuple[str, ...] = SENSORS


def _rgb(raw: np.ndarray, num_classes: int) -> torch.Tensor:
    import torch  # noqa: PLC0415 (the registry's names stay importable without torch: the cloud's web side)

    # (N, H, W, 3) viewed as (N, 3, H, W) is the channels-last layout the policies run in: no copy to reorder
    x = torch.from_numpy(np.ascontiguousarray(raw)).permute(0, 3, 1, 2).float()
    return x.mul_(2.0 / 255.0).sub_(1.0)


def _depth(raw: np.ndarray, num_classes: int) -> torch.Tensor:
    import torch  # noqa: PLC0415

    x = torch.from_numpy(np.ascontiguousarray(raw, dtype=np.float32)).unsqueeze(1)
    return x.mul(2.0).sub_(1.0)


def _segmentation(raw: np.ndarray, num_classes: int) -> torch.Tensor:
    import torch  # noqa: PLC0415

    ids = np.asarray(raw)
    if not np.issubdtype(ids.dtype, np.integer):
        ids = ids.astype(np.int64)  # as torch's .long() did: truncated toward zero
    if ids.size and (int(ids.min()) < 0 or int(ids.max()) >= num_classes):
        lo, hi = int(ids.min()), int(ids.max())
        raise ValueError(f"segmentation class ids must lie in [0, {num_classes}); got {lo}..{hi}")
    # one row of the identity per pixel, (N, H, W, K), viewed as (N, K, H, W): channels-last, in one pass
    # (zeros and a scatter in the default layout took 10.3 ms a batch of 64 against 1.5 ms, 2026-12-25)
    onehot = np.take(np.eye(num_classes, dtype=np.float32), ids, axis=0)
    return torch.from_numpy(onehot).permute(0, 3, 1, 2)


@dataclass(frozen=True)
class SensorType:
    name: str
    raw_ndim: int  # dimensions of one raw frame: 3 for (H, W, 3), 2 for (H, W)
    _channels: Callable[[int], int]
    _preprocess: Callable[[np.ndarray, int], torch.Tensor]

    def channels(self, num_classes: int) -> int:
        return self._channels(num_classes)

    def preprocess(self, raw: np.ndarray, num_classes: int) -> torch.Tensor:
        """A batch of raw frames to a float32 (N, C, H, W) tensor."""
        raw = np.asarray(raw)
        if raw.ndim != self.raw_ndim + 1:
            layout = "(N, H, W, 3)" if self.raw_ndim == 3 else "(N, H, W)"
            raise ValueError(f"a {self.name} batch must have the layout {layout}; got shape {raw.shape}")
        if self.name == "rgb" and raw.shape[-1] != 3:
            raise ValueError(f"rgb frames must have 3 colour channels last; got shape {raw.shape}")
        return self._preprocess(raw, num_classes)


SENSOR_TYPES: dict[str, SensorType] = {
    "rgb": SensorType("rgb", 3, lambda k: 3, _rgb),
    "depth": SensorType("depth", 2, lambda k: 1, _depth),
    "segmentation": SensorType("segmentation", 2, lambda k: k, _segmentation),
}


def sensor_get(name: str) -> SensorType:
    return SENSOR_TYPES[check_name("sensor", name, SENSOR_NAMES)]


def sensor_channels(name: str, num_classes: int) -> int:
    return sensor_get(name).channels(num_classes)


def preprocess(sensor: str, raw: np.ndarray, num_classes: int) -> torch.Tensor:
    return sensor_get(sensor).preprocess(raw, num_classes)
