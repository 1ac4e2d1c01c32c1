"""Knowledge fusion (formulas 3-4): rules that turn a (models × scenes) output matrix into labels.

Rules are pure numpy functions registered by name, one per module: ``median`` (the paper's choice: one
model's confident mistake cannot move it beyond the good models' range), ``mean`` and ``trimmed_mean``;
and competence-aware extensions that also read a :class:`~fil.fusion.context.FusionContext` (what the
cloud knows of each upload): ``sensor_median`` (one vote per sensor type), ``error_weighted`` (a median
weighted by each upload's reported validation error), ``ood_weighted`` (a median weighted, scene by scene,
by how familiar the scene is to each model, from the feature statistics its upload carried: :mod:`fil.ood`)
and ``ood_error_weighted`` (both weights at once). :mod:`fil.fusion.label` runs the private models over
the cloud's scenes and applies a rule.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fil.errors import check_name
from fil.fusion.context import FusionContext
from fil.fusion.error_weighted import fuse_error_weighted
from fil.fusion.mean import fuse_mean
from fil.fusion.median import fuse_median
from fil.fusion.ood_weighted import fuse_ood_error_weighted, fuse_ood_weighted
from fil.fusion.sensor_median import fuse_sensor_median
from fil.fusion.trimmed_mean import fuse_trimmed_mean

FusionRule = Callable[[np.ndarray, FusionContext | None], np.ndarray]


def _matrix_only(fn: Callable[[np.ndarray], np.ndarray]) -> FusionRule:
    def rule(outputs: np.ndarray, ctx: FusionContext | None = None) -> np.ndarray:
        return fn(outputs)

    rule.__name__ = fn.__name__
    return rule


FUSION_RULES: dict[str, FusionRule] = {
    "median": _matrix_only(fuse_median),
    "mean": _matrix_only(fuse_mean),
    "trimmed_mean": _matrix_only(fuse_trimmed_mean),
    "sensor_median": fuse_sensor_median,
    "error_weighted": fuse_error_weighted,
    "ood_weighted": fuse_ood_weighted,
    "ood_error_weighted": fuse_ood_error_weighted,
}
SCORED_RULES = frozenset({"ood_weighted", "ood_error_weighted"})  # they read each model's scores (fil.ood)
FUSION_RULE_NAMES: tuple[str, ...] = tuple(FUSION_RULES)


def fusion_rule_get(name: str) -> FusionRule:
    """The rule of that name; call it as ``rule(outputs, ctx)`` (``ctx`` may be None for matrix-only rules)."""
    return FUSION_RULES[check_name("fusion rule", name, FUSION_RULE_NAMES)]
