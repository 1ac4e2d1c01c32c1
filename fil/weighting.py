"""Sample weights for behavioural cloning: make the rare, decisive frames count.

Most demonstration frames steer almost straight; the frames that decide a challenge (a swerve around an
obstacle, the apex of a tight turn) steer hard and are few. An unweighted MSE lets a policy that keeps
straight everywhere look good on average. ``steer`` weights each frame by the inverse frequency of its
steering magnitude in the training set (``|y|`` in ``bins`` equal bins over [0, 1]), raised to ``power``
(0.5: the square root, a common compromise between no weighting and full re-balancing) and capped at
``cap`` times the mean, then normalised so that the weights average 1 over the training frames: the
weighted loss has the scale of the plain MSE, so learning rates and L2 keep their meaning.

The weights are a function of the label alone, so they are computed from the training targets once and
applied to each batch by table look-up; the validation error stays unweighted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

WEIGHTINGS = ("none", "steer")


@dataclass(frozen=True)
class SteeringWeights:
    """A look-up table from steering-magnitude bin to weight."""

    table: torch.Tensor  # (bins,) float32

    @property
    def bins(self) -> int:
        return len(self.table)

    def __call__(self, y: torch.Tensor) -> torch.Tensor:
        return self.table[_bin(y, self.bins)]


def _bin(y: torch.Tensor, bins: int) -> torch.Tensor:
    """The magnitude bin of each target (one function for the table and the look-up, so they agree)."""
    return (y.float().abs() * bins).long().clamp_(0, bins - 1)


def steering_weights(
    targets: np.ndarray, scheme: str = "steer", bins: int = 10, power: float = 0.5, cap: float = 10.0
) -> SteeringWeights | None:
    """The weights of ``scheme`` for a training set with these targets (None for ``none``)."""
    if scheme not in WEIGHTINGS:
        raise ValueError(f"unknown weighting {scheme!r}; valid: {', '.join(WEIGHTINGS)}")
    if scheme == "none":
        return None
    if bins < 1 or power < 0 or cap < 1:
        raise ValueError("need bins >= 1, power >= 0 and cap >= 1")
    y = np.asarray(targets, dtype=np.float32).reshape(-1)
    if not len(y) or not np.isfinite(y).all():
        raise ValueError("the targets must be finite and not empty")
    idx = _bin(torch.from_numpy(y), bins).numpy()
    counts = np.bincount(idx, minlength=bins).astype(np.float64)
    freq = counts / counts.sum()
    raw = np.where(counts > 0, np.power(np.maximum(freq, 1e-12), -power), 0.0)
    for _ in range(3):  # normalise, cap, renormalise: a capped bin pulls the mean down a little
        mean = float((raw[idx]).mean())
        raw = np.minimum(raw / mean, cap)
    raw = raw / float(raw[idx].mean())
    raw[counts == 0] = 1.0  # a magnitude the training set lacks (only other data can have one) weighs 1
    return SteeringWeights(torch.tensor(raw, dtype=torch.float32))
