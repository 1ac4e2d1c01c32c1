"""A PyBullet world built from a :class:`sim.track.Track`, with one car in it.

One physics client per world (``p.DIRECT``) and ``physicsClientId`` on every call, so many worlds can
live in one process. The car is a rigid box driven by a kinematic bicycle model: each control step the
steering angle moves toward the command at a limited rate, and the body's velocity is set from speed,
heading and yaw rate; PyBullet integrates the motion and detects and resolves contacts with obstacles.
The car has no visual shape, so its own camera never sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pybullet as p

from sim import primitives
from sim.camera import CameraConfig, Frame, Light, capture
from sim.classes import CLASS_ID
from sim.culling import Culler
from sim.meshes import Mesh, band_meshes, curb_meshes, dashed_meshes
from sim.primitives import MeshBuilder
from sim.textures import palette_file, texture_file
from sim.track import CAR_HALF_LENGTH, CAR_HALF_WIDTH, Track

MAX_STEER_RAD = 0.69  # steering command ±1 maps to this wheel angle


@dataclass(frozen=True)
class CarConfig:
    speed: float = 8.0  # m/s cruise
    wheelbase: float = 2.7
    control_dt: float = 0.1  # seconds per control step (one camera frame)
    substeps: int = 2
    steer_rate: float = 2.0  # rad/s: how fast the wheels follow the command


def _rgba(colour: tuple[int, int, int], alpha: float = 1.0) -> list[float]:
    return [colour[0] / 255, colour[1] / 255, colour[2] / 255, alpha]


class World:
    def __init__(self, track: Track, camera: CameraConfig | None = None, car: CarConfig | None = None) -> None:
        self.track = track
        self.camera = camera or CameraConfig()
        self.car_cfg = car or CarConfig()
        look = track.family.look
        self.light = Light(look.light_direction, look.light_ambient, look.light_diffuse)
        self.client = p.connect(p.DIRECT)
        self._classes: dict[int, int] = {}
        self.obstacle_of_body: dict[int, int] = {}
        self._culler = Culler(self.client, self.camera)
        try:
            self._build()
            self._culler.freeze()
        except BaseException:
            p.disconnect(self.client)
            raise
        self.class_lut = np.zeros(max(self._classes) + 2, dtype=np.uint8)
        for uid, cls in self._classes.items():
            self.class_lut[uid + 1] = cls
        self.steer_angle = 0.0
        self.reset_car(0.0)

    # -- building -------------------------------------------------------------------------------
    def _body(
        self,
        visual: int,
        cls: str,
        pos=(0, 0, 0),
        yaw: float = 0.0,
        collision: int = -1,
        rgba: list[float] | None = None,
        cull: bool = True,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> int:
        """A static body of class ``cls``; ``bounds`` (world AABB) is needed for visual-only bodies."""
        orn = p.getQuaternionFromEuler([0, 0, yaw])
        uid = p.createMultiBody(0, collision, visual, list(pos), orn, physicsClientId=self.client)
        self._classes[uid] = CLASS_ID[cls]
        if cull:
            lo, hi = bounds if bounds is not None else p.getAABB(uid, -1, physicsClientId=self.client)
            self._culler.add(uid, lo, hi, rgba or [1, 1, 1, 1])
        return uid

    def _mesh(
        self, mesh: Mesh, colour: tuple[int, int, int], cls: str, texture: int | None = None, collision: int = -1
    ) -> int:
        """A static mesh body; the ground (the one with a collision shape) is never culled."""
        vis = p.createVisualShape(
            p.GEOM_MESH,
            vertices=mesh.vertices.tolist(),
            indices=mesh.indices.tolist(),
            uvs=mesh.uvs.tolist(),
            normals=mesh.normals.tolist(),
            rgbaColor=[1, 1, 1, 1] if texture is not None else _rgba(colour),
            physicsClientId=self.client,
        )
        bounds = (mesh.vertices.min(0), mesh.vertices.max(0))
        rgba = [1, 1, 1, 1] if texture is not None else _rgba(colour)
        uid = self._body(vis, cls, collision=collision, rgba=rgba, cull=collision < 0, bounds=bounds)
        if texture is not None:
            p.changeVisualShape(uid, -1, textureUniqueId=texture, physicsClientId=self.client)
        return uid

    def _texture(self, colour: tuple[int, int, int], contrast: float, salt: int) -> int:
        path = texture_file(colour, contrast, self.track.seed * 1000 + salt)
        return p.loadTexture(path, physicsClientId=self.client)

    def _build(self) -> None:
        c, tr, look = self.client, self.track, self.track.family.look
        p.setGravity(0, 0, 0, physicsClientId=c)  # the car is velocity-driven; static props need none
        p.setTimeStep(self.car_cfg.control_dt / self.car_cfg.substeps, physicsClientId=c)
        # ground: a collision plane and a textured visual quad around the whole track
        lo, hi = tr.xy.min(0) - 250.0, tr.xy.max(0) + 250.0
        quad = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
        uvs = quad[:, :2] / 6.0
        ground = Mesh(quad, np.array([0, 1, 2, 0, 2, 3], dtype=np.int32), uvs, np.tile([0, 0, 1.0], (4, 1)))
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        gtex = self._texture(look.ground, look.ground_noise, 1)
        self.ground = self._mesh(ground, look.ground, "background", gtex, collision=plane)
        half = tr.width / 2
        rtex = self._texture(look.road, look.road_noise, 2)
        for m in band_meshes(tr, -half, half, 0.02):
            self._mesh(m, look.road, "road", rtex)
        for side in (-1.0, 1.0):
            edge = side * (half - 0.35)
            for m in band_meshes(tr, edge - 0.08, edge + 0.08, 0.03):
                self._mesh(m, look.marking, "lane_marking")
            for m in curb_meshes(tr, side, 0.3, 0.15):
                self._mesh(m, look.curb, "curb")
        if tr.family.layout.dashed_centre:
            for m in dashed_meshes(tr, 0.0, 0.15, 0.03, 3.0, 6.0):
                self._mesh(m, look.centre_marking, "lane_marking")
        for k, ob in enumerate(tr.obstacles):
            for uid in self._obstacle(ob):
                self.obstacle_of_body[uid] = k
        self._props()
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[CAR_HALF_LENGTH, CAR_HALF_WIDTH, 0.7], physicsClientId=c)
        self.car = p.createMultiBody(1200.0, box, -1, [0, 0, 0.75], physicsClientId=c)
        p.changeDynamics(self.car, -1, linearDamping=0, angularDamping=0, physicsClientId=c)

    def _obstacle(self, ob) -> list[int]:
        c = self.client
        if ob.kind in ("box", "parked_car"):
            body_h = ob.height if ob.kind == "box" else ob.height * 0.55
            ext = [ob.half_length, ob.half_width, body_h / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=ext, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=ext, rgbaColor=_rgba(ob.colour), physicsClientId=c)
            cls = "obstacle" if ob.kind == "box" else "vehicle"
            uids = [self._body(vis, cls, (ob.x, ob.y, body_h / 2), ob.yaw, col, _rgba(ob.colour))]
            if ob.kind == "parked_car":  # cabin, darker
                cab = [ob.half_length * 0.55, ob.half_width * 0.9, ob.height * 0.225]
                dark = tuple(int(v * 0.6) for v in ob.colour)
                cvis = p.createVisualShape(p.GEOM_BOX, halfExtents=cab, rgbaColor=_rgba(dark), physicsClientId=c)
                r = np.array([ob.half_length, ob.half_length, 2.0])
                centre = np.array([ob.x, ob.y, 0.0])
                uids.append(
                    self._body(
                        cvis,
                        "vehicle",
                        (ob.x, ob.y, body_h + cab[2]),
                        ob.yaw,
                        rgba=_rgba(dark),
                        bounds=(centre - r, centre + r),
                    )
                )
            return uids
        radius = ob.half_width if ob.kind == "pedestrian" else ob.half_width * 0.8
        h = ob.height * (0.85 if ob.kind == "pedestrian" else 1.0)
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=h, physicsClientId=c)
        builder = MeshBuilder()
        top = 0.35 if ob.kind == "cone" else 1.0  # cones taper
        v, n, t = primitives.cylinder(radius, h, (0.0, 0.0, -h / 2))
        v[len(v) // 2 :, :2] *= top
        builder.add(v, n, t, ob.colour)
        if ob.kind == "pedestrian":  # head
            builder.add(*primitives.sphere(0.13, (0.0, 0.0, h / 2 + 0.13), 6, 4), ob.colour)
        m = builder.mesh()
        vis = p.createVisualShape(
            p.GEOM_MESH,
            vertices=m.vertices.tolist(),
            indices=m.indices.tolist(),
            normals=m.normals.tolist(),
            rgbaColor=_rgba(ob.colour),
            physicsClientId=c,
        )
        cls = "pedestrian" if ob.kind == "pedestrian" else "obstacle"
        return [self._body(vis, cls, (ob.x, ob.y, h / 2), 0.0, col, _rgba(ob.colour))]

    def _props(self) -> None:
        """Scenery merged into one mesh per class and stretch of road, coloured by a palette texture."""
        groups: dict[tuple[str, int], MeshBuilder] = {}
        for prop in self.track.props:
            s, _lat = self.track.project(prop.x, prop.y)
            cls = "building" if prop.kind == "building" else "vegetation"
            b = groups.setdefault((cls, int(s // 150.0)), MeshBuilder())
            if prop.kind == "building":
                b.add(*primitives.box(prop.size, (prop.x, prop.y, prop.size[2]), prop.yaw), prop.colour)
            else:
                crown, trunk = prop.size[0], prop.size[1]
                b.add(*primitives.cylinder(0.25, trunk, (prop.x, prop.y, 0.0), sides=6), (90, 60, 30))
                b.add(*primitives.sphere(crown, (prop.x, prop.y, trunk + crown * 0.8)), prop.colour)
        for (cls, _region), builder in sorted(groups.items()):
            tex_path = palette_file(builder.palette_image())
            tex = p.loadTexture(tex_path, physicsClientId=self.client)
            self._mesh(builder.mesh(), (255, 255, 255), cls, tex)

    # -- driving -------------------------------------------------------------------------------
    def reset_car(self, s: float, lateral: float = 0.0, yaw_offset: float = 0.0) -> None:
        """Put the car on the track at arc length ``s``, aligned with the road, wheels set for its curve."""
        x, y, h = self.track.pose(s, lateral)
        self.yaw = h + yaw_offset
        orn = p.getQuaternionFromEuler([0, 0, self.yaw])
        p.resetBasePositionAndOrientation(self.car, [x, y, 0.75], orn, physicsClientId=self.client)
        p.resetBaseVelocity(self.car, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        kappa = float(self.track.curvature[self.track.index(s)])
        self.steer_angle = math.atan(self.car_cfg.wheelbase * kappa)
        self.x, self.y = x, y

    def step(self, steer: float) -> set[int]:
        """Drive one control step with ``steer`` in [-1, 1] (+ = left); returns the bodies the car touched."""
        cfg, c = self.car_cfg, self.client
        target = float(np.clip(steer, -1.0, 1.0)) * MAX_STEER_RAD
        max_delta = cfg.steer_rate * cfg.control_dt
        self.steer_angle += float(np.clip(target - self.steer_angle, -max_delta, max_delta))
        omega = cfg.speed * math.tan(self.steer_angle) / cfg.wheelbase
        touched: set[int] = set()
        for _ in range(cfg.substeps):
            vel = [cfg.speed * math.cos(self.yaw), cfg.speed * math.sin(self.yaw), 0.0]
            p.resetBaseVelocity(self.car, vel, [0, 0, omega], physicsClientId=c)
            p.stepSimulation(physicsClientId=c)
            pos, orn = p.getBasePositionAndOrientation(self.car, physicsClientId=c)
            self.yaw = p.getEulerFromQuaternion(orn)[2]
            for cp in p.getContactPoints(bodyA=self.car, physicsClientId=c):
                if cp[2] != self.ground:
                    touched.add(int(cp[2]))
        if touched or abs(pos[2] - 0.75) > 0.01:  # a knock may tilt the box: keep it upright
            p.resetBasePositionAndOrientation(
                self.car, [pos[0], pos[1], 0.75], p.getQuaternionFromEuler([0, 0, self.yaw]), physicsClientId=c
            )
        self.x, self.y = pos[0], pos[1]
        return touched

    def render(self, size: int | None = None) -> Frame:
        """The car's view by every sensor; with ``size``, square frames of that many pixels from the same
        mount, field of view and range (the culling depends only on those, not on the pixel count)."""
        self._culler.update(self.x, self.y, self.yaw)
        cam = self.camera if size is None else replace(self.camera, width=size, height=size)
        return capture(self.client, cam, self.x, self.y, self.yaw, self.class_lut, self.light)

    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
