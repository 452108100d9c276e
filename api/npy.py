"""``application/x-npy`` bodies: parse safely (no pickles, numeric 2-D only) and answer."""

from __future__ import annotations

import io

import numpy as np
from fastapi import Request
from fastapi.responses import Response

from framegraph.errors import InvalidInputError, LimitExceededError

__all__ = ["NPY", "wants_npy", "is_npy", "parse_npy", "npy_response"]

NPY = "application/x-npy"


def is_npy(request: Request) -> bool:
    return request.headers.get("content-type", "").split(";")[0].strip().lower() == NPY


def wants_npy(request: Request) -> bool:
    return NPY in request.headers.get("accept", "").lower()


def parse_npy(body: bytes, field: str, widths: tuple[int, ...], max_rows: int) -> np.ndarray:
    """A float64 ``(N, w)`` array from .npy bytes, checking the header before the data."""
    buf = io.BytesIO(body)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
    except Exception as exc:
        raise InvalidInputError(f"{field}: body is not a valid .npy array ({exc})",
                                field=field) from None
    if dtype.hasobject or dtype.kind not in "fiu":
        raise InvalidInputError(f"{field}: .npy dtype must be numeric (float or int); got "
                                f"{dtype}", field=field)
    if len(shape) != 2 or shape[1] not in widths:
        want = " or ".join(f"(N, {w})" for w in widths)
        raise InvalidInputError(f"{field}: .npy array must have shape {want}; got {shape}",
                                field=field, shape=list(shape))
    if shape[0] > max_rows:
        raise LimitExceededError(f"{field}: {shape[0]} rows exceed the limit of {max_rows} "
                                 "(setting max_rows)", limit="max_rows", maximum=max_rows)
    count = shape[0] * shape[1]
    data = body[buf.tell():]
    if len(data) != count * dtype.itemsize:
        raise InvalidInputError(f"{field}: .npy data has {len(data)} bytes; the header "
                                f"promises {count * dtype.itemsize}", field=field)
    arr = np.frombuffer(data, dtype=dtype, count=count)
    arr = arr.reshape(shape[::-1]).T if fortran else arr.reshape(shape)
    return np.asarray(arr, dtype=np.float64)


def npy_bytes(arr: np.ndarray) -> bytes:
    """The bytes ``np.save`` writes, with one copy of the data instead of three."""
    arr = np.ascontiguousarray(arr)
    head = io.BytesIO()
    try:
        if arr.dtype.hasobject:
            raise ValueError("object arrays: let np.save refuse them")
        np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(arr))
    except ValueError:  # and a header too long for format 1.0 (never our 2-D float arrays)
        buf = io.BytesIO()
        np.save(buf, arr, allow_pickle=False)
        return buf.getvalue()
    return b"".join((head.getvalue(), arr.reshape(-1).view(np.uint8)))


def npy_response(arr: np.ndarray, headers: dict | None = None) -> Response:
    return Response(npy_bytes(arr), media_type=NPY, headers=headers)
