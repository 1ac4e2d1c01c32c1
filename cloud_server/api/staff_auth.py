"""``Authorization: Staff <token>``: a staff user's signed, expiring token, so that a script that polls the
API (the demo, the benchmarks, an operator's loop over ``round_wait``) checks its password once.

HTTP Basic runs the password hasher on every request: PBKDF2-SHA256 with Django 5.2's 1,000,000
iterations, 0.9 s of CPU on one core of this machine (2026-12-24). A client polling a round once a second
with Basic kept a gunicorn worker on about half a core for the whole round, beside the workers it waited on.

The token is stateless: ``django.core.signing`` over the user's id and session-auth hash (an HMAC of the
password hash, so a changed password ends every token at once), with a timestamp checked against
``STAFF_TOKEN_MAX_AGE_S``. Verifying it is an HMAC and one primary-key lookup. Nothing is stored; a
leaked token dies with its age or the next password change, and only staff users can obtain one.
"""

from __future__ import annotations

from django.contrib.auth import get_user_model
from django.core import signing
from django.utils.crypto import constant_time_compare
from drf_spectacular.extensions import OpenApiAuthenticationExtension
from rest_framework import authentication, exceptions

STAFF_TOKEN_MAX_AGE_S = 8 * 3600  # a working day; the staff client fetches a new one when it expires
_SALT = "fil.cloud.staff-token"


def staff_token_issue(user) -> str:
    """A token for a staff user (``is_staff`` and active), valid ``STAFF_TOKEN_MAX_AGE_S``."""
    if not (user.is_active and user.is_staff):
        raise ValueError("only an active staff user gets a staff token")
    return signing.dumps({"u": user.pk, "h": user.get_session_auth_hash()}, salt=_SALT, compress=False)


def staff_token_user(token: str, max_age: float = STAFF_TOKEN_MAX_AGE_S):
    """The active staff user a token names, or None (bad signature, expired, password changed since, no
    longer staff or active, unknown user)."""
    try:
        data = signing.loads(token, salt=_SALT, max_age=max_age)
    except signing.BadSignature:  # SignatureExpired is one too
        return None
    if not isinstance(data, dict) or not isinstance(data.get("u"), int) or not isinstance(data.get("h"), str):
        return None
    user = get_user_model().objects.filter(pk=data["u"]).first()
    if user is None or not (user.is_active and user.is_staff):
        return None
    if not constant_time_compare(user.get_session_auth_hash(), data["h"]):
        return None
    return user


class StaffTokenAuthentication(authentication.BaseAuthentication):
    keyword = "Staff"

    def authenticate(self, request):
        header = authentication.get_authorization_header(request).decode("latin-1")
        scheme, _, token = header.partition(" ")
        if scheme.lower() != self.keyword.lower():  # RFC 7235: the scheme is case-insensitive
            return None
        user = staff_token_user(token.strip())
        if user is None:
            raise exceptions.AuthenticationFailed(
                "invalid or expired staff token: get a new one with POST /api/v1/staff/token/"
            )
        return user, None

    def authenticate_header(self, request) -> str:
        return f'{self.keyword} realm="fil"'


class StaffTokenScheme(OpenApiAuthenticationExtension):
    """Describes the staff token in the OpenAPI schema."""

    target_class = "cloud_server.api.staff_auth.StaffTokenAuthentication"
    name = "staffToken"

    def get_security_definition(self, auto_schema):
        return {
            "type": "apiKey",
            "in": "header",
            "name": "Authorization",
            "description": "'Staff <token>', the token from POST /api/v1/staff/token/ (Basic or session auth)",
        }
