"""The layout's import rules (DESIGN.md section 2), checked in a fresh interpreter."""

from __future__ import annotations

import ast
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
    # the experiment drives fil, sim and robot_client in-process; it never starts the cloud
    res = _import_with_blocked(_modules("experiments"), ["django", "celery", "cloud_server"])
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_sim_does_not_need_the_learning_core():
    # every module of fil is blocked but fil.clikit, the CLI convention's standard-library-only module,
    # fil.names (the sensors and weathers, standard library only) and
    # fil.npfile, the packed numpy writer (numpy and safetensors, which the world's shards need anyway)
    core = [m for m in _modules("fil") if m not in ("fil", "fil.clikit", "fil.npfile", "fil.names")]
    res = _import_with_blocked(_modules("sim"), ["django", "torch", "cloud_server", "requests", *core])
    assert res.returncode == 0, res.stderr


def test_the_cli_convention_needs_only_the_standard_library():
    res = _import_with_blocked(["fil.clikit"], ["torch", "numpy", "safetensors", "django", "sim"])
    assert res.returncode == 0, res.stderr


def test_the_numpy_writer_needs_no_torch():
    res = _import_with_blocked(["fil.npfile"], ["torch", "django", "sim", "pybullet"])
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
    # gunicorn and Celery run cloud_server alone; onebox (local processes, demo, benchmarks) stays outside it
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


PACKAGES = ("fil", "sim", "robot_client", "cloud_server", "experiments", "onebox")


def import_graph(root: Path, packages: tuple[str, ...]) -> dict[str, set[str]]:
    """Module -> project modules it imports, at module level or inside a function (a function-level import
    still makes a cycle: it only hides it from the interpreter until the call)."""
    files = {}
    for pkg in packages:
        for f in (root / pkg).rglob("*.py"):
            if "migrations" not in f.parts:
                name = ".".join(f.relative_to(root).with_suffix("").parts)
                files[name.removesuffix(".__init__")] = f

    def resolve(name: str) -> str | None:  # the longest project module a dotted name lies in
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, f in files.items():
        package = mod if f.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                targets = [resolve(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*parts, base] if base else parts)
                targets = [resolve(f"{base}.{a.name}") for a in node.names]
            else:
                continue
            graph[mod] |= {t for t in targets if t and t != mod}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, edges = work[-1]
            w = next(edges, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_no_import_cycles_between_project_modules():
    cycles = import_cycles(import_graph(ROOT, PACKAGES))
    assert cycles == [], f"import cycles (function-level imports count): {cycles}"


def test_the_cycle_check_finds_a_cycle_hidden_in_a_function(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import g\n\ndef f():\n    return g()\n")
    (pkg / "b.py").write_text("def g():\n    from pkg import a  # noqa: PLC0415\n    return a\n")
    (pkg / "c.py").write_text("from . import a\n")
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.c"] == {"pkg.a"}  # relative imports resolve
    assert import_cycles(graph) == [["pkg.a", "pkg.b"]]


def test_the_experiment_never_imports_a_study():
    # experiments/studies/* may build on the experiment; the experiment (all of experiments/ but the
    # studies and the command line that dispatches to them) never on a study
    graph = import_graph(ROOT, PACKAGES)
    wrong = {
        m: sorted(t for t in targets if t.startswith("experiments.studies"))
        for m, targets in graph.items()
        if m.startswith("experiments") and not m.startswith("experiments.studies") and m != "experiments.cli"
    }
    assert {m: t for m, t in wrong.items() if t} == {}
