from django.contrib import admin

from cloud_server.federation.admin import ReadOnlyAdmin
from cloud_server.guides.models import Guide


@admin.register(Guide)
class GuideAdmin(ReadOnlyAdmin):
    list_display = ("id", "sensor", "round", "preset", "size", "short_sha", "created_at")
    list_filter = ("sensor",)
    exclude = ("file", "history")
    readonly_fields = ("round", "sensor", "preset", "num_classes", "sha256", "size", "metrics", "created_at")

    @admin.display(description="sha256")
    def short_sha(self, g: Guide) -> str:
        return g.sha256[:12]
