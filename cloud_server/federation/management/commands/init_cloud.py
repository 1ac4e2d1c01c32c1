"""One-shot set-up of a deployment (docker-compose's ``init`` service), safe to run again.

    manage.py init_cloud --robots rgb-1:rgb,depth-1:depth,segmentation-1:segmentation --token-dir /tokens \\
        --scene-families industrial,coast,town,rural,highway --scene-frames 1000 --audit-frames 200

Creates the staff user from DJANGO_SUPERUSER_USERNAME/PASSWORD (if set and missing), captures the scene
database (collections that exist are kept), registers the robots and writes each one's token to
``<token-dir>/<name>.token`` (mode 0600) where its container reads it: no secret is copied by hand. A
robot whose token file exists keeps its token.
"""

from __future__ import annotations

import os
from pathlib import Path

from django.contrib.auth import get_user_model
from django.core.management import call_command
from django.core.management.base import BaseCommand, CommandError

from cloud_server.robots.models import Robot
from cloud_server.robots.services import robot_create, token_issue, token_revoke


class Command(BaseCommand):
    help = "Set up a deployment: staff user, scene database, robots and their token files."

    def add_arguments(self, parser) -> None:
        parser.add_argument("--robots", default="", help="name:sensor pairs, comma-separated")
        parser.add_argument("--token-dir", default=None)
        parser.add_argument("--scene-families", default="industrial,coast,town,rural,highway")
        parser.add_argument("--scene-frames", type=int, default=1000)
        parser.add_argument("--audit-frames", type=int, default=0)

    def handle(self, *args, **o) -> None:
        user = os.environ.get("DJANGO_SUPERUSER_USERNAME")
        if user and not get_user_model().objects.filter(username=user).exists():
            call_command("createsuperuser", interactive=False, verbosity=0)
            self.stdout.write(f"staff user {user} created")
        if o["scene_frames"] > 0:
            call_command(
                "collect_scenes",
                families=o["scene_families"],
                frames=o["scene_frames"],
                audit_frames=o["audit_frames"],
                stdout=self.stdout,
            )
        pairs = [p.split(":") for p in o["robots"].split(",") if p]
        if pairs and not o["token_dir"]:
            raise CommandError("--token-dir is needed to hand the robots their tokens")
        token_dir = Path(o["token_dir"]) if o["token_dir"] else None
        if token_dir:
            token_dir.mkdir(parents=True, exist_ok=True)
        for name, sensor in pairs:
            path = token_dir / f"{name}.token"
            robot = Robot.objects.filter(name=name).first()
            if robot is None:
                robot, token = robot_create(name=name, sensor=sensor)
            elif path.exists():
                self.stdout.write(f"robot {name}: exists, its token file is kept")
                continue
            else:
                token_revoke(robot=robot)
                token = token_issue(robot=robot)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(token + "\n")
            tmp.chmod(0o600)
            tmp.replace(path)
            self.stdout.write(f"robot {name} ({sensor}): token written to {path}")
