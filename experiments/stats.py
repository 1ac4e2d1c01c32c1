"""Means with 95% confidence intervals over seeds (Student's t, from scipy), and pooled challenge counts."""

from __future__ import annotations

import math
from collections.abc import Sequence

from scipy import stats


def t_critical(df: int) -> float:
    """Two-sided 95% critical value of Student's t with ``df`` degrees of freedom."""
    if df < 1:
        raise ValueError("a confidence interval needs at least two values")
    return float(stats.t.ppf(0.975, df))


def mean_ci(values: Sequence[float]) -> dict:
    """Mean and half-width of its 95% interval over ``values`` (NaNs are left out)."""
    xs = [float(v) for v in values if v is not None and not math.isnan(v)]
    n = len(xs)
    if n == 0:
        return {"mean": None, "ci95": None, "n": 0}
    mean = sum(xs) / n
    if n == 1:
        return {"mean": mean, "ci95": None, "n": 1}
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    return {"mean": mean, "ci95": t_critical(n - 1) * sd / math.sqrt(n), "n": n}


def fmt_ci(stat: dict, digits: int = 1) -> str:
    if stat.get("mean") is None:
        return "n/a"
    if stat.get("ci95") is None:
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['ci95']:.{digits}f}"


def finite_json(v: object) -> object:
    """NaN and infinities as null (JSON has neither): e.g. the spread over seeds of one seed."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: finite_json(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [finite_json(x) for x in v]
    return v
