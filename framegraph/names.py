"""Frame names: 1 to 128 characters of letters, digits and ``_ . - /``.

Leading ``/`` are stripped (tf2's habit), so ``"/base_link"`` and ``"base_link"``
name the same frame; ``"robot1/base_link"`` is one name.
"""

from __future__ import annotations

import re

from .errors import InvalidFrameNameError

__all__ = ["normalize_frame_name", "MAX_NAME_LENGTH"]

MAX_NAME_LENGTH = 128
_VALID = re.compile(r"[A-Za-z0-9_.\-/]+")
_CACHE: dict[str, str] = {}  # validated names (lookups see the same few names again and again)


def normalize_frame_name(name, field: str = "frame") -> str:
    """Validate a frame name and strip its leading ``/``.

    Examples
    --------
    >>> normalize_frame_name("/robot1/base_link")
    'robot1/base_link'
    >>> normalize_frame_name("cam 0")
    Traceback (most recent call last):
    ...
    framegraph.errors.InvalidFrameNameError: frame name 'cam 0' has an invalid character ' ' ...
    """
    cached = _CACHE.get(name) if isinstance(name, str) else None
    if cached is not None:
        return cached
    original = name
    if isinstance(name, str) and name[:1] == "/":
        name = name.lstrip("/")
    if not isinstance(name, str):
        raise InvalidFrameNameError(f"{field} must be a string; got {type(name).__name__}",
                                    field=field)
    if not name:
        raise InvalidFrameNameError(f"{field} name must not be empty", field=field)
    if len(name) > MAX_NAME_LENGTH:
        raise InvalidFrameNameError(
            f"{field} name is {len(name)} characters long; at most {MAX_NAME_LENGTH} allowed",
            field=field, value=name[:MAX_NAME_LENGTH] + "...")
    if _VALID.fullmatch(name) is None:
        pos = next(i for i, c in enumerate(name) if _VALID.fullmatch(c) is None)
        raise InvalidFrameNameError(
            f"{field} name {name!r} has an invalid character {name[pos]!r} at position {pos}; "
            "allowed are letters, digits and _ . - /", field=field, value=name)
    if len(_CACHE) > 65536:
        _CACHE.clear()
    _CACHE[original] = name
    return name
