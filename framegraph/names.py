"""Frame names: 1 to 128 characters of letters, digits and ``_ . - /``.

Leading ``/`` are stripped (tf2's habit), so ``"/base_link"`` and ``"base_link"``
name the same frame; ``"robot1/base_link"`` is one name.
"""

from __future__ import annotations

import difflib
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


# FrameNotFoundError's suggestions: difflib compares the missing name with every frame
# name up to _SUGGEST_ALL frames; in a larger graph only with the few (_SUGGEST_POOL per
# side) that share the longest prefix or the longest suffix with it.
_SUGGEST_ALL = 5000
_SUGGEST_POOL = 100


def close_names(name: str, names) -> list[str]:
    """Up to three frame names close to ``name`` (a missing frame), best first."""
    if len(names) <= _SUGGEST_ALL:
        return difflib.get_close_matches(name, list(names), n=3, cutoff=0.6)
    pool = dict.fromkeys(_sharing(name, names, False))
    pool.update(dict.fromkeys(_sharing(name, names, True)))
    return difflib.get_close_matches(name, list(pool), n=3, cutoff=0.6)


def _sharing(name: str, names, suffix: bool) -> list[str]:
    """The names sharing the longest prefix (or suffix) with ``name``, at most
    ``_SUGGEST_POOL`` of them; none when no name shares even its first (last) character.

    A binary search on the length shared: each probe scans only the names that share the
    length proven so far, so a large graph costs a few passes of ``str.startswith``.
    """
    lo, hi, best = 0, len(name), names
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if suffix:
            part = name[-mid:]
            found = [m for m in best if m.endswith(part)]
        else:
            part = name[:mid]
            found = [m for m in best if m.startswith(part)]
        if found:
            lo, best = mid, found
        else:
            hi = mid - 1
    return best[:_SUGGEST_POOL] if lo else []
