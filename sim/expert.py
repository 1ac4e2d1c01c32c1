"""The expert driver: pure pursuit on the lane centre, swerving around obstacles by a lateral offset.

It reads the privileged state (the car's pose and the track's reference path), never the camera, and
labels each frame with its steering command in [-1, 1] (+1 = full left = +0.69 rad at the wheels).
"""

from __future__ import annotations

import math

from sim.track import Track
from sim.world import MAX_STEER_RAD


class Expert:
    """Pure pursuit with a speed-scaled look-ahead on :meth:`Track.reference`."""

    privileged = True
    sensor = None

    def __init__(self, track: Track, wheelbase: float = 2.7, lookahead: float = 6.0) -> None:
        self.track = track
        self.wheelbase = wheelbase
        self.lookahead = lookahead

    def steer(self, x: float, y: float, yaw: float, s: float, avoid: bool = True) -> float:
        """Steering in [-1, 1] for a car at (x, y, yaw) whose arc length along the track is about ``s``.
        ``avoid=False``: towards the centre line itself, as if there were no obstacles (what a driver that
        keeps its lane through them would do; recorded with every labelled frame as ``lane_steering``)."""
        if avoid:
            tx, ty = self.track.reference(s + self.lookahead)
        else:
            tx, ty, _ = self.track.pose(s + self.lookahead)
        dx, dy = tx - x, ty - y
        dist = max(1e-3, math.hypot(dx, dy))
        alpha = math.atan2(dy, dx) - yaw
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        delta = math.atan2(2.0 * self.wheelbase * math.sin(alpha), dist)
        return max(-1.0, min(1.0, delta / MAX_STEER_RAD))
