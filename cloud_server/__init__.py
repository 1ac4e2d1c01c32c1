"""The FIL cloud: a Django project with a Celery app (imported here so that ``@shared_task`` binds to it)."""

from cloud_server.celery import app as celery_app

__all__ = ["celery_app"]
