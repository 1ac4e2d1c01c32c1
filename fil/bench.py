"""Benchmarks of the learning core; every figure is printed beside its baseline from the same run.

* training samples/s of each preset and sensor at the preset's input size (64×64 but ``fine96``'s 96×96),
  batch 64, 2 threads, through the real input pipeline (a dataset folder on disk, preprocessing per batch);
  target for ``fast``: >= 2,000/s;
* a layer-transfer epoch on cached features against a full back-propagation epoch on the same data
  (target: >= 5× faster), and the one-time cost of filling the cache;
* the strict decoder's throughput in MB/s against plain ``safetensors.torch.load`` of the same bytes
  (target: the checks cost under 2× the plain load).

The frames are random arrays of the right shapes and dtypes: throughput does not depend on the pictures.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch
from safetensors.torch import load as safetensors_load

from fil.dataset import DatasetView, ShardDataset, dataset_write
from fil.policy import parameter_count, policy_build
from fil.presets import FRAME_SIZE, PRESET_NAMES, preset_get
from fil.sensors import SENSOR_NAMES
from fil.sources import DatasetSource
from fil.train import TrainConfig, train_bc
from fil.transfer import features_cache
from fil.wire import policy_decode, policy_encode

FAST_TARGET_SPS = 2000.0
TRANSFER_TARGET_SPEEDUP = 5.0
DECODE_TARGET_RATIO = 2.0
CLASSES = tuple(f"class{i}" for i in range(9))


def _synthetic(folder: str, frames: int, size: int = 64, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    dataset_write(
        folder,
        {
            "rgb": rng.integers(0, 256, (frames, size, size, 3), dtype=np.uint8),
            "depth": rng.random((frames, size, size), dtype=np.float32),
            "segmentation": rng.integers(0, len(CLASSES), (frames, size, size), dtype=np.uint8),
            "steering": rng.uniform(-1, 1, frames).astype(np.float32),
            "episode": (np.arange(frames) // 100).astype(np.int32),
        },
        CLASSES,
        shard_frames=500,
    )


def _epoch_time(model: torch.nn.Module, source, epochs: int = 1, channels_last: bool = True) -> float:
    cfg = TrainConfig(epochs=epochs, patience=epochs, batch_size=64, channels_last=channels_last)
    t = time.perf_counter()
    train_bc(model, source, None, cfg, progress=False)
    return (time.perf_counter() - t) / epochs


def _best_of(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def run_bench(quick: bool = False, log: Callable[[str], None] = print) -> dict:
    torch.set_num_threads(2)
    results: dict = {"threads": 2, "image": f"{FRAME_SIZE}x{FRAME_SIZE}", "batch": 64}
    frames = 640 if quick else 2560
    with tempfile.TemporaryDirectory() as root:
        tmp = f"{root}/{FRAME_SIZE}px"
        _synthetic(tmp, frames, FRAME_SIZE)
        sized = {FRAME_SIZE: tmp}  # a folder of frames at each preset's input size
        train_rows: dict = {}
        for preset in PRESET_NAMES:
            size = preset_get(preset).image_size
            if size not in sized:
                sized[size] = f"{root}/{size}px"
                _synthetic(sized[size], min(frames, 256 if quick else 640), size)
            for sensor in SENSOR_NAMES:
                ds = ShardDataset(sized[size], [sensor])
                n = frames if preset == "fast" else min(frames, 256 if quick else 640)
                src = DatasetSource(ds.all() if n == frames else _head(ds, n), sensor)
                model = policy_build(sensor, preset, ds.num_classes)
                _epoch_time(model, DatasetSource(_head(ds, 128), sensor))  # warm-up: first reads, allocator
                sps = n / _best_of(lambda m=model, s=src: _epoch_time(m, s), 1 if quick else 2)
                train_rows[f"{preset}/{sensor}"] = {
                    "samples_per_s": round(sps),
                    "params": parameter_count(model),
                    "image": f"{size}x{size}",
                }
                target = f"(target >= {FAST_TARGET_SPS:.0f}/s: {'met' if sps >= FAST_TARGET_SPS else 'NOT met'})"
                log(
                    f"train {preset:6s} {sensor:12s} {size:3d} px {parameter_count(model):>9,} params  "
                    f"{sps:7.0f} samples/s  "
                    f"{target if preset == 'fast' else ''}"
                )
        results["train"] = train_rows
        results["layout"] = _layout_rows(tmp, frames, 1 if quick else 2, log)

        ds = ShardDataset(tmp, ["rgb"])
        src = DatasetSource(ds.all(), "rgb")
        full = _best_of(lambda: _epoch_time(policy_build("rgb"), src), 2)
        guide = policy_build("rgb")
        t = time.perf_counter()
        cache = features_cache(guide.features, src)
        cache_s = time.perf_counter() - t
        head_epoch = _best_of(lambda: _epoch_time(guide.head, cache, 3), 2)
        speedup = full / head_epoch
        results["transfer"] = {
            "frames": frames,
            "full_backprop_epoch_s": round(full, 4),
            "cached_head_epoch_s": round(head_epoch, 4),
            "speedup": round(speedup, 1),
            "cache_fill_s": round(cache_s, 4),
            "target_met": speedup >= TRANSFER_TARGET_SPEEDUP,
        }
        log(
            f"transfer epoch on {frames} frames: full backprop {full:.3f} s, cached features {head_epoch:.4f} s "
            f"-> {speedup:.1f}x (target >= {TRANSFER_TARGET_SPEEDUP:.0f}x: "
            f"{'met' if speedup >= TRANSFER_TARGET_SPEEDUP else 'NOT met'}); filling the cache once {cache_s:.3f} s"
        )

    dec: dict = {}
    for preset in PRESET_NAMES:
        data = policy_encode(policy_build("rgb", preset))
        reps = 5 if quick else 20
        plain = _best_of(lambda d=data: _timed(lambda: safetensors_load(d)), reps)
        strict = _best_of(lambda d=data: _timed(lambda: policy_decode(d)), reps)
        mb = len(data) / 1e6
        ratio = strict / plain
        dec[preset] = {
            "mb": round(mb, 2),
            "plain_mb_per_s": round(mb / plain),
            "decoder_mb_per_s": round(mb / strict),
            "ratio": round(ratio, 2),
            "target_met": ratio < DECODE_TARGET_RATIO,
        }
        log(
            f"decode {preset:5s} {mb:6.2f} MB: plain safetensors {mb / plain:7.0f} MB/s, strict decoder "
            f"{mb / strict:7.0f} MB/s -> {ratio:.2f}x the plain load (target < {DECODE_TARGET_RATIO:.0f}x: "
            f"{'met' if ratio < DECODE_TARGET_RATIO else 'NOT met'})"
        )
    results["decode"] = dec
    return results


def _layout_rows(folder: str, frames: int, repeats: int, log: Callable[[str], None]) -> dict:
    """The layout the trainer runs in (channels-last) beside the default one: `fast`, the same frames."""
    rows: dict = {}
    for sensor in SENSOR_NAMES:
        ds = ShardDataset(folder, [sensor])
        src = DatasetSource(ds.all(), sensor)
        sps = {}
        for cl in (False, True):
            model = policy_build(sensor, "fast", ds.num_classes)
            _epoch_time(model, DatasetSource(_head(ds, 128), sensor), channels_last=cl)  # warm-up
            sps[cl] = frames / _best_of(lambda m=model, s=src, c=cl: _epoch_time(m, s, channels_last=c), repeats)
        rows[sensor] = {
            "default_samples_per_s": round(sps[False]),
            "channels_last_samples_per_s": round(sps[True]),
            "speedup": round(sps[True] / sps[False], 2),
        }
        log(
            f"train fast   {sensor:12s} channels-last {sps[True]:7.0f} samples/s, default layout "
            f"{sps[False]:7.0f} samples/s -> {sps[True] / sps[False]:.2f}x"
        )
    return rows


def _head(ds: ShardDataset, n: int) -> DatasetView:
    return DatasetView(ds, np.arange(n))


def _timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t
