"""Durability of the real service: SIGKILL mid-stream, restart, and refusal of bad stores.

(a) A client streams writes (static edges, dynamic samples, batches, frames, removals) to
``python -m framegraph serve`` on a store file and records every write that got a 2xx
answer; another thread SIGKILLs the server while writes are in flight. After a restart
on the same file the graph must be exactly the acknowledged state, or that state plus the
one write that was in flight at the kill, applied whole (so a batch is all there or not
at all). The kill/restart cycle is repeated a few times. The same test runs on the SQLite store
and on a Redis store (a real redis-server with ``appendfsync always`` that stays up while
the server, one replica of it, is killed).

(b) A corrupt, truncated or foreign store file, or one written by a newer schema, makes
the service exit non-zero with one line on stderr that names the file (no traceback).

Every server is a subprocess killed in a ``finally``; every wait is bounded.
"""

from __future__ import annotations

import contextlib
import copy
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from api_helpers import free_port, server_process

from framegraph.graph import FrameGraph
from framegraph.stamps import to_ns
from framegraph.store import SCHEMA_VERSION, SQLiteStore
from framegraph.transform import Transform
from framegraph.wire import transform_from_wire

pytestmark = pytest.mark.server

REPO = Path(__file__).resolve().parent.parent
START_TIMEOUT = 60.0  # seconds for a server to answer /health (bound, not an assertion)
EXIT_TIMEOUT = 60.0  # seconds for a refused start to exit
STREAM_BOUND = 60.0  # seconds one write stream may last at most
KILL_CYCLES = 3


# ----------------------------------------------------------------------------- processes
def _env() -> dict[str, str]:
    """The parent's environment without FRAMEGRAPH_* settings, the repository importable."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _serve_cmd(store: Path, port: int) -> list[str]:
    return [sys.executable, "-m", "framegraph", "serve", "--host", "127.0.0.1",
            "--port", str(port), "--store", str(store)]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=30)


def _server(store: Path | str, logs: Path):
    """The real server on ``store``: ``(proc, base_url)`` once /health answers."""
    return server_process(logs, store=store)


# ----------------------------------------------------------------------------- the model
def _freeze(matrix) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in matrix)


@dataclass
class State:
    """What the graph holds, as far as the store keeps it."""

    frames: dict[str, tuple[str, str | None]] = field(default_factory=dict)
    # (parent, child) -> ("static", matrix) | ("dynamic", newest stamp, matrix)
    edges: dict[tuple[str, str], tuple] = field(default_factory=dict)

    def touch(self, name: str) -> None:
        self.frames.setdefault(name, ("spatial", None))

    def set_edge(self, parent: str, child: str, matrix: tuple, stamp: float | None,
                 replace: bool = False) -> None:
        self.touch(parent)
        self.touch(child)
        key = (parent, child)
        old = self.edges.get(key)
        if stamp is not None:  # stamps are whole nanoseconds: the service answers those
            stamp = to_ns(stamp) / 1e9
        if replace:  # the edge written anew, history dropped
            self.edges[key] = ("static", matrix) if stamp is None else \
                ("dynamic", stamp, matrix)
        elif stamp is None:
            self.edges[key] = ("static", matrix)
        elif old is not None and old[0] == "dynamic" and stamp < old[1]:
            pass  # an older sample: the newest stays the newest
        else:
            self.edges[key] = ("dynamic", stamp, matrix)

    def newest_stamp(self, key) -> float | None:
        e = self.edges.get(key)
        return e[1] if e is not None and e[0] == "dynamic" else None


def _expected_matrix(item: dict) -> tuple:
    body = {k: v for k, v in item.items()
            if k not in ("parent", "child", "stamp", "ttl", "replace")}
    return _freeze(transform_from_wire(body).matrix)


@dataclass
class Op:
    kind: str
    method: str
    url: str
    body: dict | None
    items: list[dict] = field(default_factory=list)  # edges set (PUT /transforms, batch)
    frame: tuple[str, str, str] | None = None  # (name, kind, description)
    removed: tuple[str, str] | None = None

    def apply(self, state: State) -> None:
        for it in self.items:
            state.set_edge(it["parent"], it["child"], _expected_matrix(it), it.get("stamp"),
                           it.get("replace", False))
        if self.frame is not None:
            name, kind, description = self.frame
            state.frames[name] = (kind, description)
        if self.removed is not None:
            del state.edges[self.removed]

    def __str__(self) -> str:
        return f"{self.method} {self.url} {self.body}"


RIG = [("rig", f"rig/r{j}") for j in range(4)]


class Workload:
    """A seeded stream of writes; each cycle starts with one write of every kind."""

    KINDS = ("static", "dynamic", "batch", "frame", "delete")
    WEIGHTS = (25, 35, 15, 10, 15)

    def __init__(self, seed: int):
        self.rng = random.Random(seed)
        self.clock = 1000.0
        self.batch = 0
        self.revision = 0
        self.first_round: list[str] = []

    def start_cycle(self, state: State) -> None:
        stamps = [e[1] for e in state.edges.values() if e[0] == "dynamic"]
        self.clock = max([self.clock, *stamps])
        self.batch = max([self.batch, *(_rig_batch(state) or [0])])
        self.first_round = list(self.KINDS)

    def _vec(self, scale: float = 5.0) -> list[float]:
        return [self.rng.uniform(-scale, scale) for _ in range(3)]

    def _static_item(self) -> dict:
        child = f"s{self.rng.randrange(6)}"
        # (replace: the edge may have turned dynamic; a kind change must be asked for)
        if self.rng.random() < 0.5:
            m = Transform.from_rpy(self._vec(3.0), self._vec()).matrix.tolist()
            return {"parent": "world", "child": child, "matrix": m, "replace": True}
        return {"parent": "world", "child": child, "translation": self._vec(),
                "rotation": {"rpy": self._vec(3.0)}, "replace": True}

    def _dynamic_item(self, state: State, key=None) -> dict:
        if key is None:
            key = ("odom", f"d{self.rng.randrange(4)}") if self.rng.random() < 0.85 else \
                ("world", f"s{self.rng.randrange(6)}")  # a static edge turning dynamic
        turning = key[0] == "world"  # a static edge turning dynamic: replace, asked for
        newest = state.newest_stamp(key)
        if newest is not None and not turning and self.rng.random() < 0.25:
            stamp = newest - 0.5  # out of order, inside the cache window: not the newest
        else:
            self.clock += 0.01
            stamp = self.clock
        q = [self.rng.gauss(0, 1) for _ in range(4)]
        norm = sum(v * v for v in q) ** 0.5
        q = [v / norm for v in q]
        item = {"parent": key[0], "child": key[1], "translation": self._vec(),
                "rotation": {"quaternion": dict(zip("xyzw", q, strict=True))},
                "stamp": stamp}
        if turning:
            item["replace"] = True
        return item

    def next(self, state: State) -> Op:
        if self.first_round:
            kind = self.first_round.pop(0)
        else:
            kind = self.rng.choices(self.KINDS, self.WEIGHTS)[0]
        if kind == "delete":
            keys = sorted(k for k in state.edges if k[0] != "rig")
            if keys:
                parent, child = self.rng.choice(keys)
                return Op("delete", "DELETE", f"/transforms?parent={parent}&child={child}",
                          None, removed=(parent, child))
            kind = "static"
        if kind == "static":
            item = self._static_item()
            return Op(kind, "PUT", "/transforms", item, items=[item])
        if kind == "dynamic":
            item = self._dynamic_item(state)
            return Op(kind, "PUT", "/transforms", item, items=[item])
        if kind == "batch":
            self.batch += 1
            n = float(self.batch)
            items = [{"parent": p, "child": c, "translation": [n, float(j), 0.5],
                      "rotation": {"rpy": [0.0, 0.0, 0.1 * j]}}
                     for j, (p, c) in enumerate(RIG)]
            items.append({"parent": "rig", "child": f"bat/{self.batch}",
                          "matrix": [[1, 0, 0, n], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]})
            items.append(self._dynamic_item(state, ("rig", "rig/dyn")))
            return Op(kind, "POST", "/transforms/batch", {"transforms": items}, items=items)
        self.revision += 1
        name = f"lab/f{self.rng.randrange(5)}"
        desc = f"revision {self.revision}"
        return Op("frame", "PUT", f"/frames/{name}", {"kind": "spatial", "description": desc},
                  frame=(name, "spatial", desc))


def _rig_batch(state: State) -> list[int]:
    """The batch number each rig edge carries (its x translation)."""
    return [int(state.edges[k][1][0][3]) for k in RIG if k in state.edges]


# ----------------------------------------------------------------------------- reading back
def _read_state(client: httpx.Client, *, after_restart: bool) -> State:
    r = client.get("/frames")
    assert r.status_code == 200, r.text
    frames = {f["name"]: (f["kind"], f.get("description")) for f in r.json()["frames"]}
    r = client.get("/transforms")
    assert r.status_code == 200, r.text
    edges = {}
    for e in r.json()["transforms"]:
        m = _freeze(e["matrix"])
        key = (e["parent"], e["child"])
        if e["static"]:
            edges[key] = ("static", m)
        else:
            edges[key] = ("dynamic", e["last_stamp"], m)
            if after_restart:  # the store keeps the newest sample of a dynamic edge
                assert e["samples"] == 1 and e["first_stamp"] == e["last_stamp"], e
    return State(frames, edges)


def _diff(observed: State, expected: State, limit: int = 12) -> str:
    out = []
    for what, a, b in (("frame", observed.frames, expected.frames),
                       ("edge", observed.edges, expected.edges)):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a:
                out.append(f"missing {what} {k}: expected {b[k]}")
            elif k not in b:
                out.append(f"unexpected {what} {k}: {a[k]}")
            elif a[k] != b[k]:
                out.append(f"{what} {k}: got {a[k]}, expected {b[k]}")
    return "\n".join(out[:limit]) + (f"\n... {len(out) - limit} more" if len(out) > limit else "")


def _check_restart(observed: State, acked: State, inflight: Op | None) -> None:
    candidates = [acked]
    if inflight is not None:
        with_inflight = copy.deepcopy(acked)
        inflight.apply(with_inflight)
        candidates.append(with_inflight)
    batches = _rig_batch(observed)
    assert len(batches) in (0, len(RIG)) and len(set(batches)) <= 1, \
        f"a batch is half there: rig edges carry batches {batches}"
    if batches and batches[0] > 0:
        assert ("rig", f"bat/{batches[0]}") in observed.edges, \
            f"batch {batches[0]} is half there: its bat/{batches[0]} edge is missing"
    if observed in candidates:
        return
    pytest.fail(f"after the restart the graph is neither the acknowledged state nor that "
                f"state plus the write in flight ({inflight}).\nAgainst the acknowledged "
                f"state:\n{_diff(observed, acked)}")


# ----------------------------------------------------------------------------- (a) SIGKILL
def _stream(client: httpx.Client, state: State, work: Workload, proc: subprocess.Popen,
            rng: random.Random) -> tuple[list[str], Op | None, bool]:
    """Write until the server dies; SIGKILL it from a timer thread after the first round.

    Returns (kinds of the writes acknowledged, the write in flight at the kill or None,
    whether the kill fired).
    """
    acked: list[str] = []
    fired = threading.Event()

    def kill():
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGKILL)
        fired.set()

    timer: threading.Timer | None = None
    deadline = time.monotonic() + STREAM_BOUND
    try:
        while time.monotonic() < deadline:
            if timer is None and not work.first_round:
                # every kind of write has been acknowledged once: arm the kill
                timer = threading.Timer(rng.uniform(0.05, 0.6), kill)
                timer.daemon = True
                timer.start()
            op = work.next(state)
            try:
                r = client.request(op.method, op.url, json=op.body)
            except httpx.TransportError:
                return acked, op, fired.is_set()
            assert 200 <= r.status_code < 300, \
                f"{op} was refused with {r.status_code}: {r.text}"
            op.apply(state)
            acked.append(op.kind)
            if op.kind in ("static", "dynamic"):
                e = r.json()
                key = (op.items[0]["parent"], op.items[0]["child"])
                assert _freeze(e["matrix"]) == state.edges[key][-1], (op, e)
        return acked, None, fired.is_set()
    finally:
        if timer is not None:
            timer.cancel()
            timer.join(timeout=10)


@pytest.fixture(params=["sqlite", "redis"])
def store_location(request, tmp_path):
    """The store the server runs on: an SQLite file, or a real redis-server (AOF with
    ``appendfsync always``) that stays up while the server is killed and restarted."""
    if request.param == "sqlite":
        yield tmp_path / "s.db"
        return
    from redis_helpers import RedisServer, require_redis_server

    require_redis_server()
    server = RedisServer(tmp_path / "redis")
    server.start()
    try:
        yield server.url
    finally:
        server.stop()


def test_acknowledged_writes_survive_sigkill(tmp_path, store_location):
    store = store_location
    state = State()
    inflight: Op | None = None
    work = Workload(seed=20240611)
    rng = random.Random(7)
    total = 0
    kinds_acked: set[str] = set()
    for cycle in range(KILL_CYCLES + 1):
        with _server(store, tmp_path / f"run{cycle}") as (proc, url), \
                httpx.Client(base_url=url, timeout=10.0) as client:
            observed = _read_state(client, after_restart=True)
            _check_restart(observed, state, inflight)
            state = observed  # the in-flight write is now settled, one way or the other
            if cycle == KILL_CYCLES:
                break
            work.start_cycle(state)
            acked, inflight, fired = _stream(client, state, work, proc, rng)
            kinds_acked |= set(acked)
            total += len(acked)
            assert fired, "the write stream ended before the server was killed"
            proc.wait(timeout=30)
            assert proc.returncode == -signal.SIGKILL
    assert kinds_acked == set(Workload.KINDS)
    assert total > 0
    assert state.edges and state.frames


# ----------------------------------------------------------------------------- (b) refusals
@pytest.fixture(scope="module")
def filled_store(tmp_path_factory) -> Path:
    """A closed store file holding a few hundred frames and static edges (many pages)."""
    path = tmp_path_factory.mktemp("filled") / "base.db"
    store = SQLiteStore(str(path))
    graph = FrameGraph(journal=store)
    rng = random.Random(1)
    try:
        for i in range(300):
            T = Transform.from_rpy([rng.uniform(-3, 3) for _ in range(3)],
                                   [rng.uniform(-9, 9) for _ in range(3)])
            graph.set_transform("world", f"cal/f{i}", T)
            graph.add_frame(f"cal/f{i}", description=f"calibrated frame number {i}")
    finally:
        store.close()
    assert not Path(f"{path}-wal").exists() or Path(f"{path}-wal").stat().st_size == 0
    return path


def _refused(store: Path) -> str:
    """Run the server on ``store``; it must exit non-zero with one line naming the file."""
    before = store.read_bytes() if store.exists() else None
    proc = subprocess.Popen(_serve_cmd(store, free_port()), cwd=REPO, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)
    try:
        try:
            out, err = proc.communicate(timeout=EXIT_TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the server started on a bad store {store} instead of refusing it")
    finally:
        _stop(proc)
    assert proc.returncode not in (0, None), (proc.returncode, err)
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
    assert str(store) in lines[0] or str(store.resolve()) in lines[0], lines[0]
    if before is not None:
        assert store.read_bytes() == before, "refusing the store modified it"
    return lines[0]


def test_overwritten_middle_is_refused(filled_store, tmp_path):
    bad = tmp_path / "overwritten.db"
    shutil.copyfile(filled_store, bad)
    size = bad.stat().st_size
    offset = (size // 2 // 4096) * 4096
    junk = random.Random(3).randbytes(8192)
    with open(bad, "r+b") as f:
        f.seek(offset)
        f.write(junk)
    line = _refused(bad)
    assert "corrupt" in line or "malformed" in line, line


@pytest.mark.parametrize("keep", ["half", "header", "last-page"])
def test_truncated_store_is_refused(filled_store, tmp_path, keep):
    bad = tmp_path / f"truncated-{keep}.db"
    shutil.copyfile(filled_store, bad)
    size = bad.stat().st_size
    os.truncate(bad, {"half": size // 2, "header": 100, "last-page": size - 1000}[keep])
    _refused(bad)


def test_not_a_store_is_refused(tmp_path):
    bad = tmp_path / "notes.db"
    bad.write_text("these are my lab notes, not a database\n" * 200)
    _refused(bad)


def test_other_sqlite_database_is_refused(tmp_path):
    bad = tmp_path / "other.db"
    db = sqlite3.connect(bad)
    db.execute("CREATE TABLE measurements (x REAL)")
    db.commit()
    db.close()
    line = _refused(bad)
    assert "not a framegraph store" in line, line


def _set_schema_version(path: Path, value: str) -> None:
    db = sqlite3.connect(path)
    with db:
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (value,))
    db.close()


def test_newer_schema_is_refused(filled_store, tmp_path):
    newer = tmp_path / "newer.db"
    shutil.copyfile(filled_store, newer)
    _set_schema_version(newer, str(SCHEMA_VERSION + 1))
    line = _refused(newer)
    assert f"schema version {SCHEMA_VERSION + 1}" in line, line
    assert f"({SCHEMA_VERSION})" in line, line


def test_unreadable_schema_version_is_refused(filled_store, tmp_path):
    odd = tmp_path / "odd-version.db"
    shutil.copyfile(filled_store, odd)
    _set_schema_version(odd, "two")
    line = _refused(odd)
    assert "schema version" in line, line


def test_a_new_store_is_in_wal_mode(tmp_path):
    path = tmp_path / "new.db"
    SQLiteStore(str(path)).close()
    db = sqlite3.connect(path)
    try:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        db.close()


def test_store_survives_a_clean_restart(filled_store, tmp_path):
    """Control for the refusals: the same file, undamaged, serves its 300 edges."""
    good = tmp_path / "good.db"
    shutil.copyfile(filled_store, good)
    with _server(good, tmp_path / "logs") as (_proc, url):
        health = httpx.get(f"{url}/health", timeout=10.0).json()
    assert health["edges"] == 300 and health["frames"] == 301
