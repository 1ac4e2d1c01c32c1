"""Server-side plots of a fusion round for the admin (matplotlib, Agg, PNG as data URIs).

They are drawn from the round's stored statistics and the guides' histories: no page loads a tensor.
"""

from __future__ import annotations

import base64
import io
import itertools

COLOURS = {"rgb": "#d62728", "depth": "#1f77b4", "segmentation": "#2ca02c"}


def _subplots(figsize: tuple[float, float]):
    """A figure and its axes, without pyplot's global state (matplotlib's advice for web servers: each
    request draws its own Figure), imported on the first plot so that starting the cloud does not pay it."""
    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=figsize)
    return fig, fig.subplots()


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _bars(ax, hist: dict, **kw) -> None:
    edges = hist["edges"]
    centres = [(a + b) / 2 for a, b in itertools.pairwise(edges)]
    ax.step(centres, hist["counts"], where="mid", **kw)


def plot_labels(stats: dict) -> str | None:
    """Histogram of the fused labels and of each sensor's private models' outputs."""
    if "label" not in stats:
        return None
    fig, ax = _subplots(figsize=(6, 3))
    _bars(ax, stats["label"]["histogram"], color="black", linewidth=2, label="fused label")
    for sensor, s in stats.get("by_sensor", {}).items():
        if "output_histogram" in s:
            h = s["output_histogram"]
            total = max(1, sum(h["counts"]))
            scale = sum(stats["label"]["histogram"]["counts"]) / total  # same area as the fused labels
            _bars(
                ax,
                {**h, "counts": [c * scale for c in h["counts"]]},
                color=COLOURS.get(sensor),
                alpha=0.8,
                label=f"{sensor} models ({s['models']})",
            )
    ax.set_xlabel("steering")
    ax.set_ylabel("scenes")
    ax.set_title("labels: fused vs each sensor's private models")
    ax.legend(fontsize=7)
    return _png(fig)


def plot_spread(stats: dict) -> str | None:
    if "spread" not in stats:
        return None
    fig, ax = _subplots(figsize=(6, 3))
    h = stats["spread"]["histogram"]
    widths = [b - a for a, b in itertools.pairwise(h["edges"])]
    ax.bar(h["edges"][:-1], h["counts"], width=widths, align="edge", color="#7f7f7f")
    ax.axvline(stats["spread"]["mean"], color="black", linestyle="--", label=f"mean {stats['spread']['mean']:.3f}")
    ax.set_xlabel("spread between private models (max - min steering)")
    ax.set_ylabel("scenes")
    ax.legend(fontsize=7)
    return _png(fig)


def plot_audit(stats: dict) -> str | None:
    audit = stats.get("audit")
    if not audit:
        return None
    fig, ax = _subplots(figsize=(3.6, 3.6))
    ax.scatter(audit["sample"]["expert"], audit["sample"]["fused"], s=6, alpha=0.6)
    ax.plot([-1, 1], [-1, 1], color="black", linewidth=0.8)
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_xlabel("expert steering (audit)")
    ax.set_ylabel("fused label")
    ax.set_title(f"audit: MAE {audit['fused_mae']:.3f} on {audit['scenes']} scenes", fontsize=9)
    return _png(fig)


def plot_guides(guides) -> str | None:
    """Validation MAE (to the fused labels) per epoch of each guide."""
    guides = list(guides)
    if not guides:
        return None
    fig, ax = _subplots(figsize=(6, 3))
    for g in guides:
        h = g.history.get("history", [])
        ax.plot(
            [r["epoch"] for r in h],
            [r["val_mae"] for r in h],
            marker="o",
            color=COLOURS.get(g.sensor),
            label=f"{g.sensor} guide",
        )
    ax.set_xlabel("epoch")
    ax.set_ylabel("validation MAE to fused labels")
    ax.set_title("guide training")
    ax.legend(fontsize=7)
    return _png(fig)
