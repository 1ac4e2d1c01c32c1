"""The layout's import rules (DESIGN.md section 2), checked in a fresh interpreter."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _modules(package: str) -> list[str]:
    names = [package]
    for info in pkgutil.walk_packages([str(ROOT / package)], prefix=f"{package}."):
        names.append(info.name)
    return names


def _import_with_blocked(modules: list[str], blocked: list[str]) -> subprocess.CompletedProcess:
    code = "import sys\n"
    code += "".join(f"sys.modules[{b!r}] = None\n" for b in blocked)
    code += "".join(f"import {m}\n" for m in modules)
    code += "print('ok')\n"
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, check=False
    )


def test_core_sim_and_robot_import_with_django_blocked():
    mods = _modules("fil") + _modules("sim") + _modules("robot_client")
    res = _import_with_blocked(mods, ["django", "celery", "cloud_server"])
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_experiments_run_without_the_cloud_server():
    # the experiment drives fil, sim and robot_client in-process; only `fil-experiment bench` starts the cloud
    res = _import_with_blocked(_modules("experiments"), ["django", "celery", "cloud_server"])
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_sim_does_not_need_the_learning_core():
    res = _import_with_blocked(_modules("sim"), ["django", "fil", "torch", "cloud_server", "requests"])
    assert res.returncode == 0, res.stderr


def test_core_needs_only_torch_numpy_and_safetensors():
    blocked = ["django", "celery", "cloud_server", "pybullet", "sim", "requests", "robot_client", "tqdm", "matplotlib"]
    res = _import_with_blocked(_modules("fil"), blocked)
    assert res.returncode == 0, res.stderr


def test_blocking_really_blocks():
    # the check above can only pass honestly if a blocked import fails
    res = _import_with_blocked(["django"], ["django"])
    assert res.returncode != 0 and "ModuleNotFoundError" in res.stderr


def test_the_server_never_imports_the_one_machine_room():
    # gunicorn and Celery run cloud_server alone; onebox (local processes, demo, benchmarks) stays outside it,
    # and the deprecated cloud_server.stack re-export resolves onebox only when a name is asked for
    mods = [m for m in _modules("cloud_server") if ".migrations." not in m and not m.endswith(".tests")]
    code = "import os, sys\nos.environ.setdefault('DJANGO_SETTINGS_MODULE', 'cloud_server.settings')\n"
    code += "sys.modules['onebox'] = None\nimport django\ndjango.setup()\n"
    code += "".join(f"import {m}\n" for m in mods) + "print('ok')\n"
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=180, check=False
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_onebox_talks_to_the_cloud_without_importing_it():
    res = _import_with_blocked(_modules("onebox"), ["django", "celery", "cloud_server"])
    assert res.returncode == 0, res.stderr


def test_the_old_stack_path_still_gives_local_cloud():
    import warnings  # noqa: PLC0415

    import cloud_server.stack  # noqa: PLC0415
    from onebox.cloud import LocalCloud  # noqa: PLC0415

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cloud_server.stack.LocalCloud is LocalCloud
    assert any(issubclass(w.category, DeprecationWarning) and "onebox.cloud" in str(w.message) for w in caught)
