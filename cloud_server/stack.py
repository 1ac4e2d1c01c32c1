"""Moved to :mod:`onebox.cloud` (the room that runs the whole system on one machine); this name is kept
for one release because scripts outside the project import ``cloud_server.stack.LocalCloud``.

The re-export is lazy (module ``__getattr__``), so importing ``cloud_server`` never imports the room:
only a caller that asks for one of these names does, and is warned.
"""

from __future__ import annotations

import warnings

_MOVED = ("LocalCloud", "ROOT", "BIN", "free_port")


def __getattr__(name: str) -> object:
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"cloud_server.stack.{name} moved to onebox.cloud.{name}; the old path goes in the next release",
        DeprecationWarning,
        stacklevel=2,
    )
    from onebox import cloud  # noqa: PLC0415 (the deprecated path, resolved only on use)

    return getattr(cloud, name)
