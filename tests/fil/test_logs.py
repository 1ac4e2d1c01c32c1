"""One log format for the commands and the services (fil.logs)."""

from __future__ import annotations

import io
import json
import logging
import re

import pytest

from fil.logs import log_format, log_setup


@pytest.fixture(autouse=True)
def _restore_root():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def test_text_lines_carry_time_level_and_logger():
    out = io.StringIO()
    log_setup(0, "text", stream=out)
    logging.getLogger("robot_client.robot").info("collect: 50 frames")
    logging.getLogger("x").debug("not at INFO")
    (line,) = out.getvalue().splitlines()
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d INFO robot_client\.robot: collect: 50 frames", line)


def test_json_lines_parse_and_carry_the_exception():
    out = io.StringIO()
    log_setup(1, "json", stream=out)
    log = logging.getLogger("cloud_server.federation")
    log.debug("round %s queued", 4)
    try:
        raise RuntimeError("boom")
    except RuntimeError:
        log.exception("round failed")
    first, second = (json.loads(x) for x in out.getvalue().splitlines())
    assert first["level"] == "DEBUG" and first["message"] == "round 4 queued" and first["time"].endswith("+00:00")
    assert second["logger"] == "cloud_server.federation" and "RuntimeError: boom" in second["exception"]


def test_setup_replaces_its_own_handler_and_quiet_keeps_warnings():
    a, b = io.StringIO(), io.StringIO()
    log_setup(0, "text", stream=a)
    log_setup(-1, "text", stream=b)  # a command run twice in one process
    logging.getLogger("y").info("hidden")
    logging.getLogger("y").warning("shown")
    assert a.getvalue() == "" and b.getvalue().count("\n") == 1 and "WARNING y: shown" in b.getvalue()


def test_the_format_comes_from_the_environment_and_a_bad_one_is_named(monkeypatch):
    monkeypatch.setenv("FIL_LOG_FORMAT", "json")
    assert log_format() == "json" and log_format("text") == "text"
    monkeypatch.setenv("FIL_LOG_FORMAT", "xml")
    with pytest.raises(ValueError, match="FIL_LOG_FORMAT='xml'"):
        log_format()
