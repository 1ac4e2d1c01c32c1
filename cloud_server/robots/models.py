"""Robots and their API tokens. A token is shown once when issued; only its sha256 is stored."""

from __future__ import annotations

from django.conf import settings
from django.db import models

SENSOR_CHOICES = [("rgb", "RGB"), ("depth", "Depth"), ("segmentation", "Semantic segmentation")]


class Robot(models.Model):
    name = models.CharField(max_length=100, unique=True)
    sensor = models.CharField(max_length=20, choices=SENSOR_CHOICES)
    owner = models.ForeignKey(settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL)
    active = models.BooleanField(default=True)
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        ordering = ["name"]

    def __str__(self) -> str:
        return f"{self.name} ({self.sensor})"


class ApiToken(models.Model):
    robot = models.ForeignKey(Robot, related_name="tokens", on_delete=models.CASCADE)
    prefix = models.CharField(max_length=12, unique=True)  # the public part, for lookup
    key_hash = models.CharField(max_length=64)  # sha256 of the whole token
    created_at = models.DateTimeField(auto_now_add=True)
    last_used_at = models.DateTimeField(null=True, blank=True)
    revoked_at = models.DateTimeField(null=True, blank=True)

    def __str__(self) -> str:
        return f"{self.prefix}… of {self.robot.name}{' (revoked)' if self.revoked_at else ''}"


class WorkerHeartbeat(models.Model):
    """Written by every Celery worker every few seconds (see ``cloud_server.robots.heartbeat``)."""

    hostname = models.CharField(max_length=200, unique=True)
    last_seen = models.DateTimeField()
    # the last time this worker consumed a message (its own ping task, sent by its heartbeat), and whether
    # it had tasks running at its last beat: alive is not enough, health wants a worker that consumes
    consumed_at = models.DateTimeField(null=True, blank=True)
    busy = models.BooleanField(default=False)
    # this worker process's start token (heartbeat.INSTANCE): a worker restarted under the same hostname
    # writes a new one, so the steps its predecessor held are known lost at its first beat
    instance = models.CharField(max_length=40, blank=True, default="")
