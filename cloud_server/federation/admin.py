"""The operator's window onto fusion rounds: read-only round data, plots drawn server-side on the detail
page only, and one action that re-runs failed rounds through the same service as the API."""

from __future__ import annotations

import json

from django.conf import settings
from django.contrib import admin, messages
from django.utils.html import format_html, format_html_join

from cloud_server.federation import plots
from cloud_server.federation.errors import FederationError
from cloud_server.federation.frames import collection_frame_sizes, sizes_text
from cloud_server.federation.models import FusionRound, RoundState, SceneCollection, Upload
from cloud_server.federation.retention import disk_used
from cloud_server.federation.rounds import round_is_stale, round_rerun
from sim.weather import conditions


def _num(v: object) -> str:
    return f"{v:.4f}" if isinstance(v, int | float) else "-"


def _sampling(s: dict | None) -> str:
    """How a guide sampled its scenes (FIL_GUIDE_OBSTACLE_REPEAT), from its metrics."""
    if not s or s.get("obstacle_repeat", 1) == 1:
        return s.get("note", "each scene once") if s else "-"
    return f"{s['obstacle_scenes']:,} of {s['scenes']:,}, {s['obstacle_repeat']}x an epoch"


def scene_composition() -> dict | None:
    """Training scenes by family and weather, what each weather's severity means in physical units, each
    sensor's frame size, and the collections captured at other sizes than FIL_FRAME_SIZES."""
    rows = list(SceneCollection.objects.values_list("family", "seed", "weather", "severity", "frames", "audit"))
    other_sizes = [
        c.name
        for c in SceneCollection.objects.order_by("name").only("name", "folder")
        if collection_frame_sizes(c.folder) not in (None, settings.FIL_FRAME_SIZES)
    ]
    train = [r for r in rows if not r[5]]
    if not train:
        return None
    weathers = sorted(
        {f"{w} {s:g}" if w != "normal" else w for _, _, w, s, _, _ in train}, key=lambda x: (x != "normal", x)
    )
    families = sorted({r[0] for r in train})
    table = []
    for fam in families:
        counts = dict.fromkeys(weathers, 0)
        for f, _, w, s, n, _ in train:
            if f == fam:
                counts[f"{w} {s:g}" if w != "normal" else w] += n
        table.append({"family": fam, "counts": list(counts.values()), "total": sum(counts.values())})
    return {
        "scenes": sum(r[4] for r in train),
        "tracks": len({(r[0], r[1]) for r in train}),
        "audit": sum(r[4] for r in rows if r[5]),
        "weathers": weathers,
        "rows": table,
        "frames": sizes_text(),
        "other_sizes": other_sizes,
        "conditions": [
            {"weather": key, "physical": conditions(w, sev).describe()}
            for key, w, sev in sorted({(f"{w} {s:g}", w, s) for _, _, w, s, _, _ in train if w != "normal"})
        ],
    }


class ReadOnlyAdmin(admin.ModelAdmin):
    def has_add_permission(self, request) -> bool:
        return False

    def has_change_permission(self, request, obj=None) -> bool:
        return False

    def has_delete_permission(self, request, obj=None) -> bool:
        return False


def _table(headers: tuple[str, ...], rows, css: str = ""):
    """An HTML table; every cell is escaped."""
    head = format_html_join("", "<th>{}</th>", ((h,) for h in headers))
    body = format_html_join(
        "", "<tr>{}</tr>", ((format_html_join("", "<td>{}</td>", ((c,) for c in row)),) for row in rows)
    )
    return format_html('<table class="{}"><tr>{}</tr>{}</table>', css, head, body)


def _img(uri: str | None, alt: str):
    return format_html('<img src="{}" alt="{}" class="fil-plot">', uri, alt) if uri else "-"


STATE_FIELDS = (
    "state",
    "degraded_text",
    "progress_text",
    "attempts",
    "error",
    "created_at",
    "started_at",
    "labelled_at",
    "finished_at",
    "duration",
    "timings",
)
LABEL_FIELDS = ("label_summary", "labels_plot", "spread_plot", "models_table", "audit_plot")


@admin.register(FusionRound)
class FusionRoundAdmin(ReadOnlyAdmin):
    list_display = ("id", "state", "degraded", "mode", "rule", "participant_count", "scenes", "duration", "created_at")
    list_filter = ("state", "degraded", "mode", "rule")
    actions = ["rerun_failed"]
    change_list_template = "admin/federation/fusionround/change_list.html"

    def changelist_view(self, request, extra_context=None):
        """The list, headed by the disk the cloud uses and the retention policy."""
        used = {k: f"{v / 1e6:.1f} MB" for k, v in disk_used().items()}
        from cloud_server.guides.models import Guide  # noqa: PLC0415 (a sibling app's table)

        disk = {
            "used": used,
            "retain": settings.FIL_RETAIN_ROUNDS,
            "pruned": Upload.objects.filter(pruned_at__isnull=False).count(),
            "retain_guides": settings.FIL_RETAIN_GUIDES,
            "pruned_guides": Guide.objects.filter(pruned_at__isnull=False).count(),
        }
        return super().changelist_view(request, {**(extra_context or {}), "disk": disk})

    fieldsets = (
        ("Round", {"fields": ("mode", "rule", "l2", "epochs", "preset", "sensor_presets", "sensors", "requested_by")}),
        ("State", {"fields": STATE_FIELDS}),
        ("Participants", {"fields": ("screen_text", "participants_table")}),
        ("Label statistics", {"fields": LABEL_FIELDS}),
        ("Guides", {"fields": ("guides_table", "guides_plot")}),
    )
    readonly_fields = (
        "mode",
        "rule",
        "l2",
        "epochs",
        "preset",
        "sensor_presets",
        "sensors",
        "requested_by",
        "state",
        "degraded_text",
        "progress_text",
        "attempts",
        "error",
        "created_at",
        "started_at",
        "labelled_at",
        "finished_at",
        "duration",
        "timings",
        "screen_text",
        "participants_table",
        "label_summary",
        "labels_plot",
        "spread_plot",
        "models_table",
        "audit_plot",
        "guides_table",
        "guides_plot",
    )

    def get_queryset(self, request):
        return super().get_queryset(request).prefetch_related("uploads")

    @admin.display(description="participants")
    def participant_count(self, r: FusionRound) -> int:
        return len(r.uploads.all())

    @admin.display(description="scenes")
    def scenes(self, r: FusionRound):
        return r.stats.get("scenes", "-")

    @admin.display(description="duration")
    def duration(self, r: FusionRound) -> str:
        return f"{r.duration_s:.1f} s" if r.duration_s is not None else "-"

    @admin.display(description="degraded")
    def degraded_text(self, r: FusionRound) -> str:
        if not r.degraded:
            return "no" if r.labelled_at else "-"
        published = "its guides were published as degraded" if r.state == RoundState.PUBLISHED else "no guides"
        return f"yes ({published}): {r.degraded_reason}"

    @admin.display(description="progress")
    def progress_text(self, r: FusionRound) -> str:
        return json.dumps(r.progress, indent=1)

    @admin.display(description="timings (s)")
    def timings(self, r: FusionRound) -> str:
        t = dict(r.stats.get("timings", {}))
        for g in r.guides.all():
            t[f"guide {g.sensor}"] = g.metrics.get("train_s")
        return ", ".join(f"{k}: {v}" for k, v in t.items()) or "-"

    @admin.display(description="screening")
    def screen_text(self, r: FusionRound) -> str:
        """How the round was screened: the mode and each test's line, as its statistics recorded them."""
        sc = (r.stats or {}).get("screen")
        if not sc:
            return "off" if r.labelled_at else "-"

        def line(v, words: str) -> str:
            return f"{words} off" if v is None else f"{words} {v:g}"

        parts = [
            sc["mode"],
            line(None if sc.get("corr_min") in (None, -1.0) else sc["corr_min"], "correlation line"),
            "majority's direction " + ("on" if sc.get("majority") else "off"),
            line(sc.get("spread_min_ratio") or None, "spread line"),
            line(sc.get("z_max"), "this round's score line"),
            line(sc.get("history_z_max"), "record line"),
        ]
        if sc.get("min_scored"):
            parts.append(f"scores from {sc['min_scored']} uploads")
        flagged = sum(1 for e in sc.get("uploads", []) if e.get("flagged"))
        excluded = sum(1 for e in sc.get("uploads", []) if e.get("excluded"))
        text = f"{'; '.join(parts)}. Flagged {flagged}, excluded {excluded} of {len(sc.get('uploads', []))}"
        return text + (f" ({sc['note']})" if sc.get("note") else "")

    @admin.display(description="participating uploads")
    def participants_table(self, r: FusionRound):
        left_out = {e["upload"]: e["reason"] for e in (r.stats or {}).get("excluded", [])}
        rows = [
            (
                u.id,
                u.robot.name,
                u.sensor,
                f"{u.size:,}",
                u.sha256[:16],
                ", ".join(f"{k}={v}" for k, v in u.metrics.items()) or "-",
                f"left out: {left_out[u.id]}" if u.id in left_out else "fused",
            )
            for u in r.uploads.select_related("robot").order_by("id")
        ]
        headers = ("upload", "robot", "sensor", "bytes", "sha256", "reported metrics", "screening")
        return _table(headers, rows, "fil-participants")

    @admin.display(description="labels")
    def label_summary(self, r: FusionRound) -> str:
        s = r.stats
        if "label" not in s:
            return "not labelled yet"
        text = (
            f"{s['scenes']} scenes; fused label mean {s['label']['mean']:.3f}, std {s['label']['std']:.3f}; "
            f"spread between private models: mean {s['spread']['mean']:.3f}, p95 {s['spread']['p95']:.3f}"
        )
        if "audit" in s:
            text += f"; against the audit subset ({s['audit']['scenes']} scenes): MAE {s['audit']['fused_mae']:.3f}"
        return text

    @admin.display(description="label histograms")
    def labels_plot(self, r: FusionRound):
        return _img(plots.plot_labels(r.stats), "label histograms")

    @admin.display(description="spread")
    def spread_plot(self, r: FusionRound):
        return _img(plots.plot_spread(r.stats), "spread between private models")

    @admin.display(description="private models")
    def models_table(self, r: FusionRound):
        audit = {m["upload"]: m["mae"] for m in r.stats.get("audit", {}).get("model_mae", [])}
        screen = {e["upload"]: e for e in (r.stats.get("screen") or {}).get("uploads", [])}

        def flag(e: dict | None) -> str:
            if e is None:
                return "-"
            r = e.get("correlation")  # rounds screened before the direction test have none
            opp = e.get("opposed")  # nor before the majority's direction
            sd = e.get("spread")  # nor before the spread test
            return (
                f"{e['score']:+.1f} (record {e['history_mean']:+.1f} over {e['rounds']})"
                + ("" if r is None else f", correlation {r:+.2f}")
                + ("" if not opp else f", against {opp[0]} of {opp[1]} others")
                + ("" if sd is None else f", spread {sd:.2g}")
                + (f", flagged: {e['reason']}" if e["flagged"] else "")
            )

        rows = [
            (
                m["robot"],
                m["sensor"],
                f"{m['mae_to_label']:.4f}",
                f"{audit[m['upload']]:.4f}" if m["upload"] in audit else "-",
                flag(screen.get(m["upload"])),
            )
            for m in r.stats.get("models", [])
        ]
        headers = (
            "robot",
            "sensor",
            "mean |output - fused label|",
            "MAE to audit labels",
            "disagreement score (MADs), correlation with the labels, uploads it steers against, spread of outputs",
        )
        return _table(headers, rows)

    @admin.display(description="fused label vs audit")
    def audit_plot(self, r: FusionRound):
        return _img(plots.plot_audit(r.stats), "fused label against audit labels")

    @admin.display(description="guides")
    def guides_table(self, r: FusionRound):
        rows = [
            (
                g.sensor,
                g.preset,
                g.sha256[:16],
                _num(g.metrics.get("val_mae_to_fused")),
                _num(g.metrics.get("audit_mae")),
                _sampling(g.metrics.get("sampling")),
            )
            for g in r.guides.order_by("sensor")
        ]
        headers = ("sensor", "preset", "sha256", "val MAE to fused", "MAE to audit labels", "obstacle scenes")
        return _table(headers, rows)

    @admin.display(description="training curves")
    def guides_plot(self, r: FusionRound):
        return _img(plots.plot_guides(r.guides.order_by("sensor")), "guide training curves")

    @admin.action(description="Re-run the selected failed or stale rounds")
    def rerun_failed(self, request, queryset) -> None:
        for r in queryset:
            if r.state != RoundState.FAILED and not round_is_stale(r):
                message = f"round {r.id} is {r.state}; only failed rounds, and stale ones, are re-run"
                self.message_user(request, message, messages.WARNING)
                continue
            try:
                round_rerun(r.id)
            except FederationError as e:
                self.message_user(request, str(e), messages.ERROR)
            else:
                self.message_user(request, f"round {r.id} queued again", messages.SUCCESS)


@admin.register(Upload)
class UploadAdmin(ReadOnlyAdmin):
    list_display = ("id", "robot", "sensor", "preset", "size", "short_sha", "features", "received_at")
    list_filter = ("sensor", "preset")
    search_fields = ("robot__name", "sha256")
    exclude = ("file", "feature_stats")
    readonly_fields = (
        "robot",
        "sensor",
        "preset",
        "num_classes",
        "spec_hash",
        "sha256",
        "size",
        "metrics",
        "features",
        "idempotency_key",
        "received_at",
    )

    @admin.display(description="feature statistics")
    def features(self, u: Upload) -> str:
        st = u.feature_stats
        if not st:
            return "none sent"
        return f"{st['layer']}: {len(st['mean'])} units over {st['frames']:,} frames, threshold {st['threshold']:.3g}"

    @admin.display(description="sha256")
    def short_sha(self, u: Upload) -> str:
        return u.sha256[:12]


@admin.register(SceneCollection)
class SceneCollectionAdmin(ReadOnlyAdmin):
    list_display = ("name", "family", "seed", "weather", "severity", "frames", "audit", "created_at")
    list_filter = ("family", "audit", "weather", "severity")

    def changelist_view(self, request, extra_context=None):
        """The list, headed by the database's composition: training scenes by family and weather."""
        return super().changelist_view(request, {**(extra_context or {}), "composition": scene_composition()})
