"""Procedural, seeded tracks: road segments, obstacles, scenery and the challenges they make.

Pure numpy, no PyBullet: a :class:`Track` is the plan a :class:`sim.world.World` builds. The centre line
is sampled every ``DS`` metres; straights, left and right turns of the family's radii follow each other,
the heading never swings more than ~95° from the start so the road cannot cross itself (a distance check
rejects near-misses and redraws). On-road obstacles sit on straights, offset to one side so that the car
can pass on the other; the expert's reference path swerves around them (``offset``).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from sim.family_types import Family

DS = 0.5  # centre-line sampling step, metres
CAR_HALF_WIDTH = 0.9
CAR_HALF_LENGTH = 2.1
CLEARANCE = 0.6  # lateral gap the expert keeps to an obstacle
RAMP_IN, RAMP_OUT = 12.0, 10.0  # metres over which the reference path swerves out and back
RUN_OUT = 40.0  # unscored straight after the last segment, so look-ahead never runs off the map
MAX_HEADING = math.radians(95)


@dataclass(frozen=True)
class Segment:
    kind: str  # "straight" | "left" | "right"
    s_start: float
    s_end: float
    radius: float = 0.0  # turns only
    angle: float = 0.0  # turns only, radians


@dataclass(frozen=True)
class Obstacle:
    kind: str  # "box" | "parked_car" | "pedestrian" | "cone"
    s: float
    lateral: float  # centre, metres left of the centre line (negative: right)
    half_length: float
    half_width: float
    height: float
    colour: tuple[int, int, int]
    on_road: bool
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0


@dataclass(frozen=True)
class Prop:
    """Scenery: a building (box) or a tree (trunk and crown)."""

    kind: str  # "building" | "tree"
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]  # building: half extents; tree: crown radius, trunk height, 0
    colour: tuple[int, int, int]


CHALLENGE_KINDS: tuple[str, ...] = ("obstacle", "turn", "straight")  # what a challenge can be


@dataclass(frozen=True)
class Challenge:
    """Something along the route that the driver can do or fail: a straight, a turn or an obstacle."""

    kind: str  # one of CHALLENGE_KINDS
    direction: str  # "left" | "right" | "" (straights)
    s_start: float
    s_end: float
    obstacle_index: int = -1  # index into Track.obstacles for obstacle challenges


@dataclass
class Track:
    family: Family
    seed: int
    segments: list[Segment]
    xy: np.ndarray  # (N, 2) centre line
    heading: np.ndarray  # (N,)
    curvature: np.ndarray  # (N,) 1/m, positive to the left
    obstacles: list[Obstacle] = field(default_factory=list)
    props: list[Prop] = field(default_factory=list)
    offset: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) expert's lateral offset

    @property
    def width(self) -> float:
        return self.family.layout.road_width

    @property
    def length(self) -> float:
        """Length of the scored part (without the run-out)."""
        return self.segments[-1].s_end

    @property
    def s(self) -> np.ndarray:
        return np.arange(len(self.xy)) * DS

    def index(self, s: float) -> int:
        return int(np.clip(round(s / DS), 0, len(self.xy) - 1))

    def pose(self, s: float, lateral: float = 0.0) -> tuple[float, float, float]:
        """World (x, y, heading) of the point ``lateral`` metres left of the centre line at ``s``."""
        i = self.index(s)
        h = float(self.heading[i])
        x = float(self.xy[i, 0]) - math.sin(h) * lateral
        y = float(self.xy[i, 1]) + math.cos(h) * lateral
        return x, y, h

    def reference(self, s: float) -> tuple[float, float]:
        """The expert's target point at ``s``: centre line plus its obstacle-avoiding offset."""
        x, y, _ = self.pose(s, float(self.offset[self.index(s)]))
        return x, y

    def project(self, x: float, y: float, s_hint: float | None = None, window: float = 25.0) -> tuple[float, float]:
        """Arc length ``s`` and signed lateral offset (left positive) of a world point.

        With ``s_hint`` only centre-line samples within ``window`` metres of it are searched, which keeps
        a car on a winding road from snapping to a neighbouring stretch.
        """
        if s_hint is None:
            lo, hi = 0, len(self.xy)
        else:
            lo = max(0, self.index(s_hint - window))
            hi = min(len(self.xy), self.index(s_hint + window) + 1)
        pts = self.xy[lo:hi]
        d2 = (pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2
        i = lo + int(np.argmin(d2))
        h = float(self.heading[i])
        dx, dy = x - self.xy[i, 0], y - self.xy[i, 1]
        along = math.cos(h) * dx + math.sin(h) * dy
        lateral = -math.sin(h) * dx + math.cos(h) * dy
        return i * DS + along, lateral

    def challenges(self) -> list[Challenge]:
        out: list[Challenge] = []
        for seg in self.segments:
            kind = "straight" if seg.kind == "straight" else "turn"
            out.append(Challenge(kind, "" if kind == "straight" else seg.kind, seg.s_start, seg.s_end))
        for k, ob in enumerate(self.obstacles):
            if ob.on_road:
                out.append(Challenge("obstacle", "", ob.s - ob.half_length - RAMP_IN, ob.s + ob.half_length + 3.0, k))
        return sorted(out, key=lambda c: (c.s_start, c.kind))

    def start_points(self, n: int) -> list[tuple[float, float]]:
        """``n`` routes (start s, end s) that tile the scored track, each starting on a straight."""
        straights = [seg.s_start for seg in self.segments if seg.kind == "straight"]
        starts: list[float] = [0.0]
        for k in range(1, n):
            target = k * self.length / n
            best = min(straights, key=lambda s: abs(s - target))
            if best > starts[-1]:
                starts.append(best)
        ends = [*starts[1:], self.length]
        return list(zip(starts, ends, strict=True))


def family_rng(family: Family, seed: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(family.name.encode()), int(seed)])


def draw_segments(family: Family, rng: np.random.Generator, length: float) -> list[Segment]:
    lay = family.layout
    segs: list[Segment] = []
    heading = 0.0
    s = 0.0
    kind = "straight"  # every track starts on a straight
    while s < length:
        if kind == "straight":
            seg_len = float(rng.uniform(*lay.straight_length))
            segs.append(Segment("straight", s, s + seg_len))
        else:
            radius = float(rng.uniform(*lay.turn_radius))
            angle = math.radians(float(rng.uniform(*lay.turn_angle)))
            sign = 1.0 if kind == "left" else -1.0
            if abs(heading + sign * angle) > MAX_HEADING:  # would turn back on itself: turn the other way
                kind = "right" if kind == "left" else "left"
                sign = -sign
            heading += sign * angle
            seg_len = radius * angle
            segs.append(Segment(kind, s, s + seg_len, radius, angle))
        s += seg_len
        w = np.array(lay.segment_weights, dtype=float)
        if kind == "straight":
            w[0] = 0.0  # never two straights in a row: they would be one challenge
        kind = ("straight", "left", "right")[int(rng.choice(3, p=w / w.sum()))]
    return segs


def sample_centre(segs: list[Segment]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    total = segs[-1].s_end + RUN_OUT
    n = int(total / DS) + 1
    s = np.arange(n) * DS
    kappa = np.zeros(n)
    for seg in segs:
        if seg.kind != "straight":
            mask = (s >= seg.s_start) & (s < seg.s_end)
            kappa[mask] = (1.0 if seg.kind == "left" else -1.0) / seg.radius
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * DS)])
    mid = heading + 0.5 * kappa * DS  # midpoint rule: exact for arcs
    step = np.stack([np.cos(mid), np.sin(mid)], axis=1) * DS
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step[:-1], axis=0)])
    return xy, heading, kappa


def self_clearance_ok(xy: np.ndarray, width: float) -> bool:
    """No two stretches of road more than 4 widths apart along the track come closer than 3 widths."""
    pts = xy[::4]
    d2 = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
    idx = np.arange(len(pts)) * 4 * DS
    far_along = np.abs(idx[:, None] - idx[None, :]) > 4 * width + 30.0
    return bool((d2[far_along] > (3 * width) ** 2).all())
