"""The Celery app of the cloud: fusion rounds run here, in a real worker process.

    celery -A cloud_server worker --loglevel=INFO

Tasks live in ``cloud_server.federation.tasks``; configuration comes from Django's settings
(``CELERY_*``). A worker writes a heartbeat row every few seconds, which is how the health endpoint knows
that one is up, whatever the broker.
"""

from __future__ import annotations

import os

from celery import Celery

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "cloud_server.settings")

app = Celery("cloud_server")
app.config_from_object("django.conf:settings", namespace="CELERY")
app.autodiscover_tasks()
