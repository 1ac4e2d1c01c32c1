"""Worlds drawn from a prior: ``draw:<seed>`` is an environment family whose seed fixes everything.

A draw samples a family's look (road surface and its texture, markings, ground, roadside colours, light,
obstacle colours) and its layout (road width, straights, turn radii and angles, the segment mix, which
obstacles stand on the road and how often, roadside clutter) from shared factor distributions. The same
seed gives the same family in every process (the generator is seeded from the seed alone), so a draw's
name is all a report needs to re-drive it.

Seed ranges give draws their role; they are disjoint, so a world a robot lived in can never be an exam:

============  ====================  ==========================================================
role          seeds                 what draws there are for
============  ====================  ==========================================================
home          [10000, 20000)        robots' private worlds, drawn from the whole prior
cloud         [20000, 30000)        the cloud's scene database
validation    [30000, 40000)        design choices (driven, never trained on, never in the cloud)
test          [40000, 50000)        the sealed exam (driven once, after every choice is fixed)
home-narrow   [50000, 60000)        robots' worlds from one narrow slice of the prior's geometry
reserve       [1000000, ...)        never used by this project: re-checks by others
free          anything else         ad-hoc worlds (rendering, tests)
============  ====================  ==========================================================

A narrow home keeps the prior's whole range of looks but one corner of its geometry: ``tight``
streets (narrow roads, sharp turns, pedestrians and cones), ``open`` roads (wide, gentle curves, parked
cars) or ``middle`` lanes (medium width and radius, boxes). A robot that knows one corner meets the
others only on fresh draws: that is the headroom a federation can fill.
"""

from __future__ import annotations

import colorsys
import functools
import zlib

import numpy as np

from sim.family_types import Family, Layout, Look
from sim.track import CAR_HALF_WIDTH, CLEARANCE

DRAW_PREFIX = "draw:"
RANGES: dict[str, tuple[int, int]] = {
    "home": (10_000, 20_000),
    "cloud": (20_000, 30_000),
    "validation": (30_000, 40_000),
    "test": (40_000, 50_000),
    "home-narrow": (50_000, 60_000),
}
RESERVE_FROM = 1_000_000
# roles whose draws no robot may live in and the cloud's scene database may never hold
UNSEEN_ROLES = ("validation", "test", "reserve")
SLICES = ("tight", "open", "middle")
OBSTACLE_KINDS = ("box", "parked_car", "pedestrian", "cone")
MAX_SEED = 2**31 - 1
_MIN_ROAD_CONTRAST = 45.0  # RGB distance between road and ground: a camera must be able to see the road

RGB = tuple[int, int, int]


class DrawNameError(ValueError):
    """A ``draw:`` name whose seed is not a whole number in [0, 2**31)."""


def is_draw(name: str) -> bool:
    return isinstance(name, str) and name.startswith(DRAW_PREFIX)


def draw_seed(name: str) -> int:
    """The seed of ``draw:<seed>``; anything else raises :class:`DrawNameError` naming the rule."""
    text = name[len(DRAW_PREFIX) :] if is_draw(name) else ""
    if not text.isdigit() or int(text) > MAX_SEED:
        raise DrawNameError(f"a drawn world is named draw:<seed> with a whole seed in [0, {MAX_SEED}]; got {name!r}")
    return int(text)


def draw_name(seed: int) -> str:
    return f"{DRAW_PREFIX}{int(seed)}"


def draw_role(seed: int) -> str:
    """Which range ``seed`` lies in (the table above)."""
    if seed >= RESERVE_FROM:
        return "reserve"
    for role, (lo, hi) in RANGES.items():
        if lo <= seed < hi:
            return role
    return "free"


def draw_seeds(role: str, count: int, offset: int = 0) -> list[int]:
    """``count`` seeds of ``role``'s range starting ``offset`` into it (an experiment's declared draws)."""
    if role not in RANGES:
        raise ValueError(f"unknown draw range {role!r}; valid: {', '.join(RANGES)}")
    lo, hi = RANGES[role]
    if count < 0 or offset < 0 or lo + offset + count > hi:
        raise ValueError(f"{count} draws from {offset} do not fit the {role} range [{lo}, {hi})")
    return list(range(lo + offset, lo + offset + count))


def _jitter(rng: np.random.Generator, base: RGB, amount: float) -> RGB:
    return tuple(int(np.clip(c + rng.normal(0, amount), 0, 255)) for c in base)  # type: ignore[return-value]


def _hsv(rng: np.random.Generator, hue: tuple[float, float], sat: tuple[float, float], val: tuple[float, float]) -> RGB:
    h = float(rng.uniform(*hue)) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, float(rng.uniform(*sat)), float(rng.uniform(*val)))
    return (int(255 * r), int(255 * g), int(255 * b))


def _palette(rng: np.random.Generator, n: tuple[int, int], **hsv: tuple[float, float]) -> tuple[RGB, ...]:
    return tuple(_hsv(rng, **hsv) for _ in range(int(rng.integers(n[0], n[1] + 1))))


# road surfaces (base colour, texture contrast range) and grounds (base colour), each jittered per draw
_SURFACES: tuple[tuple[RGB, tuple[float, float]], ...] = (
    ((48, 50, 54), (0.03, 0.10)),  # new asphalt
    ((80, 80, 84), (0.08, 0.18)),  # worn asphalt
    ((145, 145, 140), (0.05, 0.12)),  # concrete
    ((120, 72, 58), (0.15, 0.25)),  # brick paving
    ((110, 95, 75), (0.15, 0.28)),  # packed dirt
)
_GROUNDS: tuple[RGB, ...] = (
    (86, 140, 60),  # grass
    (52, 96, 72),  # lawn
    (196, 170, 120),  # sand
    (178, 176, 170),  # pavement
    (110, 105, 100),  # gravel
    (232, 222, 190),  # white sand
    (90, 70, 50),  # soil
)


def _look(rng: np.random.Generator) -> Look:
    for _ in range(50):
        base, noise = _SURFACES[int(rng.integers(len(_SURFACES)))]
        road = _jitter(rng, base, 10)
        ground = _jitter(rng, _GROUNDS[int(rng.integers(len(_GROUNDS)))], 18)
        if float(np.linalg.norm(np.subtract(road, ground))) >= _MIN_ROAD_CONTRAST:
            break
    white = _jitter(rng, (245, 245, 240), 6)
    centre = white if rng.random() < 0.5 else _hsv(rng, hue=(0.06, 0.16), sat=(0.6, 1.0), val=(0.85, 1.0))
    azimuth = float(rng.uniform(0, 2 * np.pi))
    elevation = float(rng.uniform(0.5, 1.0))
    return Look(
        road=road,
        road_noise=float(rng.uniform(*noise)),
        ground=ground,
        ground_noise=float(rng.uniform(0.05, 0.22)),
        marking=white,
        centre_marking=centre,
        curb=_hsv(rng, hue=(0, 1), sat=(0.0, 0.5), val=(0.35, 0.9)),
        buildings=_palette(rng, (1, 4), hue=(0, 1), sat=(0.05, 0.6), val=(0.35, 0.95)),
        trees=_palette(rng, (1, 3), hue=(0.17, 0.42), sat=(0.4, 0.8), val=(0.3, 0.6)),
        boxes=_palette(rng, (1, 2), hue=(0, 1), sat=(0.3, 0.9), val=(0.3, 0.95)),
        cars=_palette(rng, (2, 4), hue=(0, 1), sat=(0.0, 0.9), val=(0.1, 1.0)),
        light_direction=(round(np.cos(azimuth), 3), round(np.sin(azimuth), 3), round(elevation, 3)),
        light_ambient=float(rng.uniform(0.45, 0.75)),
        light_diffuse=float(rng.uniform(0.3, 0.55)),
    )


def _kinds(rng: np.random.Generator, allowed: tuple[str, ...]) -> dict[str, float]:
    n = int(rng.integers(1, len(allowed) + 1))
    chosen = sorted(rng.choice(len(allowed), size=n, replace=False).tolist())
    weights = rng.dirichlet(np.ones(n))
    return {allowed[i]: round(float(w), 3) + 0.05 for i, w in zip(chosen, weights, strict=True)}


# narrow slices: (road width, smallest turn radius, the radius range's spread, obstacle kinds)
_SLICE_GEOMETRY: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[str, ...]]] = {
    "tight": ((5.6, 6.4), (11.0, 14.0), (1.3, 1.6), ("pedestrian", "cone")),
    "open": ((8.6, 9.6), (38.0, 50.0), (1.4, 1.8), ("parked_car",)),
    "middle": ((6.8, 7.8), (18.0, 24.0), (1.3, 1.6), ("box",)),
}


def _layout(rng: np.random.Generator, narrow: str | None) -> Layout:
    if narrow is None:
        width = float(rng.uniform(5.6, 9.6))
        r0 = float(rng.uniform(11.0, 45.0))
        spread = float(rng.uniform(1.3, 2.0))
        kinds = _kinds(rng, OBSTACLE_KINDS)
    else:
        w, r, sp, allowed = _SLICE_GEOMETRY[narrow]
        width, r0, spread = float(rng.uniform(*w)), float(rng.uniform(*r)), float(rng.uniform(*sp))
        kinds = _kinds(rng, allowed)
    s0 = float(rng.uniform(25.0, 50.0))
    straight = float(rng.uniform(0.35, 0.55))
    left = float(rng.uniform(0.4, 0.6)) * (1.0 - straight)
    return Layout(
        road_width=round(width, 2),
        straight_length=(round(s0, 1), round(s0 + float(rng.uniform(35.0, 80.0)), 1)),
        turn_radius=(round(r0, 1), round(r0 * spread, 1)),
        turn_angle=(round(float(rng.uniform(25.0, 50.0)), 1), round(float(rng.uniform(70.0, 90.0)), 1)),
        segment_weights=(round(straight, 3), round(left, 3), round(1.0 - straight - left, 3)),
        obstacle_probability=round(float(rng.uniform(0.6, 0.85)), 3),
        obstacle_kinds=kinds,
        roadside_per_100m=round(float(rng.uniform(0.5, 2.0)), 2),
        buildings_per_100m=round(float(rng.uniform(0.0, 6.0)), 2),
        trees_per_100m=round(float(rng.uniform(0.0, 7.0)), 2),
        dashed_centre=bool(rng.random() < 0.7),
    )


def draw_slice(seed: int) -> str | None:
    """The narrow slice of a ``home-narrow`` draw (``SLICES[seed % 3]``); None for every other draw."""
    return SLICES[seed % len(SLICES)] if draw_role(seed) == "home-narrow" else None


def narrow_home(slot: int, index: int) -> str:
    """The home draw of robot group ``index`` (a sensor) in fleet ``slot``: a ``home-narrow`` draw in slice
    ``SLICES[(index + slot) % 3]``, three seeds a group and 30 a slot, so that a slot's first three groups
    cover the three slices and each group meets every slice over three slots. The test bed's seed ``s``
    is slot ``s`` (``ExperimentConfig.robots_of``); slot 0, which no experiment's seed takes, is the demo's."""
    if slot < 0 or not 0 <= index < 4:  # a slot's seeds from 12 on are its newcomers' (experiments.newcomer)
        raise ValueError(f"a fleet slot is >= 0 and a group index in [0, 4); got slot {slot}, index {index}")
    base = RANGES["home-narrow"][0] + 30 * slot + 3 * index
    want = (index + slot) % len(SLICES)
    seed = base + (want - base) % len(SLICES)
    if seed >= RANGES["home-narrow"][1]:
        raise ValueError(f"fleet slot {slot} lies past the home-narrow range {RANGES['home-narrow']}")
    return draw_name(seed)


@functools.lru_cache(maxsize=512)
def family_draw(name: str) -> Family:
    """The family ``draw:<seed>``: its look and layout drawn from the prior by its seed alone."""
    seed = draw_seed(name)
    rng = np.random.default_rng([zlib.crc32(b"fil-prior-v1"), seed])
    narrow = draw_slice(seed)
    look = _look(rng)
    layout = _layout(rng, narrow)
    # the obstacle must leave the car a lane to pass in (sim.objects places it so)
    assert layout.road_width / 2 - 0.25 - 2 * CAR_HALF_WIDTH - CLEARANCE > -0.3, layout.road_width
    kinds = ", ".join(sorted(layout.obstacle_kinds))
    where = f"{narrow} slice of the prior" if narrow else "the prior"
    desc = (
        f"drawn from {where}: road {layout.road_width:.1f} m, turns of {layout.turn_radius[0]:.0f}-"
        f"{layout.turn_radius[1]:.0f} m, obstacles: {kinds}"
    )
    return Family(name, draw_role(seed), desc, look, layout)
