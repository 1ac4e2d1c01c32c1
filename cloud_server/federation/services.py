"""Upload services: a model file becomes an Upload row only after it passed the fil decoder."""

from __future__ import annotations

import hashlib
import math

from django.conf import settings
from django.db import IntegrityError, transaction

from cloud_server.federation.errors import IdempotencyConflict, InvalidFeatureStats, InvalidMetrics, SensorNotAllowed
from cloud_server.federation.files import dated_folder, discard, write_whole
from cloud_server.federation.models import OnlineCounter, RoundMode, Upload
from cloud_server.federation.rounds import round_start, round_take_newest
from cloud_server.robots.models import Robot
from sim.classes import NUM_CLASSES

MAX_METRICS = 50
MAX_METRIC = 2.0**53  # every metric must survive a round trip through a float (JSON in any database)


def metrics_check(metrics: object) -> dict[str, float]:
    """Reported metrics are a flat map of short names to finite numbers: nothing else is accepted."""
    if metrics is None:
        return {}
    if not isinstance(metrics, dict) or len(metrics) > MAX_METRICS:
        raise InvalidMetrics(f"metrics must be an object of at most {MAX_METRICS} name: number pairs")
    out = {}
    for k, v in metrics.items():
        if not isinstance(k, str) or not 0 < len(k) <= 64:
            raise InvalidMetrics("metric names must be strings of 1 to 64 characters")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or abs(v) > MAX_METRIC:
            raise InvalidMetrics(f"metric {k[:64]!r} must be a finite number of at most {MAX_METRIC:.0e}", field=k[:64])
        out[k] = v
    return out


def _replay(robot: Robot, key: str, sha256: str) -> Upload | None:
    existing = Upload.objects.filter(robot=robot, idempotency_key=key).first()
    if existing is not None and existing.sha256 != sha256:
        raise IdempotencyConflict(
            f"Idempotency-Key {key!r} was used for another file (upload {existing.pk}); use a new key",
            upload=existing.pk,
        )
    return existing


def upload_create(
    *,
    robot: Robot,
    data: bytes,
    sensor: str,
    preset: str,
    metrics: object = None,
    idempotency_key: str | None = None,
    feature_stats: object = None,
) -> tuple[Upload, bool]:
    """Check and store a private model; returns (upload, replayed). Nothing is stored unless all checks pass.
    ``feature_stats``: the parsed JSON of the features' statistics the robot sent (fil.ood), or None."""
    sha256 = hashlib.sha256(data).hexdigest()
    if idempotency_key:
        existing = _replay(robot, idempotency_key, sha256)
        if existing is not None:
            return existing, True
    if sensor != robot.sensor:
        raise SensorNotAllowed(
            f"robot {robot.name!r} carries a {robot.sensor} sensor; it cannot upload {sensor} models"
        )
    clean_metrics = metrics_check(metrics)
    # torch's modules, imported by the first upload: management commands and the web's start skip them
    from fil.ood import FeatureStats, FeatureStatsError  # noqa: PLC0415
    from fil.wire import policy_decode  # noqa: PLC0415

    # NEVER unpickle or torch.load upload bytes: the one strict decoder checks them before anything is stored
    decoded = policy_decode(
        data,
        max_bytes=settings.FIL_UPLOAD_MAX_BYTES,
        expected_sensor=sensor,
        expected_preset=preset,
        expected_num_classes=NUM_CLASSES if sensor == "segmentation" else 0,
    )
    clean_stats = None
    if feature_stats is not None:
        try:  # checked against the decoded model: a known layer of the width it has, finite numbers
            clean_stats = FeatureStats.from_json(feature_stats, decoded.to_model()).to_json()
        except FeatureStatsError as e:
            raise InvalidFeatureStats(str(e)) from None
    # the whole file first, under a name of its own; the row after it, so a row always finds its file
    name = write_whole(dated_folder("uploads"), f"{sha256[:32]}.safetensors", data)
    try:
        with transaction.atomic():
            upload = Upload(
                robot=robot,
                sensor=decoded.sensor,
                preset=decoded.preset,
                num_classes=decoded.num_classes,
                spec_hash=decoded.spec_hash,
                sha256=sha256,
                size=len(data),
                metrics=clean_metrics,
                feature_stats=clean_stats,
                idempotency_key=idempotency_key or None,
            )
            upload.file.name = name
            upload.save()
            _online_count(upload)
    except IntegrityError:
        discard(name)
        if idempotency_key:  # a concurrent retry with the same key won the race
            existing = _replay(robot, idempotency_key, sha256)
            if existing is not None:
                return existing, True
        raise
    except BaseException:  # the database went away, the request was cut off...: no row, so no file
        discard(name)
        raise
    return upload, False


def _online_count(upload: Upload) -> None:
    """Algorithm 1: with FIL_ONLINE_EVERY = f > 0, every f-th upload starts an online round; or, while an
    online round is still pending (no worker has taken it yet), that round takes the newest uploads instead
    (rounds.round_take_newest), so uploads faster than the workers fuse never pile up rounds that would
    fuse models already superseded."""
    every = settings.FIL_ONLINE_EVERY
    if every <= 0:
        return
    counter, _ = OnlineCounter.objects.select_for_update().get_or_create(pk=1)
    counter.uploads_since_round += 1
    if counter.uploads_since_round >= every:
        counter.uploads_since_round = 0
        why = f"online after upload {upload.pk}"
        if round_take_newest(why) is None:
            round_start(mode=RoundMode.ONLINE, requested_by=why)
    counter.save()
