"""Procedural textures (seeded value noise) written once to a cache folder for PyBullet's loadTexture."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np


def _cache_dir() -> Path:
    root = Path(os.environ.get("FIL_SIM_CACHE", Path(tempfile.gettempdir()) / "fil_sim_cache"))
    path = root / "textures"
    path.mkdir(parents=True, exist_ok=True)
    return path


def noise_texture(colour: tuple[int, int, int], contrast: float, seed: int, size: int = 64) -> np.ndarray:
    """A size×size RGB texture: ``colour`` modulated by two octaves of smooth noise of ``contrast``."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size), dtype=np.float32)
    for cells, weight in ((8, 0.6), (32, 0.4)):
        coarse = rng.standard_normal((cells, cells)).astype(np.float32)
        # wrap-around so the tile repeats without seams
        tiled = np.tile(coarse, (3, 3))
        up = cv2.resize(tiled, (size * 3, size * 3), interpolation=cv2.INTER_CUBIC)[size : 2 * size, size : 2 * size]
        img += weight * up
    img /= max(1e-6, float(np.abs(img).max()))
    out = np.asarray(colour, dtype=np.float32)[None, None, :] * (1.0 + contrast * img[..., None])
    return np.clip(out, 0, 255).astype(np.uint8)


def palette_file(image: np.ndarray) -> str:
    """Path of a PNG holding ``image`` (RGB), cached by content."""
    key = hashlib.sha256(image.tobytes()).hexdigest()[:16]
    return _write_once(f"palette_{key}.png", image)


def _write_once(name: str, image: np.ndarray) -> str:
    path = _cache_dir() / name
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp.png")
        cv2.imwrite(str(tmp), image[..., ::-1])
        os.replace(tmp, path)  # atomic: parallel workers never read half a file
    return str(path)


def texture_file(colour: tuple[int, int, int], contrast: float, seed: int) -> str:
    """Path of a PNG holding :func:`noise_texture` (written on first use, then reused)."""
    key = hashlib.sha256(repr((colour, round(contrast, 4), seed)).encode()).hexdigest()[:16]
    path = _cache_dir() / f"noise_{key}.png"
    if path.exists():
        return str(path)
    return _write_once(path.name, noise_texture(colour, contrast, seed))
