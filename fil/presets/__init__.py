"""Policy architecture presets, registered by name (one preset per module).

A preset fixes the convolutional blocks of ``features`` and the hidden layers of ``head``; the sensor only
changes the first convolution's input channels. ``fast`` is the default for 2-CPU machines; ``paper`` is
closer to the paper's VGG-16-like network and is meant for benchmarks and longer experiments; ``wide``
(twice ``fast``'s channels) and ``fine`` (``fast`` without its stride-2 stem) are the mid-size presets the
imitation study measures against ``fast`` on the validation family.
"""

from __future__ import annotations

from fil.errors import check_name
from fil.presets.base import PolicyPreset
from fil.presets.fast import FAST
from fil.presets.fine import FINE
from fil.presets.paper import PAPER
from fil.presets.wide import WIDE

__all__ = ["DEFAULT_PRESET", "PRESETS", "PRESET_NAMES", "PolicyPreset", "preset_get"]


PRESETS: dict[str, PolicyPreset] = {p.name: p for p in (FAST, PAPER, WIDE, FINE)}
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
DEFAULT_PRESET = "fast"


def preset_get(name: str) -> PolicyPreset:
    return PRESETS[check_name("preset", name, PRESET_NAMES)]
