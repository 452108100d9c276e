"""What valid input means, decided in one place.

Constructors and public functions call these helpers on the way in; the kernels behind
them trust their arguments. Every failure names the argument, the constraint and what
was found.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError

DEFAULT_ATOL = 1e-6
"""Default absolute tolerance for orthonormality, unit length and kind inference."""


def as_float_array(value, name: str, *, last_dims: tuple[int, ...] | None = None,
                   error=InvalidInputError, finite: bool = True) -> np.ndarray:
    """Convert ``value`` to a float64 array and check its trailing shape and finiteness.

    Parameters
    ----------
    value : array_like
        The input.
    name : str
        The argument's name, quoted in errors.
    last_dims : tuple of int, optional
        Required trailing dimensions, e.g. ``(3,)`` for points, ``(4, 4)`` for matrices.
        ``-1`` in a position accepts any size there.
    error : type
        The exception class raised.
    finite : bool
        Reject NaN and infinite entries.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise error(f"{name} must be numeric array_like; got {_describe(value)} ({exc})",
                    field=name) from None
    if last_dims is not None:
        nd = len(last_dims)
        tail = arr.shape[-nd:] if arr.ndim >= nd else None
        ok = tail is not None and all(w == -1 or w == s for w, s in zip(last_dims, tail,
                                                                        strict=True))
        if not ok:
            want = "(..., " + ", ".join("N" if d == -1 else str(d) for d in last_dims) + ")"
            raise error(f"{name} must have shape {want}; got shape {arr.shape}",
                        field=name, shape=list(arr.shape))
    if finite and arr.size and not _all_finite(arr):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise error(
            f"{name} must contain only finite numbers; found {arr[tuple(bad)]} at index "
            f"{tuple(int(i) for i in bad)}",
            field=name, index=[int(i) for i in bad])
    return arr


def _all_finite(arr: np.ndarray) -> bool:
    """Whether every entry is finite; on large arrays one reduction first (a sum is finite
    only if every entry is, unless it overflows), the element-wise test only after that."""
    if arr.size < 4096:
        return bool(np.isfinite(arr).all())
    with np.errstate(over="ignore", invalid="ignore"):
        total = arr.sum()
    return bool(np.isfinite(total)) or bool(np.isfinite(arr).all())


def as_batch(value, name: str, width: int | tuple[int, ...], *,
             error=InvalidInputError) -> tuple[np.ndarray, bool]:
    """Accept one row ``(width,)`` or a batch ``(N, width)``; return ``(batch, was_single)``.

    ``width`` may be a tuple of accepted widths (e.g. ``(3, 4)`` for points or
    homogeneous points).
    """
    widths = (width,) if isinstance(width, int) else tuple(width)
    arr = as_float_array(value, name, error=error)
    single = arr.ndim == 1
    batch = arr[None, :] if single else arr
    if batch.ndim != 2 or batch.shape[1] not in widths:
        want = " or ".join(f"(N, {w})" for w in widths)
        one = " or ".join(f"({w},)" for w in widths)
        raise error(f"{name} must have shape {want} (or {one} for one row); "
                    f"got shape {arr.shape}", field=name, shape=list(arr.shape))
    return batch, single


def as_scalar(value, name: str, *, error=InvalidInputError, positive: bool = False) -> float:
    """A finite float (optionally > 0)."""
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise error(f"{name} must be a number; got {_describe(value)}", field=name) from None
    if not np.isfinite(x):
        raise error(f"{name} must be finite; got {x}", field=name)
    if positive and x <= 0:
        raise error(f"{name} must be > 0; got {x}", field=name)
    return x


def readonly(arr: np.ndarray) -> np.ndarray:
    """A read-only copy of ``arr`` (callers mutating their input never change ours)."""
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _describe(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
