"""The Redis store's replication inside one process: graphs attached to a real
redis-server (``appendfsync always``), each with its own connection and follower thread.

Conditional writes: a write validated against a version another writer has already
moved past is refused by Redis, and the graph re-validates and retries it on the newer
state (the other write is not lost, the retried one is not doubled).
"""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest
from redis_helpers import redis_server as started_redis
from redis_helpers import require_redis_server, short_follower_block  # noqa: F401
from robot_files import urdf_path

from framegraph.changes import AddFrame, SetEdge
from framegraph.errors import InvalidInputError, LimitExceededError, StoreError
from framegraph.graph import FrameGraph
from framegraph.robots import add_robot, remove_robot, robot, robots, set_joint_positions
from framegraph.store import open_store
from framegraph.store.follower import Follower
from framegraph.store.redis_store import RedisStore
from framegraph.transform import Transform

BOUND = 20.0  # seconds any wait may take (a bound, not an assertion)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    require_redis_server()
    with started_redis(tmp_path_factory.mktemp("redis")) as s:
        yield s


_n = iter(range(10**6))


@pytest.fixture
def url(server):
    return f"{server.url}?prefix=r{next(_n)}"


@pytest.fixture
def attached(url):
    made = []

    def make(**kwargs):
        store = open_store(url)
        graph = FrameGraph(**kwargs)
        store.attach(graph)
        made.append(store)
        return graph, store

    yield make
    for s in made:
        s.close()


def wait_until(predicate):
    deadline = time.monotonic() + BOUND
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.002)


def T(x):
    return Transform.from_translation([x, 0, 0])


def test_a_stale_write_is_refused_then_revalidated_and_retried(attached, url):
    a, sa = attached()
    b, sb = attached()
    a.set_transform("world", "x", T(1))
    wait_until(lambda: "x" in b)
    sb.follower.stop()  # b falls behind: it does not see the next write...
    other = RedisStore(url)
    other.write([AddFrame("y", "spatial"), SetEdge("world", "y", T(2).matrix, "rigid")])
    other.close()
    assert "y" not in b
    moved_to = other_version(url)

    def resume():  # ...until a new follower takes over
        time.sleep(0.3)
        sb.follower = Follower(sb, b)
        sb.follower.start()

    threading.Thread(target=resume).start()
    items = ((p, c, T(3)) for p, c in [("world", "y"), ("world", "z")])  # a generator
    assert b.set_transforms(items) == [False, True]  # validated on the state with y
    assert sb._conflict_version == moved_to  # (b's first attempt was refused)
    wait_until(lambda: "z" in a and a.edge("world", "y").transform == T(3))
    for g in (a, b):
        assert sorted(f.name for f in g.frames()) == ["world", "x", "y", "z"]
        np.testing.assert_array_equal(g.lookup("world", "y").matrix, T(3).matrix)
    assert sa.applied == sb.applied == other_version(url)


def other_version(url):
    s = RedisStore(url)
    try:
        return s.version()
    finally:
        s.close()


def test_a_limit_is_checked_against_every_replicas_writes(attached):
    a, _ = attached(max_edges=3)
    b, _ = attached(max_edges=3)
    a.set_transforms([("w", "a1", T(1)), ("w", "a2", T(2))])
    b.set_transform("w", "b1", T(3))  # the third edge: b validated on a's two
    wait_until(lambda: a.edge_count == 3)
    for g in (a, b):
        with pytest.raises(LimitExceededError):
            g.set_transform("w", "c", T(4))
    assert sorted(e.child for e in a.edges()) == sorted(e.child for e in b.edges())


def test_refused_writes_change_nothing_anywhere(attached, url):
    a, sa = attached()
    b, _ = attached()
    a.set_transform("world", "robot", T(1))
    before = other_version(url)
    with pytest.raises(InvalidInputError):
        a.set_transforms([("world", "cam", T(2)), ("robot", "robot", T(3))])
    assert other_version(url) == before == sa.applied
    wait_until(lambda: "robot" in b)
    assert "cam" not in a and "cam" not in b


def test_listeners_fire_for_replicated_writes_in_order(attached):
    a, _ = attached()
    b, _ = attached()
    seen = []
    b.subscribe(lambda v: seen.append(v))
    for i in range(20):
        a.set_transform("world", "arm", T(i), i / 10)  # (0.1 s apart: all in the window)
    wait_until(lambda: "arm" in b and b.edge("world", "arm").samples == 20)
    assert seen == sorted(seen) and len(seen) >= 20
    np.testing.assert_array_equal(b.lookup("world", "arm", 1.9).matrix, T(19).matrix)
    assert b.lookup("world", "arm", 0.95).matrix[0, 3] == pytest.approx(9.5)


def test_a_snapshot_resync_replaces_the_graph(attached, url):
    a, sa = attached()
    a.set_transform("world", "keep", T(1))
    b, sb = attached()
    b.apply_changes([AddFrame("stray", "spatial")])  # local only: not in the store
    assert "stray" in b
    sb.follower.stop()
    sb.follower = Follower(sb, b)
    sb.follower._resync("a test")  # what a gap does
    assert "stray" not in b and "keep" in b and sb.applied == sa.applied


def test_a_tampered_store_refuses_writes_and_changes_nothing(url):
    store = RedisStore(url)
    try:
        store.write([AddFrame("a", "spatial")])
        store._r.set(store.keys["version"], 0)  # the version key reset behind our back
        before = store.load()
        with pytest.raises(StoreError, match="past version 0"):
            store.write([AddFrame("b", "spatial"), AddFrame("a", "spatial", "changed")])
        assert store.load() == before
    finally:
        store.close()


def test_a_follower_reconnected_while_idle_checks_its_position_before_applying(tmp_path):
    """redis-py reconnects a pooled connection that the server closed while it sat idle,
    silently, before the next command. A follower held between two reads (here: applying
    an entry, the graph's write lock taken) while Redis restarts from an older dump and
    takes other writes under the same versions must notice the new connection and check
    its position: it resyncs, rather than applying the new store's entries on top of the
    write the store lost."""
    from redis_helpers import RedisServer

    require_redis_server()
    server = RedisServer(tmp_path / "redis", durable=False)
    server.start()
    stores = []
    try:
        def attach(graph):
            store = open_store(server.url)
            store.attach(graph)
            stores.append(store)
            return store

        replica, writer = FrameGraph(), FrameGraph()
        attach(replica)
        w = attach(writer)
        writer.set_transform("world", "kept", Transform.from_translation([1, 0, 0]))
        _wait(lambda: "kept" in replica)
        server.client().save()  # the dump Redis comes back from
        with replica._write_lock:  # the follower reads the next entry and waits here
            writer.set_transform("world", "lost", Transform.from_translation([2, 0, 0]))
            time.sleep(0.5)
            w.close()
            stores.remove(w)
            server.kill()
            server.start()
            other = FrameGraph()
            attach(other)
            for name in ("new0", "new1"):  # the versions the lost write had, and one more
                other.set_transform("world", name, Transform.from_translation([3, 0, 0]))
        _wait(lambda: "new0" in replica and "lost" not in replica)
        assert sorted(replica.frame_names()) == ["kept", "new0", "new1", "world"]
        assert stores[0].follower.resyncs == 1  # it had the lost write, and noticed
    finally:
        for s in stores:
            s.close()
        server.stop()


def _wait(predicate) -> None:
    deadline = time.monotonic() + BOUND
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_a_robot_added_on_one_replica_moves_on_the_others(attached, url):
    a, _ = attached()
    b, _ = attached()
    a.add_frame("world")
    add_robot(a, urdf_path("ur5_robot.urdf"), prefix="a/", parent="world")
    wait_until(lambda: [r.name for r in robots(b)] == ["a/ur5"])
    set_joint_positions(a, "a/ur5", {"a/shoulder_pan_joint": 4.0}, stamp=3.0)
    pan = lambda g: robot(g, "a/ur5").joint("a/shoulder_pan_joint")  # noqa: E731
    # its hint (a write of its own, after the sample's) comes along: 4, not 4 - 2 pi
    wait_until(lambda: pan(b).stamp == 3.0 and abs(pan(b).position - 4.0) < 1e-12)
    # B moves it too (its model was rebuilt from the records)
    set_joint_positions(b, "a/ur5", {"a/elbow_joint": 1.0}, stamp=4.0)
    wait_until(lambda: robot(a, "a/ur5").joint("a/elbow_joint").stamp == 4.0)
    c, _ = attached()  # a new replica loads the robot from the snapshot
    assert pan(c).position == pytest.approx(4.0, abs=1e-12)
    np.testing.assert_array_equal(c.lookup("world", "a/ee_link").matrix,
                                  a.lookup("world", "a/ee_link").matrix)
    remove_robot(b, "a/ur5")
    wait_until(lambda: robots(a) == [] and "a/ee_link" not in a)


@pytest.mark.parametrize(("query", "says"), [
    ("/0?foo=bar", "unknown option(s) foo"),
    ("/0?decode_responses=true", "unknown option(s) decode_responses"),
    ("/abc", "must be a number"),
    ("/0?db=1", "not as ?db="),
    ("/0?maxlen=0", "maxlen must be a positive integer"),
    ("/0?foo=", "unknown option(s) foo"),
    ("/0?prefix=", "prefix is empty"),
    ("/0?prefix=a&prefix=b", "option prefix is given twice"),
    ("/0?ssl_cert_reqs=none", "ssl_cert_reqs is a TLS option; TLS is rediss://"),
])
def test_a_store_url_redis_py_would_misread_is_refused_by_name(server, query, says):
    base = server.url.rsplit("/", 1)[0]  # redis://127.0.0.1:port
    with pytest.raises(StoreError, match=re.escape(says)):
        open_store(base + query)


def test_store_check_reads_a_redis_store_and_creates_nothing(server, url):
    import subprocess
    import sys

    from api_helpers import REPO

    cmd = [sys.executable, "-m", "framegraph", "store", "check", url]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode != 0 and "holds no framegraph store" in out.stderr
    assert server.client().keys(url.rsplit("prefix=", 1)[1] + ":*") == []  # nothing made
    store = open_store(url)
    store.write([AddFrame("world", "spatial"), AddFrame("tool", "spatial"),
                 SetEdge("world", "tool", T(1).matrix, "rigid")])
    store.close()
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "ok (2 frames, 1 edges, 0 robots, version 1)" in out.stdout


def test_a_replica_applies_replicated_writes_while_its_robots_are_busy(attached):
    """A local joint-state write holds the robots' lock, and on a conflict waits for its
    own follower to catch up: the follower must not wait for that lock (it did, and the
    write hung 100 s, its replica serving stale state meanwhile)."""
    from framegraph.robots import _registry

    a, _ = attached()
    b, _ = attached()
    a.add_frame("world")
    add_robot(a, urdf_path("ur5_robot.urdf"), prefix="a/", parent="world")
    wait_until(lambda: [r.name for r in robots(b)] == ["a/ur5"])
    with _registry(b).lock:  # as a joint-state write on B does
        set_joint_positions(a, "a/ur5", {"a/elbow_joint": 0.5}, stamp=2.0)
        a.set_transform("world", "elsewhere", T(1))
        wait_until(lambda: "elsewhere" in b)  # B's follower went on
    pan = lambda: robot(b, "a/ur5").joint("a/elbow_joint")  # noqa: E731
    wait_until(lambda: pan().stamp == 2.0 and abs(pan().position - 0.5) < 1e-12)


def test_the_robots_lock_applies_what_was_queued_while_it_was_held_in_order():
    """framegraph._model_lock.ModelLock: the follower queues and tries the lock; a holder
    applies what came meanwhile as it lets go (nothing is left behind, nothing reordered)."""
    from framegraph._model_lock import ModelLock

    lock, done = ModelLock(), []
    lock.drain = done.append
    held = threading.Event()
    go = threading.Event()

    def holder():
        with lock:
            held.set()
            go.wait(10)

    t = threading.Thread(target=holder)
    t.start()
    held.wait(10)
    for k in range(3):  # as replicated() does while a write holds the lock
        lock.pending.append(k)
        assert not lock.acquire(blocking=False)
    assert done == []
    go.set()
    t.join(10)
    assert done == [0, 1, 2] and not lock.pending
    lock.pending.append(3)
    assert lock.acquire(blocking=False)  # a free lock applies at once
    assert done == [0, 1, 2, 3]
    lock.release()
