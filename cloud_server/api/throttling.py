"""Rate limits per robot (DRF throttling): uploads, and requests about rounds. A robot over its rate gets
429 with ``Retry-After``, which the robot client honours; staff are not limited.

Rates come from ``settings.FIL_THROTTLE_RATES`` (read per request, so a deployment or a test may change
them). The counters live in Django's cache: Redis when the broker is Redis (shared by every web worker),
memory of each process on the embedded default. If the cache cannot be reached (Redis is down), the
limit fails open: the request is let through and the failure logged, so an upload never fails because its
counter could not be read.
"""

from __future__ import annotations

import logging

from django.conf import settings
from rest_framework.throttling import SimpleRateThrottle

from cloud_server.robots.models import Robot

log = logging.getLogger(__name__)
try:
    from redis.exceptions import RedisError
except ImportError:  # the embedded default keeps its counters in memory
    RedisError = OSError
CACHE_DOWN = (OSError, RedisError)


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

    def allow_request(self, request, view) -> bool:
        try:
            return super().allow_request(request, view)
        except CACHE_DOWN as e:
            log.warning("rate limit %s not checked, its cache is unreachable: %s", self.scope, type(e).__name__)
            return True


class UploadThrottle(RobotRateThrottle):
    scope = "uploads"
    methods = frozenset({"POST"})


class RoundThrottle(RobotRateThrottle):
    scope = "rounds"
