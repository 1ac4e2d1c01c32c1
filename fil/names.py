"""The project's two vocabularies, written once: the sensors a robot can carry and the weathers the world
makes. Standard library only, so that the world (``sim``), the learning core (``fil``), the settings table
(``fil.envvars``), the cloud, the robots and the experiments all read the same tuples.
"""

from __future__ import annotations

SENSORS: tuple[str, ...] = ("rgb", "depth", "segmentation")
WEATHERS: tuple[str, ...] = ("normal", "rain", "snow", "fog", "dust")
BAD_WEATHERS: tuple[str, ...] = WEATHERS[1:]
