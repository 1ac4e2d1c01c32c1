"""Lay out a whole track: segments, centre line, obstacles, scenery and the expert's reference path."""

from __future__ import annotations

import numpy as np

from sim.families import family_get
from sim.objects import place_obstacles, place_props
from sim.track import (
    CAR_HALF_WIDTH,
    CLEARANCE,
    RAMP_IN,
    RAMP_OUT,
    Track,
    draw_segments,
    family_rng,
    sample_centre,
    self_clearance_ok,
)


def track_generate(family_name: str, seed: int, length: float = 900.0) -> Track:
    """A track of ``family_name`` about ``length`` metres long; the same (family, seed) gives the same track."""
    family = family_get(family_name)
    rng = family_rng(family, seed)
    for _attempt in range(100):
        segs = draw_segments(family, rng, length)
        xy, heading, kappa = sample_centre(segs)
        if self_clearance_ok(xy, family.layout.road_width):
            break
    else:  # pragma: no cover - the heading limit makes this practically impossible
        raise RuntimeError(f"could not lay out a non-crossing {family_name} track for seed {seed}")
    track = Track(family, int(seed), segs, xy, heading, kappa)
    track.obstacles = place_obstacles(track, rng)
    track.props = place_props(track, rng)
    track.offset = reference_offset(track)
    return track


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def reference_offset(track: Track) -> np.ndarray:
    """Lateral offset of the expert's path: zero, except a smooth swerve past each on-road obstacle."""
    s = track.s
    offset = np.zeros_like(s)
    for ob in track.obstacles:
        if not ob.on_road:
            continue
        side = 1.0 if ob.lateral > 0 else -1.0
        inner_edge = ob.lateral - side * ob.half_width
        target = inner_edge - side * (CAR_HALF_WIDTH + CLEARANCE)
        a0 = ob.s - ob.half_length - RAMP_IN
        a1 = ob.s - ob.half_length - 3.0
        b0 = ob.s + ob.half_length + 3.0
        b1 = b0 + RAMP_OUT
        ramp = _smoothstep((s - a0) / (a1 - a0)) * (1.0 - _smoothstep((s - b0) / (b1 - b0)))
        offset += target * ramp
    return offset
