"""The store contract, run against every store: SQLite (a file) and Redis (a real
redis-server on a free port with ``appendfsync always``).

A store commits a batch of change records as one transaction and ``load()`` gives back
the records that rebuild the graph: every frame (kind, description), every static edge,
the newest sample of each dynamic edge with its time-to-live. A graph journaling to the
store and a graph rebuilt from ``load()`` answer the same.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from redis_helpers import RedisServer, require_redis_server
from robot_files import SMALL_URDF, urdf_path

from framegraph.changes import AddFrame, RemoveEdge, RemoveFrame, SetEdge
from framegraph.errors import StoreError
from framegraph.graph import FrameGraph
from framegraph.robots import add_robot, remove_robot, restore, robot, robots, set_joint_positions
from framegraph.store import SQLiteStore, open_store
from framegraph.transform import Transform


@pytest.fixture(scope="module")
def redis_url(tmp_path_factory):
    require_redis_server()
    server = RedisServer(tmp_path_factory.mktemp("redis"))
    server.start()
    try:
        yield server
    finally:
        server.stop()


_counter = iter(range(10**9))


@pytest.fixture(params=["sqlite", "redis"])
def make_store(request, tmp_path):
    """A factory of stores on ONE location (a fresh one per test): ``make_store()``."""
    made = []
    if request.param == "sqlite":
        location = str(tmp_path / "store.db")
    else:
        server = request.getfixturevalue("redis_url")
        location = f"{server.url}?prefix=t{next(_counter)}"

    def make():
        store = open_store(location)
        made.append(store)
        return store

    yield make
    for s in made:
        s.close()


def T(x: float) -> np.ndarray:
    return Transform.from_translation([x, 0.0, 0.0]).matrix


_FIELDS = {f.name for f in dataclasses.fields(SetEdge)}


def sample(parent, child, matrix, stamp, ttl=None) -> SetEdge:
    """A sample record at ``stamp`` seconds, whichever stamp field the records have
    (``stamp`` seconds, or ``stamp_ns`` integer nanoseconds)."""
    if "stamp_ns" in _FIELDS:
        return SetEdge(parent, child, matrix, "rigid", stamp_ns=round(stamp * 1e9), ttl=ttl)
    return SetEdge(parent, child, matrix, "rigid", stamp=stamp, ttl=ttl)


def _state(records) -> dict:
    """Records as comparable values (arrays as tuples)."""
    out = []
    for r in records:
        d = dict(vars(r)) if not hasattr(r, "__dataclass_fields__") else {
            k: getattr(r, k) for k in r.__dataclass_fields__}
        d = {k: (tuple(np.asarray(v).ravel().tolist()) if k == "matrix" else v)
             for k, v in d.items()}
        out.append((type(r).__name__, tuple(sorted(d.items()))))
    return sorted(out, key=repr)


def test_open_store_picks_the_engine(make_store, tmp_path):
    store = make_store()
    assert store.load() == []
    assert open_store(":memory:") is None
    assert isinstance(open_store(str(tmp_path / "x.db")), SQLiteStore)


def test_frames_and_static_edges_round_trip(make_store):
    store = make_store()
    store.write([AddFrame("world", "spatial"), AddFrame("robot", "spatial", "the base"),
                 SetEdge("world", "robot", T(1.0), "rigid")])
    store.write([AddFrame("cam/image", "image"),
                 SetEdge("cam/image", "robot", np.hstack([np.eye(3), np.zeros((3, 1))]),
                         "projection")])
    loaded = make_store().load()
    assert [type(c).__name__ for c in loaded] == ["AddFrame"] * 3 + ["SetEdge"] * 2
    frames = {c.name: (c.kind, c.description) for c in loaded if isinstance(c, AddFrame)}
    assert frames == {"world": ("spatial", None), "robot": ("spatial", "the base"),
                      "cam/image": ("image", None)}
    edges = {(c.parent, c.child): c for c in loaded if isinstance(c, SetEdge)}
    np.testing.assert_array_equal(edges["world", "robot"].matrix, T(1.0))
    assert edges["world", "robot"].stamp is None and edges["world", "robot"].kind == "rigid"
    assert edges["cam/image", "robot"].matrix.shape == (3, 4)


def test_a_description_is_kept_when_a_frame_is_added_again_without_one(make_store):
    store = make_store()
    store.write([AddFrame("a", "spatial", "first")])
    store.write([AddFrame("a", "spatial")])
    assert make_store().load() == [AddFrame("a", "spatial", "first")]
    store.write([AddFrame("a", "spatial", "second")])
    assert make_store().load() == [AddFrame("a", "spatial", "second")]


def test_the_newest_sample_wins_and_keeps_its_ttl(make_store):
    store = make_store()
    store.write([AddFrame("odom", "spatial"), AddFrame("base", "spatial"),
                 sample("odom", "base", T(1.0), 10.0, 2.5)])
    store.write([sample("odom", "base", T(2.0), 9.0)])  # older: not the newest
    (edge,) = [c for c in make_store().load() if isinstance(c, SetEdge)]
    assert (edge.stamp, edge.ttl) == (10.0, 2.5)
    np.testing.assert_array_equal(edge.matrix, T(1.0))
    store.write([sample("odom", "base", T(3.0), 11.0)])  # newer, no ttl: kept
    (edge,) = [c for c in make_store().load() if isinstance(c, SetEdge)]
    assert (edge.stamp, edge.ttl) == (11.0, 2.5)
    np.testing.assert_array_equal(edge.matrix, T(3.0))
    store.write([SetEdge("odom", "base", T(4.0), "rigid")])  # static again: no ttl
    (edge,) = [c for c in make_store().load() if isinstance(c, SetEdge)]
    assert (edge.stamp, edge.ttl) == (None, None)


def test_removals(make_store):
    store = make_store()
    store.write([AddFrame(n, "spatial") for n in ("w", "a", "b", "c")]
                + [SetEdge("w", "a", T(1), "rigid"), SetEdge("a", "b", T(2), "rigid"),
                   SetEdge("w", "c", T(3), "rigid"), SetEdge("c", "b", T(4), "rigid")])
    store.write([RemoveEdge("w", "c")])
    store.write([RemoveFrame("a")])  # and the edges w -> a, a -> b
    loaded = make_store().load()
    assert sorted(c.name for c in loaded if isinstance(c, AddFrame)) == ["b", "c", "w"]
    assert [(c.parent, c.child) for c in loaded if isinstance(c, SetEdge)] == [("c", "b")]
    store.write([AddFrame("a", "spatial"), SetEdge("a", "b", T(5), "rigid")])  # again
    loaded = make_store().load()
    assert sorted((c.parent, c.child) for c in loaded if isinstance(c, SetEdge)) == \
        [("a", "b"), ("c", "b")]


def test_a_batch_that_fails_commits_nothing(make_store):
    store = make_store()
    store.write([AddFrame("w", "spatial"), AddFrame("a", "spatial"),
                 SetEdge("w", "a", T(1), "rigid")])
    before = make_store().load()
    # the last record is refused: SQLite's foreign key (no frame "ghost"); Redis cannot
    # record a foreign object (it checks every record before sending the script)
    bad = (SetEdge("ghost", "a", T(2), "rigid") if isinstance(store, SQLiteStore)
           else "not a change record")
    with pytest.raises(StoreError):
        store.write([AddFrame("b", "spatial"), SetEdge("w", "a", T(9), "rigid"), bad])
    assert _state(make_store().load()) == _state(before)


names = st.sampled_from(["w", "a", "b", "c"])


@st.composite
def batches(draw):
    out = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["frame", "static", "sample", "remove_edge", "remove"]))
        p, c = draw(names), draw(names)
        if kind == "frame":
            out.append(AddFrame(p, "spatial", draw(st.none() | st.sampled_from(["x", "y"]))))
        elif kind in ("static", "sample") and p != c:
            stamp = None if kind == "static" else draw(st.floats(0, 100, allow_nan=False))
            ttl = None if stamp is None else draw(st.none() | st.floats(0.5, 9))
            m = T(draw(st.floats(-9, 9)))
            out += [AddFrame(p, "spatial"), AddFrame(c, "spatial"),
                    SetEdge(p, c, m, "rigid") if stamp is None else sample(p, c, m, stamp, ttl)]
        elif kind == "remove_edge":
            out.append(RemoveEdge(p, c))
        elif kind == "remove":
            out.append(RemoveFrame(p))
    return out


@hsettings(max_examples=25)
@given(st.lists(batches(), min_size=1, max_size=8))
def test_sqlite_and_redis_keep_the_same_state(tmp_path_factory, redis_url, writes):
    """Any sequence of writes leaves the two engines with the same records."""
    sqlite = SQLiteStore(str(tmp_path_factory.mktemp("h") / "s.db"))
    redis_store = open_store(f"{redis_url.url}?prefix=h{next(_counter)}")
    try:
        for batch in writes:
            sqlite.write(batch)
            redis_store.write(batch)
        assert _state(redis_store.load()) == _state(sqlite.load())
    finally:
        sqlite.close()
        redis_store.close()


def test_a_graph_rebuilt_from_the_store_answers_the_same(make_store):
    store = make_store()
    g = FrameGraph(journal=store)
    g.set_transform("world", "robot", Transform.from_rpy([0.1, 0.2, 0.3], [1, 2, 3]))
    g.set_transform("robot", "arm", Transform.from_translation([0, 0, 1]), 5.0, ttl=3.0)
    g.add_frame("robot", description="mobile base")
    g.set_transforms([("robot", "cam", Transform.from_translation([0.1, 0, 0])),
                      ("cam", "tool", Transform.from_translation([0, 0.1, 0]))])
    g.remove_transform("cam", "tool")
    h = FrameGraph()
    h.apply_changes(make_store().load())
    assert [f.name for f in h.frames()] == [f.name for f in g.frames()]
    assert h.frame("robot").description == "mobile base"
    np.testing.assert_array_equal(h.lookup("world", "cam").matrix,
                                  g.lookup("world", "cam").matrix)
    np.testing.assert_array_equal(h.lookup("world", "arm").matrix,
                                  g.lookup("world", "arm").matrix)
    assert h.edge("robot", "arm").ttl == 3.0


def test_cleared_samples_are_kept_alike(tmp_path, redis_url):
    """(Records with ClearDynamic only.) Clearing the samples of dynamic edges leaves
    them dynamic and empty, in both engines."""
    from framegraph import changes

    clear = getattr(changes, "ClearDynamic", None)
    if clear is None:
        pytest.skip("this framegraph's records have no ClearDynamic")
    def edge(p, c, x, s=None):
        return SetEdge(p, c, T(x), "rigid") if s is None else sample(p, c, T(x), s)

    writes = [[AddFrame(n, "spatial") for n in ("w", "a", "b", "c")]
              + [edge("w", "a", 1, 10), edge("w", "b", 2, 20), edge("w", "c", 3)],
              [clear(tuple([("w", "a")]))], [edge("w", "b", 4, 30)], [clear()],
              [edge("w", "a", 5, 40)]]
    sqlite = SQLiteStore(str(tmp_path / "c.db"))
    redis_store = open_store(f"{redis_url.url}?prefix=c{next(_counter)}")
    try:
        for batch in writes:
            sqlite.write(batch)
            redis_store.write(batch)
            assert _state(redis_store.load()) == _state(sqlite.load())
    finally:
        sqlite.close()
        redis_store.close()


def test_robots_survive_a_restart_through_every_store(make_store):
    store = make_store()
    g = FrameGraph(journal=store)
    g.add_frame("world")
    add_robot(g, urdf_path("ur5_robot.urdf"), prefix="a/", parent="world",
              transform=Transform.from_translation([1, 0, 0]))
    add_robot(g, SMALL_URDF)
    add_robot(g, urdf_path("panda.urdf"))
    remove_robot(g, "panda")
    # 4.0 rad is more than pi from the last hint: a RobotJointHints record is written
    q = {"a/shoulder_pan_joint": 4.0, "a/elbow_joint": -2.5, "a/wrist_3_joint": 0.25}
    set_joint_positions(g, "a/ur5", q, stamp=20.0)
    expected = g.lookup("world", "a/ee_link").matrix
    store.close()  # a restart

    store2 = make_store()
    changes = store2.load()
    g2 = FrameGraph(journal=store2)
    g2.apply_changes(changes)
    restore(g2, changes)
    assert [r.name for r in robots(g2)] == ["a/ur5", "two_link"]
    r = robot(g2, "a/ur5")
    assert (r.parent, r.prefix, r.root) == ("world", "a/", "a/world")
    for name, value in q.items():  # read back from the stored joint edges and hints
        assert r.joint(name).position == pytest.approx(value, abs=1e-12)
        assert r.joint(name).stamp == 20.0
    np.testing.assert_allclose(g2.lookup("world", "a/ee_link").matrix, expected, atol=1e-12)
    set_joint_positions(g2, "a/ur5", {"a/elbow_joint": 0.0}, stamp=21.0)
    remove_robot(g2, "two_link")
    add_robot(g2, SMALL_URDF)  # added again: last in the order
    remove_robot(g2, "two_link")
    store2.close()
    assert [c.name for c in make_store().load() if type(c).__name__ == "AddRobot"] == \
        ["a/ur5"]
