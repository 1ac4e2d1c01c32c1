"""Using a trained policy: files on disk in the wire format, and a driver the simulated world can run.

:class:`SteeringPolicy` has the shape of ``sim.policies.Policy`` (a ``sensor`` attribute and
``observation -> steering``), so ``sim.evaluate.evaluate_policy`` can drive with it; the core does not
import the world to offer it.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from fil.errors import WireErrorCode, WireFormatError
from fil.policy import PolicyNet, inference_copy
from fil.sensors import preprocess
from fil.wire import MAX_BYTES, DecodedPolicy, policy_decode, policy_encode


def policy_save(model: PolicyNet, path: str | Path) -> str:
    """Write the model in the wire format (atomically); return the sha256 of the bytes written."""
    path = Path(path)
    data = policy_encode(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.", delete=False) as f:
        f.write(data)
    os.replace(f.name, path)
    return hashlib.sha256(data).hexdigest()


def policy_read(path: str | Path, *, max_bytes: int = MAX_BYTES, **expected: object) -> DecodedPolicy:
    """Decode a model file (through the one strict decoder, like bytes from the network)."""
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:  # refuse before reading it into memory
        raise WireFormatError(WireErrorCode.TOO_LARGE, f"{size:,} bytes is more than the limit of {max_bytes:,}")
    return policy_decode(path.read_bytes(), max_bytes=max_bytes, **expected)


def policy_load(path: str | Path, **expected: object) -> PolicyNet:
    return policy_read(path, **expected).to_model()


class SteeringPolicy:
    """A policy network as a driver: one raw observation of its sensor in, steering in [-1, 1] out."""

    def __init__(self, model: PolicyNet, name: str | None = None) -> None:
        # laid out channels-last, as every batch comes (fil.sensors): a closed-loop forward of one frame took
        # 0.55 ms so against 1.03 ms for a `fast` segmentation policy (2026-12-25, one thread)
        self.model = inference_copy(model)
        self.sensor = model.sensor
        self.image_size = model.preset.image_size  # the camera's size this policy drives with
        self.name = name or f"{model.sensor}-{model.preset.name}"

    def __call__(self, observation: np.ndarray) -> float:
        # one frame per control step: a direct forward in inference mode (``predict``'s batching and
        # train/eval toggling cost about 15% of a closed-loop evaluation)
        x = preprocess(self.sensor, np.asarray(observation)[None], self.model.num_classes)
        with torch.inference_mode():
            return float(self.model(x)[0])

    @classmethod
    def from_file(cls, path: str | Path) -> SteeringPolicy:
        return cls(policy_load(path), name=Path(path).stem)
