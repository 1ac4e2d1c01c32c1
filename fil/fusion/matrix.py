"""The input every fusion rule takes: a (models × scenes) matrix of steering outputs."""

from __future__ import annotations

import numpy as np


def check_outputs(outputs: np.ndarray) -> np.ndarray:
    """Validate a (models × scenes) matrix: two dimensions, at least one model, finite values."""
    outputs = np.asarray(outputs, dtype=np.float64)
    if outputs.ndim != 2 or outputs.shape[0] < 1:
        raise ValueError(f"fusion needs a (models × scenes) matrix with at least one model; got shape {outputs.shape}")
    if not np.isfinite(outputs).all():
        raise ValueError("fusion outputs contain NaN or infinite values")
    return outputs
