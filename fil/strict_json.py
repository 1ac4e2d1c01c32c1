"""One strict JSON parse for every JSON that comes from outside (a model's header, an upload's metrics).

Python's ``json`` module is lenient where a validator must not be: it keeps the last of duplicate keys
(another parser may keep the first, and a check and a loader that disagree about which value is real is a
classic way past a validator), reads ``NaN`` and ``Infinity``, turns ``1e999`` into infinity, builds
strings holding lone surrogates that cannot be stored or encoded, reads integers of thousands of digits,
and recurses into nesting until the interpreter's stack gives out. :func:`strict_loads` refuses all of
that, each with a :class:`StrictJsonError` whose message says what is wrong without echoing the input.
"""

from __future__ import annotations

import json
import math
import re

MAX_DEPTH = 32  # nesting of objects and arrays
MAX_INT_DIGITS = 20  # beyond 64 bits there is nothing a model header or a metric needs


class StrictJsonError(ValueError):
    """JSON that the strict parse refuses; the message names the reason."""


# a JSON string (to its closing quote, or to the end of an unterminated one)
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"?', re.DOTALL)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_EMPTY_PAIR = re.compile(r"\[\]|\{\}")
# a \u escape of a surrogate: the only way a lone surrogate gets into a str parsed from encodable text
# (over-matches an escaped backslash followed by "ud800", which only costs the full check)
_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]")


def _depth(text: str, limit: int) -> None:
    """Refuse nesting deeper than ``limit`` before the recursive parser sees it (strings skipped).

    In C speed first: the brackets outside strings, then each pass removes every innermost pair, so a
    sequence gone within ``limit`` passes is nested at most that deep. Anything else (deep, or brackets
    that do not pair: invalid JSON the parser will name) is counted bracket by bracket."""
    brackets = every = _NOT_BRACKET.sub("", _STRING.sub("", text))
    for _ in range(limit):
        if not brackets:
            return
        fewer = _EMPTY_PAIR.sub("", brackets)
        if fewer == brackets:
            break
        brackets = fewer
    if not brackets:
        return
    depth = 0
    for ch in every:
        if ch in "[{":
            depth += 1
            if depth > limit:
                raise StrictJsonError(f"JSON nested more than {limit} levels deep")
        else:
            depth -= 1


def _pairs(pairs: list[tuple[str, object]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise StrictJsonError(f"duplicate key {k[:64]!r} in a JSON object")
        out[k] = v
    return out


def _constant(name: str) -> float:
    raise StrictJsonError(f"{name} is not a JSON number")


def _float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise StrictJsonError(f"number {text[:32]} is out of range")
    return v


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise StrictJsonError(f"an integer of {len(text)} digits is out of range")
    return int(text)


def _check_strings(v: object) -> None:
    stack = [v]
    while stack:
        x = stack.pop()
        if isinstance(x, str):
            try:
                x.encode("utf-8")
            except UnicodeEncodeError:
                raise StrictJsonError(
                    "a JSON string holds a lone surrogate (\\ud800-\\udfff), which is not text"
                ) from None
        elif isinstance(x, dict):
            stack.extend(x.keys())
            stack.extend(x.values())
        elif isinstance(x, list):
            stack.extend(x)


def strict_loads(data: str | bytes, *, max_bytes: int | None = None, max_depth: int = MAX_DEPTH) -> object:
    """Parse ``data`` as strict JSON (UTF-8 if bytes) or raise :class:`StrictJsonError`."""
    if max_bytes is not None and len(data) > max_bytes:
        raise StrictJsonError(f"JSON of {len(data):,} bytes is more than the limit of {max_bytes:,}")
    if isinstance(data, bytes | bytearray):
        try:
            data = bytes(data).decode("utf-8")
        except UnicodeDecodeError as e:
            raise StrictJsonError(f"JSON is not UTF-8 (byte {e.start})") from None
    _depth(data, max_depth)
    try:
        value = json.loads(data, object_pairs_hook=_pairs, parse_constant=_constant, parse_float=_float, parse_int=_int)
    except StrictJsonError:
        raise
    except json.JSONDecodeError as e:
        raise StrictJsonError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}") from None
    except (ValueError, RecursionError) as e:  # e.g. int conversion limits
        raise StrictJsonError(f"not valid JSON: {type(e).__name__}") from None
    if _SURROGATE_ESCAPE.search(data) or not _encodable(data):
        _check_strings(value)  # a lone surrogate could be in the value: look at every string
    return value


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True
