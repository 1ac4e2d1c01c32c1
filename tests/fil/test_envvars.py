"""The one table of environment variables (fil.envvars): every variable the code reads is in it, each
default passes its own checks, and a bad value is refused naming the variable, at start-up too."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from fil import envvars
from fil.logs import FORMATS
from fil.presets import DEFAULT_PRESET
from fil.sensors import SENSOR_NAMES

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fil", "sim", "robot_client", "cloud_server", "onebox", "experiments")
# names of settings or tests' services, not variables a deployment sets
NOT_VARIABLES = {"FIL_THROTTLE_RATES", "FIL_TEST_POSTGRES_URL", "FIL_TEST_REDIS_URL"}


def test_every_variable_the_code_names_is_in_the_table():
    named = set()
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            named |= set(re.findall(r"\bFIL_[A-Z0-9_]*[A-Z0-9]\b", path.read_text()))
    missing = sorted(named - set(envvars.VARS) - NOT_VARIABLES)
    assert missing == [], f"read in the code but not in fil/envvars.py: {missing}"


def test_every_cloud_variable_is_read_by_the_settings():
    source = (ROOT / "cloud_server" / "settings.py").read_text()
    cloud = [v.name for v in envvars.VARS.values() if v.section == "cloud"]
    unread = [n for n in cloud if n != "DATABASE_URL" and f'setting("{n}")' not in source]
    assert unread == [] and '"DATABASE_URL"' in source


@pytest.mark.parametrize("name", sorted(envvars.VARS))
def test_each_default_passes_its_own_checks(name):
    var = envvars.VARS[name]
    shown = var.shown_default()
    if shown:
        assert envvars.read(name, {name: shown}) == var.default
    assert envvars.read(name, {}) == var.default


@pytest.mark.parametrize(
    ("name", "text", "says"),
    [
        ("FIL_GUIDE_EPOCHS", "ten", "an integer"),
        ("FIL_GUIDE_EPOCHS", "0", "1 or more"),
        ("FIL_FUSION_L2", "nan", "a finite number"),
        ("FIL_FUSION_SCREEN", "maybe", "one of off, flag, exclude"),
        ("FIL_PUBLISH_DEGRADED", "perhaps", "a boolean"),
        ("FIL_FUSION_SCREEN_CORR", "1.5", "in [-1, 1] (-1: off)"),
        ("FIL_FUSION_SCREEN_SPREAD", "1", "in [0, 1) (0: off)"),
        ("FIL_FRAME_SIZES", "rgb", "key=value pairs"),
    ],
)
def test_a_bad_value_is_refused_naming_the_variable(name, text, says):
    with pytest.raises(envvars.SettingError) as info:
        envvars.read(name, {name: text})
    message = str(info.value)
    assert message.startswith(f"{name} is ") and says in message and repr(text) in message


def test_values_are_typed():
    assert envvars.read("FIL_FRAME_SIZES", {"FIL_FRAME_SIZES": "rgb=96, depth=64"}) == {"rgb": "96", "depth": "64"}
    assert envvars.read("FIL_GUIDE_SENSORS", {"FIL_GUIDE_SENSORS": "rgb, depth,"}) == ["rgb", "depth"]
    assert envvars.read("FIL_PUBLISH_DEGRADED", {"FIL_PUBLISH_DEGRADED": "TRUE"}) is True
    assert envvars.read("FIL_FUSION_SCREEN_SPREAD", {"FIL_FUSION_SCREEN_SPREAD": "0.999"}) == 0.999


def test_the_table_agrees_with_the_registries():
    assert envvars.VARS["FIL_SENSOR"].choices == SENSOR_NAMES
    assert envvars.VARS["FIL_PRESET"].default == DEFAULT_PRESET == envvars.VARS["FIL_GUIDE_PRESET"].default
    assert envvars.VARS["FIL_LOG_FORMAT"].choices == tuple(FORMATS)
    assert envvars.VARS["FIL_GUIDE_SENSORS"].default == list(SENSOR_NAMES)


def test_a_bad_value_stops_the_cloud_at_start_up(tmp_path):
    env = {"FIL_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin", "FIL_WORKER_STALE_S": "soon"}
    res = subprocess.run(
        [sys.executable, "manage.py", "check"], cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )
    assert res.returncode != 0
    assert "ImproperlyConfigured: FIL_WORKER_STALE_S is " in res.stderr and "'soon'" in res.stderr


def test_every_variable_the_compose_file_reads_is_in_the_table():
    compose = (ROOT / "docker-compose.yml").read_text()
    named = set(re.findall(r"\$\{([A-Z0-9_]+)", compose))
    assert sorted(named - set(envvars.VARS)) == []
