"""Weather in physical units, applied after rendering and consistent across the three sensors.

A severity in [0, 1] names physical conditions (:func:`conditions`), interpolated geometrically between a
mild and an extreme end:

* fog and dust: the meteorological optical range ``visibility_m`` (WMO: the range at which contrast falls
  to 5 %), so the extinction is ``beta = ln(20) / V`` per metre;
* rain: the rain rate in mm/h. Its drops follow Marshall-Palmer, ``N(D) = 8000 exp(-Lambda D)`` per m^3
  per mm with ``Lambda = 4.1 R^-0.21`` per mm, which gives the density of drops of 1 mm or more and, with
  an extinction efficiency of 2, the extinction ``beta = 8000 pi / Lambda^3 * 1e-6`` per metre
  (10 mm/h: about 250 drops/m^3 and 2 km of visibility). The camera has no wiper: a share of its window
  is covered by water drops, which grows with the rate;
* snow: the visibility of falling snow, with flakes of 5 mm whose density follows from it
  (``beta = N * 2 * pi D^2 / 4``).

What each sensor makes of it:

* RGB: airlight ``I' = I t + A (1 - t)`` with ``t = exp(-beta d)`` on the true depth (grey for fog and
  rain, white for snow, brown for dust, which also casts the colours); falling particles drawn from their
  density in the camera's near field, as motion-blurred streaks (rain, exposure 1/60 s, Atlas's fall
  speed) or flakes, each with the coverage its size and distance give it; rain darkens the wet scene and
  its window drops show a blurred, inverted view (what a drop on a lens refracts).
* depth, a time-of-flight range sensor of range ``depth_max`` in clear air: the return's strength falls
  as ``exp(-2 beta d) (depth_max / d)^2``; a return is detected when that margin, with log-normal speckle,
  exceeds 1 (range loss), and its range noise grows as the margin shrinks. A pixel mostly covered by a
  falling particle returns the particle's range (a real, if rare, near return); a partly covered one drops
  out with the probability of its coverage; a pixel behind a window drop has no return (the drop
  scatters the beam). Dropped pixels read as no return, never as a wall of false near returns.
* segmentation, made by the camera: a pixel whose contrast the haze pushed below the 5 % threshold is
  labelled background; so is a pixel mostly covered by a particle; behind a window drop it shows the
  drop's inverted view (labels from elsewhere in the picture).

Everything is numpy/OpenCV on (H, W) arrays and seeded by the ``rng`` passed in. No maintained library
corrupts depth and segmentation consistently with RGB (albumentations rejects 1-channel images for
these), so this module is ours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from fil import names
from sim.camera import Frame
from sim.classes import CLASS_ID
from sim.errors import check_name

WEATHERS: tuple[str, ...] = names.WEATHERS
# The weather model's name: experiments record it, and refuse to extend a run made under another one. The
# one before ("haze-2026-12", up to commit f8310cf) made fog a fixed extinction per severity, depth noise
# proportional to range, and rain and snow a mask of particles that mostly returned false near ranges.
WEATHER_MODEL = "physical-2026-12-16"
NO_RETURN = 1.0  # normalised depth of a pixel with no range return
CONTRAST_THRESHOLD = 0.05  # the contrast at which an object is no longer seen (the WMO's visibility)
_LN20 = -math.log(CONTRAST_THRESHOLD)
_BACKGROUND = CLASS_ID["background"]
_FOV_DEG = 70.0  # vertical field of view of the car's camera (sim.camera.CameraConfig.fov)
_EXPOSURE_S = 1.0 / 60.0
_NEAR_M = 0.3  # particles nearer than this pass beside the camera's window
_RANGE_NOISE_M = 0.02  # the range sensor's noise at a strong return
_SPECKLE = 0.35  # log-normal speckle of a return's strength

# (mild, extreme) ends of the scales that severity 0..1 runs along, geometrically
VISIBILITY_M = {"fog": (400.0, 25.0), "dust": (300.0, 20.0), "snow": (1000.0, 40.0)}
RAIN_RATE_MM_H = (1.0, 50.0)
SNOW_FLAKE_MM = 5.0
AIRLIGHT = {"fog": (200, 200, 200), "dust": (175, 135, 85), "rain": (150, 155, 160), "snow": (235, 235, 240)}


def _along(scale: tuple[float, float], severity: float) -> float:
    lo, hi = scale
    return lo * (hi / lo) ** severity


@dataclass(frozen=True)
class Conditions:
    """The physical conditions that a weather of some severity names."""

    weather: str
    severity: float
    visibility_m: float = math.inf  # meteorological optical range
    rain_rate_mm_h: float = 0.0
    particle_density_m3: float = 0.0  # falling drops of >= 1 mm, or flakes, per cubic metre
    particle_diameter_mm: float = 0.0
    window_cover: float = 0.0  # share of the camera's window covered by water drops

    @property
    def extinction_per_m(self) -> float:
        return 0.0 if math.isinf(self.visibility_m) else _LN20 / self.visibility_m

    def describe(self) -> str:
        if self.weather == "normal" or self.severity == 0.0:
            return "clear"
        parts = [f"visibility {self.visibility_m:,.0f} m"]
        if self.rain_rate_mm_h:
            parts.insert(0, f"{self.rain_rate_mm_h:.1f} mm/h")
            parts.append(f"{self.window_cover:.0%} of the window wet")
        if self.particle_density_m3:
            parts.append(f"{self.particle_density_m3:,.0f} particles/m³")
        return ", ".join(parts)


def _check(weather: str, severity: float) -> None:
    check_name("weather", weather, WEATHERS)
    if not 0.0 <= severity <= 1.0:
        raise ValueError(f"weather severity must be in [0, 1], got {severity}")


def conditions(weather: str, severity: float) -> Conditions:
    """The physical conditions of ``weather`` at ``severity`` in [0, 1] (the module's docstring has the
    scales)."""
    _check(weather, severity)
    if weather == "normal" or severity == 0.0:
        return Conditions(weather, severity)
    if weather in ("fog", "dust"):
        return Conditions(weather, severity, _along(VISIBILITY_M[weather], severity))
    if weather == "rain":
        rate = _along(RAIN_RATE_MM_H, severity)
        lam = 4.1 * rate**-0.21  # Marshall-Palmer slope, per mm
        density = 8000.0 / lam * math.exp(-lam)  # drops of 1 mm or more per m^3
        beta = 8000.0 * math.pi / lam**3 * 1e-6  # extinction per metre, efficiency 2
        cover = 0.3 * (1.0 - math.exp(-rate / 25.0))
        return Conditions(weather, severity, _LN20 / beta, rate, density, 1.0 + 1.0 / lam, cover)
    vis = _along(VISIBILITY_M["snow"], severity)
    d = SNOW_FLAKE_MM * 1e-3
    density = (_LN20 / vis) / (2.0 * math.pi * d * d / 4.0)
    return Conditions(weather, severity, vis, 0.0, density, SNOW_FLAKE_MM)


def _haze_rgb(rgb: np.ndarray, t: np.ndarray, airlight: tuple[int, int, int]) -> np.ndarray:
    return rgb.astype(np.float32) * t[..., None] + np.asarray(airlight, np.float32) * (1.0 - t[..., None])


def _range_sensor(
    depth_m: np.ndarray, beta: float, rng: np.random.Generator, depth_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """(measured range in metres, detected mask) of a time-of-flight sensor in extinction ``beta``."""
    d = np.maximum(depth_m, 0.05)
    margin = np.exp(-2.0 * beta * d) * (depth_max / d) ** 2
    speckle = np.exp(rng.normal(0.0, _SPECKLE, d.shape))
    detected = (margin * speckle >= 1.0) & (depth_m < depth_max)
    sigma = _RANGE_NOISE_M * (1.0 + 1.0 / np.sqrt(np.maximum(margin, 1e-3)))
    measured = depth_m + rng.normal(0.0, 1.0, d.shape) * sigma
    return measured.astype(np.float32), detected


@dataclass
class _Particles:
    cover: np.ndarray  # (H, W) share of each pixel covered by falling particles, in [0, 1]
    nearest_m: np.ndarray  # (H, W) range of the nearest particle on each pixel (inf where none)


def _fall_speed(d_mm: np.ndarray) -> np.ndarray:
    """Terminal speed of rain drops in m/s (Atlas et al.)."""
    return np.maximum(9.65 - 10.3 * np.exp(-0.6 * d_mm), 0.5)


def _falling(shape: tuple[int, int], cond: Conditions, rng: np.random.Generator) -> _Particles:
    """The particles in the camera's near field, drawn from their density, rasterised with their coverage."""
    h, w = shape
    rad_px = math.radians(_FOV_DEG) / h  # angle of one pixel
    half = math.tan(math.radians(_FOV_DEG) / 2.0)
    rain = cond.weather == "rain"
    d_mean_m = cond.particle_diameter_mm * 1e-3
    far = max(d_mean_m / (0.1 * rad_px), _NEAR_M * 1.5)  # beyond this a particle is a tenth of a pixel: haze
    volume = (2 * half) ** 2 * (w / h) * (far**3 - _NEAR_M**3) / 3.0
    n = int(rng.poisson(cond.particle_density_m3 * volume))
    cover = np.zeros(h * w, np.float32)
    nearest = np.full(h * w, np.inf, np.float32)
    if n == 0:
        return _Particles(cover.reshape(h, w), nearest.reshape(h, w))
    # ranges with density proportional to r^2 (uniform in the frustum's volume), directions uniform
    u = rng.random(n)
    r = (_NEAR_M**3 + u * (far**3 - _NEAR_M**3)) ** (1.0 / 3.0)
    x0, y0 = rng.uniform(0, w, n), rng.uniform(0, h, n)
    if rain:
        diam_mm = 1.0 + rng.exponential(cond.particle_diameter_mm - 1.0, n)
        length_px = _fall_speed(diam_mm) * _EXPOSURE_S / r / rad_px
    else:
        diam_mm = rng.uniform(0.5, 1.5, n) * cond.particle_diameter_mm
        length_px = np.zeros(n)  # flakes fall at about 1 m/s: no visible streak
    width_px = diam_mm * 1e-3 / r / rad_px
    length_px = np.maximum(length_px, width_px)
    steps = np.maximum(np.ceil(length_px).astype(int), 1)
    # a particle occludes its own area (width^2 pixels) at any moment; the streak spreads it over its length
    per_step = np.minimum(width_px * width_px / steps, 1.0)
    slant = rng.uniform(-0.2, 0.2)  # the wind slants the streaks
    idx = np.repeat(np.arange(n), steps)
    offs = np.arange(len(idx)) - np.repeat(np.cumsum(steps) - steps, steps)
    ys = (y0[idx] + offs).astype(int)
    xs = (x0[idx] + offs * slant).astype(int)
    ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    flat = ys[ok] * w + xs[ok]
    np.add.at(cover, flat, per_step[idx[ok]])
    np.minimum.at(nearest, flat, r[idx[ok]].astype(np.float32))
    return _Particles(np.clip(cover, 0.0, 1.0).reshape(h, w), nearest.reshape(h, w))


def _window_drops(shape: tuple[int, int], cover: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Source pixel indices (ys, xs) for the whole picture, and the mask of pixels behind a drop: each drop
    shows an inverted view of a wider field around it, as a water lens does. Where drops overlap, the last
    one drawn is in front."""
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    scale = h / 64.0
    mean_area = math.pi * (2.75 * scale) ** 2
    n = int(rng.poisson(cover * h * w / mean_area))
    if n == 0:
        return (ys, xs), np.zeros(shape, bool)
    # each drop's radius and centre, drawn in the order one drop at a time would draw them
    u = rng.random((n, 3))
    rad = (1.5 + (4.0 - 1.5) * u[:, 0]) * scale
    cy, cx = h * u[:, 1], w * u[:, 2]
    # the pixels of each drop's bounding box, then the drop in front (the last drawn) on every covered pixel
    k = np.arange(-math.ceil(4.0 * scale) - 1, math.ceil(4.0 * scale) + 2)
    py = np.floor(cy)[:, None, None].astype(int) + k[None, :, None]
    px = np.floor(cx)[:, None, None].astype(int) + k[None, None, :]
    hit = ((py - cy[:, None, None]) ** 2 + (px - cx[:, None, None]) ** 2 <= (rad * rad)[:, None, None]) & (
        (py >= 0) & (py < h) & (px >= 0) & (px < w)
    )
    drop = np.broadcast_to(np.arange(n)[:, None, None], hit.shape)[hit]
    front = np.full(h * w, -1)
    np.maximum.at(front, (py * w + px)[hit], drop)
    front = front.reshape(h, w)
    behind = front >= 0
    fy, fx = cy[front], cx[front]
    src_y = np.where(behind, np.clip(np.round(fy - 2.5 * (ys - fy)), 0, h - 1).astype(int), ys)
    src_x = np.where(behind, np.clip(np.round(fx - 2.5 * (xs - fx)), 0, w - 1).astype(int), xs)
    return (src_y, src_x), behind


def apply_conditions(frame: Frame, cond: Conditions, rng: np.random.Generator, depth_max: float = 50.0) -> Frame:
    """``frame`` as the three sensors see it in ``cond``."""
    if cond.weather == "normal" or cond.severity == 0.0:
        return frame
    beta = cond.extinction_per_m
    t = np.exp(-beta * frame.depth_m)
    rgb = _haze_rgb(frame.rgb, t, AIRLIGHT[cond.weather])
    if cond.weather == "dust":
        rgb *= np.array([1.0, 0.92, 0.8], np.float32) ** cond.severity
    if cond.weather == "rain":
        rgb *= 1.0 - 0.25 * (1.0 - math.exp(-cond.rain_rate_mm_h / 10.0))  # a wet scene is darker
    measured, detected = _range_sensor(frame.depth_m, beta, rng, depth_max)
    seg = frame.segmentation.copy()
    unseen = rng.random(t.shape) < np.clip((2.0 * CONTRAST_THRESHOLD - t) / CONTRAST_THRESHOLD, 0.0, 1.0)
    seg[unseen] = _BACKGROUND
    if cond.particle_density_m3 > 0:
        part = _falling(t.shape, cond, rng)
        colour = np.array((210.0, 212.0, 218.0) if cond.weather == "rain" else (250.0, 250.0, 252.0), np.float32)
        c = part.cover[..., None]
        rgb = rgb * (1.0 - c) + colour * c
        mostly = part.cover >= 0.5
        measured = np.where(mostly, part.nearest_m, measured)
        detected = np.where(mostly, True, detected & ~(rng.random(t.shape) < part.cover))
        seg[mostly] = _BACKGROUND
    depth = np.clip(measured / depth_max, 0.0, 1.0)
    depth[~detected] = NO_RETURN
    depth_m = np.where(detected, measured, depth_max).astype(np.float32)
    if cond.window_cover > 0:
        (sy, sx), behind = _window_drops(t.shape, cond.window_cover, rng)
        blurred = cv2.GaussianBlur(rgb, (0, 0), sigmaX=1.2 * frame.rgb.shape[0] / 64.0)
        rgb = np.where(behind[..., None], blurred[sy, sx] * 1.08 + 6.0, rgb)
        seg = np.where(behind, seg[sy, sx], seg)
        depth[behind] = NO_RETURN
        depth_m[behind] = depth_max
    return Frame(np.clip(rgb, 0, 255).astype(np.uint8), depth.astype(np.float32), depth_m, seg.astype(np.uint8))


def apply_weather(
    frame: Frame, weather: str, severity: float, rng: np.random.Generator, depth_max: float = 50.0
) -> Frame:
    """``frame`` as seen in ``weather`` of ``severity`` in [0, 1]; ``normal`` returns it unchanged."""
    return apply_conditions(frame, conditions(weather, severity), rng, depth_max)
