"""The three sensors a robot can carry, as views of one :class:`sim.camera.Frame`."""

from __future__ import annotations

import numpy as np

from fil import names
from sim.camera import Frame
from sim.errors import check_name

SENSORS: tuple[str, ...] = names.SENSORS


def sensor_check(name: str) -> str:
    return check_name("sensor", name, SENSORS)


def observe(frame: Frame, sensor: str) -> np.ndarray:
    """The raw array a sensor delivers: RGB (H, W, 3) uint8, depth (H, W) float32 in [0, 1],
    segmentation (H, W) uint8 class ids (networks one-hot it; see ``sim.classes.one_hot``)."""
    sensor_check(sensor)
    if sensor == "rgb":
        return frame.rgb
    if sensor == "depth":
        return frame.depth
    return frame.segmentation
