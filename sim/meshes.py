"""Triangle meshes for the road surface, lane markings and curbs, built from the centre line.

All meshes are visual only (the car drives on the ground plane, and leaving the road is measured from
geometry); they are cut into chunks so that no single PyBullet shape holds too many vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.track import DS, Track

CHUNK_METRES = 120.0


@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3)
    indices: np.ndarray  # (T*3,)
    uvs: np.ndarray  # (V, 2)
    normals: np.ndarray  # (V, 3)


def _strip(left: np.ndarray, right: np.ndarray, v: np.ndarray, normal: tuple[float, float, float]) -> Mesh:
    """A quad strip between two (N, 3) polylines; faces wound counter-clockwise seen from ``normal``."""
    n = len(left)
    verts = np.empty((2 * n, 3))
    verts[0::2], verts[1::2] = right, left
    uvs = np.empty((2 * n, 2))
    uvs[0::2, 0], uvs[1::2, 0] = 0.0, 1.0
    uvs[0::2, 1] = uvs[1::2, 1] = v
    k = np.arange(n - 1) * 2
    tris = np.stack([k, k + 2, k + 1, k + 1, k + 2, k + 3], axis=1).reshape(-1)
    normals = np.tile(np.asarray(normal, dtype=float), (2 * n, 1))
    return Mesh(verts, tris.astype(np.int32), uvs, normals)


def _offset_line(track: Track, idx: np.ndarray, lateral: float, z: float) -> np.ndarray:
    h = track.heading[idx]
    x = track.xy[idx, 0] - np.sin(h) * lateral
    y = track.xy[idx, 1] + np.cos(h) * lateral
    return np.stack([x, y, np.full_like(x, z)], axis=1)


def _chunks(track: Track, step: int = 4) -> list[np.ndarray]:
    idx = np.arange(0, len(track.xy), step)
    if idx[-1] != len(track.xy) - 1:
        idx = np.append(idx, len(track.xy) - 1)
    per = max(2, int(CHUNK_METRES / (step * DS)))
    return [idx[i : i + per + 1] for i in range(0, len(idx) - 1, per)]


def band_meshes(track: Track, lat_right: float, lat_left: float, z: float, tile: float = 8.0) -> list[Mesh]:
    """A flat band between two lateral offsets along the whole track, texture tiled every ``tile`` m."""
    out = []
    for idx in _chunks(track):
        right = _offset_line(track, idx, lat_right, z)
        left = _offset_line(track, idx, lat_left, z)
        out.append(_strip(left, right, idx * DS / tile, (0.0, 0.0, 1.0)))
    return out


def dashed_meshes(track: Track, lateral: float, width: float, z: float, on: float, off: float) -> list[Mesh]:
    """Dashes ``on`` metres long every ``on + off`` metres, merged into chunked meshes."""
    meshes: list[Mesh] = []
    verts: list[np.ndarray] = []
    period = on + off
    n_dash = int(track.s[-1] / period)
    for d in range(n_dash):
        i0, i1 = track.index(d * period), track.index(d * period + on)
        idx = np.array([i0, (i0 + i1) // 2, i1])
        right = _offset_line(track, idx, lateral - width / 2, z)
        left = _offset_line(track, idx, lateral + width / 2, z)
        verts.append(np.stack([right, left], axis=1).reshape(-1, 3))
        if len(verts) == 40 or d == n_dash - 1:
            meshes.append(_dash_mesh(verts))
            verts = []
    return meshes


def _dash_mesh(dashes: list[np.ndarray]) -> Mesh:
    vs, ts = [], []
    for k, v in enumerate(dashes):
        base = k * 6
        vs.append(v)
        ts.append(base + np.array([0, 2, 1, 1, 2, 3, 2, 4, 3, 3, 4, 5]))
    verts = np.concatenate(vs)
    uvs = np.zeros((len(verts), 2))
    return Mesh(verts, np.concatenate(ts).astype(np.int32), uvs, np.tile([0.0, 0.0, 1.0], (len(verts), 1)))


def curb_meshes(track: Track, side: float, width: float, height: float) -> list[Mesh]:
    """A raised curb on one side (``side`` = +1 left, -1 right): its top and the face toward the road."""
    half = track.width / 2
    out = []
    for idx in _chunks(track):
        inner = side * half
        outer = side * (half + width)
        if side > 0:
            top = _strip(
                _offset_line(track, idx, outer, height), _offset_line(track, idx, inner, height), idx, (0, 0, 1)
            )
            face = _strip(
                _offset_line(track, idx, inner, height), _offset_line(track, idx, inner, 0.0), idx, (0, -1, 0)
            )
        else:
            top = _strip(
                _offset_line(track, idx, inner, height), _offset_line(track, idx, outer, height), idx, (0, 0, 1)
            )
            face = _strip(_offset_line(track, idx, inner, 0.0), _offset_line(track, idx, inner, height), idx, (0, 1, 0))
        h = np.repeat(track.heading[idx], 2)
        face.normals = np.stack([np.sin(h) * side, -np.cos(h) * side, np.zeros_like(h)], axis=1)
        nv = len(top.vertices)
        out.append(
            Mesh(
                np.concatenate([top.vertices, face.vertices]),
                np.concatenate([top.indices, face.indices + nv]).astype(np.int32),
                np.concatenate([top.uvs, face.uvs]),
                np.concatenate([top.normals, face.normals]),
            )
        )
    return out
