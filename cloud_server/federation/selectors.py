"""Federation selectors (reads): a new round's participants, the scene database, a round's files.

Every step of a round reads through these, so the state machine (rounds), the labelling step and the
guides' step depend on them and not on one another's modules.
"""

from __future__ import annotations

from pathlib import Path

from django.conf import settings
from django.db.models import Max

from cloud_server.federation.models import SceneCollection, Upload


def round_dir(round_id: int) -> Path:
    """Where a round's files live (fused labels, the output matrix)."""
    return Path(settings.MEDIA_ROOT) / "rounds" / str(round_id)


def latest_uploads() -> list[Upload]:
    """The newest upload of every active robot: the participants of a new round."""
    newest = Upload.objects.filter(robot__active=True).values("robot").annotate(last=Max("id")).values("last")
    return list(Upload.objects.filter(id__in=newest).select_related("robot").order_by("id"))


def scene_folders(audit: bool = False) -> list[str]:
    """The scene database's folders (or the expert-labelled audit subset's), in a fixed order."""
    return list(SceneCollection.objects.filter(audit=audit).order_by("name").values_list("folder", flat=True))
