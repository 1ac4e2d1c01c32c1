"""Low-polygon meshes of boxes, cylinders and spheres, placed in world coordinates and merged.

PyBullet's TinyRenderer pays per shape and per triangle; its built-in spheres and cylinders are finely
tessellated. Scenery is therefore merged into a few meshes per stretch of road, coloured through a small
palette texture (each vertex's uv points at its colour's cell), which renders several times faster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.meshes import Mesh

PALETTE_CELLS = 8  # the palette texture is PALETTE_CELLS × PALETTE_CELLS colours


@dataclass
class MeshBuilder:
    """Accumulates triangles; ``colour_uv`` maps a colour to the uv of its palette cell."""

    palette: list[tuple[int, int, int]] = field(default_factory=list)
    _verts: list[np.ndarray] = field(default_factory=list)
    _norms: list[np.ndarray] = field(default_factory=list)
    _uvs: list[np.ndarray] = field(default_factory=list)
    _tris: list[np.ndarray] = field(default_factory=list)
    _count: int = 0

    def colour_uv(self, colour: tuple[int, int, int]) -> tuple[float, float]:
        if colour not in self.palette:
            if len(self.palette) >= PALETTE_CELLS * PALETTE_CELLS:
                colour = min(self.palette, key=lambda c: sum((a - b) ** 2 for a, b in zip(c, colour, strict=True)))
            else:
                self.palette.append(colour)
        k = self.palette.index(colour)
        return ((k % PALETTE_CELLS) + 0.5) / PALETTE_CELLS, ((k // PALETTE_CELLS) + 0.5) / PALETTE_CELLS

    def add(self, verts: np.ndarray, norms: np.ndarray, tris: np.ndarray, colour: tuple[int, int, int]) -> None:
        uv = self.colour_uv(colour)
        self._verts.append(verts)
        self._norms.append(norms)
        self._uvs.append(np.tile(uv, (len(verts), 1)))
        self._tris.append(tris + self._count)
        self._count += len(verts)

    @property
    def empty(self) -> bool:
        return self._count == 0

    def mesh(self) -> Mesh:
        return Mesh(
            np.concatenate(self._verts),
            np.concatenate(self._tris).astype(np.int32),
            np.concatenate(self._uvs),
            np.concatenate(self._norms),
        )

    def palette_image(self) -> np.ndarray:
        img = np.zeros((PALETTE_CELLS * 8, PALETTE_CELLS * 8, 3), dtype=np.uint8)
        for k, c in enumerate(self.palette):
            r, q = divmod(k, PALETTE_CELLS)
            img[r * 8 : (r + 1) * 8, q * 8 : (q + 1) * 8] = c
        return img[::-1].copy()  # TinyRenderer puts v = 0 at the bottom row of the image


def _place(verts: np.ndarray, norms: np.ndarray, pos: tuple[float, float, float], yaw: float):
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return verts @ rot.T + np.asarray(pos), norms @ rot.T


def box(half: tuple[float, float, float], pos: tuple[float, float, float], yaw: float = 0.0):
    """24 vertices (4 per face, flat normals), 12 triangles; ``pos`` is the box centre."""
    hx, hy, hz = half
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u, v = [a for a in range(3) if a != axis]
            quad = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                pnt = np.zeros(3)
                pnt[axis], pnt[u], pnt[v] = sign, a, b
                quad.append(pnt)
            quad = np.array(quad)
            if np.dot(np.cross(quad[1] - quad[0], quad[2] - quad[0]), n) < 0:
                quad = quad[::-1]
            faces.append((quad * [hx, hy, hz], np.tile(n, (4, 1))))
    verts = np.concatenate([f[0] for f in faces])
    norms = np.concatenate([f[1] for f in faces])
    tris = np.concatenate([np.array([0, 1, 2, 0, 2, 3]) + 4 * k for k in range(6)])
    v, n = _place(verts, norms, pos, yaw)
    return v, n, tris


def cylinder(radius: float, height: float, pos: tuple[float, float, float], sides: int = 8):
    """Side faces and a top cap; ``pos`` is the centre of the base."""
    ang = np.arange(sides) * 2 * math.pi / sides
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(sides)], axis=1)
    bottom, top = ring * [radius, radius, 0], ring * [radius, radius, 0] + [0, 0, height]
    verts = np.concatenate([bottom, top, [[0, 0, height]], top])
    norms = np.concatenate([ring, ring, [[0, 0, 1.0]], np.tile([0, 0, 1.0], (sides, 1))])
    tris = []
    for i in range(sides):
        j = (i + 1) % sides
        tris += [i, j, sides + j, i, sides + j, sides + i]
        tris += [2 * sides, 2 * sides + 1 + i, 2 * sides + 1 + j]
    return verts + np.asarray(pos), norms, np.array(tris)


def sphere(radius: float, pos: tuple[float, float, float], segments: int = 8, rings: int = 5):
    """A UV sphere with smooth normals."""
    verts = [[0, 0, 1.0]]
    for r in range(1, rings):
        phi = math.pi * r / rings
        for k in range(segments):
            th = 2 * math.pi * k / segments
            verts.append([math.sin(phi) * math.cos(th), math.sin(phi) * math.sin(th), math.cos(phi)])
    verts.append([0, 0, -1.0])
    verts = np.array(verts)
    tris = []
    last = len(verts) - 1
    for k in range(segments):
        tris += [0, 1 + k, 1 + (k + 1) % segments]
    for r in range(rings - 2):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        for k in range(segments):
            k1 = (k + 1) % segments
            tris += [a + k, b + k, b + k1, a + k, b + k1, a + k1]
    base = 1 + (rings - 2) * segments
    for k in range(segments):
        tris += [last, base + (k + 1) % segments, base + k]
    return verts * radius + np.asarray(pos), verts.copy(), np.array(tris)
