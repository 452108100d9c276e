"""Change records (:mod:`framegraph.changes`) to JSON and back, generically.

Every field of a record's dataclass travels by name (``dataclasses.fields``), so a field
added to a record later passes through without a change here; array fields (annotated
``np.ndarray``) travel as nested lists of floats, which JSON keeps exactly (``repr``
floats round-trip).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from .. import changes as _changes
from ..errors import StoreError

__all__ = ["record_to_dict", "record_from_dict", "dumps_records", "loads_records",
           "RECORD_TYPES"]

# every record class of framegraph.changes (a record added there travels too)
_TYPES = {name: cls for name, cls in vars(_changes).items()
          if isinstance(cls, type) and dataclasses.is_dataclass(cls)
          and cls.__module__ == _changes.__name__}


def _array_fields(cls) -> frozenset[str]:
    return frozenset(f.name for f in dataclasses.fields(cls) if "ndarray" in str(f.type))


def _tuple_fields(cls) -> frozenset[str]:
    return frozenset(f.name for f in dataclasses.fields(cls) if "tuple[" in str(f.type))


def _deep_tuple(value):
    return tuple(_deep_tuple(v) for v in value) if isinstance(value, list) else value


_ARRAYS = {name: _array_fields(cls) for name, cls in _TYPES.items()}
_TUPLES = {name: _tuple_fields(cls) for name, cls in _TYPES.items()}
RECORD_TYPES = _TYPES  # class name -> record class


def record_to_dict(change) -> dict:
    """``change`` as a JSON-safe dict: ``{"type": <class name>, <field>: <value>, ...}``.

    Examples
    --------
    >>> from framegraph.changes import RemoveEdge
    >>> record_to_dict(RemoveEdge("world", "robot"))
    {'type': 'RemoveEdge', 'parent': 'world', 'child': 'robot'}
    """
    out = {"type": type(change).__name__}
    for f in dataclasses.fields(change):
        value = getattr(change, f.name)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        out[f.name] = value
    return out


def record_from_dict(data: dict):
    """The change record of :func:`record_to_dict` output (unknown fields are refused).

    Examples
    --------
    >>> from framegraph.changes import SetEdge
    >>> import numpy as np
    >>> e = SetEdge("a", "b", np.eye(4), "rigid", 1_500_000_000)  # stamp_ns
    >>> record_from_dict(record_to_dict(e)).stamp_ns
    1500000000
    """
    data = dict(data)
    name = data.pop("type", None)
    cls = _TYPES.get(name)
    if cls is None:
        raise StoreError(f"the store holds a change record of unknown type {name!r}")
    for key in _TUPLES[name] & data.keys():  # JSON has lists; the records hold tuples
        data[key] = _deep_tuple(data[key])
    for key in _ARRAYS[name] & data.keys():
        m = np.array(data[key], dtype=np.float64)
        m.flags.writeable = False
        data[key] = m
    try:
        return cls(**data)
    except TypeError as exc:
        raise StoreError(f"the store holds an unreadable {name} record: {exc}") from None


def dumps_records(changes) -> str:
    """A list of change records as one JSON text."""
    return json.dumps([record_to_dict(c) for c in changes], separators=(",", ":"),
                      allow_nan=False)


def loads_records(text: str | bytes) -> list:
    """The change records of :func:`dumps_records` output."""
    return [record_from_dict(d) for d in json.loads(text)]
