"""Limit/offset pagination whose numbers are checked: a limit is capped, an offset beyond any table or a
number that is not a small non-negative integer is a 400 (DRF's own class hands huge offsets to the
database, which answered 500)."""

from __future__ import annotations

from rest_framework.exceptions import ValidationError
from rest_framework.pagination import LimitOffsetPagination

MAX_OFFSET = 10**9


class BoundedLimitOffsetPagination(LimitOffsetPagination):
    max_limit = 1000  # the default limit is PAGE_SIZE

    def _number(self, request, name: str, most: int) -> int | None:
        raw = request.query_params.get(name)
        if raw is None or raw == "":
            return None
        if not (raw.isascii() and raw.isdigit()) or len(raw) > 10 or int(raw) > most:
            raise ValidationError({name: f"must be an integer from 0 to {most}"})
        return int(raw)

    def get_limit(self, request) -> int:
        limit = self._number(request, self.limit_query_param, 10**9)
        return self.default_limit if limit in (None, 0) else min(limit, self.max_limit)

    def get_offset(self, request) -> int:
        return self._number(request, self.offset_query_param, MAX_OFFSET) or 0
