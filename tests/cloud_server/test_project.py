from __future__ import annotations

import secrets
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _manage(tmp_path, *args: str, **env: str) -> subprocess.CompletedProcess:
    full = {"FIL_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin", **env}
    return subprocess.run(
        [sys.executable, "manage.py", *args], cwd=ROOT, env=full, capture_output=True, text=True, check=False
    )


def test_manage_check_passes(tmp_path):
    res = _manage(tmp_path, "check")
    assert res.returncode == 0, res.stderr
    assert "no issues" in res.stdout


def test_the_cloud_starts_without_the_physics_engine(tmp_path):
    """The web process (settings, every app, the admin) never loads PyBullet: only capturing scenes does."""
    code = (
        "import sys, django; django.setup(); print(sorted(m for m in ('pybullet', 'cv2', 'torch') if m in sys.modules))"
    )
    env = {"FIL_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin", "DJANGO_SETTINGS_MODULE": "cloud_server.settings"}
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert "pybullet" not in res.stdout, res.stdout


def test_the_web_side_and_management_commands_load_neither_torch_nor_pyplot(tmp_path):
    """Settings, every app, the URLs (the API and the admin) and the system checks stay light: torch is
    imported by the first upload's decoder and matplotlib by the first plot, so `manage.py migrate`,
    `create_robot` or a web worker's start do not pay about five seconds of imports for them."""
    code = (
        "import sys, django; django.setup()\n"
        "from django.urls import get_resolver; get_resolver().url_patterns\n"
        "from django.core.management import call_command; call_command('check')\n"
        "print(sorted(m for m in ('torch', 'matplotlib.pyplot', 'matplotlib.figure') if m in sys.modules))"
    )
    env = {"FIL_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin", "DJANGO_SETTINGS_MODULE": "cloud_server.settings"}
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "[]", res.stdout


def test_a_guide_preset_that_does_not_take_its_sensors_frames_is_a_configuration_error(tmp_path):
    res = _manage(tmp_path, "check", FIL_FRAME_SIZES="rgb=96")
    assert res.returncode != 0
    assert "rgb's guide preset 'fast' does not take rgb's 96x96 frames (FIL_FRAME_SIZES)" in res.stderr
    assert "FIL_GUIDE_SENSOR_PRESETS=rgb=one of fine96" in res.stderr
    res = _manage(tmp_path, "check", FIL_FRAME_SIZES="rgb=100")
    assert res.returncode != 0 and "FIL_FRAME_SIZES: rgb's frame size 100 is no preset's input size" in res.stderr
    assert _manage(tmp_path, "check", FIL_FRAME_SIZES="rgb=96", FIL_GUIDE_SENSOR_PRESETS="rgb=fine96").returncode == 0


def test_production_refuses_to_start_without_a_secret(tmp_path):
    res = _manage(tmp_path, "check", DEBUG="0")
    assert res.returncode != 0 and "SECRET_KEY must be set" in res.stderr


def test_production_settings_pass_the_deploy_check_without_warnings(tmp_path):
    res = _manage(
        tmp_path, "check", "--deploy", "--fail-level", "WARNING", DEBUG="0", SECRET_KEY=secrets.token_urlsafe(50)
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "no issues (0 silenced)" in res.stdout


def _names(text: str) -> list[str]:
    out = []
    for line in text.splitlines():
        body = line.removeprefix("# ") if line.startswith("# FIL_") else line
        if "=" in body and not body.startswith("#"):
            out.append(body.split("=", 1)[0].strip())
    return out


def test_the_env_example_names_only_settings_that_exist():
    text = (ROOT / ".env.example").read_text()
    server, compose_only = text.split("# docker compose only")
    settings_src = (ROOT / "cloud_server" / "settings.py").read_text()
    compose_src = (ROOT / "docker-compose.yml").read_text()
    names = _names(server)
    assert names and [n for n in names if f'"{n}"' not in settings_src] == []
    extra = _names(compose_only)
    assert extra and [n for n in extra if "${" + n not in compose_src] == []


def test_the_schema_validates_without_warnings(tmp_path):
    res = _manage(tmp_path, "spectacular", "--validate", "--fail-on-warn", "--file", str(tmp_path / "schema.yml"))
    assert res.returncode == 0, res.stderr
    assert "/api/v1/uploads/" in (tmp_path / "schema.yml").read_text()


def test_a_correlation_line_outside_minus_one_and_one_is_refused_at_start_up(tmp_path):
    res = _manage(tmp_path, "check", FIL_FUSION_SCREEN_CORR="1.5")
    assert res.returncode != 0 and "FIL_FUSION_SCREEN_CORR is a correlation line in [-1, 1]" in res.stderr


def test_a_negative_record_line_is_refused_at_start_up(tmp_path):
    res = _manage(tmp_path, "check", FIL_FUSION_SCREEN_HISTORY_Z="-1")
    assert res.returncode != 0 and "FIL_FUSION_SCREEN_HISTORY_Z is a line in MADs, 0 or more" in res.stderr


def test_a_spread_line_outside_zero_and_one_is_refused_at_start_up(tmp_path):
    res = _manage(tmp_path, "check", FIL_FUSION_SCREEN_SPREAD="-0.1")
    assert res.returncode != 0 and "FIL_FUSION_SCREEN_SPREAD is a share of the median upload's spread" in res.stderr
