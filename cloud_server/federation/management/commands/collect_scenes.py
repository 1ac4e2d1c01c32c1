"""Capture the cloud's scene database in sim: unlabeled multi-sensor scenes in many environments.

    manage.py collect_scenes --families industrial,coast,town,rural,highway --frames 2000 [--audit-frames 300]

Each family gets one collection (all three sensors from one render, weather drawn per collection from
--weathers). The held-out family is refused: the cloud must never see it. An optional audit subset is
expert-labelled and only measures label quality; it is never trained on.
"""

from __future__ import annotations

from pathlib import Path

from django.conf import settings
from django.core.management.base import BaseCommand, CommandError

from cloud_server.federation.models import SceneCollection
from sim.collect import CollectConfig, collect
from sim.families import FAMILY_NAMES, HELDOUT_FAMILIES, VALIDATION_FAMILIES
from sim.weather import WEATHERS


class Command(BaseCommand):
    help = "Capture unlabeled multi-sensor scenes from sim into the cloud's scene database."

    def add_arguments(self, parser) -> None:
        parser.add_argument("--families", default="industrial,coast,town,rural,highway")
        parser.add_argument("--frames", type=int, default=2000, help="scenes per family")
        parser.add_argument("--audit-frames", type=int, default=0, help="expert-labelled audit scenes per family")
        parser.add_argument("--seed", type=int, default=1000, help="first track seed (robots use small seeds)")
        parser.add_argument("--weathers", default="normal", help="comma-separated weathers, cycled over families")
        parser.add_argument("--severity", type=float, default=0.5)
        parser.add_argument("--replace", action="store_true", help="recapture collections that exist")

    def handle(self, *args, **o) -> None:
        families = [f for f in o["families"].split(",") if f]
        weathers = [w for w in o["weathers"].split(",") if w]
        for f in families:
            if f not in FAMILY_NAMES:
                raise CommandError(f"unknown family {f!r}; valid: {', '.join(FAMILY_NAMES)}")
            if f in HELDOUT_FAMILIES:
                raise CommandError(f"{f!r} is the held-out family: the cloud's scene database must never hold it")
            if f in VALIDATION_FAMILIES:
                raise CommandError(f"{f!r} is the validation family: the cloud's scene database must never hold it")
        for w in weathers:
            if w not in WEATHERS:
                raise CommandError(f"unknown weather {w!r}; valid: {', '.join(WEATHERS)}")
        root = Path(settings.FIL_SCENE_DIR)
        for i, family in enumerate(families):
            weather = weathers[i % len(weathers)]
            seed = o["seed"] + i
            for audit, frames in ((False, o["frames"]), (True, o["audit_frames"])):
                if frames <= 0:
                    continue
                name = f"{'audit-' if audit else ''}{family}-{seed}-{weather}"
                if SceneCollection.objects.filter(name=name).exists() and not o["replace"]:
                    self.stdout.write(f"{name}: exists, kept (use --replace to recapture)")
                    continue
                folder = root / name
                cfg = CollectConfig(
                    family, seed + (500 if audit else 0), frames, unlabeled=not audit, weather=weather,
                    severity=o["severity"] if weather != "normal" else 0.0,
                )  # fmt: skip
                stats = collect(cfg, folder)
                SceneCollection.objects.update_or_create(
                    name=name,
                    defaults={
                        "family": family, "seed": cfg.seed, "weather": weather, "severity": cfg.severity,
                        "frames": stats.frames, "folder": str(folder), "audit": audit,
                    },
                )  # fmt: skip
                self.stdout.write(f"{name}: {stats.frames} scenes in {folder}")
