"""``error_weighted``: a weighted median, each model weighted by the inverse square of the validation error
its robot reported (a competent model counts more than one that barely beats predicting the mean).

Weights are ``1 / max(val_mae, floor)²``, the floor keeping one tiny reported error from taking over. A
model that reported no error gets the median of the others' weights (all equal when none reported, which
is the paper's median). The weighted median is the value where the cumulative weight first reaches half;
where it lands exactly on half, the mean of the two values either side (as the plain median does).
"""

from __future__ import annotations

import numpy as np

from fil.fusion.context import FusionContext
from fil.fusion.matrix import check_outputs

ERROR_FLOOR = 0.01  # steering MAE; below this a reported error earns no more weight


def error_weights(val_mae: tuple[float | None, ...] | None, models: int, floor: float = ERROR_FLOOR) -> np.ndarray:
    """Normalised weights (summing to 1) from reported errors."""
    if val_mae is None:
        return np.full(models, 1.0 / models)
    known = [float(v) for v in val_mae if v is not None and np.isfinite(v) and v >= 0]
    fill = float(np.median([1.0 / max(v, floor) ** 2 for v in known])) if known else 1.0
    w = np.array(
        [1.0 / max(float(v), floor) ** 2 if v is not None and np.isfinite(v) and v >= 0 else fill for v in val_mae]
    )
    return w / w.sum()


def weighted_median(outputs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-scene weighted median of a (models × scenes) matrix; ``weights`` sum to 1."""
    order = np.argsort(outputs, axis=0, kind="stable")
    values = np.take_along_axis(outputs, order, axis=0)
    cw = np.cumsum(weights[order], axis=0)
    eps = 1e-9
    lower = np.argmax(cw >= 0.5 - eps, axis=0)
    cols = np.arange(outputs.shape[1])
    on_half = np.abs(cw[lower, cols] - 0.5) < eps
    upper = np.minimum(lower + 1, len(outputs) - 1)
    return np.where(on_half, 0.5 * (values[lower, cols] + values[upper, cols]), values[lower, cols])


def fuse_error_weighted(outputs: np.ndarray, ctx: FusionContext | None = None) -> np.ndarray:
    outputs = check_outputs(outputs)
    if ctx is not None:
        ctx.check(len(outputs))
    return weighted_median(outputs, error_weights(None if ctx is None else ctx.val_mae, len(outputs)))
