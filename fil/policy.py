"""Policy networks: a VGG-style conv feature extractor (``features``) and an FC head ending in tanh.

One network per sensor type; they are identical but for the first conv's input channels. ``features`` is
an ``nn.Sequential`` of conv blocks (``features[-1]`` is the last block, which layer transfer may unfreeze),
``head`` flattens and maps to one steering value in [-1, 1].

The *spec* of a network is the ordered list of its tensors' names, shapes and dtypes; its hash travels in
the wire format so that both ends agree on the architecture before any weight is used.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from fil.presets import DEFAULT_PRESET, PolicyPreset, preset_get
from fil.sensors import preprocess, sensor_channels, sensor_get


def _block(in_ch: int, widths: tuple[int, ...], first_stride: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, out_ch in enumerate(widths):
        layers += [nn.Conv2d(in_ch, out_ch, 3, stride=first_stride if i == 0 else 1, padding=1), nn.ReLU(inplace=True)]
        in_ch = out_ch
    layers.append(nn.MaxPool2d(2))
    return nn.Sequential(*layers)


class PolicyNet(nn.Module):
    """Steering policy for one sensor: ``head(features(x))``, x a preprocessed (N, C, H, W) batch."""

    def __init__(self, sensor: str, preset: str | PolicyPreset = DEFAULT_PRESET, num_classes: int = 0) -> None:
        super().__init__()
        sensor_get(sensor)
        self.preset = preset if isinstance(preset, PolicyPreset) else preset_get(preset)
        if sensor == "segmentation" and num_classes < 2:
            raise ValueError("a segmentation policy needs num_classes >= 2 (K from the data's class table)")
        self.sensor = sensor
        self.num_classes = int(num_classes) if sensor == "segmentation" else 0
        self.in_channels = sensor_channels(sensor, self.num_classes)
        blocks, ch = [], self.in_channels
        for i, widths in enumerate(self.preset.blocks):
            blocks.append(_block(ch, widths, self.preset.first_stride if i == 0 else 1))
            ch = widths[-1]
        self.features = nn.Sequential(*blocks)
        head: list[nn.Module] = [nn.Flatten()]
        width = self.preset.feature_size
        for units in self.preset.head:
            if self.preset.dropout:
                head.append(nn.Dropout(self.preset.dropout))
            head += [nn.Linear(width, units), nn.ReLU(inplace=True)]
            width = units
        head += [nn.Linear(width, 1), nn.Tanh()]
        self.head = nn.Sequential(*head)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = self.preset.image_size
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[2:] != (size, size):
            raise ValueError(
                f"a {self.sensor}/{self.preset.name} policy takes (N, {self.in_channels}, {size}, {size}) inputs; "
                f"got {tuple(x.shape)}"
            )
        return self.head(self.features(x)).squeeze(-1)

    @torch.no_grad()
    def predict(self, raw: np.ndarray, batch_size: int = 256) -> np.ndarray:
        """Steering for a batch of raw frames of this policy's sensor, in eval mode."""
        was_training = self.training
        self.eval()
        try:
            outs = [
                self(preprocess(self.sensor, raw[i : i + batch_size], self.num_classes))
                for i in range(0, len(raw), batch_size)
            ]
        finally:
            self.train(was_training)
        return torch.cat(outs).numpy() if outs else np.zeros(0, np.float32)


def inference_copy(model: PolicyNet) -> PolicyNet:
    """An eval-mode copy of ``model`` with its weights laid out channels-last, for batched inference.

    On CPU, oneDNN runs these small convolutions about 2.5x faster channels-last than in the default
    (contiguous) layout (measured by ``python -m onebox.cloud_bench --parts fleet``); the outputs are the
    same to float rounding (about 1e-8). A copy, because the layout changes training's float rounding too,
    and a model being trained is the trainer's business."""
    return copy.deepcopy(model).eval().to(memory_format=torch.channels_last)


def policy_build(
    sensor: str, preset: str | PolicyPreset = DEFAULT_PRESET, num_classes: int = 0, seed: int | None = 0
) -> PolicyNet:
    """A freshly initialised policy; ``seed`` makes the initial weights reproducible (None: torch's state)."""
    if seed is None:
        return PolicyNet(sensor, preset, num_classes)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return PolicyNet(sensor, preset, num_classes)


@dataclass(frozen=True)
class TensorSpec:
    name: str
    shape: tuple[int, ...]
    dtype: str  # safetensors' dtype names: "F32", ...


_DTYPE_NAMES = {torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16", torch.float64: "F64"}


@functools.lru_cache(maxsize=64)
def policy_spec(sensor: str, preset: str = DEFAULT_PRESET, num_classes: int = 0) -> tuple[TensorSpec, ...]:
    """Names, shapes and dtypes of a policy's tensors, without allocating any weights (cached)."""
    with torch.device("meta"):
        net = PolicyNet(sensor, preset, num_classes)
    return tuple(TensorSpec(k, tuple(v.shape), _DTYPE_NAMES[v.dtype]) for k, v in net.state_dict().items())


def spec_hash(spec: tuple[TensorSpec, ...]) -> str:
    """sha256 over the canonical JSON of the spec (order-independent: sorted by name)."""
    rows = sorted([s.name, list(s.shape), s.dtype] for s in spec)
    return hashlib.sha256(json.dumps(rows, separators=(",", ":")).encode()).hexdigest()


@functools.lru_cache(maxsize=64)
def policy_spec_hash(sensor: str, preset: str = DEFAULT_PRESET, num_classes: int = 0) -> str:
    return spec_hash(policy_spec(sensor, preset, num_classes))


def parameter_count(model: nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def policy_describe(model: PolicyNet) -> str:
    """One line: sensor, preset and parameter counts of features and head."""
    f, h = parameter_count(model.features), parameter_count(model.head)
    return (
        f"{model.sensor} policy, preset {model.preset.name}: {f + h:,} parameters "
        f"(features {f:,} in {len(model.features)} conv blocks, head {h:,})"
    )
