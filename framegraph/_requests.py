"""Request descriptions and answer readers shared by the client's operations.

A :class:`_Request` says what to send and how to read the answer; the sync and async
executors of :mod:`framegraph.client` send it. The helpers here build query parameters
and bodies (validated like the library's own arguments) and read JSON and .npy answers.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np

from ._responses import json_of
from ._validation import as_scalar
from .errors import InvalidInputError, ServiceUnavailableError
from .names import normalize_frame_name

__all__ = ["NPY", "_Request"]

NPY = "application/x-npy"
_JSON = "application/json"
_TIME_HEADER = "x-framegraph-time"


# ============================================================================ requests
@dataclass(frozen=True, slots=True)
class _Request:
    """What to send and how to read the answer (shared by the sync and async executors)."""

    method: str
    path: str
    parse: Callable[[httpx.Response], Any]
    params: dict[str, Any] | None = None
    body: bytes | None = None
    content_type: str | None = None
    accept: str = _JSON
    extra_timeout: float = 0.0   # a lookup with ``wait`` may legitimately take that long


def _json_body(obj) -> bytes:
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except ValueError as exc:  # NaN or inf slipped through
        raise InvalidInputError(f"request body is not JSON-safe: {exc}", field="body") from None


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(arr, dtype=np.float64),
                              allow_pickle=False)
    return buf.getvalue()


def _params(**kw) -> dict[str, Any]:
    """Query parameters without the None ones (floats keep every digit: ``repr``)."""
    return {k: (repr(float(v)) if isinstance(v, float) else v)
            for k, v in kw.items() if v is not None}


def _opt_float(value, name: str) -> float | None:
    return None if value is None else as_scalar(value, name)


def _names(*pairs) -> list[str]:
    """Validate frame names here, so a bad one raises InvalidFrameNameError as locally."""
    return [normalize_frame_name(name, field) for name, field in pairs]


# ============================================================================ answers
_json = json_of


def _npy(resp: httpx.Response) -> np.ndarray:
    if resp.headers.get("content-type", "").split(";")[0].strip().lower() != NPY:
        raise ServiceUnavailableError(f"{resp.request.url} did not answer with a .npy array",
                                      url=str(resp.request.url))
    return np.load(io.BytesIO(resp.content), allow_pickle=False)


def _header_time(resp: httpx.Response) -> float | None:
    t = resp.headers.get(_TIME_HEADER, "")
    return float(t) if t else None


def _rows(data, width: int) -> np.ndarray:
    """JSON rows as float64 (null becomes NaN); an empty list keeps its width."""
    a = np.array(data, dtype=np.float64)
    return a.reshape(0, width) if a.size == 0 else a
