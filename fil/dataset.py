"""Demonstrations and scenes on disk, read in bounded memory.

A dataset folder is what a robot (or the cloud's scene capture) writes, chunk by chunk:

* ``meta.json``: ``format_version`` (1), ``classes`` (the segmentation class table; K = its length),
  ``shards`` (file names in order), ``labelled`` and ``config.sensors``;
* ``shard_NNNNN.safetensors``: arrays ``rgb`` (N, H, W, 3) uint8, ``depth`` (N, H, W) float32 in [0, 1],
  ``segmentation`` (N, H, W) uint8 class ids, ``steering`` (N,) float32 in [-1, 1] (labelled data only),
  ``lane_steering`` (N,) float32 (labelled data collected since 2026-12-16: the expert's steering without
  its obstacle avoidance, read with :meth:`ShardDataset.row_values`) and ``episode`` (N,) int32.

Frames are private: they never leave the robot; only the models trained on them do. No pickle anywhere.

:class:`ShardDataset` opens one or several folders. It reads the small per-row arrays (episode, steering)
at once and the image arrays lazily, per shard, keeping at most ``cache_bytes`` of them in memory (least
recently used shards are dropped). If everything fits, an epoch after the first reads nothing from disk;
if not, each epoch streams the shards in a shuffled order and shuffles rows within windows of shards
that fit. The validation split is by episode, never by frame, so that near-identical neighbouring frames
do not sit on both sides of it.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors import safe_open

from fil.errors import DatasetError
from fil.npfile import save_arrays
from fil.sensors import SENSOR_NAMES

FORMAT_VERSION = 1
DEFAULT_CACHE_BYTES = 2 * 1024**3
_RAW_DTYPES = {"rgb": np.uint8, "depth": np.float32, "segmentation": np.uint8}


@dataclass(frozen=True)
class _Shard:
    path: Path
    folder: int
    start: int  # global index of its first row
    rows: int
    nbytes: int  # bytes of the image arrays this dataset reads from it


class ShardDataset:
    """Rows of one or more dataset folders, with the image arrays of ``keys`` (sensor names)."""

    def __init__(
        self,
        folders: str | Path | Sequence[str | Path],
        keys: Sequence[str],
        *,
        labels: np.ndarray | None = None,
        require_labels: bool = True,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
    ) -> None:
        folders = [folders] if isinstance(folders, str | Path) else list(folders)
        if not folders:
            raise DatasetError("no dataset folders given")
        for k in keys:
            if k not in SENSOR_NAMES:
                raise DatasetError(f"unknown sensor {k!r}; valid names are: {', '.join(SENSOR_NAMES)}")
        self.keys = tuple(keys)
        self.cache_bytes = int(cache_bytes)
        self.folders = [Path(f) for f in folders]
        self.shards: list[_Shard] = []
        episodes, steering, classes = [], [], None
        for fi, folder in enumerate(self.folders):
            meta = self._meta(folder)
            if classes is not None and meta["classes"] != classes:
                raise DatasetError(f"{folder}: its class table differs from that of {self.folders[0]}")
            classes = meta["classes"]
            missing = [k for k in self.keys if k not in meta.get("config", {}).get("sensors", [])]
            if missing:
                raise DatasetError(f"{folder}: holds no {', '.join(missing)} frames")
            for name in meta["shards"]:
                ep, st, nbytes, rows = self._index_shard(folder / name, require_labels and labels is None)
                start = sum(s.rows for s in self.shards)
                self.shards.append(_Shard(folder / name, fi, start, rows, nbytes))
                episodes.append(ep)
                steering.append(st)
        self.class_names: tuple[str, ...] = tuple(classes or ())
        self.num_classes = len(self.class_names)
        self.episode = np.concatenate(episodes) if episodes else np.zeros(0, np.int32)
        self.folder_of_row = np.concatenate(
            [np.full(s.rows, s.folder, np.int32) for s in self.shards] or [np.zeros(0, np.int32)]
        )
        n = len(self.episode)
        if labels is not None:
            labels = np.asarray(labels, dtype=np.float32)
            if labels.shape != (n,):
                raise DatasetError(f"labels have shape {labels.shape}; the dataset has {n} rows")
            if not np.isfinite(labels).all():
                raise DatasetError("labels contain NaN or infinite values")
            self.steering: np.ndarray | None = labels
        elif all(s is not None for s in steering):
            self.steering = np.concatenate(steering) if steering else np.zeros(0, np.float32)
        else:
            self.steering = None
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self.loaded_bytes = 0
        self.peak_loaded_bytes = 0
        self.shard_reads = 0

    # ---- opening -------------------------------------------------------------------------------------
    @staticmethod
    def _meta(folder: Path) -> dict:
        path = folder / "meta.json"
        try:
            meta = json.loads(path.read_text())
        except FileNotFoundError:
            raise DatasetError(f"{path}: missing; is {folder} a dataset folder?") from None
        except json.JSONDecodeError as e:
            raise DatasetError(f"{path}: not valid JSON ({e})") from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise DatasetError(f"{path}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
        if not isinstance(meta.get("classes"), list) or not isinstance(meta.get("shards"), list):
            raise DatasetError(f"{path}: needs a 'classes' list and a 'shards' list")
        return meta

    def _index_shard(self, path: Path, require_labels: bool) -> tuple[np.ndarray, np.ndarray | None, int, int]:
        try:
            with safe_open(str(path), framework="numpy") as f:
                names = set(f.keys())
                if "episode" not in names:
                    raise DatasetError(f"{path}: has no 'episode' array")
                ep = f.get_tensor("episode").astype(np.int32)
                steering = f.get_tensor("steering").astype(np.float32) if "steering" in names else None
                nbytes = 0
                for k in self.keys:
                    if k not in names:
                        raise DatasetError(f"{path}: has no {k!r} array")
                    shape = f.get_slice(k).get_shape()
                    if shape[0] != len(ep):
                        raise DatasetError(f"{path}: {k} has {shape[0]} rows but episode has {len(ep)}")
                    nbytes += int(np.prod(shape)) * np.dtype(_RAW_DTYPES[k]).itemsize
        except FileNotFoundError:
            raise DatasetError(f"{path}: listed in meta.json but missing") from None
        except DatasetError:
            raise
        except Exception as e:
            raise DatasetError(f"{path}: not a readable safetensors shard ({e})") from None
        if require_labels and steering is None:
            raise DatasetError(f"{path}: has no steering labels (an unlabeled collection?)")
        return ep, steering, nbytes, len(ep)

    # ---- reading -------------------------------------------------------------------------------------
    def row_values(self, key: str) -> np.ndarray:
        """A per-row float array other than the steering (e.g. ``lane_steering``), over every shard, in row
        order; a DatasetError names the first shard without it or with the wrong length."""
        parts = []
        for shard in self.shards:
            with safe_open(str(shard.path), framework="numpy") as f:
                if key not in set(f.keys()):
                    raise DatasetError(f"{shard.path}: has no {key!r} array (collected before it was recorded?)")
                a = f.get_tensor(key)
            if a.shape != (shard.rows,):
                raise DatasetError(f"{shard.path}: {key} has shape {a.shape}, expected ({shard.rows},)")
            parts.append(a.astype(np.float32))
        return np.concatenate(parts) if parts else np.zeros(0, np.float32)

    def __len__(self) -> int:
        return len(self.episode)

    @property
    def image_shape(self) -> tuple[int, int]:
        if not self.shards:
            return (0, 0)
        with safe_open(str(self.shards[0].path), framework="numpy") as f:
            return tuple(f.get_slice(self.keys[0]).get_shape()[1:3]) if self.keys else (0, 0)

    def frame_size_of(self, key: str) -> tuple[int, int]:
        """(height, width) of ``key``'s frames (sensors may differ: a collection with ``sizes``)."""
        if key not in self.keys:
            raise DatasetError(f"the dataset was opened without {key!r} frames (keys {self.keys})")
        if not self.shards:
            return (0, 0)
        with safe_open(str(self.shards[0].path), framework="numpy") as f:
            return tuple(f.get_slice(key).get_shape()[1:3])

    def _load(self, si: int) -> dict[str, np.ndarray]:
        if si in self._cache:
            self._cache.move_to_end(si)
            return self._cache[si]
        shard = self.shards[si]
        while self._cache and self.loaded_bytes + shard.nbytes > self.cache_bytes:
            _, old = self._cache.popitem(last=False)
            self.loaded_bytes -= sum(a.nbytes for a in old.values())
        with safe_open(str(shard.path), framework="numpy") as f:
            arrays = {k: f.get_tensor(k) for k in self.keys}
        for k, a in arrays.items():
            if a.dtype != _RAW_DTYPES[k]:
                raise DatasetError(f"{shard.path}: {k} is {a.dtype}, expected {np.dtype(_RAW_DTYPES[k])}")
        self.shard_reads += 1
        self._cache[si] = arrays
        self.loaded_bytes += sum(a.nbytes for a in arrays.values())
        self.peak_loaded_bytes = max(self.peak_loaded_bytes, self.loaded_bytes)
        return arrays

    def all(self) -> DatasetView:
        return DatasetView(self, np.arange(len(self)))

    def split(self, val_fraction: float = 0.2, seed: int = 0) -> tuple[DatasetView, DatasetView]:
        """Train and validation views; whole episodes go to one side (at least one to each if possible)."""
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must lie in [0, 1); got {val_fraction}")
        groups = np.unique(np.stack([self.folder_of_row, self.episode], axis=1), axis=0)
        rng = np.random.default_rng([seed, 104729])
        order = rng.permutation(len(groups))
        n_val = round(val_fraction * len(groups))
        if val_fraction > 0 and len(groups) >= 2:
            n_val = min(max(n_val, 1), len(groups) - 1)
        val_groups = groups[order[:n_val]]
        key = self.folder_of_row.astype(np.int64) * (1 << 32) + self.episode.astype(np.int64)
        val_keys = val_groups[:, 0].astype(np.int64) * (1 << 32) + val_groups[:, 1].astype(np.int64)
        is_val = np.isin(key, val_keys)
        return DatasetView(self, np.flatnonzero(~is_val)), DatasetView(self, np.flatnonzero(is_val))


class DatasetView:
    """A subset of a dataset's rows (sorted global indices) that can be iterated in batches."""

    def __init__(self, dataset: ShardDataset, rows: np.ndarray) -> None:
        self.dataset = dataset
        self.rows = np.sort(np.asarray(rows, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.rows)

    def labels(self) -> np.ndarray:
        if self.dataset.steering is None:
            raise DatasetError("this dataset has no steering labels")
        return self.dataset.steering[self.rows]

    def episodes(self) -> set[tuple[int, int]]:
        d = self.dataset
        return set(zip(d.folder_of_row[self.rows].tolist(), d.episode[self.rows].tolist(), strict=True))

    def batches(self, batch_size: int, shuffle: bool = False, seed: int = 0) -> Iterator[dict[str, np.ndarray]]:
        """Dicts of ``keys`` arrays plus ``index`` (global rows) and ``steering`` (if labelled).

        Without shuffling, rows come in global order. With it, the shard order is shuffled and rows are
        shuffled within windows of as many shards as ``cache_bytes`` holds (all of them if they fit).
        """
        d = self.dataset
        starts = np.array([s.start for s in d.shards], dtype=np.int64)
        shard_of = np.searchsorted(starts, self.rows, side="right") - 1
        rng = np.random.default_rng([seed, 15485863])
        present = np.unique(shard_of)
        if shuffle:
            present = rng.permutation(present)
        biggest = max((d.shards[s].nbytes for s in present), default=1)
        window = max(1, d.cache_bytes // max(biggest, 1))
        carry: list[tuple[np.ndarray, np.ndarray]] = []  # (shard ids, global rows) not yet yielded
        for w in range(0, len(present), window):
            chosen = present[w : w + window]
            mask = np.isin(shard_of, chosen)
            sh, rows = shard_of[mask], self.rows[mask]
            if shuffle:
                p = rng.permutation(len(rows))
                sh, rows = sh[p], rows[p]
            if carry:
                sh = np.concatenate([carry[0][0], sh])
                rows = np.concatenate([carry[0][1], rows])
                carry = []
            last_window = w + window >= len(present)
            full = len(rows) if last_window else (len(rows) // batch_size) * batch_size
            for b in range(0, full, batch_size):
                yield self._gather(sh[b : b + batch_size], rows[b : b + batch_size])
            if full < len(rows):
                carry = [(sh[full:], rows[full:])]

    def _gather(self, sh: np.ndarray, rows: np.ndarray) -> dict[str, np.ndarray]:
        d = self.dataset
        order = np.argsort(sh, kind="stable")
        sh, rows = sh[order], rows[order]
        parts: dict[str, list[np.ndarray]] = {k: [] for k in d.keys}
        for s in np.unique(sh):
            arrays = d._load(int(s))
            local = rows[sh == s] - d.shards[s].start
            for k in d.keys:
                parts[k].append(arrays[k][local])
        out = {k: np.concatenate(v) for k, v in parts.items()}
        out["index"] = rows
        if d.steering is not None:
            out["steering"] = d.steering[rows]
        return out


def dataset_write(
    folder: str | Path,
    arrays: dict[str, np.ndarray],
    classes: Sequence[str],
    shard_frames: int = 1000,
    extra_meta: dict | None = None,
) -> Path:
    """Write in-memory arrays as a dataset folder (the format above): ``arrays`` holds sensor arrays,
    ``episode`` and optionally ``steering``, all with the same number of rows."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if "episode" not in arrays:
        raise DatasetError("a dataset needs an 'episode' array to split by")
    n = len(arrays["episode"])
    if any(len(a) != n for a in arrays.values()):
        raise DatasetError("all arrays of a dataset must have the same number of rows")
    sensors = [k for k in arrays if k in SENSOR_NAMES]
    names = []
    for i, start in enumerate(range(0, n, shard_frames)):
        name = f"shard_{i:05d}.safetensors"
        save_arrays({k: v[start : start + shard_frames] for k, v in arrays.items()}, folder / name)
        names.append(name)
    meta = {
        "format_version": FORMAT_VERSION,
        "config": {"sensors": sensors},
        "classes": list(classes),
        "shards": names,
        "labelled": "steering" in arrays,
        **(extra_meta or {}),
    }
    (folder / "meta.json").write_text(json.dumps(meta, indent=2))
    return folder
