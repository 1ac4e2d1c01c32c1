"""Logging for every command and service of the project: one formatter (time, level, logger name) and a
JSON-lines form for containers, chosen by ``FIL_LOG_FORMAT`` (``text``, the default, or ``json``).

Library code logs through ``logging.getLogger(__name__)``; the command lines call :func:`log_setup`
once (``-v`` / ``-q`` move the level), and the Django settings use the same formatters. Progress bars and
a command's own results (tables, JSON on stdout) are output, not logs, and stay as they are.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from datetime import UTC, datetime
from typing import TextIO

TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
FORMATS = ("text", "json")
_HANDLER_NAME = "fil"


class JsonLinesFormatter(logging.Formatter):
    """One JSON object a line: ``time`` (UTC, ISO 8601), ``level``, ``logger``, ``message`` and, for an
    exception, ``exception`` (its traceback as text)."""

    def format(self, record: logging.LogRecord) -> str:
        line = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        if record.exc_info:
            line["exception"] = self.formatException(record.exc_info)
        return json.dumps(line)


def text_formatter() -> logging.Formatter:
    return logging.Formatter(TEXT_FORMAT, datefmt="%Y-%m-%d %H:%M:%S")


def log_format(fmt: str | None = None) -> str:
    """The format asked for, else ``FIL_LOG_FORMAT``, else text; a bad value is a ValueError naming it."""
    fmt = fmt or os.environ.get("FIL_LOG_FORMAT") or "text"
    if fmt not in FORMATS:
        raise ValueError(f"FIL_LOG_FORMAT={fmt!r} is not a log format; valid: {', '.join(FORMATS)}")
    return fmt


def formatter(fmt: str | None = None) -> logging.Formatter:
    return JsonLinesFormatter() if log_format(fmt) == "json" else text_formatter()


def log_setup(verbosity: int = 0, fmt: str | None = None, stream: TextIO | None = None) -> logging.Handler:
    """Configure the root logger for a command: INFO, DEBUG with ``verbosity`` > 0, WARNING with < 0, on
    ``stream`` (stderr by default). Calling it again replaces its handler (tests call commands many times)."""
    root = logging.getLogger()
    for h in [h for h in root.handlers if h.get_name() == _HANDLER_NAME]:
        root.removeHandler(h)
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.set_name(_HANDLER_NAME)
    handler.setFormatter(formatter(fmt))
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbosity > 0 else logging.WARNING if verbosity < 0 else logging.INFO)
    return handler
