"""The preset type, apart from the registry so that each preset module can import it without a cycle."""

from __future__ import annotations

from dataclasses import dataclass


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
