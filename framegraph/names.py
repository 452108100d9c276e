"""Frame names: 1 to 128 characters of letters, digits and ``_ . - /``.

Leading ``/`` are stripped (tf2's habit), so ``"/base_link"`` and ``"base_link"``
name the same frame; ``"robot1/base_link"`` is one name.
"""

from __future__ import annotations

import bisect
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
    label = field if field.endswith("name") else f"{field} name"  # (not "name name")
    if not name:
        raise InvalidFrameNameError(f"{label} must not be empty", field=field)
    if len(name) > MAX_NAME_LENGTH:
        raise InvalidFrameNameError(
            f"{label} is {len(name)} characters long; at most {MAX_NAME_LENGTH} allowed",
            field=field, value=name[:MAX_NAME_LENGTH] + "...")
    if _VALID.fullmatch(name) is None:
        pos = next(i for i, c in enumerate(name) if _VALID.fullmatch(c) is None)
        raise InvalidFrameNameError(
            f"{label} {name!r} has an invalid character {name[pos]!r} at position {pos}; "
            "allowed are letters, digits and _ . - /", field=field, value=name)
    if len(_CACHE) > 65536:
        _CACHE.clear()
    _CACHE[original] = name
    return name


# FrameNotFoundError's suggestions: difflib compares the missing name with every frame
# name in a small graph; in a larger one only with the few names next to it in sorted
# order, by prefix and by suffix (case folded), from an index kept by NameIndex.
_SUGGEST_ALL = 200
_NEIGHBOURS = 2  # names taken on each side of the missing one, per ordering
_RECENT_MAX = 64  # names added or removed since the index was sorted, before a re-sort


def close_names(name: str, names) -> list[str]:
    """Up to three frame names close to ``name`` (a missing frame), best first."""
    return NameIndex(dict.fromkeys(names)).close(name)


class NameIndex:
    """Suggestions for a missing frame name that cost little however many frames there are.

    ``names`` is the live mapping (or set) of the graph's frame names, the topology's own
    (not a copy: a new frame costs the index one entry in its change set). Two sorted
    lists (by the case-folded name and by its reverse) are rebuilt lazily, when a
    suggestion is asked for and more than a few names changed since; the names next to a
    missing one in either order, and those changed since, are the candidates difflib
    ranks. The change set is bounded: past ``_RECENT_MAX`` names the sorted lists are
    dropped (rebuilt at the next suggestion), so a graph whose names churn and that is
    never asked for one keeps nothing.
    """

    __slots__ = ("_names", "_by_prefix", "_by_suffix", "_changed")

    def __init__(self, names):
        self._names = names
        self._by_prefix: list[tuple[str, str]] = []
        self._by_suffix: list[tuple[str, str]] = []
        self._changed: set[str] = set()

    def __len__(self) -> int:
        return len(self._names)

    def changed(self, name: str) -> None:
        """``name`` was added to or removed from the names."""
        changed = self._changed
        if len(changed) >= _RECENT_MAX:
            changed.clear()
            self._by_prefix = self._by_suffix = []
        changed.add(name)

    def close(self, name: str) -> list[str]:
        names = self._names
        if len(names) <= _SUGGEST_ALL:
            return difflib.get_close_matches(name, sorted(names), n=3, cutoff=0.6)
        if not self._by_prefix:
            self._by_prefix = sorted((n.casefold(), n) for n in names)
            self._by_suffix = sorted((n.casefold()[::-1], n) for n in names)
            self._changed = set()
        folded = name.casefold()
        pool = {n for n in self._changed if n in names}
        for ordered, key in ((self._by_prefix, folded), (self._by_suffix, folded[::-1])):
            i = bisect.bisect_left(ordered, (key, ""))
            for _, n in ordered[max(0, i - _NEIGHBOURS):i + _NEIGHBOURS]:
                if n in names:
                    pool.add(n)
        return difflib.get_close_matches(name, sorted(pool), n=3, cutoff=0.6)
