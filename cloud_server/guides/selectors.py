"""Guide selectors (reads)."""

from __future__ import annotations

from cloud_server.federation.models import RoundState
from cloud_server.guides.models import Guide


def guide_latest_for_sensor(sensor: str) -> Guide | None:
    return (
        Guide.objects.filter(sensor=sensor, round__state=RoundState.PUBLISHED)
        .select_related("round")
        .order_by("-round__finished_at", "-round_id")
        .first()
    )


def guide_for_round(round_id: int, sensor: str) -> Guide | None:
    return Guide.objects.filter(round_id=round_id, sensor=sensor).select_related("round").first()
