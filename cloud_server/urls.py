from django.contrib import admin
from django.http import HttpRequest, JsonResponse
from django.urls import include, path
from django.views.defaults import page_not_found

from cloud_server.api.errors import error_body

urlpatterns = [
    path("admin/", admin.site.urls),
    path("api/v1/", include("cloud_server.api.urls")),
]


def not_found(request: HttpRequest, exception: Exception):
    """A path that matches no route: the API's error shape under /api/, Django's page elsewhere."""
    if request.path.startswith("/api/"):
        return JsonResponse(error_body(404, "not_found", "no such resource"), status=404)
    return page_not_found(request, exception)


handler404 = not_found
