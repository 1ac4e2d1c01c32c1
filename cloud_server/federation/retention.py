"""Retention: the model files of old uploads and superseded guides are pruned by policy, never one a row
still needs.

With ``FIL_RETAIN_ROUNDS`` = N > 0, an upload keeps its file when it is an input of one of the last N
finished rounds (published or degraded, by when they finished), of any round not finished (pending,
labelling, training, or failed: a failed round can be re-run with the same inputs), or the newest upload
of its robot (the next round's input). Every other upload's file is deleted, and its row stays with its
hash, metrics and rounds, ``file`` empty and ``pruned_at`` set: no row ever points to a missing file.
N = 0, the default, prunes nothing.

With ``FIL_RETAIN_GUIDES`` = M > 0, each sensor keeps the files of its newest M guides of finished rounds
(by when the round finished) and always the guide the cloud serves as that sensor's newest; a guide of a
round still training is never touched. An older guide's file is deleted and its row stays (hash, metrics,
``pruned_at`` set): asking for its weights answers ``410 guide_pruned`` with what to fetch instead. M = 0,
the default, keeps every guide (a robot may ask for any published round's guide).

The workers' sweep runs both with the orphan sweep (:mod:`cloud_server.robots.heartbeat`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from django.conf import settings
from django.core.files.storage import default_storage
from django.db import transaction
from django.db.models import Max
from django.utils import timezone

FINISHED = ("published", "degraded")


@dataclass(frozen=True)
class PruneResult:
    pruned: list[int]  # upload ids whose file went
    freed_bytes: int


def uploads_kept(retain_rounds: int) -> set[int]:
    """The ids of the uploads whose files retention keeps (see the module's rules)."""
    from cloud_server.federation.models import FusionRound, Upload  # noqa: PLC0415

    # every robot's newest upload, active or not (a robot switched back on takes part with it)
    keep = set(Upload.objects.values("robot").annotate(last=Max("id")).values_list("last", flat=True))
    unfinished = FusionRound.objects.exclude(state__in=FINISHED)
    keep |= set(Upload.objects.filter(rounds__in=unfinished).values_list("id", flat=True))
    recent = FusionRound.objects.filter(state__in=FINISHED).order_by("-finished_at", "-id")[:retain_rounds]
    keep |= set(Upload.objects.filter(rounds__in=list(recent)).values_list("id", flat=True))
    return keep


def prune_uploads(retain_rounds: int | None = None) -> PruneResult:
    """Delete the files of the uploads :func:`uploads_kept` leaves out (nothing when the policy is 0)."""
    from cloud_server.federation.models import Upload  # noqa: PLC0415

    n = settings.FIL_RETAIN_ROUNDS if retain_rounds is None else retain_rounds
    if n <= 0:
        return PruneResult([], 0)
    pruned, freed = [], 0
    for upload_id in Upload.objects.exclude(file="").exclude(id__in=uploads_kept(n)).values_list("id", flat=True):
        with transaction.atomic():  # checked again under the row's lock: a round may have just taken it
            u = Upload.objects.select_for_update().get(pk=upload_id)
            taken = u.rounds.exclude(state__in=FINISHED).exists()
            newest = not Upload.objects.filter(robot_id=u.robot_id, id__gt=u.id).exists()
            if not u.file or taken or newest:
                continue
            name = u.file.name
            Upload.objects.filter(pk=u.pk).update(file="", pruned_at=timezone.now())
            transaction.on_commit(lambda name=name: default_storage.delete(name))
        pruned.append(u.id)
        freed += u.size
    return PruneResult(pruned, freed)


def guides_kept(retain_guides: int) -> set[int]:
    """The ids of the guides whose files retention keeps (see the module's rules)."""
    from cloud_server.guides.models import Guide  # noqa: PLC0415
    from cloud_server.guides.selectors import guide_latest_for_sensor  # noqa: PLC0415

    keep = set(Guide.objects.exclude(round__state__in=FINISHED).values_list("id", flat=True))
    for sensor in set(Guide.objects.values_list("sensor", flat=True)):
        newest = Guide.objects.filter(sensor=sensor, round__state__in=FINISHED)
        keep |= set(newest.order_by("-round__finished_at", "-round_id").values_list("id", flat=True)[:retain_guides])
        served = guide_latest_for_sensor(sensor)
        if served is not None:
            keep.add(served.id)
    return keep


def prune_guides(retain_guides: int | None = None) -> PruneResult:
    """Delete the files of the guides :func:`guides_kept` leaves out (nothing when the policy is 0); the
    ids in the result are guides'."""
    from cloud_server.guides.models import Guide  # noqa: PLC0415

    n = settings.FIL_RETAIN_GUIDES if retain_guides is None else retain_guides
    if n <= 0:
        return PruneResult([], 0)
    pruned, freed = [], 0
    for guide_id in Guide.objects.exclude(file="").exclude(id__in=guides_kept(n)).values_list("id", flat=True):
        with transaction.atomic():  # under the row's lock, and the kept set judged again inside it
            g = Guide.objects.select_for_update().get(pk=guide_id)
            if not g.file or g.id in guides_kept(n):
                continue
            name = g.file.name
            Guide.objects.filter(pk=g.pk).update(file="", pruned_at=timezone.now())
            transaction.on_commit(lambda name=name: default_storage.delete(name))
        pruned.append(g.id)
        freed += g.size
    return PruneResult(pruned, freed)


def prune(retain_rounds: int | None = None, retain_guides: int | None = None) -> dict[str, PruneResult]:
    """Both policies, as the workers' sweep runs them."""
    return {"uploads": prune_uploads(retain_rounds), "guides": prune_guides(retain_guides)}


def disk_used() -> dict[str, int]:
    """Bytes on disk under the cloud's folders: uploads, guides, the scene database."""

    def size(folder: Path) -> int:
        return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) if folder.exists() else 0

    media = Path(settings.MEDIA_ROOT)
    return {
        "uploads": size(media / "uploads"),
        "guides": size(media / "guides"),
        "scenes": size(Path(settings.FIL_SCENE_DIR)),
    }
