"""Guide models: one per sensor type and fusion round, served by sensor type."""

from __future__ import annotations

from django.db import models

from cloud_server.federation.models import FusionRound
from cloud_server.robots.models import SENSOR_CHOICES


class Guide(models.Model):
    round = models.ForeignKey(FusionRound, related_name="guides", on_delete=models.CASCADE)
    sensor = models.CharField(max_length=20, choices=SENSOR_CHOICES)
    preset = models.CharField(max_length=40)
    num_classes = models.PositiveIntegerField(default=0)
    file = models.FileField(upload_to="guides/")
    sha256 = models.CharField(max_length=64)
    size = models.PositiveBigIntegerField()
    history = models.JSONField(default=dict, blank=True)  # fil TrainResult.to_dict()
    metrics = models.JSONField(default=dict, blank=True)  # validation MAE to fused labels, audit MAE, ...
    created_at = models.DateTimeField(auto_now_add=True)
    # retention (FIL_RETAIN_GUIDES) deleted its file: the row stays with its hash and metrics, ``file`` empty
    pruned_at = models.DateTimeField(null=True, blank=True)

    class Meta:
        ordering = ["-created_at", "-id"]
        constraints = [models.UniqueConstraint(fields=["round", "sensor"], name="one_guide_per_sensor_and_round")]

    def __str__(self) -> str:
        return f"{self.sensor} guide of round {self.round_id}"
