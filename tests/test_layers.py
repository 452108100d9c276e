"""The package's structure as a checked contract: its layers (``[tool.importlinter]`` in
pyproject.toml: kernels -> values -> topology -> resolver -> facade -> client), the
library never importing the service, and no import cycle between its modules."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "framegraph"


def test_the_import_contracts_hold():
    code = "from importlinter.cli import lint_imports_command; lint_imports_command()"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "broken" in proc.stdout and " 0 broken" in proc.stdout, proc.stdout


def _module_imports() -> dict[str, set[str]]:
    """Module -> the framegraph modules it imports (at any depth of the file)."""
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(REPO).with_suffix("").parts)
        name = name.removesuffix(".__init__")
        mods[name] = path
    out = {}
    for name, path in mods.items():
        pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                for alias in node.names:
                    cand = f"{base}.{alias.name}"
                    found.add(cand if cand in mods else base)
            elif isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
        out[name] = {m for m in found if m in mods and m != name}
    return out


def test_no_module_imports_itself_through_a_cycle():
    graph = _module_imports()
    graph["framegraph"] = set()  # the package's __init__ re-exports: not a layer
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                cycle = stack[stack.index(m):] + [m]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_import_framegraph_loads_no_service_or_graph_library():
    code = ("import sys, framegraph; "
            "print(sorted(m for m in ('fastapi', 'uvicorn', 'httpx', 'networkx', 'yaml', "
            "'framegraph_service', 'api')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                         text=True, timeout=60, check=True).stdout.strip()
    assert out == "[]", out


def test_service_installs_as_framegraph_service_not_api():
    """The api/ folder installs as ``framegraph_service``; no top-level ``api`` exists."""
    code = ("import importlib.util as u, pathlib; "
            "s = u.find_spec('framegraph_service'); "
            "print(u.find_spec('api') is None, "
            "pathlib.Path(s.submodule_search_locations[0]).name)")
    out = subprocess.run([sys.executable, "-c", code], cwd="/", capture_output=True,
                         text=True, timeout=60, check=True).stdout.split()
    assert out == ["True", "api"], out


def test_no_test_imports_the_service_as_api():
    """Run from the checkout, ``import api`` would load the api/ folder a second time as
    another package: every test module is imported at collection, before this runs."""
    assert "api" not in sys.modules, sys.modules["api"].__file__
