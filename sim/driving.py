"""One car on one track: step it, know where it is, and tell when it has failed.

Shared by the closed-loop evaluator, DART collection and the Gymnasium env, so that all three agree on
what leaving the road or hitting an obstacle means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.camera import CameraConfig
from sim.expert import Expert
from sim.track import CAR_HALF_WIDTH, Track
from sim.world import CarConfig, World

OFF_ROAD_MARGIN = 0.3  # a wheel this far past the road edge counts as leaving the road
WRONG_WAY = math.radians(90)


@dataclass(frozen=True)
class StepResult:
    s: float
    lateral: float
    heading_error: float
    touched: frozenset[int]  # obstacle indices (Track.obstacles) the car touched this step
    off_road: bool
    wrong_way: bool

    @property
    def failed(self) -> bool:
        return bool(self.touched) or self.off_road or self.wrong_way


class Drive:
    def __init__(self, track: Track, camera: CameraConfig | None = None, car: CarConfig | None = None) -> None:
        self.track = track
        self.world = World(track, camera, car)
        self.expert = Expert(track, self.world.car_cfg.wheelbase)
        self.s = 0.0
        self.lateral = 0.0

    def reset(self, s: float, lateral: float | None = None, yaw_offset: float = 0.0) -> None:
        """Car at ``s``; by default on the expert's reference path (so never inside an obstacle)."""
        if lateral is None:
            lateral = float(self.track.offset[self.track.index(s)])
        self.world.reset_car(s, lateral, yaw_offset)
        self.s, self.lateral = self.track.project(self.world.x, self.world.y, s)

    def expert_steer(self, avoid: bool = True) -> float:
        w = self.world
        return self.expert.steer(w.x, w.y, w.yaw, self.s, avoid=avoid)

    def step(self, steer: float) -> StepResult:
        w = self.world
        bodies = w.step(steer)
        self.s, self.lateral = self.track.project(w.x, w.y, self.s)
        heading = float(self.track.heading[self.track.index(self.s)])
        err = (w.yaw - heading + math.pi) % (2 * math.pi) - math.pi
        touched = frozenset(w.obstacle_of_body[b] for b in bodies if b in w.obstacle_of_body)
        off_road = abs(self.lateral) + CAR_HALF_WIDTH > self.track.width / 2 + OFF_ROAD_MARGIN
        return StepResult(self.s, self.lateral, err, touched, off_road, abs(err) > WRONG_WAY)

    def close(self) -> None:
        self.world.close()
