"""FrameGraph under concurrent writers and readers.

Writers only ever make consistent states: the edges ``a -> b`` and ``b -> c`` are set
together (one ``set_transforms`` batch) to ``X`` and ``X^-1``, so ``T_a_c`` is the
identity in every state a reader can see, and so is the loop ``a -> b -> c`` closed by
the static ``a -> c = I``. Every thread has a bounded loop count and every join a
timeout, so a deadlock fails the test instead of hanging it.
"""

from __future__ import annotations

import threading

import numpy as np
from scipy.spatial.transform import Rotation

from framegraph import FrameGraph, FrameNotFoundError, NoPathError

JOIN_TIMEOUT = 120.0


def random_rigid(rng) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.uniform(-5.0, 5.0, 3)
    return m


def run_threads(targets):
    errors: list[BaseException] = []
    start = threading.Barrier(len(targets))

    def wrap(fn, seed):
        def body():
            try:
                start.wait(timeout=JOIN_TIMEOUT)
                fn(np.random.default_rng(seed))
            except BaseException as exc:  # collected and re-raised in the main thread
                errors.append(exc)
        return body

    threads = [threading.Thread(target=wrap(fn, i), daemon=True)
               for i, fn in enumerate(targets)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(JOIN_TIMEOUT)
    assert not any(t.is_alive() for t in threads), "a thread did not finish (deadlock?)"
    if errors:
        raise errors[0]


def test_readers_only_ever_see_consistent_states():
    g = FrameGraph(cache_duration=1e6, max_samples=64)
    g.set_transforms([("a", "b", np.eye(4)), ("b", "c", np.eye(4))])
    g.set_transform("a", "c", np.eye(4), role="redundant")  # a static loop closure
    g.set_transforms([("d", "e", np.eye(4), 0.0), ("e", "f", np.eye(4), 0.0)])
    g.set_transform("world", "a", np.eye(4))
    g.set_transform("world", "d", np.eye(4))
    counters = {"static": 0, "dynamic": 0, "reads": 0}
    lock = threading.Lock()
    n_writes, n_reads = 300, 300

    def static_writer(rng):
        for _ in range(n_writes):
            X = random_rigid(rng)
            g.set_transforms([("a", "b", X), ("b", "c", np.linalg.inv(X))])
            with lock:
                counters["static"] += 1

    def dynamic_writer(offset):
        def body(rng):
            for i in range(n_writes):
                X = random_rigid(rng)
                stamp = float(2 * i + offset)   # two writers interleave their stamps
                g.set_transforms([("d", "e", X, stamp), ("e", "f", np.linalg.inv(X), stamp)])
                with lock:
                    counters["dynamic"] += 1
        return body

    def other_writer(rng):
        for _ in range(n_writes):
            g.set_transform("world", "a", random_rigid(rng))
            g.set_transform("world", "d", random_rigid(rng))

    def reader(rng):
        for _ in range(n_reads):
            r1 = g.lookup("a", "c")
            assert r1.path in (("a", "c"), ("a", "b", "c"))
            np.testing.assert_allclose(r1.matrix, np.eye(4), atol=1e-9)
            r2 = g.lookup("d", "f")                 # latest common time of both edges
            np.testing.assert_allclose(r2.matrix, np.eye(4), atol=1e-9)
            assert r2.time is not None
            r3 = g.lookup("c", "a")
            np.testing.assert_allclose(r3.matrix, np.eye(4), atol=1e-9)
            # the loop a -> b -> c -> a closes in every state
            reports = g.check_consistency()
            assert len(reports) == 1
            assert reports[0].translation_error < 1e-9
            assert reports[0].rotation_error_deg < 1e-7
            g.lookup("world", "f")                  # crosses edges being written
            with lock:
                counters["reads"] += 1

    run_threads([static_writer, static_writer, dynamic_writer(0), dynamic_writer(1),
                 other_writer, reader, reader, reader])
    assert counters == {"static": 2 * n_writes, "dynamic": 2 * n_writes,
                        "reads": 3 * n_reads}
    assert g.edge("d", "e").samples == g.edge("e", "f").samples == 64
    assert g.edge("d", "e").last_stamp == g.edge("e", "f").last_stamp == 2.0 * n_writes - 1


def test_paired_lookups_see_the_pair_whole():
    """A reader composing a -> b and b -> c from one lookup never sees half a batch."""
    g = FrameGraph()
    g.set_transforms([("a", "b", np.eye(4)), ("b", "c", np.eye(4))])
    stop = threading.Event()

    def writer(rng):
        for _ in range(500):
            X = random_rigid(rng)
            g.set_transforms([("a", "b", X), ("b", "c", np.linalg.inv(X))])
        stop.set()

    def reader(rng):
        n = 0
        while not stop.is_set() and n < 20000:
            np.testing.assert_allclose(g.lookup("a", "c").matrix, np.eye(4), atol=1e-9)
            n += 1

    run_threads([writer, reader, reader])


def test_frames_come_and_go_while_others_look_up():
    g = FrameGraph()
    fixed = random_rigid(np.random.default_rng(99))
    g.set_transform("world", "base", fixed)
    tmp = random_rigid(np.random.default_rng(98))
    second = random_rigid(np.random.default_rng(97))

    def churn(rng):
        for i in range(300):
            g.set_transform("world", "tmp", tmp)
            g.set_transform("base", "tmp", second, role="redundant")  # a second measurement
            if i % 2:
                g.remove_transform("base", "tmp")
            g.remove_frame("tmp")

    def reader(rng):
        for _ in range(600):
            np.testing.assert_allclose(g.lookup("world", "base").matrix, fixed, atol=1e-12)
            try:
                res = g.lookup("world", "tmp")
            except (FrameNotFoundError, NoPathError):
                continue
            # whichever parents tmp has now, the fewest-edge route is world -> tmp
            assert res.path == ("world", "tmp")
            np.testing.assert_allclose(res.matrix, tmp, atol=1e-12)
            try:
                res = g.lookup("base", "tmp")
            except (FrameNotFoundError, NoPathError):
                continue
            if res.path == ("base", "tmp"):
                np.testing.assert_allclose(res.matrix, second, atol=1e-12)
            else:
                assert res.path == ("base", "world", "tmp")
                np.testing.assert_allclose(res.matrix, np.linalg.inv(fixed) @ tmp, atol=1e-9)

    run_threads([churn, reader, reader, reader])
    assert "tmp" not in g and g.edge_count == 1
    assert g.frames()[0].name == "base" and len(g) == 2


def test_listeners_and_journal_see_every_write_once():
    written, seen = [], []
    lock = threading.Lock()

    class Journal:
        def write(self, changes):
            with lock:
                written.append(len(changes))

    g = FrameGraph(journal=Journal(), cache_duration=1e6)
    g.subscribe(lambda v: seen.append(v))

    def writer(rng):
        for i in range(200):
            g.set_transform("w", f"f{int(rng.integers(0, 5))}", random_rigid(rng), float(i))

    run_threads([writer, writer, writer])
    assert len(written) == 600 and len(seen) == 600
    assert sorted(seen) == list(range(g.version - 599, g.version + 1))
