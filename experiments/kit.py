"""What the experiment and every study share: one way to say how a long run is going.

A run's progress lines go through :mod:`logging` under ``experiments.<name>``, so ``fil-experiment``'s
``-v``/``-q`` and ``FIL_LOG_FORMAT`` (:mod:`fil.logs`) govern them like every other command's logs. A
worker process that a pool spawned has no handler of its own: its first line configures one the same
way, so what a seed's worker says still reaches the terminal.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from fil.logs import log_setup


def run_log(name: str) -> Callable[[str], None]:
    """``say(msg)``: an INFO line of the logger ``experiments.<name>``."""
    log = logging.getLogger(f"experiments.{name}")

    def say(msg: str) -> None:
        if not logging.getLogger().handlers:  # a spawned worker: configure it as the command line would
            log_setup()
        log.info(msg)

    return say
