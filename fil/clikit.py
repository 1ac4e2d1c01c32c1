"""The one convention of the project's command lines (fil, fil-sim, fil-robot, fil-demo, fil-experiment,
fil-bench): comma-separated lists, ``--json`` prints JSON on stdout while ``--out`` names files,
``--version``, and these exit codes, printed in every ``--help``:

    0 done, 1 failed, 2 bad usage, 3 pending (run again later), 130 interrupted

Standard library only, so that every package may use it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from importlib import metadata

EXIT_DONE, EXIT_FAILED, EXIT_USAGE, EXIT_PENDING, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_EPILOG = "exit codes: 0 done, 1 failed, 2 bad usage, 3 pending (run again later), 130 interrupted"
DISTRIBUTION = "fil-cloud"


class UsageError(ValueError):
    """Bad usage the parser could not see (an option value that cannot work together with the others, a
    folder that holds no run): the command ends with the message and exit 2."""


def version() -> str:
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:  # a checkout run without installing it
        return "unknown (not installed)"


def parser(prog: str, description: str | None = None, **kw) -> argparse.ArgumentParser:
    """An ``ArgumentParser`` with the project's ``--version``, ``-v``/``-q`` and the exit codes in its epilog."""
    ap = argparse.ArgumentParser(prog=prog, description=description, epilog=EXIT_EPILOG, **kw)
    ap.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more log lines (-vv: debug)")
    ap.add_argument("-q", "--quiet", action="count", default=0, help="warnings and errors only")
    return ap


def parse(ap: argparse.ArgumentParser, argv: list[str] | None, stream=None) -> argparse.Namespace:
    """Parse the command line and configure logging from ``-v``/``-q`` and ``FIL_LOG_FORMAT`` (fil.logs); a
    bad ``FIL_LOG_FORMAT`` is a usage error (exit 2)."""
    from fil.logs import log_setup  # noqa: PLC0415 (standard library only, like this module)

    args = ap.parse_args(argv)
    try:
        log_setup(getattr(args, "verbose", 0) - getattr(args, "quiet", 0), stream=stream)
    except ValueError as e:
        ap.error(str(e))
    return args


def comma_list(valid: tuple[str, ...] | None = None, kind: str = "value") -> Callable[[str], list[str]]:
    """An argparse type: ``a,b,c`` as a list, each checked against ``valid`` when given."""

    def parse(text: str) -> list[str]:
        items = [x.strip() for x in text.split(",") if x.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"give at least one {kind}, comma-separated")
        bad = [x for x in items if valid is not None and x not in valid]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {kind} {bad[0]!r}; valid: {', '.join(valid or ())}")
        return items

    return parse


def flatten(groups: list[list[str]] | None) -> list[str]:
    """``nargs="+"`` of ``comma_list`` values as one list (``--data a,b c`` is ``[a, b, c]``)."""
    return [x for g in groups or [] for x in g]


def interruptible(main: Callable[[list[str] | None], int]) -> Callable[[list[str] | None], int]:
    """Ctrl-C ends a command with 130 and one line, not a traceback and never 0; a :class:`UsageError`
    with its message and 2."""

    def run(argv: list[str] | None = None) -> int:
        try:
            return main(argv)
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except UsageError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_USAGE

    run.__doc__, run.__name__, run.__wrapped__ = main.__doc__, main.__name__, main
    return run
