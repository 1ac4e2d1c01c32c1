"""Policy architecture presets, registered by name (one preset per module).

A preset fixes the convolutional blocks of ``features`` and the hidden layers of ``head``; the sensor only
changes the first convolution's input channels. ``fast`` is the default for 2-CPU machines; ``paper`` is
closer to the paper's VGG-16-like network and is meant for benchmarks and longer experiments.
"""

from __future__ import annotations

from dataclasses import dataclass

from fil.errors import check_name


@dataclass(frozen=True)
class PolicyPreset:
    name: str
    blocks: tuple[tuple[int, ...], ...]  # output channels of each 3×3 conv, grouped in blocks ending in a 2×2 max pool
    head: tuple[int, ...]  # hidden units of the fully connected head (then one tanh output)
    first_stride: int = 1  # stride of the very first conv (2 halves the work of the whole net)
    dropout: float = 0.0  # dropout before each hidden FC layer of the head
    image_size: int = 64  # height and width of the input frames
    description: str = ""

    def __post_init__(self) -> None:
        if not self.blocks or any(not b for b in self.blocks):
            raise ValueError("a preset needs at least one conv block, each with at least one conv")
        reduction = self.first_stride * 2 ** len(self.blocks)
        if self.image_size % reduction:
            raise ValueError(f"image size {self.image_size} is not divisible by the net's reduction {reduction}")

    @property
    def feature_size(self) -> int:
        """Hidden size after ``features`` (flattened)."""
        side = self.image_size // (self.first_stride * 2 ** len(self.blocks))
        return self.blocks[-1][-1] * side * side


def _registry() -> dict[str, PolicyPreset]:
    from fil.presets.fast import FAST  # noqa: PLC0415 (the registry is built from the preset modules)
    from fil.presets.paper import PAPER  # noqa: PLC0415

    return {p.name: p for p in (FAST, PAPER)}


PRESETS: dict[str, PolicyPreset] = _registry()
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
DEFAULT_PRESET = "fast"


def preset_get(name: str) -> PolicyPreset:
    return PRESETS[check_name("preset", name, PRESET_NAMES)]
