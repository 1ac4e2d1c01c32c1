"""A Gymnasium env: drive a car on a track of a family with one sensor (or all three).

Observation: the chosen sensor's image (``rgb`` H×W×3 uint8, ``depth`` H×W float32 in [0, 1],
``segmentation`` H×W uint8 class ids) or, with ``sensor="all"``, a dict of the three. Action: steering
in [-1, 1]. Reward: metres of progress along the road per step, less a small penalty for distance from
the reference path; the episode terminates on contact, leaving the road or turning the wrong way, and is
truncated after ``max_steps`` or at the end of the track. ``info["expert_steering"]`` is the expert's
label for the current state (for imitation).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.camera import CameraConfig, Frame
from sim.classes import NUM_CLASSES
from sim.driving import Drive
from sim.errors import check_name
from sim.generate import track_generate
from sim.sensors import SENSORS, observe
from sim.weather import WEATHERS, apply_weather


def _space(sensor: str, cam: CameraConfig) -> spaces.Box:
    h, w = cam.height, cam.width
    if sensor == "rgb":
        return spaces.Box(0, 255, (h, w, 3), np.uint8)
    if sensor == "depth":
        return spaces.Box(0.0, 1.0, (h, w), np.float32)
    return spaces.Box(0, NUM_CLASSES - 1, (h, w), np.uint8)


class DrivingEnv(gym.Env):
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        family: str = "town",
        track_seed: int = 0,
        sensor: str = "rgb",
        weather: str = "normal",
        severity: float = 0.6,
        camera: CameraConfig | None = None,
        max_steps: int = 400,
        track_length: float = 600.0,
        render_mode: str | None = None,
    ) -> None:
        check_name("sensor", sensor, (*SENSORS, "all"))
        check_name("weather", weather, WEATHERS)
        if render_mode is not None:
            check_name("render mode", render_mode, self.metadata["render_modes"])
        self.sensor, self.weather, self.severity = sensor, weather, severity
        self.camera = camera or CameraConfig()
        self.max_steps = max_steps
        self.render_mode = render_mode
        self.drive = Drive(track_generate(family, track_seed, track_length), self.camera)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        if sensor == "all":
            self.observation_space = spaces.Dict({s: _space(s, self.camera) for s in SENSORS})
        else:
            self.observation_space = _space(sensor, self.camera)
        self._frame: Frame | None = None
        self._steps = 0

    def _observe(self) -> Any:
        frame = self.drive.world.render()
        frame = apply_weather(frame, self.weather, self.severity, self.np_random, self.camera.depth_max)
        self._frame = frame
        if self.sensor == "all":
            return {s: observe(frame, s).copy() for s in SENSORS}
        return observe(frame, self.sensor).copy()

    def _info(self) -> dict[str, Any]:
        return {"expert_steering": self.drive.expert_steer(), "s": self.drive.s, "lateral": self.drive.lateral}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        track = self.drive.track
        start = float((options or {}).get("s", self.np_random.uniform(0.0, max(1.0, track.length - 100.0))))
        self.drive.reset(start)
        self._steps = 0
        return self._observe(), self._info()

    def step(self, action):
        steer = float(np.clip(np.asarray(action, dtype=np.float32).reshape(-1)[0], -1.0, 1.0))
        before = self.drive.s
        res = self.drive.step(steer)
        self._steps += 1
        half = self.drive.track.width / 2
        ref = float(self.drive.track.offset[self.drive.track.index(res.s)])
        reward = (res.s - before) - 0.1 * abs(res.lateral - ref) / half
        terminated = res.failed
        truncated = self._steps >= self.max_steps or res.s >= self.drive.track.length
        info = self._info() | {"collision": bool(res.touched), "off_road": res.off_road, "wrong_way": res.wrong_way}
        return self._observe(), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode == "rgb_array":
            if self._frame is None:
                self._frame = self.drive.world.render()
            return self._frame.rgb.copy()
        return None

    def close(self) -> None:
        self.drive.close()


gym.register(id="FilSim/Driving-v0", entry_point="sim.env:DrivingEnv")
