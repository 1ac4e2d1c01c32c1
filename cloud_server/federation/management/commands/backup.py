"""``manage.py backup DIR`` (``fil-cloud backup DIR``): the cloud's database, uploads, guides and scene
database into a new folder, with a manifest of SHA-256 (cloud_server.federation.backup)."""

from __future__ import annotations

from django.core.management.base import BaseCommand, CommandError

from cloud_server.federation.backup import BackupError, backup


class Command(BaseCommand):
    help = "Save the database, the uploads, the guides and the scene database into DIR (new or empty)."

    def add_arguments(self, parser) -> None:
        parser.add_argument("dir", help="where the backup goes (a new or empty folder)")

    def handle(self, *args, **options) -> None:
        try:
            s = backup(options["dir"])
        except BackupError as e:
            raise CommandError(str(e)) from None
        self.stdout.write(
            f"backed up the {s.engine} database and {s.files - 1} files ({s.bytes / 1e6:.1f} MB) to {s.folder}"
        )
