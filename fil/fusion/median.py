"""``median`` (formula 4, Me_n = median_i l_in): with an even number of models, the mean of the middle two."""

from __future__ import annotations

import numpy as np

from fil.fusion.matrix import check_outputs


def fuse_median(outputs: np.ndarray) -> np.ndarray:
    """Per-scene median over models of a (models × scenes) matrix."""
    return np.median(check_outputs(outputs), axis=0)
