"""Policy architecture presets, registered by name (one preset per module).

A preset fixes the convolutional blocks of ``features`` and the hidden layers of ``head``; the sensor only
changes the first convolution's input channels. ``fast`` is the default for 2-CPU machines; ``paper`` is
closer to the paper's VGG-16-like network and is meant for benchmarks and longer experiments; ``wide``
(twice ``fast``'s channels) and ``fine`` (``fast`` without its stride-2 stem) are the mid-size presets the
imitation study measures against ``fast`` on the validation family. ``fine96`` is ``fine`` on 96×96
frames, the study's question of input size; every other preset takes the product's 64×64 frames.

``PRESET_NAMES`` is every preset a model file may name (the decoder's set). ``FRAME_SIZE`` is the cameras'
default; a sensor's frames may take another size (``frame_sizes``: e.g. rgb at 96 for ``fine96``), and then
the robots of that sensor collect, and the cloud's scenes of that sensor are captured, at that size. A
preset fits a sensor when its input size is that sensor's frame size (``presets_of_size``).
"""

from __future__ import annotations

from collections.abc import Mapping

from fil.errors import check_name
from fil.names import SENSORS as SENSOR_NAMES
from fil.presets.base import PolicyPreset
from fil.presets.fast import FAST
from fil.presets.fine import FINE
from fil.presets.fine96 import FINE96
from fil.presets.paper import PAPER
from fil.presets.wide import WIDE

__all__ = [
    "DEFAULT_PRESET",
    "FRAME_SIZE",
    "PRESETS",
    "PRESET_NAMES",
    "PolicyPreset",
    "frame_sizes",
    "preset_get",
    "presets_of_size",
]


PRESETS: dict[str, PolicyPreset] = {p.name: p for p in (FAST, PAPER, WIDE, FINE, FINE96)}
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
FRAME_SIZE = 64  # height and width of the product's frames (sim.camera.CameraConfig's default)
DEFAULT_PRESET = "fast"


def preset_get(name: str) -> PolicyPreset:
    return PRESETS[check_name("preset", name, PRESET_NAMES)]


def presets_of_size(size: int) -> tuple[str, ...]:
    """The presets whose input is ``size`` x ``size`` frames."""
    return tuple(n for n, p in PRESETS.items() if p.image_size == size)


def frame_sizes(overrides: Mapping[str, object] | None = None) -> dict[str, int]:
    """Every sensor's square frame size: ``FRAME_SIZE`` unless ``overrides`` (sensor -> pixels, numbers or
    their text, as a setting gives them) names another. A ValueError names an unknown sensor, or a size that
    is not a whole number or that no preset takes."""
    out = dict.fromkeys(SENSOR_NAMES, FRAME_SIZE)
    for sensor, raw in (overrides or {}).items():
        check_name("sensor", sensor, SENSOR_NAMES)
        try:
            size = int(str(raw).strip())
        except ValueError:
            raise ValueError(f"{sensor}'s frame size must be a whole number of pixels; got {raw!r}") from None
        if not presets_of_size(size):
            sizes = sorted({p.image_size for p in PRESETS.values()})
            raise ValueError(
                f"{sensor}'s frame size {size} is no preset's input size (they take {', '.join(map(str, sizes))})"
            )
        out[sensor] = size
    return out
