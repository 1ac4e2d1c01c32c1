"""The semantic classes of the segmentation sensor.

Every body in a world is registered with one of these classes; the camera maps PyBullet's body-id mask
through that table. Networks receive the class ids one-hot (``K = NUM_CLASSES`` channels), so this table
is the one place that fixes K. Background covers the ground beside the road and the sky.
"""

from __future__ import annotations

import numpy as np

CLASS_NAMES: tuple[str, ...] = (
    "background",
    "road",
    "lane_marking",
    "curb",
    "obstacle",
    "vehicle",
    "pedestrian",
    "building",
    "vegetation",
)
NUM_CLASSES = len(CLASS_NAMES)
CLASS_ID: dict[str, int] = {name: i for i, name in enumerate(CLASS_NAMES)}

# Colours for looking at segmentation maps (not used by networks).
CLASS_COLOURS = np.array(
    [
        (20, 20, 20),  # background
        (128, 64, 128),  # road
        (255, 255, 255),  # lane marking
        (244, 35, 232),  # curb
        (250, 170, 30),  # obstacle
        (0, 0, 142),  # vehicle
        (220, 20, 60),  # pedestrian
        (70, 70, 70),  # building
        (107, 142, 35),  # vegetation
    ],
    dtype=np.uint8,
)


def colourise(seg: np.ndarray) -> np.ndarray:
    """Class-id map (H×W) to an RGB picture (H×W×3 uint8)."""
    return CLASS_COLOURS[np.clip(seg, 0, NUM_CLASSES - 1)]


def one_hot(seg: np.ndarray) -> np.ndarray:
    """Class-id map (H×W) to a K×H×W float32 one-hot array."""
    out = np.zeros((NUM_CLASSES, *seg.shape), dtype=np.float32)
    np.put_along_axis(out, seg[None].astype(np.int64), 1.0, axis=0)
    return out
