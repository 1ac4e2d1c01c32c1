from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_manage_check_passes(tmp_path):
    env = {"FIL_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"}
    res = subprocess.run(
        [sys.executable, "manage.py", "check"], cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stderr
    assert "no issues" in res.stdout


def test_production_refuses_to_start_without_a_secret(tmp_path):
    env = {"FIL_DATA_DIR": str(tmp_path), "DEBUG": "0", "PATH": "/usr/bin:/bin"}
    res = subprocess.run(
        [sys.executable, "manage.py", "check"], cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )
    assert res.returncode != 0 and "SECRET_KEY must be set" in res.stderr
