"""The report's figures: the paired differences (primary endpoints first) with both intervals, Table 1
and Table 2 as charts with 95% intervals, and Fig. 10's curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.tables import METHODS

COLOURS = {
    "expert": "#555555",
    "straight": "#bbbbbb",
    "local": "#d62728",
    "guide-median": "#1f77b4",
    "guide-mean": "#aec7e8",
    "fil-median": "#2ca02c",
    "fil-median-block": "#98df8a",
    "fil-mean": "#bcbd22",
    "guide-sensor_median": "#17becf",
    "guide-error_weighted": "#9edae5",
    "fil-median-all": "#006400",
    "fil-sensor_median": "#8c564b",
    "fil-error_weighted": "#c49c94",
    "fedavg": "#ff7f0e",
    "oracle": "#9467bd",
}


def _err(c: dict) -> float:
    return c["ci95"] if c.get("ci95") is not None else 0.0


def plot_table1(t1: dict, path: Path) -> None:
    sensors = list(t1)
    fig, axes = plt.subplots(1, len(sensors), figsize=(5 * len(sensors), 4.2), sharey=True, squeeze=False)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        methods = list(t1[sensor])
        vals = [t1[sensor][m]["error_rate_pct"]["mean"] or 0.0 for m in methods]
        errs = [_err(t1[sensor][m]["error_rate_pct"]) for m in methods]
        ax.bar(range(len(methods)), vals, yerr=errs, capsize=3, color=[COLOURS[m] for m in methods])
        ax.set_xticks(range(len(methods)), [METHODS[m] for m in methods], rotation=60, ha="right", fontsize=7)
        ax.set_title(f"{sensor}: error over all challenges, normal weather", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("failed challenges (%), mean ± 95% CI over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_table2(t2: dict, weathers: tuple[str, ...], path: Path) -> None:
    sensors = list(t2)
    fig, axes = plt.subplots(1, len(sensors), figsize=(5 * len(sensors), 4.0), sharey=True, squeeze=False)
    x = np.arange(len(weathers))
    for ax, sensor in zip(axes[0], sensors, strict=True):
        for m, row in t2[sensor].items():
            means = [row["weathers"][w]["mean"] or 0.0 for w in weathers]
            errs = [_err(row["weathers"][w]) for w in weathers]
            ax.errorbar(
                x,
                means,
                yerr=errs,
                label=METHODS[m],
                color=COLOURS[m],
                marker="o",
                capsize=2,
                lw=2.2 if m in ("local", "fil-median") else 1.0,
            )
        ax.set_xticks(x, weathers)
        ax.set_title(f"{sensor}: error rate by weather (held-out family)", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("failed challenges (%)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig10(curves: dict, path: Path) -> None:
    sensors = list(curves)
    fig, axes = plt.subplots(1, len(sensors), figsize=(5 * len(sensors), 3.8), squeeze=False)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        for m, c in curves[sensor].items():
            ax.plot(c["epoch"], c["mean"], label=f"{METHODS[m]} ({c['runs']} runs)", color=COLOURS[m], marker=".")
            ax.fill_between(c["epoch"], c["min"], c["max"], color=COLOURS[m], alpha=0.15)
        ax.set_title(f"{sensor}: validation error per epoch (robot's own data)", fontsize=9)
        ax.set_xlabel("epoch (0 = before training; FedAvg: rounds x local epochs)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("validation MAE (mean, band = min..max)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_differences(comparisons: list[dict], path: Path, title: str) -> None:
    """A forest plot: each comparison's paired difference with its bootstrap and paired-t intervals."""
    n = len(comparisons)
    fig, ax = plt.subplots(figsize=(12, 0.42 * n + 1.6), layout="constrained")
    y = np.arange(n)[::-1]
    for yi, c in zip(y, comparisons, strict=True):
        lo, hi = c["bootstrap_ci"]
        ax.plot(
            [lo, hi], [yi + 0.12] * 2, color="#1f77b4", lw=2.5, label="hierarchical bootstrap" if yi == y[0] else None
        )
        if c["t_ci"] is not None:
            lo, hi = c["t_ci"]
            ax.plot(
                [lo, hi], [yi - 0.12] * 2, color="#ff7f0e", lw=2.5, label="paired t over seeds" if yi == y[0] else None
            )
        ax.plot([c["diff_pp"]], [yi], "ko", ms=4)
    ax.axvline(0, color="#555555", lw=1)
    ax.set_xlim(-100, 100)  # a difference of two rates lies within ±100 points; wider intervals run off the edge
    ax.set_yticks(y, [f"{c['name']} ({c['verdict']})" for c in comparisons], fontsize=7)
    ax.set_xlabel("arm minus baseline, points of challenges failed (< 0: the arm fails fewer)")
    ax.set_title(title, fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=110)
    plt.close(fig)
