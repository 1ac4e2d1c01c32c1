from django.urls import path, register_converter
from drf_spectacular.views import SpectacularAPIView, SpectacularSwaggerView

from cloud_server.api import views


class IdConverter:
    """A database id: 1 to 18 ASCII digits, so it always fits a 64-bit key (a longer one is a 404, not a 500)."""

    regex = "[0-9]{1,18}"

    def to_python(self, value: str) -> int:
        return int(value)

    def to_url(self, value: int) -> str:
        return str(value)


register_converter(IdConverter, "id")

app_name = "api"
urlpatterns = [
    path("uploads/", views.UploadListCreate.as_view(), name="uploads"),
    path("uploads/<id:pk>/", views.UploadDetail.as_view(), name="upload-detail"),
    path("rounds/", views.RoundListCreate.as_view(), name="rounds"),
    path("rounds/<id:pk>/", views.RoundDetail.as_view(), name="round-detail"),
    path("rounds/<id:pk>/rerun/", views.RoundRerun.as_view(), name="round-rerun"),
    path("rounds/<id:round_id>/guides/<str:sensor>/", views.GuideLatest.as_view(), name="round-guide"),
    path("rounds/<id:round_id>/guides/<str:sensor>/weights/", views.GuideWeights.as_view(), name="round-guide-weights"),
    path("guides/<str:sensor>/", views.GuideLatest.as_view(), name="guide-latest"),
    path("guides/<str:sensor>/weights/", views.GuideWeights.as_view(), name="guide-weights"),
    path("robots/", views.RobotListCreate.as_view(), name="robots"),
    path("robots/me/", views.RobotMe.as_view(), name="robot-me"),
    path("robots/<id:pk>/", views.RobotDetail.as_view(), name="robot-detail"),
    path("robots/<id:pk>/token/", views.RobotToken.as_view(), name="robot-token"),
    path("staff/token/", views.StaffToken.as_view(), name="staff-token"),
    path("health/", views.Health.as_view(), name="health"),
    path("schema/", SpectacularAPIView.as_view(), name="schema"),
    path("docs/", SpectacularSwaggerView.as_view(url_name="api:schema"), name="docs"),
]
