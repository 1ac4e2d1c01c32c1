from django.core.management.base import BaseCommand, CommandError

from cloud_server.robots.services import RobotError, robot_create
from fil.sensors import SENSOR_NAMES


class Command(BaseCommand):
    help = "Register a robot and print its API token (shown only this once)."

    def add_arguments(self, parser) -> None:
        parser.add_argument("--name", required=True)
        parser.add_argument("--sensor", required=True, choices=SENSOR_NAMES)

    def handle(self, *args, name: str, sensor: str, **options) -> None:
        try:
            robot, token = robot_create(name=name, sensor=sensor)
        except RobotError as e:
            raise CommandError(str(e)) from None
        self.stderr.write(f"robot {robot.name} ({robot.sensor}) created; its token, shown only once:")
        self.stdout.write(token)
