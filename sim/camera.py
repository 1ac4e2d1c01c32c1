"""The car's camera: one ``getCameraImage`` call gives RGB, depth and semantic segmentation.

Depth comes from PyBullet's non-linear z-buffer, linearised to metres along the optical axis
(``far*near/(far-(far-near)*z)``) and normalised by ``depth_max`` to [0, 1]; segmentation maps the
body-id mask through the world's body-to-class table.

PyBullet is imported by ``capture`` alone: what reads frames (the weather, the cloud's admin) needs no engine.

TinyRenderer samples pixel (row v, column u) at its lower-left corner: normalised device coordinates
``x = 2u/W - 1``, ``y = 2(H-1-v)/H - 1`` (not the pixel centre); ray tests that check depth use that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraConfig:
    width: int = 64
    height: int = 64
    fov: float = 70.0  # vertical field of view, degrees
    near: float = 0.1
    far: float = 100.0
    depth_max: float = 50.0  # metres mapped to normalised depth 1.0
    mount_height: float = 1.4  # metres above the ground
    mount_forward: float = 1.6  # metres ahead of the car's centre
    pitch: float = 6.0  # degrees looking down

    def __post_init__(self) -> None:
        if not (8 <= self.width <= 1024 and 8 <= self.height <= 1024):
            raise ValueError(f"camera size {self.width}x{self.height} must be between 8 and 1024 pixels")
        if not 0 < self.near < self.far:
            raise ValueError("camera needs 0 < near < far")


@dataclass
class Frame:
    """One capture of a scene by all three sensors."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 in [0, 1]: metres / depth_max, clipped
    depth_m: np.ndarray  # (H, W) float32, metres along the optical axis
    segmentation: np.ndarray  # (H, W) uint8 class ids

    def copy(self) -> Frame:
        return Frame(self.rgb.copy(), self.depth.copy(), self.depth_m.copy(), self.segmentation.copy())


@dataclass(frozen=True)
class Light:
    direction: tuple[float, float, float]
    ambient: float
    diffuse: float


def camera_pose(cfg: CameraConfig, x: float, y: float, yaw: float) -> tuple[list[float], list[float]]:
    """Eye and target points of the camera mounted on a car at (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    eye = [x + c * cfg.mount_forward, y + s * cfg.mount_forward, cfg.mount_height]
    dz = -math.tan(math.radians(cfg.pitch)) * 10.0
    target = [eye[0] + c * 10.0, eye[1] + s * 10.0, eye[2] + dz]
    return eye, target


def linearise_depth(zbuf: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metres from the depth buffer. TinyRenderer now and then writes NaN into the buffer for the pixels of
    a body seen from very close (measured: 771 pixels of one frame in a closed-loop run); those read as no
    return (the far plane), so no NaN ever reaches a sensor, the weather or a policy."""
    z = np.where(np.isfinite(zbuf), zbuf, 1.0)
    return (far * near / (far - (far - near) * z)).astype(np.float32)


def capture(
    client: int, cfg: CameraConfig, x: float, y: float, yaw: float, class_lut: np.ndarray, light: Light
) -> Frame:
    """Render the view of a car at (x, y, yaw) with every sensor at once."""
    import pybullet as p  # noqa: PLC0415 (here, so that Frame and the weather load without the engine: the cloud's web)

    eye, target = camera_pose(cfg, x, y, yaw)
    view = p.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(cfg.fov, cfg.width / cfg.height, cfg.near, cfg.far, physicsClientId=client)
    _w, _h, rgba, zbuf, mask = p.getCameraImage(
        cfg.width,
        cfg.height,
        view,
        proj,
        shadow=0,
        lightDirection=list(light.direction),
        lightAmbientCoeff=light.ambient,
        lightDiffuseCoeff=light.diffuse,
        lightSpecularCoeff=0.0,
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(cfg.height, cfg.width, 4)[..., :3].copy()
    depth_m = linearise_depth(np.asarray(zbuf, dtype=np.float32).reshape(cfg.height, cfg.width), cfg.near, cfg.far)
    mask_arr = np.asarray(mask, dtype=np.int64).reshape(cfg.height, cfg.width)
    seg = class_lut[np.clip(mask_arr + 1, 0, len(class_lut) - 1)]
    depth = np.clip(depth_m / cfg.depth_max, 0.0, 1.0).astype(np.float32)
    return Frame(rgb, depth, depth_m, seg.astype(np.uint8))
