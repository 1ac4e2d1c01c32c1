from __future__ import annotations

from rest_framework.permissions import BasePermission

from cloud_server.robots.models import Robot


def robot_of(request) -> Robot | None:
    return request.auth if isinstance(request.auth, Robot) else None


class IsRobot(BasePermission):
    message = "this endpoint is for robots: authenticate with 'Authorization: Bearer <robot token>'"

    def has_permission(self, request, view) -> bool:
        return robot_of(request) is not None


class IsStaff(BasePermission):
    message = "this endpoint is for staff users"

    def has_permission(self, request, view) -> bool:
        return bool(request.user and request.user.is_authenticated and getattr(request.user, "is_staff", False))


class IsRobotOrStaff(BasePermission):
    message = "authenticate as a robot (Bearer token) or as a staff user"

    def has_permission(self, request, view) -> bool:
        return IsRobot().has_permission(request, view) or IsStaff().has_permission(request, view)
