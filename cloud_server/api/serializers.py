from __future__ import annotations

from django.urls import reverse
from drf_spectacular.utils import extend_schema_field
from rest_framework import serializers

from cloud_server.federation.frames import cloud_preset_names, preset_misfit, sizes_text
from cloud_server.federation.models import FusionRound, RoundMode, Upload
from cloud_server.guides.models import Guide
from cloud_server.robots.models import SENSOR_CHOICES, Robot
from fil.fusion import FUSION_RULE_NAMES

MAX_ID = 2**63 - 1  # the largest 64-bit key; a bigger number is an input error, not a database fault


def _choice(choices, *, why: str = "", **kw) -> serializers.ChoiceField:
    """A choice field whose error lists the valid values (and ``why`` those, where given) and never echoes
    the input (which may be huge)."""
    names = [c[0] if isinstance(c, tuple | list) else c for c in choices]
    message = f"not one of: {', '.join(map(str, names))}" + (f" ({why})" if why else "")
    return serializers.ChoiceField(choices=choices, error_messages={"invalid_choice": message}, **kw)


def _preset_choice(**kw) -> serializers.ChoiceField:
    """A preset the cloud takes: one whose input size is one of its frame sizes (FIL_FRAME_SIZES, read when
    a form is made); whether it fits the sensor named beside it is the form's ``validate``."""
    return _choice(cloud_preset_names(), why=f"the presets of {sizes_text()}", **kw)


class ErrorSerializer(serializers.Serializer):
    """The body of every error response."""

    class _Error(serializers.Serializer):
        status = serializers.IntegerField()
        code = serializers.CharField(help_text="stable machine-readable code, e.g. wrong_shape, too_large")
        message = serializers.CharField()
        tensor = serializers.CharField(required=False, allow_null=True, help_text="the tensor to blame, if any")
        fields = serializers.DictField(required=False, help_text="per-field messages of a validation error")

    error = _Error()


class RobotSerializer(serializers.ModelSerializer):
    class Meta:
        model = Robot
        fields = ["id", "name", "sensor", "active", "created_at"]
        read_only_fields = ["id", "created_at"]


class RobotCreatedSerializer(RobotSerializer):
    token = serializers.CharField(read_only=True, help_text="shown only in this response; store it")

    class Meta(RobotSerializer.Meta):
        fields = [*RobotSerializer.Meta.fields, "token"]


class TokenSerializer(serializers.Serializer):
    token = serializers.CharField(read_only=True)


class StaffTokenSerializer(serializers.Serializer):
    token = serializers.CharField(read_only=True, help_text="send it as 'Authorization: Staff <token>'")
    expires_in_s = serializers.IntegerField(read_only=True)


class UploadCreateSerializer(serializers.Serializer):
    file = serializers.FileField(help_text="the model in the fil wire format (safetensors); never data")
    sensor = _choice(SENSOR_CHOICES)
    preset = _preset_choice(help_text="the policy's preset; its input size must be the cloud's for the sensor")
    # JSON text, parsed by the view with fil's strict parse (DRF's own parse has no depth bound)
    metrics = serializers.CharField(
        required=False,
        max_length=16 * 1024,
        trim_whitespace=False,
        help_text="local training metrics as JSON text: a flat object of at most 50 names and numbers",
    )
    feature_stats = serializers.CharField(
        required=False,
        max_length=64 * 1024,
        trim_whitespace=False,
        help_text="the policy's feature statistics on the robot's own frames as JSON text (fil.ood.FeatureStats: "
        "format, layer, mean, var, threshold, frames); summaries, never frames. Optional: without them the "
        "out-of-distribution rules give the upload the others' median weight",
    )

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fields["preset"] = _preset_choice(help_text=self.fields["preset"].help_text)  # today's settings

    def validate(self, attrs: dict) -> dict:
        why = preset_misfit(attrs["sensor"], attrs["preset"])
        if why:
            raise serializers.ValidationError({"preset": why})
        return attrs


class UploadSerializer(serializers.ModelSerializer):
    robot = serializers.CharField(source="robot.name")
    rounds = serializers.PrimaryKeyRelatedField(many=True, read_only=True)
    exclusions = serializers.SerializerMethodField(help_text="rounds whose screening left this model out, and why")
    feature_stats = serializers.SerializerMethodField(help_text="layer and frames of the features' statistics, if sent")

    class Meta:
        model = Upload
        fields = [
            "id",
            "robot",
            "sensor",
            "preset",
            "num_classes",
            "spec_hash",
            "sha256",
            "size",
            "metrics",
            "idempotency_key",
            "received_at",
            "rounds",
            "exclusions",
            "feature_stats",
        ]

    @extend_schema_field({"type": "object", "nullable": True})
    def get_feature_stats(self, obj: Upload) -> dict | None:
        st = obj.feature_stats
        return None if not st else {"layer": st["layer"], "units": len(st["mean"]), "frames": st["frames"]}

    def get_exclusions(self, obj: Upload) -> list[dict]:
        return [{"round": r.id, "reason": _excluded(r)[obj.id]} for r in obj.rounds.all() if obj.id in _excluded(r)]


class GuideSerializer(serializers.ModelSerializer):
    weights_url = serializers.SerializerMethodField()
    # a guide of a degraded round (published only with FIL_PUBLISH_DEGRADED) says so, to every robot
    degraded = serializers.BooleanField(source="round.degraded", read_only=True)
    degraded_reason = serializers.CharField(source="round.degraded_reason", read_only=True)

    class Meta:
        model = Guide
        fields = [
            "id",
            "sensor",
            "round",
            "preset",
            "num_classes",
            "sha256",
            "size",
            "metrics",
            "created_at",
            "weights_url",
            "degraded",
            "degraded_reason",
            "pruned_at",  # set when retention (FIL_RETAIN_GUIDES) deleted its weights: they answer 410
        ]

    def get_weights_url(self, obj: Guide) -> str:
        return reverse("api:round-guide-weights", args=[obj.round_id, obj.sensor])


class GuideDetailSerializer(GuideSerializer):
    class Meta(GuideSerializer.Meta):
        fields = [*GuideSerializer.Meta.fields, "history"]


class RoundSerializer(serializers.ModelSerializer):
    participants = serializers.SerializerMethodField()
    participant_count = serializers.SerializerMethodField()
    guides = GuideSerializer(many=True, read_only=True)
    duration_s = serializers.FloatField(read_only=True, allow_null=True)

    class Meta:
        model = FusionRound
        fields = [
            "id",
            "mode",
            "rule",
            "l2",
            "epochs",
            "preset",
            "sensor_presets",
            "sensors",
            "state",
            "progress",
            "attempts",
            "error",
            "requested_by",
            "created_at",
            "started_at",
            "labelled_at",
            "finished_at",
            "duration_s",
            "active_at",
            "sent_at",
            "degraded",
            "degraded_reason",
            "participants",
            "participant_count",
            "guides",
        ]

    def _restricted(self) -> bool:
        """A robot is asking (staff, and code that passes no request, see everything)."""
        request = self.context.get("request")
        return request is not None and not _staff(request)

    def _robot(self):
        return self.context["request"].auth if self._restricted() else None

    def get_participants(self, obj: FusionRound) -> list[dict]:
        """Staff see every participant; a robot sees its own uploads in the round, nobody else's."""
        uploads = obj.uploads.select_related("robot").order_by("id")
        robot = self._robot()
        if robot is not None:
            uploads = uploads.filter(robot=robot)
        out = _excluded(obj)
        return [
            {"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "sha256": u.sha256, "excluded": out.get(u.id)}
            for u in uploads
        ]

    def get_participant_count(self, obj: FusionRound) -> int:
        """Models fused into the round's labels (uploads the screening left out do not count)."""
        return obj.uploads.count() - len(_excluded(obj))

    def to_representation(self, obj: FusionRound) -> dict:
        data = super().to_representation(obj)
        if self._restricted():
            data["requested_by"] = None
            if data.get("error"):
                data["error"] = "the round failed; an operator can see why"
            if "stats" in data:
                data["stats"] = _robot_stats(data["stats"] or {})
        return data


def _excluded(r: FusionRound) -> dict[int, str]:
    """Upload id -> why the round's screening left it out."""
    return {e["upload"]: e["reason"] for e in (r.stats or {}).get("excluded", [])}


def _staff(request) -> bool:
    return bool(getattr(request.user, "is_staff", False))


ROBOT_STATS = ("scenes", "participants", "label", "spread", "timings")  # aggregates only: no paths, no models


def _robot_stats(stats: dict) -> dict:
    """What a robot may see of a round's statistics: aggregates of the fused labels, nothing that names
    a file on the server or another robot's model."""
    out = {k: stats[k] for k in ROBOT_STATS if k in stats}
    if "timings" in out:  # which worker hosts labelled the chunks is the operator's business
        out["timings"] = {k: v for k, v in out["timings"].items() if k != "chunks_by"}
    if "by_sensor" in stats:
        out["by_sensor"] = {s: {"models": v.get("models")} for s, v in stats["by_sensor"].items()}
    if "audit" in stats:
        out["audit"] = {k: stats["audit"][k] for k in ("scenes", "fused_mae") if k in stats["audit"]}
    return out


class RoundDetailSerializer(RoundSerializer):
    class Meta(RoundSerializer.Meta):
        fields = [*RoundSerializer.Meta.fields, "stats"]


class RoundCreateSerializer(serializers.Serializer):
    rule = _choice(FUSION_RULE_NAMES, required=False)
    l2 = serializers.FloatField(min_value=0.0, max_value=1.0, required=False)
    epochs = serializers.IntegerField(min_value=1, max_value=500, required=False)
    preset = _preset_choice(required=False)
    sensor_presets = serializers.DictField(
        child=_preset_choice(),
        required=False,
        help_text="sensor -> preset of that sensor's guide, where it differs from preset (default: the server's)",
    )
    sensors = serializers.ListField(child=_choice(SENSOR_CHOICES), required=False, allow_empty=False)

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # the choices of today's settings (FIL_FRAME_SIZES); the fit of each sensor's is round_start's check
        old = self.fields["sensor_presets"]
        self.fields["preset"] = _preset_choice(required=False)
        self.fields["sensor_presets"] = serializers.DictField(
            child=_preset_choice(), required=False, help_text=old.help_text
        )

    def validate_sensor_presets(self, value: dict) -> dict:
        valid = [c for c, _ in SENSOR_CHOICES]
        unknown = sorted(set(value) - set(valid))
        if unknown:  # named, cut short: the input may be huge
            raise serializers.ValidationError(f"unknown sensor {unknown[0][:40]!r}; valid: {', '.join(valid)}")
        return value

    uploads = serializers.ListField(
        child=serializers.IntegerField(min_value=1, max_value=MAX_ID),
        required=False,
        allow_empty=False,
        max_length=1000,
    )
    mode = _choice(RoundMode.choices, default=RoundMode.OFFLINE)


class HealthSerializer(serializers.Serializer):
    ok = serializers.BooleanField()
    database = serializers.DictField()
    broker = serializers.DictField()
    worker = serializers.DictField()
