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
