"""Pictures a person can look at: the three sensors side by side and a top-down map of the track."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon

from sim.camera import Frame
from sim.classes import CLASS_COLOURS, CLASS_NAMES, colourise
from sim.track import CAR_HALF_LENGTH, CAR_HALF_WIDTH, Track


def _edges(track: Track, lateral: float) -> np.ndarray:
    h = track.heading
    return np.stack([track.xy[:, 0] - np.sin(h) * lateral, track.xy[:, 1] + np.cos(h) * lateral], axis=1)


def _rect(x: float, y: float, yaw: float, hl: float, hw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    return pts @ np.array([[c, s], [-s, c]]) + [x, y]


def draw_map(ax, track: Track, car: tuple[float, float, float] | None = None, zoom: float | None = None) -> None:
    look = track.family.look
    ax.set_facecolor(np.array(look.ground) / 255)
    left, right = _edges(track, track.width / 2), _edges(track, -track.width / 2)
    ax.add_patch(Polygon(np.concatenate([left, right[::-1]]), closed=True, color=np.array(look.road) / 255))
    ref = np.stack([track.reference(s)[0:2] for s in track.s[::4]])
    ax.plot(ref[:, 0], ref[:, 1], "--", color="white", lw=0.6, label="expert path")
    for prop in track.props:
        colour = np.array(prop.colour) / 255
        if prop.kind == "building":
            ax.add_patch(Polygon(_rect(prop.x, prop.y, prop.yaw, prop.size[0], prop.size[1]), color=colour))
        else:
            ax.add_patch(Circle((prop.x, prop.y), prop.size[0], color=colour))
    for ob in track.obstacles:
        edge = "red" if ob.on_road else "none"
        ax.add_patch(
            Polygon(_rect(ob.x, ob.y, ob.yaw, ob.half_length, ob.half_width), fc=np.array(ob.colour) / 255, ec=edge)
        )
    if car is not None:
        x, y, yaw = car
        ax.add_patch(Polygon(_rect(x, y, yaw, CAR_HALF_LENGTH, CAR_HALF_WIDTH), fc="yellow", ec="black", lw=0.8))
        ax.annotate(
            "",
            (x + 12 * math.cos(yaw), y + 12 * math.sin(yaw)),
            (x, y),
            arrowprops={"arrowstyle": "->", "color": "yellow"},
        )
    ax.plot(*track.xy[0], "go", ms=4, label="start")
    ax.set_aspect("equal")
    ax.autoscale_view()
    if zoom is not None and car is not None:
        ax.set_xlim(car[0] - zoom, car[0] + zoom)
        ax.set_ylim(car[1] - zoom, car[1] + zoom)
        ax.set_title(f"around the car ({2 * zoom:.0f} m across)", fontsize=8)
        return
    ax.legend(loc="lower right", fontsize=6)
    n = len(track.challenges())
    ax.set_title(f"{track.family.name} seed {track.seed}: {track.length:.0f} m, {n} challenges", fontsize=8)


def render_png(frame: Frame, track: Track, car: tuple[float, float, float], path: str | Path, title: str = "") -> Path:
    """Write RGB, depth and segmentation side by side with a top-down map of the track and the car."""
    fig = plt.figure(figsize=(11, 8), dpi=100)
    grid = fig.add_gridspec(2, 6, height_ratios=[1, 1.25])
    panels = [
        (frame.rgb, "RGB"),
        (frame.depth, "depth (0 near, 1 = 50 m+)"),
        (colourise(frame.segmentation), "segmentation"),
    ]
    for k, (img, name) in enumerate(panels):
        ax = fig.add_subplot(grid[0, 2 * k : 2 * k + 2])
        ax.imshow(
            img,
            cmap="gray" if img.ndim == 2 else None,
            vmin=0,
            vmax=1 if img.ndim == 2 else None,
            interpolation="nearest",
        )
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    present = sorted(set(np.unique(frame.segmentation).tolist()))
    handles = [plt.Rectangle((0, 0), 1, 1, color=CLASS_COLOURS[c] / 255) for c in present]
    fig.axes[2].legend(
        handles,
        [CLASS_NAMES[c] for c in present],
        fontsize=6,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.02),
        ncol=3,
        frameon=False,
    )
    draw_map(fig.add_subplot(grid[1, :4]), track, car)
    draw_map(fig.add_subplot(grid[1, 4:]), track, car, zoom=35.0)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
