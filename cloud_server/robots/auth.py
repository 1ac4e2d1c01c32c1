"""``Authorization: Bearer <token>`` for robots. A robot request has ``request.auth`` = the Robot."""

from __future__ import annotations

from drf_spectacular.extensions import OpenApiAuthenticationExtension
from rest_framework import authentication, exceptions

from cloud_server.robots.services import token_authenticate


class RobotPrincipal:
    """What ``request.user`` is for a robot: authenticated, never staff."""

    is_authenticated = True
    is_staff = False
    is_active = True

    def __init__(self, robot) -> None:
        self.robot = robot
        self.pk = None

    def __str__(self) -> str:
        return f"robot:{self.robot.name}"


class RobotTokenAuthentication(authentication.BaseAuthentication):
    keyword = "Bearer"

    def authenticate(self, request):
        header = authentication.get_authorization_header(request).decode("latin-1")
        scheme, _, token = header.partition(" ")
        if scheme.lower() != self.keyword.lower():  # RFC 7235: the scheme is case-insensitive
            return None
        token = token.strip()
        robot = token_authenticate(token)
        if robot is None:
            raise exceptions.AuthenticationFailed("invalid or revoked robot token")
        return RobotPrincipal(robot), robot

    def authenticate_header(self, request) -> str:
        return f'{self.keyword} realm="fil"'


class RobotTokenScheme(OpenApiAuthenticationExtension):
    """Describes the robot token in the OpenAPI schema."""

    target_class = "cloud_server.robots.auth.RobotTokenAuthentication"
    name = "robotToken"

    def get_security_definition(self, auto_schema):
        return {"type": "http", "scheme": "bearer", "description": "a robot's API token (manage.py create_robot)"}
