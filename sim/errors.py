"""Typed errors of the simulated world."""

from __future__ import annotations

from collections.abc import Iterable


class UnknownNameError(ValueError):
    """A family, weather, sensor or policy name that the world does not know.

    The message lists the valid names so that a user can correct the call at once.
    """

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid names are: {', '.join(self.valid)}")


def check_name(kind: str, name: str, valid: Iterable[str]) -> str:
    """Return ``name`` if it is one of ``valid``, else raise :class:`UnknownNameError`."""
    valid = tuple(valid)
    if name not in valid:
        raise UnknownNameError(kind, name, valid)
    return name
