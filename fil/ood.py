"""How far a scene lies from what a model was trained on: feature statistics an upload carries.

A robot summarises the features its policy computes on its own training frames: per unit of one layer,
the mean and the variance (a diagonal Gaussian), and a threshold, the median of the distance below on
frames it held out (whole episodes). These are a few hundred numbers about the policy's representation, never a
frame: the robot still sends no data. The cloud scores every scene for every model that sent them,

    d(x) = mean_k (f_k(x) - mu_k)² / (var_k + eps),    score(x) = d(x) / threshold,

a diagonal Mahalanobis distance (Lee et al., 2018, with the covariance's diagonal) in units of the
model's own typical held-out scene: 1 for a typical scene of its own kind, well above on scenes it has
never seen the like of. Calibrated so, the scores of models of different sensors and layers compare.
:mod:`fil.fusion.ood_weighted` weights the fusion by it.

Layers (``LAYERS``): ``pooled`` (the default), the last convolutional block averaged over the image (64
channels in ``fast``), the visual features before the head; and ``penultimate``, the head's last hidden
layer after its ReLU (32 units in ``fast``), what the steering output is a linear read-out of. Measured
on the audit scenes (``fil-experiment ood``, reports/ood, four seeds), ``pooled`` tells a robot's home
family from the others (AUROC 0.71-0.91) and depth's bad weather from its normal (0.92-0.95);
``penultimate``, trained to keep little but the steering, does not (0.32-0.70).

:class:`FeatureStats` travels as JSON (``to_json`` / ``from_json``); ``from_json`` is strict: the exact
keys, a known layer, the width that layer has in the model, finite numbers, variances and threshold above
zero, so that nothing malformed reaches a round.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import torch

from fil.dataset import DatasetView
from fil.policy import PolicyNet
from fil.sensors import preprocess

FORMAT = "fil-feature-stats/1"
QUANTILE = 0.5  # the held-out quantile of the distance that becomes the threshold (score 1)
HELD_OUT = 0.2  # share of the frames (whole episodes) held out to set the threshold
MAX_FRAMES = 8000  # frames that enter the statistics at most (a spread sample of the robot's data)
MAX_UNITS = 1024  # the widest layer of any preset has 256 units; the cloud also checks the model's width
_EPS_REL = 1e-3  # variance floor relative to the mean variance (dead ReLU units have none)


def _penultimate(model: PolicyNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    z = model.head[:-2](model.features(x))
    return model.head[-2:](z).squeeze(-1), z


def _pooled(model: PolicyNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    h = model.features(x)
    return model.head(h).squeeze(-1), h.mean(dim=(2, 3))


LAYERS: dict[str, Callable[[PolicyNet, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]] = {
    "penultimate": _penultimate,
    "pooled": _pooled,
}
DEFAULT_LAYER = "pooled"


def layer_width(model: PolicyNet, layer: str) -> int:
    if layer == "penultimate":
        return model.preset.head[-1] if model.preset.head else model.preset.feature_size
    if layer == "pooled":
        return model.preset.blocks[-1][-1]
    raise ValueError(f"unknown feature layer {layer!r}; valid names are: {', '.join(LAYERS)}")


def outputs_and_features(model: PolicyNet, x: torch.Tensor, layer: str) -> tuple[torch.Tensor, torch.Tensor]:
    """The model's steering for a preprocessed batch and, from the same pass, the features of ``layer``."""
    if layer not in LAYERS:
        raise ValueError(f"unknown feature layer {layer!r}; valid names are: {', '.join(LAYERS)}")
    return LAYERS[layer](model, x)


class FeatureStatsError(ValueError):
    """Feature statistics that do not fit the model or are malformed; the message names the problem."""


@dataclass(frozen=True)
class FeatureStats:
    layer: str
    mean: np.ndarray  # (width,) float64
    var: np.ndarray  # (width,) float64, > 0
    threshold: float  # the held-out QUANTILE of d (its median): score 1
    frames: int  # how many frames the mean and variance came from

    @property
    def width(self) -> int:
        return len(self.mean)

    def distance(self, features: np.ndarray) -> np.ndarray:
        """d for each row of (N, width) features."""
        eps = _EPS_REL * float(self.var.mean()) + 1e-12
        return np.mean((np.asarray(features, np.float64) - self.mean) ** 2 / (self.var + eps), axis=1)

    def score(self, features: np.ndarray) -> np.ndarray:
        """d / threshold for each row: 1 for a typical scene of the model's own kind."""
        return self.distance(features) / self.threshold

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "layer": self.layer,
            "mean": [float(v) for v in self.mean],
            "var": [float(v) for v in self.var],
            "threshold": float(self.threshold),
            "frames": int(self.frames),
        }

    @classmethod
    def from_json(cls, obj: object, model: PolicyNet | None = None) -> FeatureStats:
        """Checked statistics, or :class:`FeatureStatsError` naming what is wrong. With ``model``, the
        width must be that of the layer in that model."""
        keys = {"format", "layer", "mean", "var", "threshold", "frames"}
        if not isinstance(obj, dict):
            raise FeatureStatsError(f"feature statistics must be a JSON object; got {type(obj).__name__}")
        if set(obj) != keys:
            extra, missing = sorted(set(obj) - keys), sorted(keys - set(obj))
            parts = ([f"unknown keys {extra}"] if extra else []) + ([f"no {missing}"] if missing else [])
            raise FeatureStatsError("feature statistics have " + "; ".join(parts))
        if obj["format"] != FORMAT:
            raise FeatureStatsError(f"feature statistics format {obj['format']!r}; expected {FORMAT!r}")
        layer = obj["layer"]
        if layer not in LAYERS:
            raise FeatureStatsError(f"unknown feature layer {layer!r}; valid names are: {', '.join(LAYERS)}")
        mean, var = _vector(obj["mean"], "mean"), _vector(obj["var"], "var")
        if len(mean) != len(var):
            raise FeatureStatsError(f"mean has {len(mean)} values but var has {len(var)}")
        if model is not None and len(mean) != layer_width(model, layer):
            raise FeatureStatsError(
                f"the {layer} layer of a {model.sensor}/{model.preset.name} policy has "
                f"{layer_width(model, layer)} units; the statistics have {len(mean)}"
            )
        if not (var >= 0).all() or not var.sum() > 0:
            raise FeatureStatsError("var must be non-negative and not all zero")
        threshold, frames = obj["threshold"], obj["frames"]
        if not _number(threshold) or not math.isfinite(threshold) or threshold <= 0:
            raise FeatureStatsError(f"threshold must be a finite number above 0; got {threshold!r}")
        if not isinstance(frames, int) or isinstance(frames, bool) or frames < 2:
            raise FeatureStatsError(f"frames must be an integer of at least 2; got {frames!r}")
        return cls(layer, mean, var, float(threshold), frames)


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _vector(values: object, name: str) -> np.ndarray:
    if not isinstance(values, list) or not values or len(values) > MAX_UNITS:
        raise FeatureStatsError(f"{name} must be a list of 1 to {MAX_UNITS} numbers")
    if not all(_number(v) and math.isfinite(v) for v in values):
        raise FeatureStatsError(f"{name} must hold finite numbers only")
    return np.asarray(values, dtype=np.float64)


@torch.no_grad()
def features_of(model: PolicyNet, batches: Iterable[dict[str, np.ndarray]], layer: str) -> np.ndarray:
    """(N, width) features of ``layer`` for every frame of the batches (the model's own sensor view)."""
    was = model.training
    model.eval()
    parts = []
    try:
        for b in batches:
            x = preprocess(model.sensor, b[model.sensor], model.num_classes)
            parts.append(outputs_and_features(model, x, layer)[1].double().numpy())
    finally:
        model.train(was)
    return np.concatenate(parts) if parts else np.zeros((0, layer_width(model, layer)))


def feature_stats_fit(train: np.ndarray, held_out: np.ndarray, layer: str) -> FeatureStats:
    """Statistics from (N, width) features of training frames, the threshold from held-out frames."""
    if len(train) < 2 or len(held_out) < 1:
        raise ValueError(
            f"feature statistics need at least 2 training and 1 held-out frame; got {len(train)}, {len(held_out)}"
        )
    mean, var = train.mean(axis=0), train.var(axis=0)
    if not var.sum() > 0:
        raise ValueError(f"every unit of the {layer} layer is constant on these frames: no statistics to fit")
    partial = FeatureStats(layer, mean, var, 1.0, len(train))
    threshold = float(np.quantile(partial.distance(held_out), QUANTILE))
    return FeatureStats(layer, mean, var, max(threshold, 1e-9), len(train))


def feature_stats_compute(
    model: PolicyNet, dataset, layer: str = DEFAULT_LAYER, seed: int = 0, batch_size: int = 256
) -> FeatureStats:
    """A robot's statistics from its own dataset (a :class:`fil.dataset.ShardDataset` with its sensor):
    whole episodes held out for the threshold (frames, if it has one episode only), at most ``MAX_FRAMES``
    frames spread over the data."""
    train, val = dataset.split(HELD_OUT, seed=seed)
    rng = np.random.default_rng([seed, 7919])
    if not len(val):  # one episode only: hold out frames instead (they resemble the training ones more)
        rows = rng.permutation(len(dataset))
        cut = max(1, round(HELD_OUT * len(rows)))
        train, val = DatasetView(dataset, rows[cut:]), DatasetView(dataset, rows[:cut])
    views = []
    for view, share in ((train, 1 - HELD_OUT), (val, HELD_OUT)):
        cap = max(1, int(MAX_FRAMES * share))
        rows = view.rows if len(view) <= cap else np.sort(rng.choice(view.rows, cap, replace=False))
        views.append(DatasetView(dataset, rows))
    tr, va = (features_of(model, v.batches(batch_size), layer) for v in views)
    return feature_stats_fit(tr, va, layer)
