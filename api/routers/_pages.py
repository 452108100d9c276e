"""Whole-graph answers in pages (``limit``, ``cursor``), built off the event loop.

A page is computed from the sorted names (or edge keys) and one short graph call per
item, so no single call holds the graph lock (and with it every lookup) for long. The
cursor is opaque: URL-safe base64 of the last item's key, JSON-encoded.
"""

from __future__ import annotations

import base64
import binascii
import bisect
import json

from framegraph.errors import EdgeNotFoundError, FrameNotFoundError, InvalidInputError
from framegraph.wire import edge_to_wire, frame_to_wire

__all__ = ["encode_cursor", "decode_cursor", "frames_page", "edges_page", "MAX_LIMIT",
           "CURSOR_PATTERN"]

MAX_LIMIT = 10_000
CURSOR_PATTERN = r"^[A-Za-z0-9_-]+$"  # URL-safe base64 without padding


def encode_cursor(key) -> str:
    """The cursor that continues after ``key``.

    Examples
    --------
    >>> decode_cursor(encode_cursor(["world", "camera"]))
    ['world', 'camera']
    """
    return base64.urlsafe_b64encode(json.dumps(key).encode()).decode().rstrip("=")


def decode_cursor(cursor: str):
    """The key a cursor continues after (422 ``invalid_input`` for a cursor not ours)."""
    try:
        pad = "=" * (-len(cursor) % 4)
        return json.loads(base64.urlsafe_b64decode(cursor + pad))
    except (ValueError, binascii.Error, UnicodeDecodeError):
        raise InvalidInputError("cursor is not one this service gave out; pass the "
                                "next_cursor of the previous page", field="cursor") from None


def _window(keys: list, cursor, limit: int | None) -> tuple[list, object]:
    keys.sort()
    start = 0
    if cursor is not None:
        start = bisect.bisect_right(keys, cursor)
    end = len(keys) if limit is None else min(len(keys), start + limit)
    nxt = keys[end - 1] if limit is not None and end < len(keys) and end > start else None
    return keys[start:end], nxt


def frames_page(graph, limit: int | None, cursor: str | None) -> dict:
    """``{"frames": [...]}``, with ``"next_cursor"`` when ``limit`` or ``cursor`` is given."""
    after = decode_cursor(cursor) if cursor is not None else None
    if after is not None and not isinstance(after, str):
        raise InvalidInputError("cursor is not a frames cursor", field="cursor")
    names, nxt = _window(graph.frame_names(), after, limit)
    out = []
    for name in names:
        try:
            out.append(frame_to_wire(graph.frame(name)))
        except FrameNotFoundError:  # removed since the names were read
            continue
    body: dict = {"frames": out}
    if limit is not None or cursor is not None:
        body["next_cursor"] = encode_cursor(nxt) if nxt is not None else None
    return body


def edges_page(graph, limit: int | None, cursor: str | None) -> dict:
    """``{"transforms": [...]}``, with ``"next_cursor"`` when ``limit``/``cursor`` is given."""
    after = decode_cursor(cursor) if cursor is not None else None
    if after is not None:
        if not (isinstance(after, list) and len(after) == 2
                and all(isinstance(v, str) for v in after)):
            raise InvalidInputError("cursor is not a transforms cursor", field="cursor")
        after = tuple(after)
    keys, nxt = _window(graph.edge_keys(), after, limit)
    out = []
    for parent, child in keys:
        try:
            out.append(edge_to_wire(graph.edge(parent, child)))
        except (EdgeNotFoundError, FrameNotFoundError):
            continue
    body: dict = {"transforms": out}
    if limit is not None or cursor is not None:
        body["next_cursor"] = encode_cursor(list(nxt)) if nxt is not None else None
    return body
