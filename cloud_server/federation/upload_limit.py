"""The upload size limit, enforced while the request body streams in (not after buffering it all)."""

from __future__ import annotations

from django.conf import settings
from django.core.files.uploadhandler import MemoryFileUploadHandler
from rest_framework.exceptions import APIException

MULTIPART_SLACK = 64 * 1024  # boundaries and the small form fields around the file


class UploadTooLarge(APIException):
    status_code = 413
    default_code = "too_large"
    default_detail = "the upload is larger than the limit"


def _too_large(limit: int, seen: int) -> UploadTooLarge:
    return UploadTooLarge(f"the upload is larger than the limit of {limit:,} bytes (at least {seen:,} received)")


def _declared_too_large(limit: int) -> UploadTooLarge:
    # the declared length is not echoed: it is the client's claim, not what the server received
    return UploadTooLarge(f"the request's Content-Length is more than the upload limit of {limit:,} bytes")


class LimitedUploadHandler(MemoryFileUploadHandler):
    """Keeps the file in memory (models are small) and stops reading once it passes the limit."""

    def handle_raw_input(self, input_data, META, content_length, boundary, encoding=None):
        limit = settings.FIL_UPLOAD_MAX_BYTES
        if content_length and content_length > limit + MULTIPART_SLACK:
            raise _declared_too_large(limit)  # refused before a byte of the body is read
        self.activated = True
        self.received = 0

    def receive_data_chunk(self, raw_data, start):
        self.received += len(raw_data)
        if self.received > settings.FIL_UPLOAD_MAX_BYTES:
            raise _too_large(settings.FIL_UPLOAD_MAX_BYTES, self.received)
        return super().receive_data_chunk(raw_data, start)
