"""What a fusion rule may know besides the output matrix: only what the cloud legitimately has.

Each model's sensor type (from its upload), the validation error its robot reported with the upload
(the ``val_mae`` metric; ``None`` where none was reported) and, for the scenes being fused, each model's
out-of-distribution score from the feature statistics its upload carried (:mod:`fil.ood`; a
(models × scenes) matrix, NaN for a model that sent none). Never the audit labels: those only measure.
A reported error is the robot's word, not a measurement of the cloud's: rules that trust it must be read
beside the screening of uploads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class FusionContext:
    sensors: tuple[str, ...]  # one per model (row of the output matrix)
    val_mae: tuple[float | None, ...] | None = None  # reported by each upload, if it did
    ood: np.ndarray | None = None  # (models, scenes) scores of these scenes; NaN where a model sent no statistics

    @classmethod
    def of(cls, sensors: Sequence[str], val_mae: Sequence[float | None] | None = None) -> FusionContext:
        return cls(tuple(sensors), None if val_mae is None else tuple(val_mae))

    def check(self, models: int) -> None:
        if len(self.sensors) != models or (self.val_mae is not None and len(self.val_mae) != models):
            raise ValueError(f"the fusion context describes {len(self.sensors)} models but the matrix has {models}")
        if self.ood is not None and self.ood.shape[0] != models:
            raise ValueError(f"the fusion context scores {self.ood.shape[0]} models but the matrix has {models}")

    def with_scores(self, ood: np.ndarray | None) -> FusionContext:
        """The same context for one slice of scenes with their scores."""
        return replace(self, ood=None if ood is None else np.asarray(ood, dtype=np.float64))
