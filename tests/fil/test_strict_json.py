"""The strict JSON parse: what Python's json reads leniently is refused, each with its reason."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fil.strict_json import StrictJsonError, strict_loads

JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**63 - 1)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(st.characters(exclude_categories=("Cs",)), max_size=20),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=20,
)


@given(JSON_VALUES)
def test_valid_json_reads_as_json_does(value):
    text = json.dumps(value)
    assert strict_loads(text) == json.loads(text)
    assert strict_loads(text.encode()) == json.loads(text)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('{"a": 1, "a": 2}', "duplicate key 'a'"),
        ("[" * 40 + "]" * 40, "nested more than 32"),
        ('["\\udc00"]', "lone surrogate"),
        ('{"\\ud83d": 1}', "lone surrogate"),  # half of a pair as a key
        ("[NaN]", "NaN is not a JSON number"),
        ("[-Infinity]", "-Infinity is not a JSON number"),
        ("[1e400]", "out of range"),
        ("[" + "1" * 5000 + "]", "out of range"),
        ('{"a": ', "not valid JSON"),
    ],
)
def test_lenient_readings_are_refused_with_their_reason(text, reason):
    with pytest.raises(StrictJsonError, match=reason.replace("[", r"\[")):
        strict_loads(text)


def test_size_and_encoding_limits_and_strings_inside_brackets():
    with pytest.raises(StrictJsonError, match="more than the limit"):
        strict_loads("[" + "0," * 100 + "0]", max_bytes=50)
    with pytest.raises(StrictJsonError, match="not UTF-8"):
        strict_loads(b'["\xff"]')
    assert strict_loads('["[[[[", "\\"{{{"]', max_depth=1) == ["[[[[", '"{{{']  # brackets in strings do not nest
    assert strict_loads('"\\ud83d\\ude00"') == "\U0001f600"  # a proper pair is fine


def _depth_by_characters(text: str) -> int:
    """The deepest nesting outside strings, one character at a time (the reference for the fast scan)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


@settings(max_examples=1000)
@given(st.text(st.sampled_from('[]{}"\\ab\n'), max_size=60))
def test_the_depth_scan_counts_brackets_outside_strings_as_a_character_scan_does(text):
    """Any text, valid JSON or not (unterminated strings, trailing backslashes): the regex scan refuses
    exactly the texts nested deeper than the limit outside strings."""
    from fil.strict_json import _depth  # noqa: PLC0415

    limit = 3
    if _depth_by_characters(text) > limit:
        with pytest.raises(StrictJsonError, match="nested more than 3"):
            _depth(text, limit)
    else:
        _depth(text, limit)


def test_a_surrogate_from_a_raw_str_or_an_escape_is_refused_and_a_pair_or_escaped_backslash_is_not():
    with pytest.raises(StrictJsonError, match="lone surrogate"):
        strict_loads('["\udc00"]')  # a str (not bytes) may hold a raw lone surrogate
    with pytest.raises(StrictJsonError, match="lone surrogate"):
        strict_loads('{"a": [{"b": "x\\uDBFF"}]}')  # upper-case hex, nested
    assert strict_loads('["\\\\ud800"]') == ["\\ud800"]  # an escaped backslash, then plain text
    assert strict_loads('["\\uD83D\\uDE00"]') == ["\U0001f600"]
