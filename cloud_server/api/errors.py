"""One exception handler: every API error has the same JSON body, and never a traceback.

    {"error": {"status": 400, "code": "wrong_shape", "message": "...", "tensor": "features.0.0.weight"}}

``code`` is stable and machine-readable: the fil decoder's codes for a refused model, ``not_authenticated``,
``authentication_failed``, ``permission_denied``, ``sensor_not_allowed``, ``not_found``,
``idempotency_conflict``, ``too_large``, ``unsupported_media_type``, ``invalid`` (with ``fields``), ...
A dependency that is down (the database, the broker) is ``503`` with ``Retry-After``: ``database_unavailable``
or ``broker_unavailable``; ``500 server_error`` is left for real faults of the server's own.
"""

from __future__ import annotations

import logging

from django.core.exceptions import PermissionDenied as DjangoPermissionDenied
from django.core.exceptions import RequestDataTooBig, TooManyFieldsSent, TooManyFilesSent
from django.db import InterfaceError as DatabaseInterfaceError
from django.db import OperationalError as DatabaseOperationalError
from django.http import Http404
from kombu.exceptions import OperationalError as BrokerOperationalError
from rest_framework import exceptions, status
from rest_framework.response import Response
from rest_framework.views import exception_handler as drf_handler

from cloud_server.federation.errors import FederationError
from fil.errors import UnknownNameError, WireFormatError

log = logging.getLogger(__name__)


def error_body(status_code: int, code: str, message: str, **extra: object) -> dict:
    return {"error": {"status": status_code, "code": code, "message": message, **extra}}


def _flatten(detail) -> str:
    if isinstance(detail, dict):
        return "; ".join(f"{k}: {_flatten(v)}" for k, v in detail.items())
    if isinstance(detail, list):
        return "; ".join(_flatten(v) for v in detail)
    return str(detail)


def _request_limit(exc: BaseException) -> tuple[int, str, str] | None:
    """Django's own request limits (raised while DRF parses the body, possibly wrapped) as 413 / 400."""
    seen = 0
    while exc is not None and seen < 5:
        if isinstance(exc, RequestDataTooBig):
            return 413, "too_large", "the request's form fields are larger than the server accepts (1 MiB)"
        if isinstance(exc, TooManyFieldsSent):
            return 400, "too_many_fields", "the request has more form fields than the server accepts"
        if isinstance(exc, TooManyFilesSent):
            return 400, "too_many_files", "the request has more files than the server accepts"
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return None


RETRY_AFTER_S = 5  # what a client is told to wait when a dependency is down


def _dependency_down(exc: BaseException) -> tuple[str, str] | None:
    """The database or the broker is unreachable: the request may succeed later, so 503, not 500."""
    if isinstance(exc, DatabaseOperationalError | DatabaseInterfaceError):
        return "database_unavailable", "the database is unavailable; retry later (an idempotency key makes it safe)"
    if isinstance(exc, BrokerOperationalError):
        return "broker_unavailable", "the task broker is unavailable; retry later (an idempotency key makes it safe)"
    return None


def _project_error(exc: BaseException) -> Response | None:
    """The answer to one of the project's own errors (a refused model, a federation conflict, an unknown
    name, a request over a limit), else None."""
    if isinstance(exc, WireFormatError):
        return Response(error_body(400, exc.code.value, exc.detail, tensor=exc.tensor), status=400)
    if isinstance(exc, FederationError):
        return Response(error_body(exc.status, exc.code, exc.message, **exc.extra), status=exc.status)
    if isinstance(exc, UnknownNameError):
        return Response(error_body(400, "unknown_name", str(exc), valid=list(exc.valid)), status=400)
    limit = _request_limit(exc)
    return None if limit is None else Response(error_body(*limit), status=limit[0])


def exception_handler(exc, context):
    ours = _project_error(exc)
    if ours is not None:
        return ours
    if isinstance(exc, Http404):
        exc = exceptions.NotFound()
    elif isinstance(exc, DjangoPermissionDenied):
        exc = exceptions.PermissionDenied()
    down = _dependency_down(exc)
    if down is not None:
        log.warning("dependency down in %s: %s", context.get("view"), type(exc).__name__)
        return Response(error_body(503, *down), status=503, headers={"Retry-After": str(RETRY_AFTER_S)})
    response = drf_handler(exc, context)
    if response is None:  # an unexpected error: log it, say nothing of its insides
        log.exception("unhandled error in %s", context.get("view"))
        return Response(
            error_body(500, "server_error", "internal error; it has been logged"),
            status=status.HTTP_500_INTERNAL_SERVER_ERROR,
        )
    code = exc.get_codes() if isinstance(exc, exceptions.APIException) else "error"
    if isinstance(exc, exceptions.ValidationError):
        response.data = error_body(response.status_code, "invalid", _flatten(exc.detail), fields=exc.detail)
    else:
        code = code if isinstance(code, str) else "error"
        response.data = error_body(response.status_code, code, _flatten(exc.detail))
    return response
