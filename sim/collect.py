"""Collecting demonstrations (or unlabeled scenes) with the expert, DART-style.

The car executes the expert's action plus a perturbation that is held for a few steps, so it drifts and
the data holds recovery situations; each frame is labelled with the expert's CLEAN action for the state
the car is in. If the perturbed car still ends up failing (contact, off the road, wrong way), the last
``drop_window`` frames of that episode are dropped, since they show the expert failing.

Output folder: ``meta.json`` and shards ``shard_00000.safetensors`` ... with arrays ``rgb`` (N, H, W, 3)
uint8, ``depth`` (N, H, W) float32 in [0, 1], ``segmentation`` (N, H, W) uint8 class ids (only the
sensors asked for; each at the camera's size unless ``sizes`` names another for it: one render per
distinct size, from the same pose), ``steering`` (N,) float32 (absent with ``unlabeled``), ``lane_steering`` (N,)
float32 (the expert's steering had it kept its lane through obstacles; what a ``targeted`` attacker
trains on, fil.faults; absent with ``unlabeled``) and ``episode`` (N,) int32 for splitting by episode.
No pickle anywhere: safetensors and JSON only.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fil.npfile import save_arrays
from sim.camera import CameraConfig
from sim.classes import CLASS_NAMES
from sim.driving import Drive
from sim.errors import check_name
from sim.families import family_get
from sim.generate import track_generate
from sim.sensors import SENSORS, observe, sensor_check
from sim.weather import WEATHERS, apply_weather

FORMAT_VERSION = 1


@dataclass(frozen=True)
class CollectConfig:
    family: str
    seed: int
    frames: int
    sensors: tuple[str, ...] = SENSORS
    unlabeled: bool = False
    weather: str = "normal"
    severity: float = 0.6
    dart_sigma: float = 0.15  # std of the steering perturbation
    hold: tuple[int, int] = (2, 6)  # a perturbation is held for this many steps
    episode_frames: int = 300
    # a frame is captured every ``stride`` steps (the car drives, perturbed, every step): a database of the
    # same size spread over ``stride`` times the road, so more distinct obstacles and turns, fewer near-copies
    stride: int = 1
    drop_window: int = 15
    shard_frames: int = 1000
    track_length: float = 900.0
    # (sensor, pixels) pairs: a sensor whose square frames differ from the camera's size (e.g. rgb at 96
    # beside depth and segmentation at 64 for a policy preset of that input size)
    sizes: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        family_get(self.family)
        for s in self.sensors:
            sensor_check(s)
        for s, px in self.sizes:
            sensor_check(s)
            if not isinstance(px, int) or not 8 <= px <= 1024:
                raise ValueError(f"{s}'s frame size must be a whole number of pixels in [8, 1024]; got {px!r}")
        if len({s for s, _ in self.sizes}) != len(self.sizes):
            raise ValueError("sizes names a sensor twice")
        check_name("weather", self.weather, WEATHERS)
        if self.frames < 1:
            raise ValueError("frames must be at least 1")
        if not isinstance(self.stride, int) or self.stride < 1:
            raise ValueError(f"stride must be a whole number of steps, at least 1; got {self.stride!r}")

    def size_of(self, sensor: str, camera: CameraConfig) -> int | None:
        """``sensor``'s frame size: its entry in ``sizes``, else None (the camera's own size)."""
        px = dict(self.sizes).get(sensor)
        return None if px is None or (px == camera.width == camera.height) else px


@dataclass
class CollectStats:
    frames: int = 0
    episodes: int = 0
    dropped: int = 0
    expert_failures: int = 0
    shards: int = 0


class _ShardWriter:
    def __init__(self, out: Path, cfg: CollectConfig) -> None:
        self.out, self.cfg = out, cfg
        self.buf: dict[str, list[np.ndarray]] = {}
        self.names: list[str] = []

    def add(self, arrays: dict[str, np.ndarray]) -> None:
        for k, v in arrays.items():
            self.buf.setdefault(k, []).append(v)
        if len(self.buf.get("episode", [])) >= self.cfg.shard_frames:
            self.flush()

    def flush(self) -> None:
        if not self.buf.get("episode"):
            return
        name = f"shard_{len(self.names):05d}.safetensors"
        save_arrays({k: np.stack(v) for k, v in self.buf.items()}, self.out / name)
        self.names.append(name)
        self.buf = {}


class _Renders:
    """The renders each frame needs: the camera's own where a sensor takes its size, and one per other size.
    The first keeps the collection's generator (for its weather), so a one-size collection is what it always
    was; every other size's weather draws from a generator of its own."""

    def __init__(self, cfg: CollectConfig, cam: CameraConfig, rng: np.random.Generator) -> None:
        self.cfg, self.cam = cfg, cam
        self.groups: dict[int | None, list[str]] = {}  # None: the camera's size
        for s in sorted(cfg.sensors, key=lambda s: cfg.size_of(s, cam) is not None):
            self.groups.setdefault(cfg.size_of(s, cam), []).append(s)
        self.rngs = {px: np.random.default_rng([int(cfg.seed), 7919, px]) for px in list(self.groups)[1:]}
        self.rngs[next(iter(self.groups))] = rng

    def observe(self, drive: Drive) -> dict[str, np.ndarray]:
        row = {}
        for px, sensors in self.groups.items():
            frame = drive.world.render(px)
            frame = apply_weather(frame, self.cfg.weather, self.cfg.severity, self.rngs[px], self.cam.depth_max)
            row |= {s: observe(frame, s) for s in sensors}
        return row


def _episode(
    cfg: CollectConfig, drive: Drive, renders: _Renders, rng: np.random.Generator, number: int, room: int
) -> tuple[list[dict[str, np.ndarray]], bool]:
    """One DART episode from the car's reset pose: its rows (at most ``room``, a row every ``cfg.stride``
    steps) and whether the perturbed expert failed."""
    episode: list[dict[str, np.ndarray]] = []
    noise, hold, step = 0.0, 0, 0
    while len(episode) < cfg.episode_frames and len(episode) < room:
        if drive.s > drive.track.length:
            break
        label = drive.expert_steer()
        if step % cfg.stride == 0:
            row = renders.observe(drive)
            if not cfg.unlabeled:
                row["steering"] = np.float32(label)
                row["lane_steering"] = np.float32(drive.expert_steer(avoid=False))
            row["episode"] = np.int32(number)
            episode.append(row)
        step += 1
        if hold <= 0:
            noise = float(rng.normal(0.0, cfg.dart_sigma))
            hold = int(rng.integers(cfg.hold[0], cfg.hold[1] + 1))
        hold -= 1
        if drive.step(label + noise).failed:
            return episode, True
    return episode, False


def collect(
    cfg: CollectConfig, out_dir: str | Path, camera: CameraConfig | None = None, progress: bool = True
) -> CollectStats:
    """Write ``cfg.frames`` frames of ``cfg.family`` (track ``cfg.seed``) to ``out_dir``."""
    cam = camera or CameraConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([int(cfg.seed), 7919])
    renders = _Renders(cfg, cam, rng)
    track = track_generate(cfg.family, cfg.seed, cfg.track_length)
    drive = Drive(track, cam)
    writer = _ShardWriter(out, cfg)
    stats = CollectStats()
    bar = tqdm(total=cfg.frames, desc=f"collect {cfg.family}/{cfg.seed}", unit="frame", disable=not progress)
    try:
        while stats.frames < cfg.frames:
            drive.reset(float(rng.uniform(0.0, max(1.0, track.length - 150.0))))
            episode, failed = _episode(cfg, drive, renders, rng, stats.episodes, cfg.frames - stats.frames)
            if failed:
                stats.expert_failures += 1
                cut = min(cfg.drop_window, len(episode))
                stats.dropped += cut
                episode = episode[: len(episode) - cut]
            for row in episode:
                writer.add(row)
            stats.frames += len(episode)
            stats.episodes += 1
            bar.update(len(episode))
        writer.flush()
    finally:
        drive.close()
        bar.close()
    stats.shards = len(writer.names)
    _write_meta(out, cfg, cam, stats, writer.names)
    return stats


def _write_meta(out: Path, cfg: CollectConfig, cam: CameraConfig, stats: CollectStats, shards: list[str]) -> None:
    """``meta.json``, written last: a folder with one is complete."""
    meta = {
        "format_version": FORMAT_VERSION,
        "config": {**asdict(cfg), "sensors": list(cfg.sensors), "sizes": [list(p) for p in cfg.sizes]},
        "camera": asdict(cam),
        "frame_sizes": {s: cfg.size_of(s, cam) or cam.width for s in cfg.sensors},  # square frames
        "classes": list(CLASS_NAMES),
        "stats": asdict(stats),
        "shards": shards,
        "labelled": not cfg.unlabeled,
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
