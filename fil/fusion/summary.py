"""The fused labels' distribution and the models' spread, as the cloud's rounds and the experiment report
them (numpy only, so that the labelling itself can use it)."""

from __future__ import annotations

import numpy as np


def histogram(values: np.ndarray, lo: float, hi: float, bins: int) -> dict:
    counts, edges = np.histogram(values, bins=bins, range=(lo, hi))
    return {"counts": counts.tolist(), "edges": [round(float(e), 4) for e in edges]}


def label_summary(labels: np.ndarray, spread: np.ndarray) -> dict:
    """The fused labels' distribution and the models' spread (max - min) per scene."""
    return {
        "label": {
            "mean": float(labels.mean()),
            "std": float(labels.std()),
            "abs_mean": float(np.abs(labels).mean()),
            "histogram": histogram(labels, -1.0, 1.0, 21),
        },
        "spread": {
            "mean": float(spread.mean()),
            "p50": float(np.percentile(spread, 50)),
            "p95": float(np.percentile(spread, 95)),
            "max": float(spread.max()),
            "histogram": histogram(spread, 0.0, 2.0, 20),
        },
    }
