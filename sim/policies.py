"""Policies the world can run: anything callable ``observation -> steering`` with a ``sensor``.

Besides learned policies (from the fil core), two built-ins make a bad reference: ``always-left``
steers hard left whatever it sees, ``straight`` never steers. ``expert`` is the privileged driver.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from sim.errors import UnknownNameError


class Policy(Protocol):
    sensor: str | None  # which sensor's observation it takes; None: it looks at nothing

    def __call__(self, observation: np.ndarray) -> float: ...


class ConstantPolicy:
    """Blind policy that always outputs the same steering."""

    sensor = None

    def __init__(self, steer: float, name: str) -> None:
        self.steer = float(steer)
        self.name = name

    def __call__(self, observation: np.ndarray) -> float:
        return self.steer


BUILTIN_POLICIES = ("expert", "always-left", "straight")


def builtin_policy(name: str) -> ConstantPolicy:
    """A blind built-in by name (``expert`` needs a track; see :class:`sim.expert.Expert`)."""
    if name == "always-left":
        return ConstantPolicy(1.0, name)
    if name == "straight":
        return ConstantPolicy(0.0, name)
    raise UnknownNameError("policy", name, BUILTIN_POLICIES)
