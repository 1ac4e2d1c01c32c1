"""Errors of the federation services; the API's exception handler maps each to a status and code."""

from __future__ import annotations


class FederationError(Exception):
    status = 400
    code = "invalid"

    def __init__(self, message: str, **extra: object) -> None:
        super().__init__(message)
        self.message = message
        self.extra = extra


class SensorNotAllowed(FederationError):
    status = 403
    code = "sensor_not_allowed"


class IdempotencyConflict(FederationError):
    status = 409
    code = "idempotency_conflict"


class RoundConflict(FederationError):
    status = 409
    code = "round_conflict"


class InvalidMetrics(FederationError):
    status = 400
    code = "invalid_metrics"


class InvalidFeatureStats(FederationError):
    status = 400
    code = "invalid_feature_stats"


class NoParticipants(FederationError):
    status = 409
    code = "no_participants"


class NoScenes(FederationError):
    status = 409
    code = "no_scenes"
