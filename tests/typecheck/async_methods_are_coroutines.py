"""Type-checked by tests/test_typing.py (never run); mypy must REFUSE this file: an
AsyncClient method's result is a coroutine, not the answer."""

from __future__ import annotations

from framegraph.client import AsyncClient
from framegraph.graph import LookupResult


def forgot_await(c: AsyncClient) -> LookupResult:
    return c.lookup("world", "robot")
