"""The Celery app of the cloud: fusion rounds run here, in a real worker process.

    celery -A cloud_server worker --loglevel=INFO

Tasks live in ``cloud_server.federation.tasks``; configuration comes from Django's settings
(``CELERY_*``). A worker writes a heartbeat row every few seconds, which is how the health endpoint knows
that one is up, whatever the broker.
"""

from __future__ import annotations

import logging
import os

from celery import Celery
from celery.signals import setup_logging

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "cloud_server.settings")

app = Celery("cloud_server")
app.config_from_object("django.conf:settings", namespace="CELERY")
app.autodiscover_tasks()


@setup_logging.connect
def _django_logging(loglevel=None, **kwargs) -> None:
    """The worker logs as the web does (settings.LOGGING: fil.logs' formatter, FIL_LOG_FORMAT), not in
    Celery's own format: connecting this signal is how Celery leaves logging to the project."""
    from logging.config import dictConfig  # noqa: PLC0415

    from django.conf import settings  # noqa: PLC0415 (configured once the worker starts)

    dictConfig(settings.LOGGING)
    if loglevel:
        logging.getLogger().setLevel(loglevel)
