from django.contrib import admin

from cloud_server.robots.models import ApiToken, Robot, WorkerHeartbeat


class ApiTokenInline(admin.TabularInline):
    model = ApiToken
    fields = ("prefix", "created_at", "last_used_at", "revoked_at")
    readonly_fields = fields
    extra = 0
    can_delete = False


@admin.register(Robot)
class RobotAdmin(admin.ModelAdmin):
    list_display = ("name", "sensor", "owner", "active", "created_at")
    list_filter = ("sensor", "active")
    search_fields = ("name",)
    inlines = [ApiTokenInline]


@admin.register(WorkerHeartbeat)
class WorkerHeartbeatAdmin(admin.ModelAdmin):
    list_display = ("hostname", "last_seen")
