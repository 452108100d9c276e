"""The public API type-checks (mypy, configured in pyproject.toml), and type checkers see
AsyncClient's methods as coroutines (framegraph/_async_client.pyi, kept current)."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys
import tomllib

import pytest
from api_helpers import REPO

from framegraph._async_stub import STUB, stub_text
from framegraph._client_ops import _OPERATIONS
from framegraph.client import AsyncClient, Client

CHECKS = REPO / "tests" / "typecheck"
MYPY_CONFIG = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["mypy"]


def mypy(*files: str) -> subprocess.CompletedProcess:
    pytest.importorskip("mypy")
    return subprocess.run([sys.executable, "-m", "mypy", "--no-error-summary",
                           "--cache-dir", str(REPO / ".mypy_cache"), *files], cwd=REPO,
                          capture_output=True, text=True, timeout=600)


def test_the_public_modules_and_a_users_code_type_check():
    files = MYPY_CONFIG["files"]
    assert "framegraph/client.py" in files and "framegraph/transform.py" in files
    proc = mypy(*files, str(CHECKS / "uses_public_api.py"))
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_an_async_method_without_await_is_a_type_error():
    proc = mypy(str(CHECKS / "async_methods_are_coroutines.py"))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'got "Coroutine[Any, Any, LookupResult]", expected "LookupResult"' in proc.stdout


def test_the_stub_is_current():
    assert STUB.read_text() == stub_text(), \
        "framegraph/_async_client.pyi is stale: run python -m framegraph._async_stub"


def test_the_stub_declares_every_method_async_and_the_runtime_has_them():
    tree = ast.parse(STUB.read_text())
    (cls,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "AsyncClient"]
    coroutines = {n.name for n in cls.body if isinstance(n, ast.AsyncFunctionDef)}
    plain = {n.name for n in cls.body if isinstance(n, ast.FunctionDef)}
    assert coroutines == set(_OPERATIONS) | {"aclose", "close", "__aenter__", "__aexit__"}
    assert plain == {"__init__", "stream"}  # stream() returns an AsyncStream at once
    for name in coroutines:
        assert inspect.iscoroutinefunction(getattr(AsyncClient, name)), name
    # the sync client has the same operations, not coroutines
    for name in _OPERATIONS:
        assert not inspect.iscoroutinefunction(getattr(Client, name)), name


def test_the_stub_is_shipped():
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "*.pyi" in data["package-data"]["framegraph"]
    assert (REPO / "framegraph" / "py.typed").exists()
