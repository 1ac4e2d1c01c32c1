"""Screening before fusion: the cloud never lets one model sink a round.

The decoder rightly accepts any valid file, so a valid model can still be broken: finite weights so
large that its outputs overflow to NaN, a diverged or untrained policy that steers the same way whatever
it sees. :func:`screen_models` runs every model over the round's scenes once and says, per model, whether
its outputs can be fused: all finite, within the policy's [-1, 1], and not constant. A model that fails
is left out with its reason; fusion goes on with the rest. (A model that is valid and merely wrong is the
fusion rule's business: that is what the median is for.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from fil.fusion.label import model_outputs
from fil.policy import PolicyNet

RANGE_TOLERANCE = 1e-5  # tanh gives [-1, 1]; float error aside, nothing beyond
MIN_STD = 1e-6  # steering that varies less than this over every scene ignores what it sees (an untrained
# policy still varies by about 1e-4; a saturated or zeroed head not at all)


@dataclass(frozen=True)
class ModelScreen:
    ok: bool
    reason: str | None  # None when ok; else a sentence for the model's owner and the operators
    scenes: int
    non_finite: int
    min: float
    max: float
    std: float

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


class OutputChecks:
    """The checks of :func:`screen_models`, accumulated batch by batch of (models, scenes) outputs."""

    def __init__(self, models: int) -> None:
        self.k, self.n = models, 0
        self.bad = np.zeros(models, dtype=np.int64)
        self.lo, self.hi = np.full(models, np.inf), np.full(models, -np.inf)
        self.s1, self.s2 = np.zeros(models), np.zeros(models)

    def add(self, out: np.ndarray) -> None:
        finite = np.isfinite(out)
        self.bad += (~finite).sum(axis=1)
        x = np.where(finite, out, 0.0)
        self.lo = np.minimum(self.lo, np.where(finite, out, np.inf).min(axis=1))
        self.hi = np.maximum(self.hi, np.where(finite, out, -np.inf).max(axis=1))
        self.s1 += x.sum(axis=1)
        self.s2 += (x * x).sum(axis=1)
        self.n += out.shape[1]

    def verdicts(self) -> list[ModelScreen]:
        n, out_list = self.n, []
        for i in range(self.k):
            bad, lo, hi = int(self.bad[i]), float(self.lo[i]), float(self.hi[i])
            good = n - bad
            mean = self.s1[i] / good if good else math.nan
            std = math.sqrt(max(self.s2[i] / good - mean * mean, 0.0)) if good else math.nan
            if n == 0:
                reason = "there were no scenes to check the model on"
            elif bad:
                reason = f"{bad} of its {n} outputs on the round's scenes are NaN or infinite"
            elif max(abs(lo), abs(hi)) > 1.0 + RANGE_TOLERANCE:
                reason = f"its outputs reach {max(abs(lo), abs(hi)):.3g}, beyond the policy's [-1, 1]"
            elif std < MIN_STD:
                reason = f"it steers {mean:+.3f} whatever it sees (its outputs vary by {std:.1e} over {n} scenes)"
            else:
                reason = None
            out_list.append(ModelScreen(reason is None, reason, n, bad, lo, hi, float(std)))
        return out_list


def screen_outputs(outputs: np.ndarray) -> list[ModelScreen]:
    """One verdict per row of a whole (models, scenes) output matrix held in memory."""
    checks = OutputChecks(outputs.shape[0])
    checks.add(np.asarray(outputs, dtype=np.float64))
    return checks.verdicts()


def screen_models(models: Sequence[PolicyNet], scene_batches: Iterable[dict[str, np.ndarray]]) -> list[ModelScreen]:
    """One verdict per model, in the order given, from its outputs on every scene of the batches."""
    checks = OutputChecks(len(models))
    for out in model_outputs(models, scene_batches):
        checks.add(out)
    return checks.verdicts()
