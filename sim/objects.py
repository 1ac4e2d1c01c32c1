"""Placing obstacles (on and beside the road) and scenery (buildings, trees) along a track."""

from __future__ import annotations

import math

import numpy as np

from sim.track import CAR_HALF_WIDTH, CLEARANCE, RAMP_IN, RAMP_OUT, Obstacle, Prop, Track

# (half length, half width, height) ranges per obstacle kind, metres
_DIMENSIONS: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "box": ((0.5, 0.8), (0.5, 0.9), (0.8, 1.2)),
    "parked_car": ((2.0, 2.3), (0.85, 0.95), (1.4, 1.6)),
    "pedestrian": ((0.3, 0.3), (0.3, 0.3), (1.6, 1.85)),
    "cone": ((0.3, 0.3), (0.3, 0.3), (0.7, 0.8)),
}
_CONE = (255, 110, 0)
_SKIN = ((200, 150, 120), (120, 80, 60), (230, 190, 160))


def _colour(track: Track, kind: str, rng: np.random.Generator) -> tuple[int, int, int]:
    look = track.family.look
    palette = {"box": look.boxes, "parked_car": look.cars, "pedestrian": _SKIN, "cone": (_CONE,)}[kind]
    return tuple(int(c) for c in palette[int(rng.integers(len(palette)))])  # type: ignore[return-value]


def _draw_obstacle(track: Track, rng: np.random.Generator) -> tuple[str, float, float, float]:
    kinds = track.family.layout.obstacle_kinds
    names = sorted(kinds)
    w = np.array([kinds[n] for n in names])
    kind = names[int(rng.choice(len(names), p=w / w.sum()))]
    (hl0, hl1), (hw0, hw1), (h0, h1) = _DIMENSIONS[kind]
    return kind, float(rng.uniform(hl0, hl1)), float(rng.uniform(hw0, hw1)), float(rng.uniform(h0, h1))


def _clear_of_road(track: Track, x: float, y: float, radius: float) -> bool:
    pts = track.xy[::2]
    d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
    return bool(d.min() >= track.width / 2 + radius)


def place_obstacles(track: Track, rng: np.random.Generator) -> list[Obstacle]:
    lay = track.family.layout
    half = track.width / 2
    out: list[Obstacle] = []
    for seg in track.segments:
        if seg.kind != "straight":
            continue
        free_from = seg.s_start
        for _slot in range(2):
            if rng.random() >= lay.obstacle_probability:
                continue
            kind, hl, hw, height = _draw_obstacle(track, rng)
            lo = max(free_from, seg.s_start) + RAMP_IN + hl
            hi = seg.s_end - hl - 3.0 - RAMP_OUT
            if hi <= lo:
                break
            s = float(rng.uniform(lo, min(hi, lo + 25.0)))
            side = 1.0 if rng.random() < 0.5 else -1.0
            # the obstacle blocks the centre of the road; the car passes on the other side and stays on it
            e_max = min(0.5, half - 0.25 - CAR_HALF_WIDTH * 2 - CLEARANCE)
            inner = float(rng.uniform(-0.3, e_max))
            lateral = side * (inner + hw)
            x, y, h = track.pose(s, lateral)
            yaw = h + (float(rng.uniform(-0.3, 0.3)) if kind == "box" else 0.0)
            out.append(Obstacle(kind, s, lateral, hl, hw, height, _colour(track, kind, rng), True, x, y, yaw))
            free_from = s + hl + 3.0 + RAMP_OUT
    n_side = int(rng.poisson(lay.roadside_per_100m * track.length / 100))
    for _ in range(n_side):
        kind, hl, hw, height = _draw_obstacle(track, rng)
        s = float(rng.uniform(0, track.length))
        side = 1.0 if rng.random() < 0.5 else -1.0
        lateral = side * (half + 0.8 + hw + float(rng.uniform(0, 2.0)))
        x, y, h = track.pose(s, lateral)
        if _clear_of_road(track, x, y, 0.5 + math.hypot(hl, hw)):
            out.append(Obstacle(kind, s, lateral, hl, hw, height, _colour(track, kind, rng), False, x, y, h))
    return out


def place_props(track: Track, rng: np.random.Generator) -> list[Prop]:
    lay, look = track.family.layout, track.family.look
    half = track.width / 2
    props: list[Prop] = []
    for _ in range(int(3 * lay.buildings_per_100m * track.length / 100)):
        if len([p for p in props if p.kind == "building"]) >= lay.buildings_per_100m * track.length / 100:
            break
        hx, hy, hz = float(rng.uniform(3, 7)), float(rng.uniform(3, 6)), float(rng.uniform(2.5, 8))
        s = float(rng.uniform(0, track.length))
        side = 1.0 if rng.random() < 0.5 else -1.0
        x, y, h = track.pose(s, side * (half + 3.0 + float(rng.uniform(0, 8)) + hy))
        if _clear_of_road(track, x, y, 2.0 + math.hypot(hx, hy)):
            colour = look.buildings[int(rng.integers(len(look.buildings)))]
            props.append(Prop("building", x, y, h, (hx, hy, hz), colour))
    n_trees = int(rng.poisson(lay.trees_per_100m * track.length / 100))
    for _ in range(n_trees):
        crown, trunk = float(rng.uniform(1.2, 2.4)), float(rng.uniform(1.5, 3.0))
        s = float(rng.uniform(0, track.length))
        side = 1.0 if rng.random() < 0.5 else -1.0
        x, y, _h = track.pose(s, side * (half + 2.0 + crown + float(rng.uniform(0, 10))))
        if _clear_of_road(track, x, y, 1.0 + crown):
            colour = look.trees[int(rng.integers(len(look.trees)))]
            props.append(Prop("tree", x, y, 0.0, (crown, trunk, 0.0), colour))
    return props
