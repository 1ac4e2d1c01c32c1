"""Policy architecture presets, registered by name (one preset per module).

A preset fixes the convolutional blocks of ``features`` and the hidden layers of ``head``; the sensor only
changes the first convolution's input channels. ``fast`` is the default for 2-CPU machines; ``paper`` is
closer to the paper's VGG-16-like network and is meant for benchmarks and longer experiments; ``wide``
(twice ``fast``'s channels) and ``fine`` (``fast`` without its stride-2 stem) are the mid-size presets the
imitation study measures against ``fast`` on the validation family. ``fine96`` is ``fine`` on 96×96
frames, the study's question of input size; every other preset takes the product's 64×64 frames.

``PRESET_NAMES`` is every preset a model file may name (the decoder's set). ``CLOUD_PRESET_NAMES`` are those
whose input size is the product's frame size (``FRAME_SIZE``: the cameras' default, the robots' data, the
cloud's scene database); the cloud, the robot client and the demo offer only these.
"""

from __future__ import annotations

from fil.errors import check_name
from fil.presets.base import PolicyPreset
from fil.presets.fast import FAST
from fil.presets.fine import FINE
from fil.presets.fine96 import FINE96
from fil.presets.paper import PAPER
from fil.presets.wide import WIDE

__all__ = [
    "CLOUD_PRESET_NAMES",
    "DEFAULT_PRESET",
    "FRAME_SIZE",
    "PRESETS",
    "PRESET_NAMES",
    "PolicyPreset",
    "preset_get",
]


PRESETS: dict[str, PolicyPreset] = {p.name: p for p in (FAST, PAPER, WIDE, FINE, FINE96)}
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
FRAME_SIZE = 64  # height and width of the product's frames (sim.camera.CameraConfig's default)
CLOUD_PRESET_NAMES: tuple[str, ...] = tuple(n for n, p in PRESETS.items() if p.image_size == FRAME_SIZE)
DEFAULT_PRESET = "fast"


def preset_get(name: str) -> PolicyPreset:
    return PRESETS[check_name("preset", name, PRESET_NAMES)]
