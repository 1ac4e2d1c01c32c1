"""The server's management commands from an installed wheel: ``fil-cloud migrate``, ``fil-cloud
collect_scenes ...``, ``fil-cloud init_cloud ...`` (the same as ``python manage.py ...`` in a checkout).
Django's own command line: its ``--help``, ``--version`` and ``-v`` apply."""

from __future__ import annotations

import os
import sys


def main() -> None:
    os.environ.setdefault("DJANGO_SETTINGS_MODULE", "cloud_server.settings")
    from django.core.management import execute_from_command_line  # noqa: PLC0415 - after the settings

    execute_from_command_line(sys.argv)


if __name__ == "__main__":
    main()
