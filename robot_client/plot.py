"""Fig. 10 of the paper for one robot: validation error per epoch of the general policy (from scratch)
against the transferred one (from the guide), as a PNG."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from robot_client.errors import MissingStep


def plot_curves(history_dir: Path, out: Path, title: str = "") -> Path:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    drawn = 0
    for name, style in (("general", "-o"), ("transfer", "-s")):
        path = Path(history_dir) / f"{name}.json"
        if not path.exists():
            continue
        h = json.loads(path.read_text())["history"]
        label = "general (from scratch)" if name == "general" else "transferred (from the guide)"
        ax.plot([r["epoch"] for r in h], [r["val_mae"] for r in h], style, markersize=3, label=label)
        drawn += 1
    online = Path(history_dir) / "online.json"
    if online.exists():
        o = json.loads(online.read_text())
        ax.plot([c["epoch"] for c in o["curve"]], [c["val_mae"] for c in o["curve"]], "-", label="online (Algorithm 1)")
        for e in o["events"]:
            if e["event"] == "transfer":
                ax.axvline(e["epoch"], color="grey", linestyle=":", linewidth=0.8)
        drawn += 1
    if not drawn:
        raise MissingStep(f"no training histories in {history_dir}; run train or transfer first")
    ax.set_xlabel("epoch (0: before training)")
    ax.set_ylabel("validation steering MAE")
    ax.set_title(title or "training curves")
    ax.legend(fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
