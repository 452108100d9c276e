"""Group commit (:mod:`framegraph._group`) on a real redis-server (``appendfsync always``).

In one process: graphs attached to the store by their own connections, written by many
threads at once. The writes share store calls (fewer calls than writes), every one of
them lands on every replica, a bad write in a shared call is refused alone with its own
error and leaves nothing behind, and two replicas writing at once still agree.

In real processes: ``python -m framegraph serve`` replicas written by many concurrent
HTTP clients, each PUT creating its own edge; after a SIGKILL of the replica, and after a
SIGKILL (and restart) of Redis, every acknowledged edge is there.

Every wait is bounded (a bound, not a timing assertion).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import threading
import time

import httpx
import pytest
from api_helpers import server_process
from redis_helpers import RedisServer, require_redis_server, short_follower_block  # noqa: F401
from redis_helpers import redis_server as started_redis

from framegraph.errors import EdgeKindConflictError, LimitExceededError, ParentConflictError
from framegraph.graph import FrameGraph
from framegraph.store import open_store
from framegraph.transform import Transform

BOUND = 30.0  # seconds any wait may take


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    require_redis_server()
    with started_redis(tmp_path_factory.mktemp("redis")) as s:
        yield s


_n = iter(range(10**6))


@pytest.fixture
def attached(server):
    url = f"{server.url}?prefix=g{next(_n)}"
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


def T(x):
    return Transform.from_translation([x, 0, 0])


def wait_until(predicate, what: str):
    deadline = time.monotonic() + BOUND
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def x_of(graph, parent, child):
    return float(graph.lookup(parent, child).transform.matrix[0, 3])


def run_threads(target, n: int) -> list:
    """``target(j)`` in ``n`` threads started together; their exceptions, if any."""
    errors, start = [], threading.Barrier(n)

    def body(j):
        start.wait()
        try:
            target(j)
        except Exception as exc:  # noqa: BLE001 - reported by the test
            errors.append(exc)

    threads = [threading.Thread(target=body, args=(j,)) for j in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(BOUND)
    return errors


# ----------------------------------------------------------------------------- in process
def test_concurrent_writes_share_store_calls_and_all_land(attached):
    a, store = attached()
    b, _ = attached()
    a.set_transform("world", "odom", T(0))
    before, group = store.version(), a._group_commit
    calls0, writes0 = group.calls, group.writes
    threads, writes = 40, 25

    def writer(j):
        for i in range(writes):
            a.set_transform("odom", f"c{j}", T(i), 1000.0 + i / 10)

    assert run_threads(writer, threads) == []
    calls, done = group.calls - calls0, group.writes - writes0
    assert done == threads * writes
    assert calls < done  # writes shared calls
    assert store.version() - before == calls  # one stream entry per call
    for g in (a, b):
        wait_until(lambda g=g: all(
            f"c{j}" in g and x_of(g, "odom", f"c{j}") == writes - 1 for j in range(threads)),
            "every write on both replicas")
        assert all(len(g.samples("odom", f"c{j}")) == writes for j in range(threads))
    fresh = FrameGraph()
    fresh.apply_changes(store.load())
    assert sorted(e.child for e in fresh.edges()) == sorted(e.child for e in a.edges())


def test_a_bad_write_in_a_shared_call_is_refused_alone(attached):
    a, _ = attached()
    b, _ = attached()
    a.set_transform("world", "fixed", T(1))  # static: a stamped write onto it conflicts
    a.set_transform("world", "arm", T(1))
    calls0, writes0 = a._group_commit.calls, a._group_commit.writes
    n = 20
    outcomes = {}

    def writer(j):
        items = [("world", f"new{j}", T(j)),
                 ("world", "fixed", T(2), 5.0) if j % 2 else ("world", f"more{j}", T(j))]
        try:
            outcomes[j] = a.set_transforms(items)
        except (EdgeKindConflictError, ParentConflictError) as exc:
            outcomes[j] = exc

    # hold the write lock so the writers queue up behind one leader: then the queue goes
    # to the store as one call with good and bad writes mixed
    with a._write_lock:
        threads = [threading.Thread(target=writer, args=(j,)) for j in range(n)]
        for t in threads:
            t.start()
        wait_until(lambda: len(a._group_commit._queue) == n - 1, "the writers to queue")
    for t in threads:
        t.join(BOUND)
    group = a._group_commit
    assert group.calls - calls0 <= 2 and group.writes - writes0 == n // 2
    for j in range(n):
        if j % 2:
            err = outcomes[j]
            assert isinstance(err, EdgeKindConflictError), err
            # numbered as the write sent its items, not as the shared call held them
            assert str(err).startswith("transforms[1] (world -> fixed)"), str(err)
            assert f"new{j}" not in a  # nothing of a refused write
        else:
            assert outcomes[j] == [True, True]
            assert x_of(a, "world", f"more{j}") == j
    wait_until(lambda: all(f"new{j}" in b for j in range(0, n, 2)), "the good writes on b")
    assert not any(f"new{j}" in b for j in range(1, n, 2))
    assert sorted(e.child for e in b.edges()) == sorted(e.child for e in a.edges())


def test_two_replicas_writing_at_once_agree(attached):
    a, _ = attached(max_edges=100)
    b, _ = attached(max_edges=100)
    acked, refused = [], []

    def writer(j):
        g = (a, b)[j % 2]
        for i in range(15):
            g.set_transform("world", "shared", T(100 * j + i))  # one edge, both replicas
            try:
                g.set_transform("world", f"own{j}_{i}", T(i))
            except LimitExceededError:
                refused.append(f"own{j}_{i}")
                return
            acked.append(f"own{j}_{i}")

    assert run_threads(writer, 16) == []

    def state(g):
        return sorted((e.child, x_of(g, "world", e.child)) for e in g.edges())

    wait_until(lambda: a.version == b.version and state(a) == state(b), "the replicas to agree")
    assert a.edge_count == 100 and len(acked) == 99  # the limit held across both replicas
    assert all(name in a and name in b for name in acked)
    assert not any(name in a for name in refused)


# ----------------------------------------------------------------------------- processes
CLIENTS = 24


def _flood(url: str, tag: str, stop: threading.Event, acked: list) -> None:
    """``CLIENTS`` threads, each PUTting new edges odom -> <tag><j>/<i> until a write
    fails or ``stop``; each acknowledged edge goes to ``acked``."""

    def client(j):
        with httpx.Client(base_url=url, timeout=15.0) as c:
            i = 0
            while not stop.is_set():
                child = f"{tag}{j}/{i}"
                try:
                    r = c.put("/transforms", json={
                        "parent": "odom", "child": child, "translation": [i, 0, 0],
                        "rotation": {"rpy": [0, 0, 0]}})
                except httpx.TransportError:
                    return
                if r.status_code == 503:
                    return
                assert r.status_code == 201, r.text
                acked.append(child)
                i += 1

    threads = [threading.Thread(target=client, args=(j,)) for j in range(CLIENTS)]
    for t in threads:
        t.start()
    return threads


def _missing(client, names) -> list[str]:
    r = client.get("/frames")
    assert r.status_code == 200, r.text
    body = r.json()
    frames = body["frames"] if isinstance(body, dict) else body
    have = {f["name"] for f in frames}
    return [n for n in names if n not in have]


def _wait_all(client, names) -> None:
    deadline = time.monotonic() + BOUND
    while (missing := _missing(client, names)):
        assert time.monotonic() < deadline, f"{len(missing)} acknowledged edges lost: " \
            f"{missing[:5]}"
        time.sleep(0.1)


def _kill_while_flooding(url: str, tag: str, kill) -> list[str]:
    acked, stop = [], threading.Event()
    threads = _flood(url, tag, stop, acked)
    try:
        deadline = time.monotonic() + BOUND
        while len(acked) < 200:  # a few hundred acknowledged, many in flight: now
            assert time.monotonic() < deadline, "the flood did not start"
            time.sleep(0.01)
        kill()
    finally:
        stop.set()
        for t in threads:
            t.join(BOUND)
    return list(acked)


@pytest.mark.server
def test_acknowledged_writes_survive_kill_9_of_the_replica_and_of_redis(tmp_path):
    require_redis_server()
    redis = RedisServer(tmp_path / "redis")
    redis.start()
    with contextlib.ExitStack() as stack:
        stack.callback(redis.stop)
        procs = []
        for i in range(2):
            proc, url = stack.enter_context(server_process(tmp_path / f"r{i}",
                                                           store=redis.url))
            procs.append((proc, url))
        (p0, url0), (_p1, url1) = procs
        other = stack.enter_context(httpx.Client(base_url=url1, timeout=15.0))
        assert other.put("/transforms", json={"parent": "world", "child": "odom",
                                              "translation": [0, 0, 0]}).status_code == 201

        def kill_replica():
            os.kill(p0.pid, signal.SIGKILL)
            p0.wait(BOUND)

        acked = _kill_while_flooding(url0, "k", kill_replica)
        assert p0.returncode == -signal.SIGKILL
        _wait_all(other, acked)  # replica 1 holds every write replica 0 acknowledged

        acked2 = _kill_while_flooding(url1, "r", redis.kill)
        redis.start()  # the append-only file (fsync'd before every ack) comes back
        deadline = time.monotonic() + BOUND
        while other.get("/health").json()["status"] != "ok":
            assert time.monotonic() < deadline, "replica 1 never came back in step"
            time.sleep(0.05)
        _wait_all(other, acked + acked2)
        metrics = other.get("/metrics").text  # the flood's writes shared store calls
        calls, writes = (float(re.search(rf"^framegraph_store_group_{what}_total (\S+)$",
                                         metrics, re.M).group(1)) for what in ("calls", "writes"))
        assert writes >= len(acked2) and 0 < calls <= writes
        # and a replica started now, from the store alone, holds them all too
        _proc, url2 = stack.enter_context(server_process(tmp_path / "r2", store=redis.url))
        with httpx.Client(base_url=url2, timeout=15.0) as fresh:
            _wait_all(fresh, acked + acked2)
