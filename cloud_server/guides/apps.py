from django.apps import AppConfig


class GuidesConfig(AppConfig):
    name = "cloud_server.guides"
    label = "guides"
    verbose_name = "Guide models"
