"""``manage.py sweep_files``: remove model files that no row references (orphans of a crashed upload)."""

from __future__ import annotations

from django.core.management.base import BaseCommand

from cloud_server.federation.files import GRACE_S, sweep_orphans


class Command(BaseCommand):
    help = "Remove upload and guide files that no row references and that are older than the grace period."

    def add_arguments(self, parser) -> None:
        parser.add_argument("--grace-s", type=float, default=GRACE_S, help=f"minimum age, s (default {GRACE_S})")

    def handle(self, *args, **options) -> None:
        res = sweep_orphans(grace_s=options["grace_s"])
        for name in res.removed:
            self.stdout.write(f"removed {name}")
        self.stdout.write(f"{len(res.removed)} removed, {res.kept} kept")
