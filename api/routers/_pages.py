"""Whole-graph answers in pages (``limit``, ``cursor``), built off the event loop.

A page is computed from the sorted names (or edge keys) and one short graph call per
item, so no single call holds the graph lock (and with it every lookup) for long. The
cursor is opaque: URL-safe base64 of the last item's key, JSON-encoded. The items of an
answer are made lazily, each encoded as soon as it is made, and streamed in pieces made
in the thread pool (:func:`chunked_json_response`), so no C call lasts longer than one
item's encoding or one piece's write, and no more than one item's objects are alive at
once: the garbage collector counts objects made and not yet freed, and a piece of 256
items (~1,500 objects) set off a young collection each, whose survivors it promoted, and
every few whole-graph reads a full collection that walked the whole graph with every
thread stopped (170-510 ms at 100,000 frames on this machine). ``/graph.dot`` is not
paged (one DOT document) but capped at the setting ``max_dot_frames`` (default
:data:`DOT_MAX_FRAMES`) frames.
"""

from __future__ import annotations

import base64
import binascii
import bisect
import json
from collections.abc import Iterator

from fastapi.responses import StreamingResponse

from framegraph.consistency import check_loops, redundant_edge_keys
from framegraph.errors import (
    EdgeNotFoundError,
    FrameNotFoundError,
    InvalidInputError,
    LimitExceededError,
)
from framegraph.serialize import (
    NODE_LINK_HEAD,
    dot_edge,
    dot_node,
    dot_text,
    node_link_edge,
    node_link_node,
)
from framegraph.wire import edge_to_wire, frame_to_wire

__all__ = ["encode_cursor", "decode_cursor", "frames_page", "edges_page", "graph_page",
           "loops_page", "dot_document", "check_picture_size", "chunked_json_response",
           "json_pieces", "PIECE_BYTES",
           "MAX_LIMIT", "DOT_MAX_FRAMES", "CURSOR_PATTERN"]

MAX_LIMIT = 10_000
DOT_MAX_FRAMES = 10_000  # the default of max_dot_frames (api/settings.py)
PIECE_BYTES = 256 * 1024  # bytes of a streamed answer per write
_encode = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode  # as json.dumps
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


def _frames_after(cursor: str | None):
    after = decode_cursor(cursor) if cursor is not None else None
    if after is not None and not isinstance(after, str):
        raise InvalidInputError("cursor is not a frames cursor", field="cursor")
    return after


def _edge_after(cursor: str | None, what: str):
    after = decode_cursor(cursor) if cursor is not None else None
    if after is not None:
        if not (isinstance(after, list) and len(after) == 2
                and all(isinstance(v, str) for v in after)):
            raise InvalidInputError(f"cursor is not a {what} cursor", field="cursor")
        after = tuple(after)
    return after


def _infos(call, keys):
    """``call(*key)`` per key, lazily, leaving out what was removed since the keys were
    read."""
    for key in keys:
        try:
            yield call(*key)
        except (EdgeNotFoundError, FrameNotFoundError):
            continue


def _paged(body: dict, limit, cursor, nxt) -> dict:
    if limit is not None or cursor is not None:
        body["next_cursor"] = encode_cursor(nxt) if nxt is not None else None
    return body


def json_pieces(body: dict, size: int = PIECE_BYTES) -> Iterator[bytes]:
    """``body`` as compact JSON, in pieces of about ``size`` bytes (the last one shorter);
    joined, the same bytes as one ``json.dumps``.

    The items of its top-level lists (or iterators) are encoded one per call, each as
    soon as it is made: one call on a 100,000-item list would hold the GIL (and so the
    event loop) until it is done, and a list of items (or a piece of them) made before
    encoding keeps enough objects alive to set off the garbage collector (see the
    module's docstring); an encoded item is a string, which the collector does not track.
    """
    out, n = ["{"], 1
    for i, (key, value) in enumerate(body.items()):
        out.append(("," if i else "") + json.dumps(key) + ":")
        if not isinstance(value, (list, Iterator)):
            out.append(_encode(value))
            continue
        sep = "["
        for item in value:
            text = _encode(item)
            out.append(sep)
            out.append(text)
            sep = ","
            n += len(text) + 1
            if n >= size:
                yield "".join(out).encode()
                out, n = [], 0
        out.append("[]" if sep == "[" else "]")
    out.append("}")
    yield "".join(out).encode()


def chunked_json_response(body: dict) -> StreamingResponse:
    """``body`` streamed as compact JSON (:func:`json_pieces`), each piece made in a worker
    thread when the connection can take it (Starlette runs a plain iterator's ``next`` in
    the thread pool).

    The event loop writes ``PIECE_BYTES`` at a time: the answer is never one string (and
    its bytes, and h11's copy, and the socket buffer's: four copies of 23-29 MB for the
    unpaged ``/graph`` and ``/transforms``), and no write copies more than one piece.
    Without ``Content-Length`` (chunked transfer encoding).
    """
    return StreamingResponse(json_pieces(body), media_type="application/json")


def frames_page(graph, limit: int | None, cursor: str | None) -> dict:
    """``{"frames": [...]}``, with ``"next_cursor"`` when ``limit`` or ``cursor`` is given."""
    names, nxt = _window(graph.frame_names(), _frames_after(cursor), limit)
    out = (frame_to_wire(f) for f in _infos(graph.frame, ((n,) for n in names)))
    return _paged({"frames": out}, limit, cursor, nxt)


def edges_page(graph, limit: int | None, cursor: str | None) -> dict:
    """``{"transforms": [...]}``, with ``"next_cursor"`` when ``limit``/``cursor`` is given."""
    keys, nxt = _window(graph.edge_keys(), _edge_after(cursor, "transforms"), limit)
    out = (edge_to_wire(e) for e in _infos(graph.edge, keys))
    return _paged({"transforms": out}, limit, cursor, None if nxt is None else list(nxt))


def graph_page(graph, limit: int | None, cursor: str | None) -> dict:
    """networkx node-link JSON; with ``limit``/``cursor``, the nodes of one page of frames
    (by name) and the edges into them (each edge is in the page of its child), and
    ``"next_cursor"``."""
    names, nxt = _window(graph.frame_names(), _frames_after(cursor), limit)
    if limit is None and cursor is None:
        frames = _infos(graph.frame, ((n,) for n in names))
        keys = sorted(graph.edge_keys())
    else:  # one page (at most MAX_LIMIT frames)
        frames = list(_infos(graph.frame, ((n,) for n in names)))
        keys = [(p, f.name) for f in frames for p in sorted(f.parents)]
    body = {**NODE_LINK_HEAD, "nodes": (node_link_node(f) for f in frames),
            "edges": (node_link_edge(e) for e in _infos(graph.edge, keys))}
    return _paged(body, limit, cursor, nxt)


def loops_page(graph, time, limit: int | None, cursor: str | None) -> dict:
    """``{"loops": [...]}`` of the redundant edges by (parent, child), one lock hold per
    loop; with ``"next_cursor"`` when ``limit``/``cursor`` is given."""
    keys, nxt = _window(redundant_edge_keys(graph), _edge_after(cursor, "consistency"), limit)
    loops = [r.to_dict() for r in check_loops(graph, keys, time)]
    return _paged({"loops": loops}, limit, cursor, None if nxt is None else list(nxt))


def check_picture_size(graph, max_frames: int, route: str = "/graph.dot") -> list[str]:
    """The sorted frame names; 413 when there are more than ``max_frames`` (setting
    ``max_dot_frames``), naming the limit and where to read the graph instead."""
    names = sorted(graph.frame_names())
    if len(names) > max_frames:
        raise LimitExceededError(
            f"the graph has {len(names)} frames; {route} answers at most {max_frames} "
            "(setting max_dot_frames; a bigger graph is too big to lay out): read the "
            "graph in pages with GET /graph?limit=1000 and its next_cursor (node-link JSON), "
            "or with GET /frames and GET /transforms", limit="max_dot_frames",
            maximum=max_frames)
    return names


def dot_document(graph, max_frames: int) -> str:
    """The whole graph as DOT, built one frame and one edge at a time; 413 beyond
    ``max_frames`` frames (:func:`check_picture_size`)."""
    names = check_picture_size(graph, max_frames)
    lines = [dot_node(f) for f in _infos(graph.frame, ((n,) for n in names))]
    lines += [dot_edge(e) for e in _infos(graph.edge, sorted(graph.edge_keys()))]
    return dot_text(lines)
