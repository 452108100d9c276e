"""JSON arrays of number rows, parsed and written without a Python object per number.

``json.loads`` turns each number of ``[[0.1, 0.2, 0.3], ...]`` into a float object and
each row into a list: ~170 bytes per row, 7 to 40 times the body. :func:`parse_rows`
finds the rows array of a geometry body, checks its grammar with one regular expression
(possessive, so without backtracking state), and has numpy read the numbers in 256 KiB
pieces straight into one float64 array, in place in the body (no copy of the array's
text); the rest of the body (names, time, plane) is parsed by ``json.loads`` with the
array cut out. Anything unusual (duplicate keys, mixed
widths, a nested field of the same name) returns None, and the caller parses the body
the ordinary way, which gives the precise error. :func:`stream_rows` writes an answer's
rows in pieces too.
"""

from __future__ import annotations

import json
import re

import numpy as np

__all__ = ["parse_rows", "stream_rows"]

_NUM = rb"-?+(?:0|[1-9][0-9]*+)(?:\.[0-9]++)?+(?:[eE][+-]?+[0-9]++)?+"
_SPAN = re.compile(rb"\[[0-9eE+\-.,\s\[\]]*\]")
_PIECE = 1 << 18  # text per numpy call (as float64, a piece of one-digit numbers is 4x it)
_BRACKETS = bytes.maketrans(b"[]", b"  ")
_GRAMMAR: dict[int, re.Pattern] = {}


def _grammar(width: int) -> re.Pattern:
    if width not in _GRAMMAR:
        row = rb"\[\s*+" + _NUM + (rb"\s*+,\s*+" + _NUM) * (width - 1) + rb"\s*+\]"
        _GRAMMAR[width] = re.compile(rb"\[\s*+(?:" + row + rb"(?:\s*+,\s*+" + row +
                                     rb")*+)?+\s*+\]")
    return _GRAMMAR[width]


def parse_rows(raw: bytes, field: str, widths: tuple[int, ...]):
    """``(other fields, (N, w) array)`` of a JSON body, or None to parse it the usual way.

    Examples
    --------
    >>> obj, arr = parse_rows(b'{"target": "A", "points": [[1, 2, 3], [4, 5, 6e0]]}',
    ...                       "points", (3, 4))
    >>> obj, arr.tolist()
    ({'target': 'A', 'points': []}, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    """
    key = re.compile(rb'(?:^|[{,])\s*"' + re.escape(field.encode()) + rb'"\s*:\s*')
    m = key.search(raw)
    if m is None:
        return None
    span = _SPAN.match(raw, m.end())
    if span is None:
        return None
    a, b = span.span()  # the array is read in place: no copy of the body's biggest part
    width = next((w for w in widths if _grammar(w).fullmatch(raw, a, b)), None)
    if width is None:
        return None
    try:
        obj = json.loads(raw[:a] + b"[]" + raw[b:])
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    if not isinstance(obj, dict) or obj.get(field) != []:
        return None
    rows = raw.count(b"[", a, b) - 1
    out = np.empty(rows * width, dtype=np.float64)
    filled = 0
    start, stop = a + 1, b - 1  # inside the outer brackets
    while start < stop:
        end = raw.find(b"]", min(stop, start + _PIECE), stop)
        end = stop if end < 0 else end + 1
        piece = raw[start:end].translate(_BRACKETS).decode("ascii").strip().strip(",")
        if piece:
            values = np.fromstring(piece, dtype=np.float64, sep=",")
            out[filled:filled + values.size] = values
            filled += values.size
        start = end
    if filled != out.size:  # cannot happen after the grammar check; parse the slow way
        return None
    return obj, out.reshape(rows, width)


def stream_rows(head: dict, field: str, arr: np.ndarray, tail: dict, rows: int = 10_000):
    """The bytes of ``{**head, field: arr rows, **tail}`` as JSON, ``rows`` rows at a time.

    Examples
    --------
    >>> b"".join(stream_rows({}, "points", np.eye(2), {"time": None}))
    b'{"points":[[1.0,0.0],[0.0,1.0]],"time":null}'
    """
    opening = json.dumps(head, separators=(",", ":"))[:-1]
    yield (opening + ("," if head else "") + json.dumps(field) + ":[").encode()
    for i in range(0, len(arr), rows):
        text = json.dumps(arr[i:i + rows].tolist(), allow_nan=False, separators=(",", ":"))
        yield ((b"," if i else b"") + text[1:-1].encode())
    closing = json.dumps(tail, separators=(",", ":"))[1:]
    yield ("]" + ("," if tail else "") + closing).encode()
