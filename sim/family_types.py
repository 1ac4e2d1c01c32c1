"""What a family is: its look and its layout (the named families, sim.families, and the drawn ones,
sim.prior, are both made of these), kept apart so that the world's modules need no family table."""

from __future__ import annotations

from dataclasses import dataclass, field

RGB = tuple[int, int, int]
Range = tuple[float, float]


@dataclass(frozen=True)
class Look:
    """Appearance of a family. Colours are 0-255 RGB; ``*_noise`` is the texture contrast (0 = flat)."""

    road: RGB
    road_noise: float
    ground: RGB
    ground_noise: float
    marking: RGB
    centre_marking: RGB
    curb: RGB
    buildings: tuple[RGB, ...]
    trees: tuple[RGB, ...]
    boxes: tuple[RGB, ...]
    cars: tuple[RGB, ...]
    light_direction: tuple[float, float, float] = (0.4, 0.3, 1.0)
    light_ambient: float = 0.6
    light_diffuse: float = 0.4


@dataclass(frozen=True)
class Layout:
    """Geometry of a family's tracks (metres, degrees)."""

    road_width: float
    straight_length: Range
    turn_radius: Range
    turn_angle: Range
    segment_weights: tuple[float, float, float]  # straight, left turn, right turn
    obstacle_probability: float  # chance that a straight long enough holds an on-road obstacle
    obstacle_kinds: dict[str, float] = field(default_factory=dict)  # kind -> weight
    roadside_per_100m: float = 1.0  # obstacles beside the road (not challenges, but collidable)
    buildings_per_100m: float = 0.0
    trees_per_100m: float = 0.0
    dashed_centre: bool = True


@dataclass(frozen=True)
class Family:
    name: str
    role: str  # "private" | "heldout" | "cloud"
    description: str
    look: Look
    layout: Layout
