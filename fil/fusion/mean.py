"""``mean``: the plain average over models; one bad model moves it by (its error) / (number of models)."""

from __future__ import annotations

import numpy as np

from fil.fusion.matrix import check_outputs


def fuse_mean(outputs: np.ndarray) -> np.ndarray:
    return check_outputs(outputs).mean(axis=0)
