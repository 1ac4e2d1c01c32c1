"""The wire format of a policy, and its one strict decoder.

A model travels as a safetensors file: the state dict of a :class:`fil.policy.PolicyNet` (float32 tensors
under their ``state_dict`` names) plus the safetensors ``__metadata__`` (string to string):

==================  ==============================================================================
``format``          ``fil-policy``
``format_version``  ``1``
``sensor``          ``rgb`` | ``depth`` | ``segmentation``
``preset``          a registered preset name (``fast``, ``paper``)
``num_classes``     K for segmentation, ``0`` otherwise
``spec_hash``       :func:`fil.policy.spec_hash` of the declared architecture's names, shapes, dtypes
==================  ==============================================================================

:func:`policy_decode` is the only way bytes from outside become a model. Before anything is kept it
checks the size limit, the safetensors framing and header size, every tensor's offsets, the metadata, the
exact tensor names, shapes and dtypes of the declared sensor and preset, that the metadata's sensor and
spec hash agree with the tensors, and that every value is finite. Each refusal is a
:class:`fil.errors.WireFormatError` with its own code.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import struct
from dataclasses import dataclass, field

import numpy as np
import torch
from safetensors.torch import load as safetensors_load
from safetensors.torch import save as safetensors_save

from fil.errors import WireErrorCode as Code
from fil.errors import WireFormatError
from fil.policy import PolicyNet, TensorSpec, policy_spec, policy_spec_hash
from fil.presets import PRESET_NAMES
from fil.sensors import SENSOR_NAMES, sensor_channels
from fil.strict_json import StrictJsonError, strict_loads

FORMAT = "fil-policy"
FORMAT_VERSION = "1"
MAX_BYTES = 64 * 1024 * 1024  # default size limit of one model (the paper preset is about 17 MB)
MAX_HEADER_BYTES = 256 * 1024  # our headers are a few kB; safetensors itself allows 100 MB
METADATA_KEYS = frozenset({"format", "format_version", "sensor", "preset", "num_classes", "spec_hash"})
_ITEMSIZE = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U8": 1, "BOOL": 1}
_CANONICAL_SMALL_INT = re.compile(r"0|[1-9][0-9]{0,3}", re.ASCII)
_SHA256_HEX = re.compile(r"[0-9a-f]{64}", re.ASCII)
_PICKLE_MAGIC = (b"PK\x03\x04", b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")  # zip (torch.save), pickle


@dataclass(frozen=True)
class DecodedPolicy:
    """A checked model: its declared architecture, its tensors and the sha256 of the exact bytes."""

    sensor: str
    preset: str
    num_classes: int
    tensors: dict[str, torch.Tensor] = field(repr=False)
    data: bytes = field(repr=False)  # the exact bytes that were checked

    @functools.cached_property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    @property
    def nbytes(self) -> int:
        return len(self.data)

    @property
    def spec_hash(self) -> str:
        return policy_spec_hash(self.sensor, self.preset, self.num_classes)  # checked equal to the metadata's

    def to_model(self) -> PolicyNet:
        model = PolicyNet(self.sensor, self.preset, self.num_classes)
        model.load_state_dict(self.tensors, strict=True)
        return model.eval()


def policy_encode(model: PolicyNet) -> bytes:
    """The model's parameters in the wire format (deterministic: the same weights give the same bytes)."""
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "sensor": model.sensor,
        "preset": model.preset.name,
        "num_classes": str(model.num_classes),
        "spec_hash": policy_spec_hash(model.sensor, model.preset.name, model.num_classes),
    }
    data = safetensors_save(tensors, metadata=meta)
    # safetensors writes the metadata map in no fixed order; rewrite the header canonically (sorted keys,
    # padded to 8 bytes as safetensors does) so that the same weights always give the same bytes and sha256
    (n,) = struct.unpack("<Q", data[:8])
    header = json.dumps(json.loads(data[8 : 8 + n]), sort_keys=True, separators=(",", ":")).encode()
    header += b" " * (-len(header) % 8)
    return struct.pack("<Q", len(header)) + header + data[8 + n :]


def _fail(code: Code, message: str, tensor: str | None = None) -> WireFormatError:
    return WireFormatError(code, message, tensor)


def _read_header(data: bytes, max_bytes: int) -> tuple[dict, int]:
    if len(data) > max_bytes:
        raise _fail(Code.TOO_LARGE, f"{len(data):,} bytes is more than the limit of {max_bytes:,}")
    (n,) = struct.unpack("<Q", data[:8]) if len(data) >= 8 else (0,)
    framed = 2 <= n <= MAX_HEADER_BYTES and data[8:9] == b"{"
    if not framed and data.startswith(_PICKLE_MAGIC):  # a safetensors length field could start alike
        raise _fail(Code.PICKLE, "this is a pickle or torch.save archive; models must be sent as safetensors")
    if len(data) < 8:
        raise _fail(Code.TRUNCATED, f"{len(data)} bytes cannot even hold the safetensors header length")
    if n < 2 or n > MAX_HEADER_BYTES:
        raise _fail(Code.NOT_SAFETENSORS, f"header length {n:,} is not that of a safetensors model header")
    if len(data) > 8 and data[8:9] != b"{":
        raise _fail(Code.NOT_SAFETENSORS, "the header is not a JSON object")
    if 8 + n > len(data):
        raise _fail(Code.TRUNCATED, f"the header declares {n:,} bytes but only {len(data) - 8:,} follow")
    raw = data[8 : 8 + n]
    try:  # duplicate names, NaN, out-of-range numbers, lone surrogates, deep nesting: all refused here
        header = strict_loads(raw, max_depth=4)
    except StrictJsonError as e:
        raise _fail(Code.BAD_HEADER, f"the header is not strict JSON: {e}") from None
    if not isinstance(header, dict):
        raise _fail(Code.BAD_HEADER, "the header is not a JSON object")
    return header, 8 + n


def _check_metadata(meta: object) -> tuple[str, str, int, str]:
    if not isinstance(meta, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in meta.items()):
        raise _fail(Code.BAD_METADATA, "the safetensors __metadata__ must be a map of strings to strings")
    missing = sorted(METADATA_KEYS - meta.keys())
    if missing:
        raise _fail(Code.BAD_METADATA, f"metadata lacks {', '.join(missing)}")
    extra = sorted(meta.keys() - METADATA_KEYS)
    if extra:
        raise _fail(Code.BAD_METADATA, f"metadata has unknown keys {', '.join(extra)}")
    if meta["format"] != FORMAT or meta["format_version"] != FORMAT_VERSION:
        raise _fail(
            Code.BAD_METADATA,
            f"format {meta['format']!r} version {meta['format_version']!r}; this decoder reads {FORMAT!r} "
            f"version {FORMAT_VERSION!r}",
        )
    sensor, preset = meta["sensor"], meta["preset"]
    if sensor not in SENSOR_NAMES:
        raise _fail(Code.UNKNOWN_SENSOR, f"sensor {sensor!r} is not one of {', '.join(SENSOR_NAMES)}")
    if preset not in PRESET_NAMES:
        raise _fail(Code.UNKNOWN_PRESET, f"preset {preset!r} is not one of {', '.join(PRESET_NAMES)}")
    k = meta["num_classes"]
    if not _CANONICAL_SMALL_INT.fullmatch(k):  # ASCII digits only: "٣" and "03" are not canonical
        raise _fail(Code.BAD_METADATA, f"num_classes must be a small non-negative integer in ASCII; got {k[:16]!r}")
    if not _SHA256_HEX.fullmatch(meta["spec_hash"]):
        raise _fail(Code.BAD_METADATA, "spec_hash must be 64 lower-case hexadecimal ASCII characters")
    num_classes = int(k)
    if (sensor == "segmentation") != (num_classes > 0) or num_classes == 1:
        raise _fail(Code.BAD_METADATA, f"num_classes {num_classes} does not suit sensor {sensor!r}")
    return sensor, preset, num_classes, meta["spec_hash"]


def _naturals(values: list) -> bool:
    for v in values:  # noqa: SIM110 (a plain loop: this runs for every tensor of every upload)
        if type(v) is not int or v < 0:
            return False
    return True


def _check_entries(header: dict, buffer_len: int) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Per-tensor entries: well formed, offsets exactly tiling the data buffer."""
    entries, spans = {}, []
    for name, e in header.items():
        if name == "__metadata__":
            continue
        if not (isinstance(e, dict) and e.keys() == {"dtype", "shape", "data_offsets"}):
            raise _fail(Code.BAD_HEADER, "an entry must have exactly dtype, shape and data_offsets", name)
        dtype, shape, offs = e["dtype"], e["shape"], e["data_offsets"]
        if dtype not in _ITEMSIZE:
            raise _fail(Code.BAD_HEADER, f"unknown dtype {dtype!r}", name)
        if not (type(shape) is list and type(offs) is list and len(offs) == 2 and _naturals(shape + offs)):
            raise _fail(Code.BAD_HEADER, "shape and data_offsets must be lists of non-negative integers", name)
        begin, end = offs
        if end - begin != math.prod(shape) * _ITEMSIZE[dtype]:
            raise _fail(Code.BAD_OFFSETS, f"offsets {begin}..{end} do not hold a {dtype} tensor of shape {shape}", name)
        entries[name] = (dtype, tuple(shape))
        spans.append((begin, end, name))
    pos = 0
    for begin, end, name in sorted(spans):
        if begin != pos:
            raise _fail(Code.BAD_OFFSETS, f"data starts at {begin} but should start at {pos} (overlap or gap)", name)
        pos = end
    if pos > buffer_len:
        raise _fail(Code.TRUNCATED, f"the tensors need {pos:,} data bytes but only {buffer_len:,} are there")
    if pos < buffer_len:
        raise _fail(Code.BAD_OFFSETS, f"{buffer_len - pos:,} bytes after the last tensor belong to no tensor")
    return entries


def _check_against_spec(entries: dict, sensor: str, preset: str, num_classes: int) -> tuple[TensorSpec, ...]:
    spec = policy_spec(sensor, preset, num_classes)
    first = spec[0]  # the first conv's weight: (out, in_channels, 3, 3); only it depends on the sensor
    got = entries.get(first.name)
    if got is not None and len(got[1]) == 4 and got[1][1] != first.shape[1]:
        c = got[1][1]
        fits = [repr(s) for s in SENSOR_NAMES if s != "segmentation" and sensor_channels(s, 0) == c]
        fits += [f"'segmentation' with {c} classes"] if c >= 2 else []
        fits_text = f"which fits {' or '.join(fits)}" if fits else "which fits no sensor"
        raise _fail(
            Code.SENSOR_MISMATCH,
            f"metadata says sensor {sensor!r} ({first.shape[1]} input channels) but the first conv takes "
            f"{got[1][1]}, {fits_text}",
            first.name,
        )
    names = {s.name for s in spec}
    for s in spec:
        if s.name not in entries:
            raise _fail(Code.MISSING_TENSOR, f"a {sensor}/{preset} policy needs this tensor", s.name)
    for name in entries:
        if name not in names:
            raise _fail(Code.UNEXPECTED_TENSOR, f"a {sensor}/{preset} policy has no such tensor", name)
    for s in spec:
        dtype, shape = entries[s.name]
        if dtype != s.dtype:
            raise _fail(Code.WRONG_DTYPE, f"dtype {dtype}, expected {s.dtype}", s.name)
        if shape != s.shape:
            raise _fail(Code.WRONG_SHAPE, f"shape {list(shape)}, expected {list(s.shape)}", s.name)
    return spec


def policy_decode(
    data: bytes,
    *,
    max_bytes: int = MAX_BYTES,
    expected_sensor: str | None = None,
    expected_preset: str | None = None,
    expected_num_classes: int | None = None,
) -> DecodedPolicy:
    """Check ``data`` completely and return the model it holds, or raise :class:`WireFormatError`.

    ``expected_*`` restrict what is acceptable (e.g. the sensor a robot registered with); a valid model
    of another kind is refused with code ``not_expected``.
    """
    # NEVER torch.load, pickle.loads or np.load(allow_pickle=True) these bytes: they may come from anyone.
    # Only this function turns them into tensors, through safetensors, after the checks below.
    data = bytes(data)
    header, data_start = _read_header(data, max_bytes)
    sensor, preset, num_classes, claimed_hash = _check_metadata(header.get("__metadata__"))
    entries = _check_entries(header, len(data) - data_start)
    _check_against_spec(entries, sensor, preset, num_classes)
    if claimed_hash != policy_spec_hash(sensor, preset, num_classes):
        raise _fail(Code.SPEC_MISMATCH, f"metadata spec_hash does not match the {sensor}/{preset} architecture")
    for what, want, have in (
        ("sensor", expected_sensor, sensor),
        ("preset", expected_preset, preset),
        ("num_classes", expected_num_classes, num_classes),
    ):
        if want is not None and want != have:
            raise _fail(Code.NOT_EXPECTED, f"this is a model with {what} {have!r}; expected {want!r}")
    # Every tensor is float32 and together they tile the data buffer, so one sum of squares over the buffer
    # checks them all: it is finite only if every value is (NaN and infinities propagate). If it is not (or it
    # overflowed), look tensor by tensor to name the culprit.
    values = np.frombuffer(data, dtype="<f4", offset=data_start)
    with np.errstate(all="ignore"):  # NaN and overflow are what we look for, not something to warn about
        suspect = not math.isfinite(float(np.dot(values, values)))  # a sum of squares: one fast BLAS pass
    try:
        tensors = safetensors_load(data)
    except Exception as e:  # the checks above make this unreachable for any input we know of
        raise _fail(Code.BAD_HEADER, f"safetensors refused the file: {e}") from None
    if suspect:
        for name, t in tensors.items():
            bad = int((~torch.isfinite(t)).sum())
            if bad:
                raise _fail(Code.NON_FINITE, f"{bad} NaN or infinite values", name)
    return DecodedPolicy(sensor, preset, num_classes, tensors, data)
