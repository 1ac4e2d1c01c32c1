"""``ood_weighted``: a weighted median per scene, each model weighted by how familiar the scene is to it.

Each model's out-of-distribution score on each scene (:mod:`fil.ood`: a diagonal Mahalanobis distance of
its features from the statistics of its own training frames, in units of its typical held-out scene)
sets its weight there: ``min(1, 1 / score) ** POWER``. A model on a scene as typical as its own (score
at most 1) keeps full weight; one far outside its experience (score 10) counts ``10 ** -POWER`` as much.
So where the models that know a kind of scene are a minority (the two robots of one family among six),
the median is theirs on those scenes and everyone's on the rest. A model that sent no statistics gets, on
each scene, the median of the others' weights there (all equal when none sent any: the paper's median).
The scores come from the cloud's own pass over its scenes with the statistics the uploads carried; the
audit labels never enter.

``ood_error_weighted`` multiplies these weights by ``error_weighted``'s (the inverse square of each
upload's reported validation error): how good a model is at home, times how much this scene is home.
"""

from __future__ import annotations

import numpy as np

from fil.fusion.context import FusionContext
from fil.fusion.error_weighted import error_weights
from fil.fusion.matrix import check_outputs

# chosen by label quality on the audit scenes of the full run's seeds 3-4 (fil-experiment ood, reports/ood:
# 0.5 of 0.5, 1, 2, 4; the weaker the scores' say the better, down to 0.5, while 0 is error_weighted, worse)
POWER = 0.5


def ood_weights(scores: np.ndarray | None, shape: tuple[int, int], power: float = POWER) -> np.ndarray:
    """(models, scenes) weights, each column summing to 1, from the scores (NaN: no statistics)."""
    if scores is None:
        return np.full(shape, 1.0 / shape[0])
    scores = np.asarray(scores, dtype=np.float64)
    if scores.shape != shape:
        raise ValueError(f"the scores' shape {scores.shape} is not the outputs' {shape}")
    known = np.isfinite(scores) & (scores >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(known, np.minimum(1.0, 1.0 / np.maximum(scores, 1e-300)) ** power, np.nan)
    fill = np.nanmedian(np.where(known.any(axis=0), w, 1.0), axis=0) if known.any() else np.ones(shape[1])
    w = np.where(known, w, fill)
    w = np.maximum(w, 1e-300)  # an underflowed weight still orders ties; never a column of zeros
    return w / w.sum(axis=0)


def weighted_median_columns(outputs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-scene weighted median with per-scene weights (each column of ``weights`` sums to 1); on an
    exact half, the mean of the two values either side that carry weight, as the plain median does."""
    order = np.argsort(outputs, axis=0, kind="stable")
    values = np.take_along_axis(outputs, order, axis=0)
    cw = np.cumsum(np.take_along_axis(weights, order, axis=0), axis=0)
    eps = 1e-9
    lower = np.argmax(cw >= 0.5 - eps, axis=0)
    cols = np.arange(outputs.shape[1])
    on_half = np.abs(cw[lower, cols] - 0.5) < eps
    upper = np.argmax(cw > 0.5 + eps, axis=0)  # the next value that carries weight (not merely the next one)
    return np.where(on_half, 0.5 * (values[lower, cols] + values[upper, cols]), values[lower, cols])


def fuse_ood_weighted(outputs: np.ndarray, ctx: FusionContext | None = None, power: float = POWER) -> np.ndarray:
    outputs = check_outputs(outputs)
    if ctx is not None:
        ctx.check(len(outputs))
    scores = None if ctx is None else ctx.ood
    return weighted_median_columns(outputs, ood_weights(scores, outputs.shape, power))


def fuse_ood_error_weighted(outputs: np.ndarray, ctx: FusionContext | None = None, power: float = POWER) -> np.ndarray:
    outputs = check_outputs(outputs)
    if ctx is not None:
        ctx.check(len(outputs))
    w = ood_weights(None if ctx is None else ctx.ood, outputs.shape, power)
    w = w * error_weights(None if ctx is None else ctx.val_mae, len(outputs))[:, None]
    return weighted_median_columns(outputs, w / w.sum(axis=0))
