"""Robot and token services (writes)."""

from __future__ import annotations

import hashlib
import hmac
import secrets

from django.db import transaction
from django.utils import timezone

from cloud_server.robots.models import SENSOR_CHOICES, ApiToken, Robot

TOKEN_PREFIX_CHARS = 10


class RobotError(ValueError):
    pass


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@transaction.atomic
def robot_create(*, name: str, sensor: str, owner=None) -> tuple[Robot, str]:
    """A new robot and its first token (returned once, in clear)."""
    if sensor not in dict(SENSOR_CHOICES):
        raise RobotError(f"unknown sensor {sensor!r}; valid: {', '.join(dict(SENSOR_CHOICES))}")
    if Robot.objects.filter(name=name).exists():
        raise RobotError(f"a robot named {name!r} exists already")
    robot = Robot.objects.create(name=name, sensor=sensor, owner=owner)
    return robot, token_issue(robot=robot)


def token_issue(*, robot: Robot) -> str:
    """``fil_<prefix>.<secret>``: the prefix finds the row, the sha256 of the whole token checks it."""
    prefix = secrets.token_hex(TOKEN_PREFIX_CHARS // 2)
    token = f"fil_{prefix}.{secrets.token_urlsafe(32)}"
    ApiToken.objects.create(robot=robot, prefix=prefix, key_hash=token_hash(token))
    return token


def token_revoke(*, robot: Robot) -> int:
    return ApiToken.objects.filter(robot=robot, revoked_at__isnull=True).update(revoked_at=timezone.now())


def token_authenticate(token: str) -> Robot | None:
    """The active robot a token belongs to, or None (unknown, revoked, inactive robot, malformed)."""
    if not token.startswith("fil_") or "." not in token:
        return None
    prefix = token[4:].split(".", 1)[0]
    row = ApiToken.objects.select_related("robot").filter(prefix=prefix, revoked_at__isnull=True).first()
    if row is None or not hmac.compare_digest(row.key_hash, token_hash(token)) or not row.robot.active:
        return None
    now = timezone.now()
    if row.last_used_at is None or (now - row.last_used_at).total_seconds() > 60:
        ApiToken.objects.filter(pk=row.pk).update(last_used_at=now)
    return row.robot
