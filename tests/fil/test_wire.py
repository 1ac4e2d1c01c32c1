"""The one strict decoder: every kind of bad bytes is refused with its own code before anything is kept."""

import io
import json
import pickle
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors.torch import save as st_save

from fil.errors import WireErrorCode as Code
from fil.errors import WireFormatError
from fil.policy import policy_build, policy_spec_hash
from fil.presets import PRESET_NAMES
from fil.sensors import SENSOR_NAMES
from fil.wire import FORMAT, FORMAT_VERSION, policy_decode, policy_encode

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def depth_model():
    return policy_build("depth", seed=3)


@pytest.fixture(scope="module")
def good(depth_model) -> bytes:
    return policy_encode(depth_model)


def _meta(sensor="depth", preset="fast", num_classes="0", **over) -> dict[str, str]:
    k = int(num_classes) if num_classes.isdigit() else 0
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "sensor": sensor,
        "preset": preset,
        "num_classes": num_classes,
        "spec_hash": policy_spec_hash(sensor, preset, k) if sensor in SENSOR_NAMES and preset in PRESET_NAMES else "x",
    }
    meta.update(over)
    return meta


def _tensors(model) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


def _header(data: bytes) -> tuple[dict, bytes]:
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + n]), data[8 + n :]


def _with_header(header: dict, body: bytes) -> bytes:
    raw = json.dumps(header).encode()
    return struct.pack("<Q", len(raw)) + raw + body


def _refused(data: bytes, **kw) -> WireFormatError:
    with pytest.raises(WireFormatError) as info:
        policy_decode(data, **kw)
    return info.value


def test_round_trip_is_exact_and_deterministic(depth_model, good):
    decoded = policy_decode(good)
    assert (decoded.sensor, decoded.preset, decoded.num_classes) == ("depth", "fast", 0)
    model = decoded.to_model()
    for (k, a), b in zip(depth_model.state_dict().items(), model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert policy_encode(model) == good
    x = torch.randn(2, 1, 64, 64)
    assert torch.equal(depth_model.eval()(x), model(x))
    assert len(decoded.sha256) == 64


def test_segmentation_models_carry_their_class_count():
    data = policy_encode(policy_build("segmentation", num_classes=9))
    assert policy_decode(data).num_classes == 9
    assert policy_decode(data, expected_num_classes=9).sensor == "segmentation"
    err = _refused(data, expected_num_classes=5)
    assert err.code is Code.NOT_EXPECTED and "num_classes" in err.detail


# --- the rejections the issue lists, each with its own code ------------------------------------------------
def case_pickle(model, good):
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    return buf.getvalue(), {}


def case_plain_pickle(model, good):
    return pickle.dumps({"features.0.0.weight": [1.0]}), {}


def case_random_bytes(model, good):
    return np.random.default_rng(0).bytes(4096), {}


def case_truncated(model, good):
    return good[: len(good) - 1000], {}


def case_truncated_header(model, good):
    return good[:40], {}


def case_lying_offsets(model, good):
    header, body = _header(good)
    names = sorted((k for k in header if k != "__metadata__"), key=lambda k: header[k]["data_offsets"][0])
    a, b = header[names[0]], header[names[1]]
    # the second tensor claims to start inside the first one (overlap), keeping its own length
    length = b["data_offsets"][1] - b["data_offsets"][0]
    b["data_offsets"] = [a["data_offsets"][0] + 4, a["data_offsets"][0] + 4 + length]
    return _with_header(header, body), {}


def case_missing_tensor(model, good):
    t = _tensors(model)
    del t["head.7.weight"]
    return st_save(t, metadata=_meta()), {}


def case_extra_tensor(model, good):
    t = _tensors(model)
    t["backdoor.weight"] = torch.zeros(4)
    return st_save(t, metadata=_meta()), {}


def case_wrong_shape(model, good):
    t = _tensors(model)
    t["features.1.0.weight"] = torch.zeros(32, 16, 3, 4)
    return st_save(t, metadata=_meta()), {}


def case_wrong_dtype(model, good):
    t = _tensors(model)
    t["features.1.0.bias"] = t["features.1.0.bias"].double()
    return st_save(t, metadata=_meta()), {}


def case_nan(model, good):
    t = _tensors(model)
    t["features.2.0.weight"][0, 0, 0, 0] = float("nan")
    return st_save(t, metadata=_meta()), {}


def case_inf(model, good):
    t = _tensors(model)
    t["head.7.bias"] = torch.full_like(t["head.7.bias"], float("inf"))
    return st_save(t, metadata=_meta()), {}


def case_oversize(model, good):
    return good, {"max_bytes": len(good) - 1}


def case_other_sensor(model, good):
    return st_save(_tensors(model), metadata=_meta(sensor="rgb")), {}


CASES = {
    "pickle (torch.save)": (case_pickle, Code.PICKLE, None),
    "pickle (plain)": (case_plain_pickle, Code.PICKLE, None),
    "random bytes": (case_random_bytes, Code.NOT_SAFETENSORS, None),
    "truncated data": (case_truncated, Code.TRUNCATED, None),
    "truncated header": (case_truncated_header, Code.TRUNCATED, None),
    "header lies about offsets": (case_lying_offsets, Code.BAD_OFFSETS, "*"),
    "missing tensor": (case_missing_tensor, Code.MISSING_TENSOR, "head.7.weight"),
    "extra tensor": (case_extra_tensor, Code.UNEXPECTED_TENSOR, "backdoor.weight"),
    "wrong shape": (case_wrong_shape, Code.WRONG_SHAPE, "features.1.0.weight"),
    "wrong dtype": (case_wrong_dtype, Code.WRONG_DTYPE, "features.1.0.bias"),
    "NaN": (case_nan, Code.NON_FINITE, "features.2.0.weight"),
    "Inf": (case_inf, Code.NON_FINITE, "head.7.bias"),
    "oversize": (case_oversize, Code.TOO_LARGE, None),
    "metadata names another sensor": (case_other_sensor, Code.SENSOR_MISMATCH, "features.0.0.weight"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_bad_input_is_refused_with_its_code(case, depth_model, good):
    make, code, tensor = CASES[case]
    data, kw = make(depth_model, good)
    err = _refused(data, **kw)
    assert err.code is code, f"{case}: {err}"
    if tensor == "*":
        assert err.tensor, f"{case} should name the tensor to blame"
    elif tensor:
        assert err.tensor == tensor
    assert err.to_dict()["code"] == code.value
    assert err.detail and code.value in str(err)


def test_the_listed_failures_have_distinct_codes():
    # pickle/plain pickle, truncated data/header and NaN/Inf are one failure each; all others differ
    groups = {"pickle": Code.PICKLE, "truncated": Code.TRUNCATED, "non-finite": Code.NON_FINITE}
    codes = [c for _, c, _ in CASES.values() if c not in groups.values()] + list(groups.values())
    assert len(codes) == len(set(codes)) == 11


def test_metadata_errors(depth_model):
    t = _tensors(depth_model)
    assert _refused(st_save(t)).code is Code.BAD_METADATA  # no metadata at all
    assert _refused(st_save(t, metadata=_meta(format_version="0"))).code is Code.BAD_METADATA
    assert _refused(st_save(t, metadata={**_meta(), "exec": "rm -rf /"})).code is Code.BAD_METADATA
    assert _refused(st_save(t, metadata=_meta(sensor="lidar"))).code is Code.UNKNOWN_SENSOR
    assert _refused(st_save(t, metadata=_meta(preset="huge"))).code is Code.UNKNOWN_PRESET
    assert _refused(st_save(t, metadata=_meta(num_classes="x"))).code is Code.BAD_METADATA
    assert _refused(st_save(t, metadata=_meta(spec_hash="0" * 64))).code is Code.SPEC_MISMATCH


def test_a_valid_model_of_another_kind_is_not_expected(good):
    err = _refused(good, expected_sensor="rgb")
    assert err.code is Code.NOT_EXPECTED and "'depth'" in err.detail
    assert policy_decode(good, expected_sensor="depth", expected_preset="fast").sensor == "depth"


def test_trailing_bytes_are_refused(good):
    assert _refused(good + b"\0" * 16).code is Code.BAD_OFFSETS


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=2048))
def test_any_bytes_give_a_model_or_a_wire_error(data):
    # any other exception type escaping the decoder fails this test
    try:
        decoded = policy_decode(data)
    except WireFormatError as e:
        assert e.code in set(Code)
    else:
        assert decoded.sensor in SENSOR_NAMES


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0), st.integers(min_value=0, max_value=255))
def test_a_corrupted_byte_never_escapes_the_typed_error(pos, value):
    data = bytearray(policy_encode(policy_build("depth", seed=3)))
    data[pos % len(data)] = value
    try:
        decoded = policy_decode(bytes(data))
    except WireFormatError:
        return
    assert all(bool(torch.isfinite(t).all()) for t in decoded.tensors.values())  # kept only if fully valid


def test_the_decode_site_is_marked_and_nothing_in_the_core_unpickles():
    src = (ROOT / "fil" / "wire.py").read_text()
    assert re.search(r"# NEVER torch\.load, pickle\.loads or np\.load\(allow_pickle=True\)", src)
    for path in (ROOT / "fil").rglob("*.py"):
        text = path.read_text()
        for banned in ("torch.load(", "pickle.load", "allow_pickle=True", "weights_only"):
            assert banned not in text.replace("# NEVER torch.load, pickle.loads or np.load(allow_pickle=True)", ""), (
                f"{path.name} uses {banned}"
            )


def test_a_header_length_that_looks_like_pickle_magic_is_not_mistaken_for_pickle(good):
    (n,) = struct.unpack("<Q", good[:8])
    padded = 0x10580  # little-endian bytes 80 05 01 ...: the start of a protocol-5 pickle
    data = struct.pack("<Q", padded) + good[8 : 8 + n] + b" " * (padded - n) + good[8 + n :]
    assert data.startswith(b"\x80\x05")
    assert policy_decode(data).sensor == "depth"


def _raw_header(text: str, body: bytes) -> bytes:
    raw = text.encode("utf-8")
    return struct.pack("<Q", len(raw)) + raw + body


def test_a_header_that_names_a_tensor_twice_is_refused_before_anything_is_loaded(good):
    header, body = _header(good)
    name = next(k for k in header if k != "__metadata__")
    entry = json.dumps(header[name])
    text = json.dumps(header)
    # the same name again, pointing at the same bytes: json.loads would keep one, another parser the other
    twice = text[:-1] + f', "{name}": {entry}' + "}"
    err = _refused(_raw_header(twice, body))
    assert err.code is Code.BAD_HEADER and "duplicate key" in err.detail
    meta_twice = text[:-1] + ', "__metadata__": {"format": "fil-policy"}}'
    assert "duplicate key" in _refused(_raw_header(meta_twice, body)).detail


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('{"a": ' * 5000 + "1" + "}" * 5000, "nested"),  # used to reach the interpreter's recursion limit
        ('{"__metadata__": {"x": "\\ud800"}}', "surrogate"),
        ('{"t": {"dtype": "F32", "shape": [NaN], "data_offsets": [0, 4]}}', "NaN"),
        ('{"t": {"dtype": "F32", "shape": [1e999], "data_offsets": [0, 4]}}', "out of range"),
        ('{"t": {"dtype": "F32", "shape": [' + "9" * 30 + '], "data_offsets": [0, 4]}}', "out of range"),
    ],
)
def test_headers_only_a_lenient_parser_reads_are_refused_with_a_reason(text, reason):
    err = _refused(_raw_header(text, b"\0" * 4))
    assert err.code is Code.BAD_HEADER and reason in err.detail
    assert len(err.detail) < 200  # the reason, not the input echoed back


@pytest.mark.parametrize("k", ["\u0663", "03", "+3", " 3", "3 ", "\uff13", "12345"])
def test_num_classes_must_be_canonical_ascii(depth_model, k):
    meta = _meta(num_classes="0")
    meta["num_classes"] = k
    err = _refused(st_save(_tensors(depth_model), metadata=meta))
    assert err.code is Code.BAD_METADATA and "num_classes" in err.detail


def test_spec_hash_must_be_ascii_hex(depth_model):
    meta = _meta()
    meta["spec_hash"] = meta["spec_hash"].upper()
    assert "spec_hash" in _refused(st_save(_tensors(depth_model), metadata=meta)).detail
