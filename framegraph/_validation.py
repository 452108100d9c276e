"""What valid input means, decided in one place.

Constructors and public functions call these helpers on the way in; the kernels behind
them trust their arguments. Every failure names the argument, the constraint and what
was found.
"""

from __future__ import annotations

import functools
import inspect

import numpy as np

from ._kernels import orth_det
from .errors import FrameGraphError, InvalidInputError, InvalidTransformError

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
             error=InvalidInputError, finite: bool = True) -> tuple[np.ndarray, bool]:
    """Accept one row ``(width,)`` or a batch ``(N, width)``; return ``(batch, was_single)``.

    ``width`` may be a tuple of accepted widths (e.g. ``(3, 4)`` for points or
    homogeneous points). ``finite=False`` leaves the finiteness check to the caller.
    """
    widths = (width,) if isinstance(width, int) else tuple(width)
    arr = as_float_array(value, name, error=error, finite=finite)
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


def check_rotation(matrix, *, atol: float = DEFAULT_ATOL, name: str = "rotation",
                   error=InvalidTransformError) -> np.ndarray:
    """Validate rotation matrices (section E) and return them as a float array.

    A rotation is orthogonal (``R^-1 = R^T``, i.e. orthonormal columns) and has
    ``det R = +1``. Both are checked within ``atol``; the error names the residual.
    (Public as :func:`framegraph.rotations.check_rotation`.)

    Examples
    --------
    >>> check_rotation(np.diag([1.0, 1.0, -1.0]))
    Traceback (most recent call last):
    ...
    framegraph.errors.InvalidTransformError: rotation has determinant -1 (a reflection); ...
    """
    if not isinstance(name, str):
        raise InvalidInputError(f"name must be a string; got {_describe(name)}", field="name")
    if not (isinstance(error, type) and issubclass(error, FrameGraphError)):
        raise InvalidInputError(f"error must be a FrameGraphError subclass; got "
                                f"{_describe(error)}", field="error")
    R = as_float_array(matrix, name, last_dims=(3, 3), error=error)
    orth, det = orth_det(R)
    if np.any(orth > atol):
        k = np.unravel_index(np.argmax(orth), orth.shape) if orth.ndim else ()
        where = f" at index {tuple(int(i) for i in k)}" if orth.ndim else ""
        raise error(
            f"{name} is not orthonormal{where}: max |R^T R - I| = {float(orth[k]):.3g} "
            f"exceeds tolerance {atol:g} (use nearest_rotation() for noisy data)",
            field=name, residual=float(orth[k]), tolerance=atol)
    if np.any(np.abs(det - 1.0) > atol):
        k = np.unravel_index(np.argmax(np.abs(det - 1.0)), det.shape) if det.ndim else ()
        where = f" at index {tuple(int(i) for i in k)}" if det.ndim else ""
        d = float(det[k])
        what = " (a reflection)" if d < 0 else ""
        raise error(f"{name} has determinant {d:.6g}{what}{where}; expected +1 within "
                    f"{atol:g}", field=name, determinant=d, tolerance=atol)
    return R


def check_unit_quat(a: np.ndarray, atol: float) -> None:
    """Raise unless every quaternion of ``a`` (trusted float array) has ``| |q| - 1 | <=
    atol``; the error names the norm found and where."""
    n = np.sqrt(np.einsum("...i,...i->...", a, a))
    off = np.abs(n - 1.0)
    if off.size and np.max(off) > atol:
        i = int(np.argmax(off.reshape(-1)))
        raise InvalidInputError(
            f"quaternion must have unit norm within {atol:g}; got norm "
            f"{n.reshape(-1)[i]:.9g}" + (f" at index {i}" if a.ndim > 1 else "")
            + " (normalise it first, or use Quaternion(...).normalized())",
            field="quaternion", norm=float(n.reshape(-1)[i]))


def normalized_quat(a: np.ndarray, name: str = "q") -> np.ndarray:
    """``a / |a|`` of quaternions (trusted float array); the zero quaternion is an error."""
    n = np.sqrt(np.einsum("...i,...i->...", a, a))
    if np.any(n == 0):
        raise InvalidInputError("the zero quaternion cannot be normalised", field=name)
    return a / n[..., None]


def unit_axis(axis, name: str = "axis") -> np.ndarray:
    """Axes ``(..., 3)`` normalised; a zero axis is an error."""
    a = as_float_array(axis, name, last_dims=(3,))
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise InvalidInputError(f"{name} must be a non-zero vector; got {a.tolist()}",
                                field=name)
    return a / n


_AXES = {"x": 0, "y": 1, "z": 2}


def euler_seq(seq) -> tuple[list[int], bool]:
    """``(axes, extrinsic)`` of an Euler sequence like ``"xyz"`` (extrinsic) or ``"ZYX"``
    (intrinsic); anything else is an error listing the 12 valid sequences."""
    if not isinstance(seq, str) or len(seq) != 3:
        raise InvalidInputError(f"seq must be a 3-letter axis sequence like 'xyz' or 'ZYX'; "
                                f"got {_describe(seq)}", field="seq")
    if not (seq.islower() or seq.isupper()) or any(c.lower() not in _AXES for c in seq):
        raise InvalidInputError(
            f"seq {seq!r} must be three of x, y, z, all lowercase (extrinsic) or all "
            "uppercase (intrinsic)", field="seq")
    axes = [_AXES[c.lower()] for c in seq]
    if axes[0] == axes[1] or axes[1] == axes[2]:
        raise InvalidInputError(f"seq {seq!r} repeats an axis in consecutive positions; the "
                                "12 valid sequences are xyz xzy yxz yzx zxy zyx xyx xzx yxy "
                                "yzy zxz zyz (or uppercase)", field="seq")
    return axes, seq.islower()


def as_flag(value, name: str) -> bool:
    """``True`` or ``False`` (also numpy's, and the integers 0 and 1); anything else is an
    error (an array's truth value is ambiguous, a string's is always true)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)) and value in (0, 1):
        return bool(value)
    raise InvalidInputError(f"{name} must be True or False; got {_describe(value)}",
                            field=name)


def as_tolerance(value, name: str = "atol") -> float:
    """A finite tolerance ``>= 0``."""
    x = as_scalar(value, name)
    if x < 0:
        raise InvalidInputError(f"{name} must be >= 0; got {x}", field=name)
    return x


def broadcast(*named) -> tuple[int, ...]:
    """The broadcast shape of ``(name, shape)`` pairs; an error naming them if none."""
    try:
        return np.broadcast_shapes(*(shape for _, shape in named))
    except ValueError:
        what = " and ".join(f"{name} {tuple(shape)}" for name, shape in named)
        raise InvalidInputError(f"the shapes of {what} do not broadcast together (their "
                                "leading dimensions must match or be 1)",
                                field=named[-1][0]) from None


_FLAGS = frozenset({"degrees", "scalar_first", "shortest", "warn", "rotation"})
_TOLERANCES = frozenset({"atol", "unit_atol"})
_CHOICES = frozenset({"form"})
_OPTIONS = _FLAGS | _TOLERANCES | _CHOICES


def checked_options(fn):
    """Validate ``fn``'s keyword options by name before calling it: the flags
    (``degrees``, ``scalar_first``, ``shortest``, ``warn``, ``rotation``) must be booleans,
    the tolerances (``atol``, ``unit_atol``) finite numbers ``>= 0``, ``form`` a string.
    Returns ``fn`` itself when it takes none of them."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins
        return fn
    if not _OPTIONS & set(params):
        return fn

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if kwargs:
            for key, value in kwargs.items():
                if key in _FLAGS:
                    kwargs[key] = as_flag(value, key)
                elif key in _TOLERANCES:
                    kwargs[key] = as_tolerance(value, key)
                elif key in _CHOICES and not isinstance(value, str):
                    raise InvalidInputError(f"{key} must be a string; got {_describe(value)}",
                                            field=key)
        return fn(*args, **kwargs)

    return wrapper


def check_module_options(namespace: dict, names) -> None:
    """Apply :func:`checked_options` to the functions ``names`` of a module namespace."""
    for name in names:
        obj = namespace.get(name)
        if inspect.isfunction(obj):
            namespace[name] = checked_options(obj)


def check_class_options(cls):
    """Class decorator: :func:`checked_options` on every public method and classmethod."""
    for name, raw in list(vars(cls).items()):
        if name.startswith("_"):
            continue
        if isinstance(raw, classmethod):
            setattr(cls, name, classmethod(checked_options(raw.__func__)))
        elif inspect.isfunction(raw):
            setattr(cls, name, checked_options(raw))
    return cls


def readonly(arr: np.ndarray) -> np.ndarray:
    """A read-only copy of ``arr`` (callers mutating their input never change ours)."""
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _describe(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
