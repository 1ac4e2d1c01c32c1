"""View culling for TinyRenderer.

TinyRenderer draws every triangle of every shape, and a triangle behind the camera can cost it a pass
over the whole image. Before each capture the world hides (alpha 0, which TinyRenderer skips) the bodies
whose bounding sphere lies outside a generous view wedge, and shows them again when they come into view.
The test is a pure function of the camera pose, so captures stay deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from sim.camera import CameraConfig, camera_pose


class Culler:
    def __init__(self, client: int, camera: CameraConfig) -> None:
        self.client = client
        self.camera = camera
        self._uids: list[int] = []
        self._centres: list[np.ndarray] = []
        self._radii: list[float] = []
        self._rgba: list[list[float]] = []
        aspect = camera.width / camera.height
        half_v = math.radians(camera.fov) / 2
        self.half_angle = math.atan(math.tan(half_v) * aspect) + math.radians(12)  # horizontal, with margin
        self.range = camera.far

    def add(self, uid: int, lo, hi, rgba: list[float]) -> None:
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self._uids.append(uid)
        self._centres.append((lo + hi)[:2] / 2)
        self._radii.append(float(np.linalg.norm((hi - lo)[:2]) / 2))
        self._rgba.append(list(rgba))

    def freeze(self) -> None:
        self.centres = np.array(self._centres).reshape(-1, 2)
        self.radii = np.array(self._radii)
        self.visible = np.ones(len(self._uids), dtype=bool)

    def visible_mask(self, x: float, y: float, yaw: float) -> np.ndarray:
        eye, _target = camera_pose(self.camera, x, y, yaw)
        d = self.centres - np.array(eye[:2])
        dist = np.hypot(d[:, 0], d[:, 1])
        ang = np.arctan2(d[:, 1], d[:, 0]) - yaw
        ang = np.abs((ang + np.pi) % (2 * np.pi) - np.pi)
        spread = np.arcsin(np.clip(self.radii / np.maximum(dist, 1e-6), 0.0, 1.0))
        inside = dist <= self.radii + 1.0
        return inside | ((dist - self.radii < self.range) & (ang - spread < self.half_angle))

    def update(self, x: float, y: float, yaw: float) -> None:
        mask = self.visible_mask(x, y, yaw)
        for k in np.flatnonzero(mask != self.visible):
            rgba = self._rgba[k] if mask[k] else [*self._rgba[k][:3], 0.0]
            p.changeVisualShape(self._uids[k], -1, rgbaColor=rgba, physicsClientId=self.client)
        self.visible = mask
