"""Knowledge fusion (formulas 3-4): rules that turn a (models × scenes) output matrix into labels.

Rules are pure numpy functions registered by name, one per module: ``median`` (the paper's choice: one
model's confident mistake cannot move it beyond the good models' range), ``mean`` and ``trimmed_mean``.
:mod:`fil.fusion.label` runs the private models over the cloud's scenes and applies a rule.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fil.errors import check_name
from fil.fusion.mean import fuse_mean
from fil.fusion.median import fuse_median
from fil.fusion.trimmed_mean import fuse_trimmed_mean

FusionRule = Callable[[np.ndarray], np.ndarray]

FUSION_RULES: dict[str, FusionRule] = {
    "median": fuse_median,
    "mean": fuse_mean,
    "trimmed_mean": fuse_trimmed_mean,
}
FUSION_RULE_NAMES: tuple[str, ...] = tuple(FUSION_RULES)


def fusion_rule_get(name: str) -> FusionRule:
    return FUSION_RULES[check_name("fusion rule", name, FUSION_RULE_NAMES)]
