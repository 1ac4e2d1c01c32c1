"""Uploaded private models, the cloud's own scene database, and fusion rounds.

An upload holds model parameters only (a wire-format file that passed the fil decoder) and the numbers
the robot reports about its local training: never images, labels or other data of the robot.
"""

from __future__ import annotations

from django.db import models

from cloud_server.robots.models import SENSOR_CHOICES, Robot


class Upload(models.Model):
    robot = models.ForeignKey(Robot, related_name="uploads", on_delete=models.PROTECT)
    sensor = models.CharField(max_length=20, choices=SENSOR_CHOICES)
    preset = models.CharField(max_length=40)
    num_classes = models.PositiveIntegerField(default=0)
    spec_hash = models.CharField(max_length=64)
    sha256 = models.CharField(max_length=64, db_index=True)
    size = models.PositiveBigIntegerField()
    file = models.FileField(upload_to="uploads/%Y/%m/%d/")
    metrics = models.JSONField(default=dict, blank=True)  # numbers the robot reports (validated: numbers only)
    # the robot's summary of its policy's features on its own frames (fil.ood.FeatureStats, checked against the
    # model): a few hundred numbers, never a frame; the competence-aware rules score every scene with it
    feature_stats = models.JSONField(null=True, blank=True)
    idempotency_key = models.CharField(max_length=200, null=True, blank=True)
    received_at = models.DateTimeField(auto_now_add=True)
    # when retention removed its model file (federation.retention): the row, its hash and metrics stay
    pruned_at = models.DateTimeField(null=True, blank=True)

    class Meta:
        ordering = ["-received_at", "-id"]
        constraints = [
            models.UniqueConstraint(fields=["robot", "idempotency_key"], name="upload_idempotency_per_robot")
        ]

    def __str__(self) -> str:
        return f"upload {self.pk} of {self.robot.name} ({self.sensor}, {self.sha256[:10]})"


class SceneCollection(models.Model):
    """One folder of multi-sensor scenes captured in sim (all sensors at once), in fil's dataset format."""

    name = models.CharField(max_length=100, unique=True)
    family = models.CharField(max_length=40)
    seed = models.IntegerField()
    weather = models.CharField(max_length=20, default="normal")
    severity = models.FloatField(default=0.0)
    frames = models.PositiveIntegerField()
    folder = models.CharField(max_length=500)
    audit = models.BooleanField(default=False)  # expert-labelled: only to measure label quality, never trained on
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        ordering = ["audit", "name"]

    def __str__(self) -> str:
        return f"{self.name} ({self.frames} scenes{', audit' if self.audit else ''})"


class RoundState(models.TextChoices):
    PENDING = "pending"
    LABELLING = "labelling"
    TRAINING = "training"
    PUBLISHED = "published"
    FAILED = "failed"
    DEGRADED = "degraded"  # labelled, but the labels collapsed: no guides (unless FIL_PUBLISH_DEGRADED)


class RoundMode(models.TextChoices):
    OFFLINE = "offline"
    ONLINE = "online"


class FusionRound(models.Model):
    mode = models.CharField(max_length=10, choices=RoundMode.choices, default=RoundMode.OFFLINE)
    rule = models.CharField(max_length=20, default="median")
    l2 = models.FloatField(default=1e-5)
    epochs = models.PositiveIntegerField(default=10)
    preset = models.CharField(max_length=40, default="fast")
    # {sensor: preset} where a sensor's guide takes another preset than ``preset`` (FIL_GUIDE_SENSOR_PRESETS)
    sensor_presets = models.JSONField(default=dict, blank=True)
    sensors = models.JSONField(default=list)  # guide sensor types to train
    scene_limit = models.PositiveIntegerField(null=True, blank=True)  # use at most this many scenes
    uploads = models.ManyToManyField(Upload, related_name="rounds", blank=True)
    state = models.CharField(max_length=12, choices=RoundState.choices, default=RoundState.PENDING, db_index=True)
    progress = models.JSONField(default=dict, blank=True)  # {"stage": ..., "fraction": ..., per sensor ...}
    stats = models.JSONField(default=dict, blank=True)  # label statistics, spread, audit comparison, timings
    attempts = models.PositiveIntegerField(default=0)
    error = models.TextField(blank=True, default="")
    # the fused labels collapsed (fil.fusion.collapse): the reason; a degraded round ends in its own state,
    # or, with FIL_PUBLISH_DEGRADED, publishes guides that say they are degraded
    degraded = models.BooleanField(default=False)
    degraded_reason = models.TextField(blank=True, default="")
    requested_by = models.CharField(max_length=150, blank=True, default="")
    created_at = models.DateTimeField(auto_now_add=True)
    started_at = models.DateTimeField(null=True, blank=True)
    labelled_at = models.DateTimeField(null=True, blank=True)
    finished_at = models.DateTimeField(null=True, blank=True)
    # the last time the round advanced (a state or progress change): the sweep re-sends a round that
    # stopped advancing; and when its current task was handed to the broker (null: queued, not sent)
    active_at = models.DateTimeField(null=True, blank=True)
    sent_at = models.DateTimeField(null=True, blank=True)
    # which worker holds each running step ("label", "guide:<sensor>"): "<hostname>#<instance>" as the task
    # that entered the step recorded it (cloud_server.robots.heartbeat.worker_identity); "" once the sweep
    # found that worker lost and sent the step again. A step whose holder is lost is re-sent at once.
    holders = models.JSONField(default=dict, blank=True)
    # a chunked labelling's plan (rounds.round_label_planned): attempt, chunk size, chunks, done, seconds
    label_plan = models.JSONField(default=dict, blank=True)

    class Meta:
        ordering = ["-created_at", "-id"]

    def __str__(self) -> str:
        return f"round {self.pk} ({self.mode}, {self.state})"

    def preset_of(self, sensor: str) -> str:
        """The preset of ``sensor``'s guide: its entry in sensor_presets, else the round's preset."""
        return (self.sensor_presets or {}).get(sensor, self.preset)

    @property
    def duration_s(self) -> float | None:
        if self.started_at and self.finished_at:
            return (self.finished_at - self.started_at).total_seconds()
        return None


class OnlineCounter(models.Model):
    """One row: uploads since the last online round (Algorithm 1 starts a round every f uploads)."""

    uploads_since_round = models.PositiveIntegerField(default=0)
