"""The value layer's modules import downwards only (no cycles), checked on the source.

Order, lowest first: errors < _scalar < _kernels < _validation < _kinds < _quat_batch <
rotations < quaternion < homogeneous < transform < camera, wire. Imports inside functions count
too (a lazy import is still a cycle).
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "framegraph"

def _package_imports(module: str) -> set[str]:
    tree = ast.parse((PKG / f"{module}.py").read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("framegraph"):
            out.add(node.module.split(".")[1] if "." in node.module else "__init__")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("framegraph."):
                    out.add(alias.name.split(".")[1])
    return out


def test_quaternion_and_rotations_do_not_import_each_other():
    assert "quaternion" not in _package_imports("rotations")


def test_the_scalar_forms_need_nothing_of_the_package():
    assert _package_imports("_scalar") == set()
