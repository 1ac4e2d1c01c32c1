"""What a fusion rule may know besides the output matrix: only what the cloud legitimately has.

Each model's sensor type (from its upload) and the validation error its robot reported with the upload
(the ``val_mae`` metric; ``None`` where none was reported). Never the audit labels: those only measure.
A reported error is the robot's word, not a measurement of the cloud's: rules that trust it must be read
beside the screening of uploads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class FusionContext:
    sensors: tuple[str, ...]  # one per model (row of the output matrix)
    val_mae: tuple[float | None, ...] | None = None  # reported by each upload, if it did

    @classmethod
    def of(cls, sensors: Sequence[str], val_mae: Sequence[float | None] | None = None) -> FusionContext:
        return cls(tuple(sensors), None if val_mae is None else tuple(val_mae))

    def check(self, models: int) -> None:
        if len(self.sensors) != models or (self.val_mae is not None and len(self.val_mae) != models):
            raise ValueError(f"the fusion context describes {len(self.sensors)} models but the matrix has {models}")
