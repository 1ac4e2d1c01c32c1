"""fil.npfile: every numpy safetensors file is written packed, so views keep their values."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file

from fil.npfile import save_arrays

ROOT = Path(__file__).resolve().parents[2]


def test_views_read_back_with_their_own_values(tmp_path):
    m = np.arange(60, dtype=np.float32).reshape(5, 12)
    views = {"columns": m[:, :2], "transposed": m.T, "strided": m[::2, 1::3], "packed": m}
    save_arrays(views, tmp_path / "v.safetensors", metadata={"rule": "median"})
    back = load_file(str(tmp_path / "v.safetensors"))
    for name, v in views.items():
        assert back[name].shape == v.shape
        np.testing.assert_array_equal(back[name], v, err_msg=name)
    with safe_open(str(tmp_path / "v.safetensors"), framework="numpy") as f:
        assert f.metadata() == {"rule": "median"}


def test_no_module_writes_numpy_safetensors_around_it():
    """The numpy writer is imported in fil/npfile.py alone; anything else would skip the packing."""
    offenders = []
    for package in ("fil", "sim", "robot_client", "cloud_server", "experiments", "onebox"):
        for path in (ROOT / package).rglob("*.py"):
            if path == ROOT / "fil" / "npfile.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, ast.ImportFrom) and node.module == "safetensors.numpy":
                    if any(a.name in ("save_file", "save") for a in node.names):
                        offenders.append(str(path.relative_to(ROOT)))
                elif isinstance(node, ast.Attribute) and node.attr == "save_file":
                    offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
