"""Numpy arrays to a safetensors file, safely.

``safetensors.numpy.save_file`` (0.8.0) writes an array's underlying buffer as it lies in memory, so a
non-contiguous view (``m[:, :2]``, a transpose, a strided slice) is saved with the wrong values and no
error (the torch writer refuses such a tensor instead). Every numpy file the project writes (dataset
shards, fused labels, study caches) goes through :func:`save_arrays`, which packs each array first.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file


def save_arrays(arrays: Mapping[str, np.ndarray], path: str | Path, metadata: dict[str, str] | None = None) -> None:
    """Write ``arrays`` to ``path`` as safetensors, each packed C-contiguous (a no-op for packed arrays)."""
    packed = {name: np.ascontiguousarray(a) for name, a in arrays.items()}
    save_file(packed, str(path), metadata=metadata)
