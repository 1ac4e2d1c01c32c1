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


def screen_models(models: Sequence[PolicyNet], scene_batches: Iterable[dict[str, np.ndarray]]) -> list[ModelScreen]:
    """One verdict per model, in the order given, from its outputs on every scene of the batches."""
    k = len(models)
    n, bad = 0, np.zeros(k, dtype=np.int64)
    lo, hi = np.full(k, np.inf), np.full(k, -np.inf)
    s1, s2 = np.zeros(k), np.zeros(k)
    for out in model_outputs(models, scene_batches):
        finite = np.isfinite(out)
        bad += (~finite).sum(axis=1)
        x = np.where(finite, out, 0.0)
        lo = np.minimum(lo, np.where(finite, out, np.inf).min(axis=1))
        hi = np.maximum(hi, np.where(finite, out, -np.inf).max(axis=1))
        s1 += x.sum(axis=1)
        s2 += (x * x).sum(axis=1)
        n += out.shape[1]
    out_list = []
    for i in range(k):
        good = n - int(bad[i])
        mean = s1[i] / good if good else math.nan
        std = math.sqrt(max(s2[i] / good - mean * mean, 0.0)) if good else math.nan
        if n == 0:
            reason = "there were no scenes to check the model on"
        elif bad[i]:
            reason = f"{int(bad[i])} of its {n} outputs on the round's scenes are NaN or infinite"
        elif max(abs(lo[i]), abs(hi[i])) > 1.0 + RANGE_TOLERANCE:
            reason = f"its outputs reach {max(abs(lo[i]), abs(hi[i])):.3g}, beyond the policy's [-1, 1]"
        elif std < MIN_STD:
            reason = f"it steers {mean:+.3f} whatever it sees (its outputs vary by {std:.1e} over {n} scenes)"
        else:
            reason = None
        out_list.append(ModelScreen(reason is None, reason, n, int(bad[i]), float(lo[i]), float(hi[i]), float(std)))
    return out_list
