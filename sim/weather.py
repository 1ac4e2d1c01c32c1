"""Weather, applied after rendering and consistent across the three sensors.

* fog and dust follow the true depth: transmission ``t = exp(-beta * d)``, ``I' = I t + A (1 - t)`` with a
  grey airlight for fog and a brown one for dust; depth loses range where ``t`` is small and gets noise
  and dropout; segmentation turns the pixels that the haze hides into background (wrong).
* rain and snow draw ONE particle mask (streaks or flakes) that all sensors share: RGB shows the
  particles, depth returns them as short ranges or drops them, segmentation labels them background.
  Both add a little haze as well.

Everything is numpy/OpenCV on (H, W) arrays and seeded by the ``rng`` passed in. No maintained library
corrupts depth and segmentation consistently with RGB (albumentations rejects 1-channel images for
these), so this module is ours.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim.camera import Frame
from sim.classes import CLASS_ID
from sim.errors import check_name

WEATHERS: tuple[str, ...] = ("normal", "rain", "snow", "fog", "dust")
NO_RETURN = 1.0  # normalised depth of a pixel with no range return
_BACKGROUND = CLASS_ID["background"]


@dataclass(frozen=True)
class Haze:
    beta: float  # extinction per metre
    airlight: tuple[float, float, float]


def _haze(frame: Frame, haze: Haze, rng: np.random.Generator, depth_max: float, severity: float) -> Frame:
    t = np.exp(-haze.beta * frame.depth_m)[..., None]
    rgb = frame.rgb.astype(np.float32) * t + np.asarray(haze.airlight, dtype=np.float32) * (1.0 - t)
    t2 = t[..., 0]
    depth_m = frame.depth_m * (1.0 + rng.normal(0.0, 0.01 + 0.04 * severity, frame.depth_m.shape)).astype(np.float32)
    lost = (t2 < 0.05) | (rng.random(t2.shape) < 0.08 * severity)
    depth = np.clip(depth_m / depth_max, 0.0, 1.0)
    depth[lost] = NO_RETURN
    seg = frame.segmentation.copy()
    seg[t2 < 0.15] = _BACKGROUND
    return Frame(np.clip(rgb, 0, 255).astype(np.uint8), depth.astype(np.float32), depth_m, seg)


def _particles(shape: tuple[int, int], kind: str, severity: float, rng: np.random.Generator) -> np.ndarray:
    """The shared particle mask: rain streaks or snow flakes, bool (H, W)."""
    h, w = shape
    scale = h * w / 4096.0
    mask = np.zeros((h, w), dtype=np.uint8)
    if kind == "rain":
        n = int((20 + 100 * severity) * scale)
        length = max(2.0, h / 64 * 6)
        ang = np.radians(rng.uniform(70, 80) * rng.choice([-1, 1]))
        xs, ys = rng.uniform(0, w, n), rng.uniform(0, h, n)
        ls = rng.uniform(0.5, 1.0, n) * length
        for x, y, ln in zip(xs, ys, ls, strict=True):
            x2, y2 = x + np.cos(ang) * ln, y + np.sin(abs(ang)) * ln
            cv2.line(mask, (int(x), int(y)), (int(x2), int(y2)), 1, 1)
    else:
        n = int((25 + 125 * severity) * scale)
        xs, ys = rng.integers(0, w, n), rng.integers(0, h, n)
        big = rng.random(n) < 0.3
        mask[ys, xs] = 1
        for x, y in zip(xs[big], ys[big], strict=True):
            cv2.circle(mask, (int(x), int(y)), 1, 1, -1)
    return mask.astype(bool)


def _precipitation(frame: Frame, kind: str, severity: float, rng: np.random.Generator, depth_max: float) -> Frame:
    if kind == "rain":
        base = _haze(frame, Haze(0.004 + 0.02 * severity, (150, 155, 160)), rng, depth_max, severity * 0.5)
        rgb = base.rgb.astype(np.float32) * (1.0 - 0.3 * severity)
        colour, alpha = np.array([200.0, 205.0, 210.0]), 0.55
    else:
        base = _haze(frame, Haze(0.006 + 0.03 * severity, (235, 235, 240)), rng, depth_max, severity * 0.5)
        rgb = base.rgb.astype(np.float32) * (1.0 - 0.15 * severity) + 255.0 * 0.15 * severity
        colour, alpha = np.array([250.0, 250.0, 252.0]), 0.9
    mask = _particles(frame.rgb.shape[:2], kind, severity, rng)
    rgb[mask] = rgb[mask] * (1 - alpha) + colour * alpha
    depth = base.depth.copy()
    near = rng.uniform(0.3, 3.0, int(mask.sum())).astype(np.float32)
    hit = rng.random(near.shape) < 0.7  # a particle returns a short range, or nothing at all
    depth[mask] = np.where(hit, near / depth_max, NO_RETURN)
    depth_m = base.depth_m.copy()
    depth_m[mask] = np.where(hit, near, depth_max)
    seg = base.segmentation.copy()
    seg[mask] = _BACKGROUND
    return Frame(np.clip(rgb, 0, 255).astype(np.uint8), depth, depth_m, seg)


def apply_weather(
    frame: Frame, weather: str, severity: float, rng: np.random.Generator, depth_max: float = 50.0
) -> Frame:
    """``frame`` as seen in ``weather`` of ``severity`` in [0, 1]; ``normal`` returns it unchanged."""
    check_name("weather", weather, WEATHERS)
    if not 0.0 <= severity <= 1.0:
        raise ValueError(f"weather severity must be in [0, 1], got {severity}")
    if weather == "normal" or severity == 0.0:
        return frame
    if weather == "fog":
        return _haze(frame, Haze(0.02 + 0.10 * severity, (200, 200, 200)), rng, depth_max, severity)
    if weather == "dust":
        hazed = _haze(frame, Haze(0.03 + 0.12 * severity, (175, 135, 85)), rng, depth_max, severity)
        cast = np.array([1.0, 0.92, 0.8]) ** severity
        hazed.rgb = np.clip(hazed.rgb.astype(np.float32) * cast, 0, 255).astype(np.uint8)
        return hazed
    return _precipitation(frame, weather, severity, rng, depth_max)
