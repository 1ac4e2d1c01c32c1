from django.urls import path
from drf_spectacular.views import SpectacularAPIView, SpectacularSwaggerView

from cloud_server.api import views

app_name = "api"
urlpatterns = [
    path("uploads/", views.UploadListCreate.as_view(), name="uploads"),
    path("uploads/<int:pk>/", views.UploadDetail.as_view(), name="upload-detail"),
    path("rounds/", views.RoundListCreate.as_view(), name="rounds"),
    path("rounds/<int:pk>/", views.RoundDetail.as_view(), name="round-detail"),
    path("rounds/<int:pk>/rerun/", views.RoundRerun.as_view(), name="round-rerun"),
    path("rounds/<int:round_id>/guides/<str:sensor>/", views.GuideLatest.as_view(), name="round-guide"),
    path(
        "rounds/<int:round_id>/guides/<str:sensor>/weights/", views.GuideWeights.as_view(), name="round-guide-weights"
    ),
    path("guides/<str:sensor>/", views.GuideLatest.as_view(), name="guide-latest"),
    path("guides/<str:sensor>/weights/", views.GuideWeights.as_view(), name="guide-weights"),
    path("robots/", views.RobotListCreate.as_view(), name="robots"),
    path("robots/me/", views.RobotMe.as_view(), name="robot-me"),
    path("robots/<int:pk>/", views.RobotDetail.as_view(), name="robot-detail"),
    path("robots/<int:pk>/token/", views.RobotToken.as_view(), name="robot-token"),
    path("health/", views.Health.as_view(), name="health"),
    path("schema/", SpectacularAPIView.as_view(), name="schema"),
    path("docs/", SpectacularSwaggerView.as_view(url_name="api:schema"), name="docs"),
]
