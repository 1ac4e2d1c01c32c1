"""The cloud's frame sizes (``FIL_FRAME_SIZES``: every sensor's square size in the scene database) and the
presets that fit them: an upload or a guide of a preset whose input size is not its sensor's is refused
before anything is stored or queued, with the sizes named."""

from __future__ import annotations

import json
from pathlib import Path

from django.conf import settings

from cloud_server.federation.errors import FederationError
from fil.presets import PRESET_NAMES, preset_get, presets_of_size


class PresetMisfit(FederationError):
    status = 400
    code = "preset_misfit"


def cloud_preset_names() -> tuple[str, ...]:
    """The presets of any of the cloud's frame sizes (the choices of an upload's or a round's preset)."""
    sizes = set(settings.FIL_FRAME_SIZES.values())
    return tuple(n for n in PRESET_NAMES if preset_get(n).image_size in sizes)


def sizes_text() -> str:
    """``the cloud's 64x64 frames``, or with sensors of other sizes ``the cloud's frames (rgb 96x96; depth,
    segmentation 64x64)``."""
    by_size: dict[int, list[str]] = {}
    for sensor, px in settings.FIL_FRAME_SIZES.items():
        by_size.setdefault(px, []).append(sensor)
    if len(by_size) == 1:
        (px,) = by_size
        return f"the cloud's {px}x{px} frames"
    parts = "; ".join(f"{', '.join(sensors)} {px}x{px}" for px, sensors in sorted(by_size.items(), reverse=True))
    return f"the cloud's frames ({parts})"


def preset_misfit(sensor: str, preset: str) -> str | None:
    """Why ``preset`` cannot serve ``sensor`` on this cloud (its input size is not the sensor's frame size),
    or None when it fits. Unknown names are the callers' to refuse."""
    px = settings.FIL_FRAME_SIZES.get(sensor)
    if px is None or preset not in PRESET_NAMES or preset_get(preset).image_size == px:
        return None
    have = preset_get(preset).image_size
    return (
        f"preset {preset!r} takes {have}x{have} frames but this cloud's {sensor} frames are {px}x{px}; "
        f"the presets for {sensor} here: {', '.join(presets_of_size(px))}"
    )


def preset_check(sensor: str, preset: str) -> None:
    """Raise :class:`PresetMisfit` (400) where ``preset`` does not fit ``sensor``'s frames."""
    why = preset_misfit(sensor, preset)
    if why:
        raise PresetMisfit(why, sensor=sensor, preset=preset)


def collection_frame_sizes(folder: str | Path) -> dict[str, int] | None:
    """Each sensor's frame size in a scene collection's folder (its ``meta.json``; a collection from before
    sizes were recorded is its camera's size), or None where the folder holds no readable collection."""
    try:
        meta = json.loads((Path(folder) / "meta.json").read_text())
        sensors = meta["config"]["sensors"]
        return {s: int(meta.get("frame_sizes", {}).get(s, meta["camera"]["width"])) for s in sensors}
    except (OSError, ValueError, KeyError, TypeError):
        return None
