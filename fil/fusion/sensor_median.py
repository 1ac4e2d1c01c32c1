"""``sensor_median``: the median within each sensor type, then the median across the sensor types.

With the paper's median over all models, a sensor type with more robots has more votes; here every
sensor type has one. Different sensors fail in different ways (depth is blind to paint, RGB to shape in
the dark), so a mistake shared by one sensor's models cannot outvote the others. With one model per
sensor it is the paper's median.
"""

from __future__ import annotations

import numpy as np

from fil.fusion.context import FusionContext
from fil.fusion.matrix import check_outputs


def fuse_sensor_median(outputs: np.ndarray, ctx: FusionContext | None = None) -> np.ndarray:
    outputs = check_outputs(outputs)
    if ctx is None:
        raise ValueError("sensor_median needs each model's sensor (a fusion context)")
    ctx.check(len(outputs))
    sensors = sorted(set(ctx.sensors))
    per_sensor = np.stack(
        [np.median(outputs[[i for i, s in enumerate(ctx.sensors) if s == t]], axis=0) for t in sensors]
    )
    return np.median(per_sensor, axis=0)
