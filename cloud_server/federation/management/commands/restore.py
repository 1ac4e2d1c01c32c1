"""``manage.py restore DIR`` (``fil-cloud restore DIR``): bring a backup into this empty cloud, after
checking every file against the backup's manifest (cloud_server.federation.backup)."""

from __future__ import annotations

from django.core.management.base import BaseCommand, CommandError

from cloud_server.federation.backup import BackupError, restore, verify


class Command(BaseCommand):
    help = "Restore a backup made by `backup` into this cloud (empty, its web and worker stopped)."

    def add_arguments(self, parser) -> None:
        parser.add_argument("dir", help="the backup's folder")
        parser.add_argument("--check", action="store_true", help="only check the backup against its manifest")

    def handle(self, *args, **options) -> None:
        try:
            if options["check"]:
                m = verify(options["dir"])
                self.stdout.write(f"{options['dir']}: {len(m['files'])} files match the manifest")
                return
            s = restore(options["dir"])
        except BackupError as e:
            raise CommandError(str(e)) from None
        self.stdout.write(
            f"restored the {s.engine} database and {s.files - 1} files ({s.bytes / 1e6:.1f} MB) from {s.folder}"
        )
