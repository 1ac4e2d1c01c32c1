from django.apps import AppConfig


class RobotsConfig(AppConfig):
    name = "cloud_server.robots"
    label = "robots"
    verbose_name = "Robots"
