"""The robot's errors: one base, a subclass per way a step can stop. The library raises them and never
exits; ``fil-robot`` (robot_client.cli) maps them to exit codes.

Exit codes of ``fil-robot``: 0 done; 1 failed (the cloud refused, a round failed or is degraded, a model or
a file is unusable, a step that must come first has not run); 2 bad usage; 3 pending (an upload waits in the
outbox, or no round was published in time: run again later); 130 interrupted.
"""

from __future__ import annotations

from fil.clikit import EXIT_DONE, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_PENDING, EXIT_USAGE

__all__ = [
    "EXIT_DONE",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_PENDING",
    "EXIT_USAGE",
    "GuideRefused",
    "MissingStep",
    "NeedsCloud",
    "Pending",
    "RobotError",
    "RobotUsageError",
    "RoundEnded",
]


class RobotError(Exception):
    """Base of every error the robot's library raises on purpose."""

    exit_code = EXIT_FAILED


class RobotUsageError(RobotError, ValueError):
    """An option or setting that cannot work (say which, and what would)."""

    exit_code = EXIT_USAGE


class NeedsCloud(RobotUsageError):
    """A step that talks to the cloud, without a server URL or a token."""


class MissingStep(RobotError):
    """What a step reads is not there yet: the step that makes it has to run first."""


class GuideRefused(RobotError):
    """The robot would not move onto the cloud's guide (a degraded round's, unless told to accept it)."""


class RoundEnded(RobotError):
    """The round with this robot's upload ended without guides: failed, or degraded."""

    def __init__(self, round_id: int, state: str, reason: str) -> None:
        self.round_id, self.state, self.reason = round_id, state, reason
        what = "failed" if state == "failed" else "is degraded, so the cloud trained no guide"
        super().__init__(f"round {round_id} {what}: {reason}")


class Pending(RobotError):
    """Nothing wrong, but not done yet: an upload waits in the outbox, or no round was published in time."""

    exit_code = EXIT_PENDING
