"""``trimmed_mean``: drop the ``proportion`` lowest and highest outputs per scene, average the rest.

``k = floor(proportion × models)`` values are dropped at each end, but at least one value always stays
(so with three models and the default proportion 0.25 nothing is dropped below four models; use 1/3 to
drop one at each end of three, which equals the median).
"""

from __future__ import annotations

import numpy as np

from fil.fusion.matrix import check_outputs

DEFAULT_PROPORTION = 0.25


def fuse_trimmed_mean(outputs: np.ndarray, proportion: float = DEFAULT_PROPORTION) -> np.ndarray:
    if not 0.0 <= proportion < 0.5:
        raise ValueError(f"proportion must lie in [0, 0.5); got {proportion}")
    outputs = np.sort(check_outputs(outputs), axis=0)
    m = outputs.shape[0]
    k = min(int(np.floor(proportion * m + 1e-9)), (m - 1) // 2)
    return outputs[k : m - k].mean(axis=0)
