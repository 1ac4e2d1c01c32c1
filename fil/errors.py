"""Typed errors of the learning core.

Every error a caller may want to show a user or map to an HTTP status is a :class:`FilError`. The wire
format's decoder raises :class:`WireFormatError` with a stable machine-readable ``code`` (one of
:class:`WireErrorCode`) and, where one is to blame, the offending ``tensor`` name.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum


class FilError(Exception):
    """Base class of the core's errors."""


class UnknownNameError(FilError, ValueError):
    """A sensor, preset or fusion rule name the core does not know; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind, self.name, self.valid = kind, name, tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid names are: {', '.join(self.valid)}")


def check_name(kind: str, name: str, valid: Iterable[str]) -> str:
    valid = tuple(valid)
    if name not in valid:
        raise UnknownNameError(kind, name, valid)
    return name


class DatasetError(FilError, ValueError):
    """A demonstration or scene folder that cannot be read as one (the message names the file)."""


class WireErrorCode(StrEnum):
    """Why the decoder refused a model. Values are stable: clients and the cloud's API rely on them."""

    TOO_LARGE = "too_large"  # more bytes than the size limit
    PICKLE = "pickle"  # a pickle or torch.save archive: never unpickled, refused on sight
    NOT_SAFETENSORS = "not_safetensors"  # no plausible safetensors header (e.g. random bytes)
    TRUNCATED = "truncated"  # the header or the data ends early
    BAD_HEADER = "bad_header"  # the header is not a JSON object of valid tensor entries
    BAD_OFFSETS = "bad_offsets"  # data offsets overlap, leave gaps, or disagree with shape and dtype
    BAD_METADATA = "bad_metadata"  # the JSON metadata is missing, malformed or of another version
    UNKNOWN_SENSOR = "unknown_sensor"
    UNKNOWN_PRESET = "unknown_preset"
    SENSOR_MISMATCH = "sensor_mismatch"  # the metadata names a sensor the tensors do not fit
    MISSING_TENSOR = "missing_tensor"
    UNEXPECTED_TENSOR = "unexpected_tensor"
    WRONG_SHAPE = "wrong_shape"
    WRONG_DTYPE = "wrong_dtype"
    NON_FINITE = "non_finite"  # NaN or infinity in a tensor
    SPEC_MISMATCH = "spec_mismatch"  # the metadata's spec hash is not the hash of the declared architecture
    NOT_EXPECTED = "not_expected"  # a valid model, but not of the sensor/preset/classes the caller asked for


class WireFormatError(FilError, ValueError):
    """A model's bytes were refused. ``code`` says why, ``tensor`` names the tensor to blame (or None)."""

    def __init__(self, code: WireErrorCode, message: str, tensor: str | None = None) -> None:
        self.code = WireErrorCode(code)
        self.tensor = tensor
        self.detail = message
        where = f" (tensor {tensor!r})" if tensor else ""
        super().__init__(f"{self.code.value}: {message}{where}")

    def to_dict(self) -> dict[str, str | None]:
        return {"code": self.code.value, "detail": self.detail, "tensor": self.tensor}
