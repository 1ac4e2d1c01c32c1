from django.apps import AppConfig


class FederationConfig(AppConfig):
    name = "cloud_server.federation"
    label = "federation"
    verbose_name = "Federation (uploads, scenes, fusion rounds)"
