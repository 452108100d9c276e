"""Replicas sharing one Redis store: real ``python -m framegraph serve`` processes and a
real redis-server (``--appendonly yes --appendfsync always``) on free loopback ports.

* a write on one replica is visible on the others (propagation p50/p99 printed; only
  eventual visibility is asserted) and a ``wait`` on one replica is woken by a write on
  another; a replica reads its own write at once;
* concurrent writers on different replicas: the result is one a serial order of their
  acknowledged writes gives (an edge limit is never overrun, batches are never mixed);
* SIGKILL of a replica mid-stream: nothing acknowledged is lost, the others keep serving;
* SIGKILL of Redis mid-stream, then a restart: nothing acknowledged is lost, the replicas
  say ``degraded`` in ``/health`` while they wait and recover by themselves;
* a stream gap (a replica paused while the stream is trimmed past it) forces a resync
  that ends with identical graphs everywhere; so does a store that lost writes (no
  append-only file) and reused their versions.

``serve --workers`` has its own tests (tests/test_workers.py).

Every process is stopped in a ``finally``; every wait is bounded (bounds, not timing
assertions).
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import statistics
import threading
import time
from pathlib import Path

import httpx
import pytest
from api_helpers import ServerLaunch
from redis_helpers import RedisServer, require_redis_server
from redis_helpers import redis_server as started_redis
from test_durability import Op, State, Workload, _check_restart, _diff, _read_state

pytestmark = pytest.mark.server

CONVERGE_TIMEOUT = 30.0  # seconds for the replicas to agree (a bound, not an assertion)
HEALTH_TIMEOUT = 30.0


@pytest.fixture
def redis_server(tmp_path):
    require_redis_server()
    with started_redis(tmp_path / "redis") as server:
        yield server


class Replicas:
    """N replica processes on one store URL; each can be killed and restarted."""

    def __init__(self, tmp_path: Path, url: str, n: int, **settings):
        self.tmp_path, self.url, self.settings = tmp_path, url, settings
        self.stack = contextlib.ExitStack()
        self.procs: list = [None] * n
        self.urls: list = [None] * n
        self.clients: list = [None] * n
        try:
            self._start_together(range(n))
        except BaseException:
            self.close()
            raise

    def _launch(self, i: int) -> ServerLaunch:
        launch = ServerLaunch(self.tmp_path / f"replica{i}", store=self.url, **self.settings)
        self.stack.push(launch.__exit__)  # stopped by close(), entered or not
        return launch

    def _started(self, i: int, launch: ServerLaunch) -> None:
        proc, url = launch.__enter__()
        self.procs[i], self.urls[i] = proc, url
        self.clients[i] = self.stack.enter_context(httpx.Client(base_url=url, timeout=15.0))

    def _start_together(self, indexes) -> None:
        """Launch the replicas at once (a start is ~1.3 s, mostly imports), then wait
        for each to answer."""
        launches = [(i, self._launch(i)) for i in indexes]
        for i, launch in launches:
            self._started(i, launch)

    def start(self, i: int) -> None:
        self._started(i, self._launch(i))

    def kill(self, i: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.procs[i].pid, signal.SIGKILL)
        self.procs[i].wait(timeout=30)

    def logs(self, i: int) -> str:
        return "\n".join(p.read_text(errors="replace")
                         for p in sorted((self.tmp_path / f"replica{i}").glob("*.log")))

    def close(self) -> None:
        # SIGTERM to every replica first, so they shut down together (a Redis replica
        # takes ~0.8 s to stop: its follower's blocking read); the stack then waits for each
        for proc in self.procs:
            if proc is not None and proc.poll() is None:
                proc.terminate()
        self.stack.close()


@contextlib.contextmanager
def replicas(tmp_path, url, n=3, **settings):
    r = Replicas(tmp_path, url, n, **settings)
    try:
        yield r
    finally:
        r.close()


def _states(clients) -> list[State]:
    return [_read_state(c, after_restart=False) for c in clients]


def converge(clients, check=None, timeout: float = CONVERGE_TIMEOUT) -> State:
    """Wait until every replica holds the same state (and ``check(state)`` passes)."""
    deadline = time.monotonic() + timeout
    while True:
        states = _states(clients)
        same = all(s == states[0] for s in states[1:])
        ok = same
        if same and check is not None:
            try:
                check(states[0])
            except AssertionError:
                ok = False
        if ok:
            return states[0]
        if time.monotonic() > deadline:
            if not same:
                pytest.fail("the replicas did not converge:\n"
                            + "\n".join(f"replica {i} vs 0:\n{_diff(s, states[0])}"
                                        for i, s in enumerate(states[1:], 1)))
            check(states[0])
        time.sleep(0.05)


def _health(client) -> dict:
    r = client.get("/health")
    assert r.status_code == 200, r.text
    return r.json()


def wait_health(client, status: str, contains: str = "") -> dict:
    deadline = time.monotonic() + HEALTH_TIMEOUT
    while True:
        h = _health(client)
        if h["status"] == status and contains in h.get("reason", ""):
            return h
        if time.monotonic() > deadline:
            pytest.fail(f"/health never said {status!r} ({contains!r}); last: {h}")
        time.sleep(0.02)


def _edge_x(client, parent, child):
    r = client.get("/transforms", params={"parent": parent, "child": child})
    return r.json()["matrix"][0][3] if r.status_code == 200 else None


def _put(client, parent, child, x, **extra):
    return client.put("/transforms", json={"parent": parent, "child": child,
                                           "translation": [x, 0.0, 0.0],
                                           "rotation": {"rpy": [0.0, 0.0, 0.0]}, **extra})


# ----------------------------------------------------------------------------- visibility
def test_a_write_on_one_replica_is_seen_on_the_others(tmp_path, redis_server):
    with replicas(tmp_path, redis_server.url) as rs:
        c = rs.clients
        lags = []
        for i in range(60):
            w = i % 3
            r = _put(c[w], "world", "probe", float(i))
            assert r.status_code in (200, 201), r.text
            acked = time.perf_counter()
            # read-your-writes: the writing replica answers with the new value at once
            assert _edge_x(c[w], "world", "probe") == float(i)
            for o in (w + 1) % 3, (w + 2) % 3:
                deadline = time.monotonic() + CONVERGE_TIMEOUT
                while _edge_x(c[o], "world", "probe") != float(i):
                    assert time.monotonic() < deadline, f"replica {o} never saw write {i}"
                    time.sleep(0.0005)
                lags.append(time.perf_counter() - acked)
        lags.sort()
        p50 = statistics.median(lags) * 1e3
        p99 = lags[int(0.99 * (len(lags) - 1))] * 1e3
        print(f"\npropagation after the ack, including one HTTP read: p50 {p50:.2f} ms, "
              f"p99 {p99:.2f} ms over {len(lags)} reads (loaded machine)")
        converge(c)


def test_a_wait_on_one_replica_is_woken_by_a_write_on_another(tmp_path, redis_server):
    with replicas(tmp_path, redis_server.url, n=2) as rs:
        a, b = rs.clients
        answer = {}

        def waiter():
            answer["r"] = b.get("/lookup", params={"target": "world", "source": "late",
                                                   "wait": 20.0}, timeout=30.0)

        t = threading.Thread(target=waiter)
        t.start()
        time.sleep(0.3)  # (the lookup is waiting by now, or comes after the write: same)
        assert _put(a, "world", "late", 4.5).status_code == 201
        t.join(timeout=40)
        r = answer["r"]
        assert r.status_code == 200, r.text
        assert r.json()["matrix"][0][3] == 4.5


def test_a_long_poll_holds_whichever_replica_answers_it(tmp_path, redis_server):
    """Behind a balancer each read may reach another replica: the ETag of GET /transforms
    names the shared store's state, so a conditional read with wait holds on any of them
    (it answered 200 at once, the whole body, when each replica had a tag of its own)."""
    with replicas(tmp_path, redis_server.url, n=2) as rs:
        a, b = rs.clients
        assert _put(a, "world", "polled", 1.0).status_code == 201
        converge(rs.clients)
        tags = {c.get("/transforms").headers["etag"] for c in (a, b)}
        assert len(tags) == 1
        rs.kill(1)
        rs.start(1)  # a replica just started (nothing written since) has it too
        b = rs.clients[1]
        assert b.get("/transforms").headers["etag"] in tags
        tag = tags.pop()
        t = time.monotonic()
        r = b.get("/transforms", params={"wait": 1.0}, headers={"If-None-Match": tag})
        assert r.status_code == 304 and time.monotonic() - t >= 0.9  # held, then unchanged
        answer = {}

        def poll():
            answer["r"] = b.get("/transforms", params={"wait": 20.0},
                                headers={"If-None-Match": tag}, timeout=30.0)

        th = threading.Thread(target=poll)
        th.start()
        time.sleep(0.3)
        assert _put(a, "world", "polled", 2.0).status_code == 200  # a write on the other
        th.join(timeout=40)
        r = answer["r"]
        assert r.status_code == 200 and r.headers["etag"] != tag
        assert r.headers["etag"] == a.get("/transforms").headers["etag"]


# ----------------------------------------------------------------------------- concurrency
RIG = [("rig", f"rig/r{j}") for j in range(4)]


def test_concurrent_writers_on_different_replicas_serialize(tmp_path, redis_server):
    """Each writer adds new edges until the edge limit refuses them, and rewrites a
    4-edge batch with its own (writer, count). In any serial order the graph ends with
    exactly max_edges edges, the acknowledged ones, and one whole batch on the rig."""
    max_edges = 40
    with replicas(tmp_path, redis_server.url, max_edges=max_edges) as rs:
        assert rs.clients[0].post("/transforms/batch", json={"transforms": [
            {"parent": p, "child": ch, "translation": [-1.0, -1.0, 0.0],
             "rotation": {"rpy": [0, 0, 0]}} for p, ch in RIG]}).status_code == 200
        acked_edges, refused_edges, acked_batches = set(), set(), set()
        lock = threading.Lock()
        errors = []

        def writer(tid: int, url: str):
            refusals = 0
            with httpx.Client(base_url=url, timeout=30.0) as client:
                for k in range(60):
                    if refusals >= 3:
                        break
                    try:
                        child = f"w{tid}/{k}"
                        r = _put(client, "world", child, float(k))
                        with lock:
                            if r.status_code == 201:
                                acked_edges.add(("world", child))
                            elif r.status_code in (413, 503):  # the limit; lost races
                                refused_edges.add(("world", child))
                                refusals += r.status_code == 413
                            else:
                                errors.append(r.text)
                        r = client.post("/transforms/batch", json={"transforms": [
                            {"parent": p, "child": ch, "translation": [float(tid), float(k),
                                                                       float(j)],
                             "rotation": {"rpy": [0, 0, 0]}} for j, (p, ch) in enumerate(RIG)]})
                        with lock:
                            if r.status_code == 200:
                                acked_batches.add((float(tid), float(k)))
                            elif r.status_code != 503:
                                errors.append(r.text)
                    except Exception as exc:  # surfaced below
                        errors.append(repr(exc))

        threads = [threading.Thread(target=writer, args=(t, rs.urls[t % 3])) for t in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=300)
        assert not errors, errors[:5]

        def check(state: State):
            edges = set(state.edges)
            assert len(edges) == max_edges, f"{len(edges)} edges, the limit is {max_edges}"
            assert acked_edges <= edges, f"acknowledged edges lost: {acked_edges - edges}"
            assert not (refused_edges & edges), f"refused edges present: {refused_edges & edges}"
            rows = [state.edges[k][1] for k in RIG]
            tags = {(m[0][3], m[1][3]) for m in rows}
            assert len(tags) == 1, f"the rig holds a mix of batches: {tags}"
            assert [m[2][3] for m in rows] == [0.0, 1.0, 2.0, 3.0]
            assert tags <= acked_batches, f"the rig holds an unacknowledged batch {tags}"

        converge(rs.clients, check)
        assert refused_edges, "the limit was never reached"


# ----------------------------------------------------------------------------- SIGKILL
def _stream_until(client, state: State, work: Workload, kill, seed: int):
    """Write until a write fails; once 10 writes are acknowledged, ``kill()`` fires from
    a timer thread a random moment later. Returns (acked ops, the op in flight or None)."""
    acked: list[Op] = []
    timer = None
    deadline = time.monotonic() + 60.0
    try:
        while time.monotonic() < deadline:
            if timer is None and len(acked) >= 10:
                timer = threading.Timer(random.Random(seed).uniform(0.05, 0.5), kill)
                timer.start()
            op = work.next(state)
            try:
                r = client.request(op.method, op.url, json=op.body)
            except httpx.TransportError:
                return acked, op
            if r.status_code == 503:
                return acked, op
            assert 200 <= r.status_code < 300, \
                f"{op} was refused with {r.status_code}: {r.text}"
            op.apply(state)
            acked.append(op)
        return acked, None
    finally:
        if timer is not None:
            timer.join()


def test_kill_a_replica_mid_stream(tmp_path, redis_server):
    with replicas(tmp_path, redis_server.url) as rs:
        state, work = State(), Workload(seed=16)
        work.start_cycle(state)
        stop = threading.Event()
        served = []

        def reader():  # replica 1 keeps serving while replica 0 dies
            while not stop.is_set():
                served.append(rs.clients[1].get("/health").status_code)
                time.sleep(0.01)

        t = threading.Thread(target=reader)
        t.start()
        try:
            acked, inflight = _stream_until(rs.clients[0], state, work,
                                            lambda: rs.kill(0), seed=5)
        finally:
            stop.set()
            t.join()
        assert rs.procs[0].returncode == -signal.SIGKILL
        assert len(acked) >= 10 and inflight is not None
        assert served and set(served) == {200}
        observed = converge(rs.clients[1:],
                            lambda s: _check_restart(s, state, inflight))
        # replica 0 restarts on the same store: everything acknowledged is there
        rs.start(0)
        after = _read_state(rs.clients[0], after_restart=True)
        assert after == observed, _diff(after, observed)


def test_kill_redis_mid_stream_and_restart_it(tmp_path, redis_server):
    with replicas(tmp_path, redis_server.url) as rs:
        state, work = State(), Workload(seed=61)
        work.start_cycle(state)
        acked, inflight = _stream_until(rs.clients[0], state, work, redis_server.kill,
                                        seed=61)
        assert len(acked) >= 10 and inflight is not None, (len(acked), inflight)
        for c in rs.clients:  # every replica says why it is behind, and keeps serving
            h = wait_health(c, "degraded", "waiting for Redis")
            assert h["frames"] >= 1
        r = _put(rs.clients[1], "world", "offline", 1.0)
        assert r.status_code == 503 and r.json()["error"]["code"] == "store_error", r.text
        redis_server.start()  # same directory: the append-only file comes back
        for c in rs.clients:
            wait_health(c, "ok")
        observed = converge(rs.clients, lambda s: _check_restart(s, state, inflight))
        assert ("world", "offline") not in observed.edges
        # and writing works again, on every replica
        assert _put(rs.clients[2], "world", "back", 2.0).status_code == 201

        def back(s: State):
            assert s.edges[("world", "back")][1][0][3] == 2.0

        converge(rs.clients, back)


# ----------------------------------------------------------------------------- stream gap
def test_a_stream_gap_forces_a_resync(tmp_path, redis_server):
    url = f"{redis_server.url}?maxlen=20"
    with replicas(tmp_path, url) as rs:
        a, _b, c = rs.clients
        assert _put(a, "world", "base", 0.0).status_code == 201
        converge(rs.clients)
        os.kill(rs.procs[2].pid, signal.SIGSTOP)  # replica 2 falls behind
        try:
            for i in range(400):  # the stream is trimmed to about 20 entries meanwhile
                r = a.post("/transforms/batch", json={"transforms": [
                    {"parent": "world", "child": f"g{i % 7}", "translation": [float(i), 0, 0],
                     "rotation": {"rpy": [0, 0, 0]}},
                    {"parent": "odom", "child": "wheel", "translation": [0, float(i), 0],
                     "rotation": {"rpy": [0, 0, 0]}, "stamp": 100.0 + i}]})
                assert r.status_code == 200, r.text
            assert redis_server.client().xlen("framegraph:stream") < 400
            assert a.delete("/transforms", params={"parent": "world",
                                                   "child": "g3"}).status_code == 204
            assert a.put("/frames/g1", json={"description": "seen"}).status_code in (200, 201)
        finally:
            os.kill(rs.procs[2].pid, signal.SIGCONT)
        state = converge(rs.clients)
        assert ("world", "g3") not in state.edges and state.frames["g1"][1] == "seen"
        assert state.edges[("odom", "wheel")][1] == 499.0
        assert _health(c)["status"] == "ok"
        assert "a stream gap" in rs.logs(2), rs.logs(2)[-2000:]


# ----------------------------------------------------------------------------- lost writes
def test_a_store_that_lost_writes_makes_a_replica_resync(tmp_path):
    """Redis without its append-only file comes back from an older dump and takes new
    writes under the versions a paused replica had applied: the replica notices (the
    entry of its version is not the write it applied) and resyncs to the store's state."""
    require_redis_server()
    server = RedisServer(tmp_path / "redis", durable=False)
    server.start()
    try:
        with replicas(tmp_path, server.url, n=1) as rs:
            (c,) = rs.clients
            for i in range(2):
                assert _put(c, "world", f"kept{i}", float(i)).status_code == 201
            server.client().save()  # the dump the restart comes back from
            for i in range(2):
                assert _put(c, "world", f"lost{i}", float(i)).status_code == 201
            os.kill(rs.procs[0].pid, signal.SIGSTOP)
            try:
                server.kill()
                server.start()
                from framegraph.graph import FrameGraph
                from framegraph.store import open_store
                from framegraph.transform import Transform

                other = open_store(server.url)  # another replica writes meanwhile
                g = FrameGraph()
                other.attach(g)
                for i in range(3):
                    g.set_transform("world", f"new{i}", Transform.from_translation([i, 0, 0]))
                other.close()
            finally:
                os.kill(rs.procs[0].pid, signal.SIGCONT)

            def check(state: State):
                assert sorted(c for _, c in state.edges) == \
                    ["kept0", "kept1", "new0", "new1", "new2"]

            converge([c], check)
            assert "lost writes" in rs.logs(0), rs.logs(0)[-2000:]
    finally:
        server.stop()
