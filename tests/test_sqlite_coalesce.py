"""SQLiteStore.write coalesces repeated samples of an edge: the stored rows are the same."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from framegraph import Transform
from framegraph.changes import AddFrame, RemoveEdge, SetEdge
from framegraph.store.sqlite import SQLiteStore, _coalesce

EDGES = [("w", "a"), ("a", "b"), ("w", "c")]


def record(edge: int, stamp, ttl, x: float) -> SetEdge:
    p, c = EDGES[edge]
    return SetEdge(p, c, Transform.from_translation([x, 0, 0]).matrix, "rigid", stamp, ttl)


records = st.lists(st.tuples(st.integers(0, 2), st.one_of(st.none(), st.sampled_from(
    [1.0, 2.0, 2.0, 3.0])), st.one_of(st.none(), st.just(5.0)), st.floats(-9, 9)),
    min_size=1, max_size=12)


def rows(store: SQLiteStore):
    return [(type(c).__name__, getattr(c, "parent", getattr(c, "name", None)),
             getattr(c, "child", None), None if not isinstance(c, SetEdge) else
             (np.asarray(c.matrix).tolist(), c.stamp, c.ttl)) for c in store.load()]


@settings(max_examples=60, deadline=None)
@given(records, records)
def test_coalesced_write_stores_what_one_by_one_writes_store(tmp_path_factory, first, second):
    d = tmp_path_factory.mktemp("coalesce")
    frames = [AddFrame(n, "spatial") for n in ("w", "a", "b", "c")]
    one, many = SQLiteStore(str(d / "one.db")), SQLiteStore(str(d / "many.db"))
    try:
        for batch in (first, second):
            changes = [record(*r) for r in batch]
            many.write(frames + changes)
            for c in frames + changes:
                one.write([c])
        assert rows(many) == rows(one)
    finally:
        one.close()
        many.close()


def test_coalesce_keeps_the_newest_sample_and_leaves_removals_alone():
    a1, a3, a2 = record(0, 1.0, None, 1), record(0, 3.0, None, 3), record(0, 2.0, None, 2)
    b = record(1, 1.0, None, 7)
    assert _coalesce([a1, b, a3, a2]) == [a3, b]
    removal = [a1, RemoveEdge("w", "a"), a2]
    assert _coalesce(removal) == removal
