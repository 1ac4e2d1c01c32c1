"""Rate limits per robot (DRF throttling): uploads, and requests about rounds. A robot over its rate gets
429 with ``Retry-After``, which the robot client honours; staff are not limited.

Rates come from ``settings.FIL_THROTTLE_RATES`` (read per request, so a deployment or a test may change
them). The counters live in Django's cache: Redis when the broker is Redis (shared by every web worker),
memory of each process on the embedded default.
"""

from __future__ import annotations

from django.conf import settings
from rest_framework.throttling import SimpleRateThrottle

from cloud_server.robots.models import Robot


class RobotRateThrottle(SimpleRateThrottle):
    scope = ""
    methods: frozenset[str] | None = None  # None: every method counts

    def get_rate(self) -> str | None:
        return settings.FIL_THROTTLE_RATES.get(self.scope)

    def get_cache_key(self, request, view) -> str | None:
        robot = getattr(request, "auth", None)
        if not isinstance(robot, Robot) or (self.methods is not None and request.method not in self.methods):
            return None  # staff, anonymous (refused elsewhere) and uncounted methods are not limited
        return self.cache_format % {"scope": self.scope, "ident": robot.pk}


class UploadThrottle(RobotRateThrottle):
    scope = "uploads"
    methods = frozenset({"POST"})


class RoundThrottle(RobotRateThrottle):
    scope = "rounds"
