"""A store shared by many replicas: Redis (or Valkey), through redis-py.

Location ``redis://host:port/db`` (``rediss://`` for TLS; query options ``prefix`` (key
prefix, default ``framegraph``) and ``maxlen`` (stream bound, default 100000)).

What Redis holds, under the prefix ``p``:

* ``p:version`` -- the number of writes committed so far;
* the snapshot: ``p:frames`` (name -> frame record), ``p:descriptions``, ``p:edges``
  (edge -> record with the newest sample), ``p:stamps``, ``p:ttls`` and one set
  ``p:touch:<frame>`` of the edges at each frame;
* the robots: ``p:robots`` (name -> AddRobot record), ``p:robot_order`` (the order
  they were added in) and ``p:robot_hints`` (their joint hints);
* ``p:stream`` -- every write, in commit order: stream id ``<version>-0``, fields ``v``
  (the version) and ``c`` (the change records, JSON), trimmed to about ``maxlen``.

A write (:meth:`RedisStore.write`) is one Lua script (:mod:`._lua`), so it is atomic and
all or nothing; once the store is attached to a graph it is conditional on the version
the graph was validated against (:class:`~framegraph.errors.WriteConflictError` when
another replica wrote first; the graph re-validates and retries). The reply comes after
Redis executed it; with ``appendfsync always`` after it is fsync'd too.

An attached store (:meth:`RedisStore.attach`) loads a snapshot into the graph and then
follows the stream (:class:`~framegraph.store.follower.Follower`).
"""

from __future__ import annotations

import dataclasses
import json
import secrets
import threading
import urllib.parse

import numpy as np

from ..changes import (
    AddFrame,
    AddRobot,
    Change,
    RemoveEdge,
    RemoveFrame,
    RemoveRobot,
    RobotJointHints,
    SetEdge,
)
from ..errors import StoreError, WriteConflictError
from ._lua import WRITE
from .records import RECORD_TYPES, dumps_records, record_from_dict, record_to_dict

__all__ = ["RedisStore", "is_redis_url"]

APPLICATION = "framegraph"
SCHEMA_VERSION = 1
DEFAULT_MAXLEN = 100_000
CATCH_UP_TIMEOUT = 2.0  # seconds a writer waits for its follower after a conflict


_RECORDED = (AddFrame, SetEdge, RemoveEdge, RemoveFrame, AddRobot, RemoveRobot,
             RobotJointHints)


def _hints_prefix(robot: str) -> str:
    """The start of every ``p:robot_hints`` field of ``robot`` (``["robot","joint"]``)."""
    return json.dumps([robot, ""])[:-3]


# query options passed on to redis-py (TLS files and checks, the client's name); the
# others would change what the store relies on (decode_responses, retries, timeouts)
_PASSED_OPTIONS = ("client_name", "ssl_cert_reqs", "ssl_ca_certs", "ssl_ca_path",
                   "ssl_certfile", "ssl_keyfile", "ssl_check_hostname")


def _check_url(parts, query: dict, url: str) -> None:
    """Refuse what redis-py would misread or silently ignore in a store URL."""
    where = _redacted(url).split("?", 1)[0]  # (an option's value may be a secret)
    db = parts.path.strip("/")
    if db and not (db.isascii() and db.isdigit()):
        raise StoreError(f"store {where}: the database in the path must be a number "
                         f"(redis://host:port/0); got {db!r}", path=where)
    if "db" in query:
        raise StoreError(f"store {where}: give the database in the path "
                         "(redis://host:port/1), not as ?db=", path=where)
    twice = sorted(k for k, v in query.items() if len(v) > 1)
    if twice:
        raise StoreError(f"store {where}: option {twice[0]} is given twice", path=where,
                         option=twice[0])
    if query.get("prefix") == [""] or query.get("maxlen") == [""]:
        empty = "prefix" if query.get("prefix") == [""] else "maxlen"
        raise StoreError(f"store {where}: {empty} is empty", path=where, option=empty)
    tls = sorted(k for k in query if k.startswith("ssl_"))
    if tls and parts.scheme != "rediss":
        raise StoreError(f"store {where}: {tls[0]} is a TLS option; TLS is rediss://",
                         path=where, option=tls[0])
    unknown = sorted(set(query) - set(_PASSED_OPTIONS) - {"prefix", "maxlen"})
    if unknown:
        raise StoreError(f"store {where}: unknown option(s) {', '.join(unknown)}; a Redis "
                         f"store URL takes prefix, maxlen and {', '.join(_PASSED_OPTIONS)}",
                         path=where, option=unknown[0])


def is_redis_url(location: str) -> bool:
    """Whether ``location`` names a Redis store (``redis://`` or ``rediss://``).

    Examples
    --------
    >>> is_redis_url("redis://127.0.0.1:6379/0"), is_redis_url("framegraph.db")
    (True, False)
    """
    return location.startswith(("redis://", "rediss://"))


def _redacted(url: str) -> str:
    """``url`` without its password (``redis://:***@host``).

    Examples
    --------
    >>> _redacted("redis://:s3cret@db:6379/0"), _redacted("redis://db:6379/0")
    ('redis://:***@db:6379/0', 'redis://db:6379/0')
    """
    parts = urllib.parse.urlsplit(url)
    if parts.password is None:
        return url
    user = parts.username or ""
    host = parts.netloc.rpartition("@")[2]
    return urllib.parse.urlunsplit(parts._replace(netloc=f"{user}:***@{host}"))


def _edge_key(parent: str, child: str) -> str:
    return json.dumps([parent, child], separators=(",", ":"), ensure_ascii=False)


def _stamp_text(change: SetEdge) -> str:
    """The sample's stamp as text ('' for a static value): ``stamp_ns`` when records
    carry it, else ``stamp``."""
    stamp = getattr(change, "stamp_ns", None)
    if stamp is None:
        stamp = getattr(change, "stamp", None)
    return "" if stamp is None else repr(stamp)


class RedisStore:
    """A framegraph store in Redis, shared by every replica that opens the same URL.

    Parameters
    ----------
    url : str
        ``redis://host:port/db``, optionally ``?prefix=...&maxlen=...``.

    Raises :class:`~framegraph.errors.StoreError`, naming the URL, when Redis cannot be
    reached or its keys are not a framegraph store of a schema this version reads.

    Examples
    --------
    >>> store = RedisStore("redis://127.0.0.1:6379/0")  # doctest: +SKIP
    >>> store.write([AddFrame("world", "spatial")])     # doctest: +SKIP
    >>> store.load()                                     # doctest: +SKIP
    [AddFrame(name='world', kind='spatial', description=None)]
    """

    applies_writes = False  # the graph applies its own writes (see attach)
    group_commit = True  # one call carries many writes (framegraph._group)

    def __init__(self, url: str, *, create: bool = True):
        try:
            import redis
            from redis.backoff import NoBackoff
            from redis.retry import Retry
        except ImportError:  # pragma: no cover - redis is a dependency
            raise StoreError("the redis store needs the redis package: pip install "
                             "'redis[hiredis]'") from None
        self._redis_mod = redis
        parts = urllib.parse.urlsplit(url)
        query = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
        _check_url(parts, query, url)
        self.prefix = query.pop("prefix", ["framegraph"])[-1]
        try:
            self.maxlen = int(query.pop("maxlen", [str(DEFAULT_MAXLEN)])[-1])
            if self.maxlen < 1:
                raise ValueError
        except ValueError:
            raise StoreError(f"store {_redacted(url)}: maxlen must be a positive integer",
                             path=_redacted(url)) from None
        rest = urllib.parse.urlencode(query, doseq=True)
        self.url = urllib.parse.urlunsplit(parts._replace(query=rest))
        self.location = _redacted(url)  # for messages (and /health): never the password
        self._conn_args = dict(socket_timeout=10.0, socket_connect_timeout=3.0,
                               retry=Retry(NoBackoff(), 0), health_check_interval=0)
        try:
            # one command retried on a lost connection could commit a write twice: never
            self._r = redis.Redis.from_url(self.url, **self._conn_args)
        except (ValueError, redis.RedisError) as exc:
            raise StoreError(f"store {self.location} is not a usable Redis URL: {exc}",
                             path=self.location) from None
        p = self.prefix
        self.keys = {name: f"{p}:{name}" for name in (
            "meta", "version", "frames", "descriptions", "edges", "stamps", "ttls", "stream",
            "token", "cleared", "robots", "robot_order", "robot_hints")}
        self.touch_prefix = f"{p}:touch:"
        self._write_keys = [self.keys[k] for k in (
            "version", "frames", "descriptions", "edges", "stamps", "ttls", "stream", "token",
            "cleared", "robots", "robot_order", "robot_hints")]
        self._script = self._r.register_script(WRITE)
        self.epoch = self._check_or_create(create)
        # the store version the attached graph reflects (None: not attached, writes are
        # unconditional); read and changed only under the graph's write lock
        self._applied: int | None = None
        self.token = ""  # the token of the write at version _applied ('' unknown)
        self._seen = threading.Condition()
        self._conflict_version = 0
        self.follower = None
        self.graph = None

    # ------------------------------------------------------------------ set-up
    def _error(self, exc, doing: str) -> StoreError:
        return StoreError(f"could not {doing} Redis store {self.location}: {exc}",
                          path=self.location)

    def _check_or_create(self, create: bool = True) -> str:
        r = self._r
        try:
            if not create and not r.exists(self.keys["meta"]):
                raise StoreError(f"store {self.location} holds no framegraph store (no key "
                                 f"{self.keys['meta']}; another prefix?)", path=self.location)
            if create:
                r.hsetnx(self.keys["meta"], "application", APPLICATION)
                r.hsetnx(self.keys["meta"], "schema_version", str(SCHEMA_VERSION))
                r.hsetnx(self.keys["meta"], "epoch", secrets.token_hex(8))
            meta = {k.decode(): v.decode() for k, v in r.hgetall(self.keys["meta"]).items()}
        except self._redis_mod.RedisError as exc:
            raise self._error(exc, "open") from None
        if meta.get("application") != APPLICATION:
            raise StoreError(f"store {self.location}: key {self.keys['meta']} is not a "
                             f"framegraph store (application {meta.get('application')!r})",
                             path=self.location)
        try:
            version = int(meta.get("schema_version", "0"))
        except ValueError:
            raise StoreError(f"store {self.location} has an unreadable schema version "
                             f"{meta.get('schema_version')!r}", path=self.location) from None
        if version != SCHEMA_VERSION:
            raise StoreError(f"store {self.location} has schema version {version}; this "
                             f"framegraph reads {SCHEMA_VERSION}", path=self.location,
                             schema_version=version)
        return meta["epoch"]

    # ------------------------------------------------------------------ journal
    def _operations(self, changes: list[Change]) -> list[str]:
        ops: list[str] = []
        for c in changes:
            if isinstance(c, AddFrame):
                rec = record_to_dict(c)
                desc = rec.pop("description", None)
                ops += ["F", c.name, json.dumps(rec), "0" if desc is None else "1",
                        "" if desc is None else desc]
            elif isinstance(c, SetEdge):
                rec = record_to_dict(c)
                ttl = rec.pop("ttl", None)
                stamp = _stamp_text(c)
                ops += ["E", _edge_key(c.parent, c.child), c.parent, c.child,
                        json.dumps(rec, allow_nan=False), stamp,
                        "" if ttl is None or not stamp else repr(float(ttl))]
            elif isinstance(c, RemoveEdge):
                ops += ["R", _edge_key(c.parent, c.child), c.parent, c.child]
            elif isinstance(c, RemoveFrame):
                ops += ["X", c.name]
            elif type(c).__name__ == "ClearDynamic":  # (records that have it)
                edges = getattr(c, "edges", None)
                ops += ["C", "all"] if edges is None else \
                    ["C", str(len(edges)), *(_edge_key(p, ch) for p, ch in edges)]
            elif isinstance(c, AddRobot):
                ops += ["B", c.name, json.dumps(record_to_dict(c), allow_nan=False),
                        _hints_prefix(c.name)]
            elif isinstance(c, RemoveRobot):
                ops += ["Q", c.name, _hints_prefix(c.name)]
            elif isinstance(c, RobotJointHints):
                angles = sorted(c.positions.items())
                ops += ["J", c.name, str(len(angles))]
                for joint, angle in angles:
                    ops += [json.dumps([c.name, joint]), repr(float(angle))]
            else:
                raise StoreError(f"the Redis store cannot record a {type(c).__name__}")
        return ops

    def write(self, changes: list[Change]) -> None:
        """Commit ``changes`` as one transaction, or raise and commit nothing.

        Attached to a graph, the write is conditional on the version the graph holds
        (the caller holds the graph's write lock): :class:`WriteConflictError` when
        another replica wrote first. A :class:`StoreError` after the script was sent
        (a lost connection) leaves its outcome unknown; the follower applies it if it
        was committed.
        """
        if not changes:
            return
        for c in changes:
            if not isinstance(c, _RECORDED) and type(c).__name__ != "ClearDynamic":
                raise StoreError(f"the Redis store cannot record a {type(c).__name__}; "
                                 "nothing was written", path=self.location)
        token = secrets.token_hex(8)
        args = ["" if self._applied is None else str(self._applied), str(self.maxlen),
                self.touch_prefix, dumps_records(changes), token, *self._operations(changes)]
        try:
            ok, version = self._script(keys=self._write_keys, args=args)
        except self._redis_mod.RedisError as exc:
            raise StoreError(f"could not write to Redis store {self.location}: {exc}; the "
                             "write was not acknowledged (if Redis ran it before the "
                             "connection went, the replicas will show it: read before "
                             "writing it again)", path=self.location) from None
        if ok == -1:
            raise StoreError(f"Redis store {self.location}: the stream {self.keys['stream']} "
                             f"holds entries past version {version} (its keys were changed "
                             "outside framegraph); nothing was written", path=self.location)
        if not ok:
            with self._seen:
                self._conflict_version = max(self._conflict_version, int(version))
            raise WriteConflictError(
                f"another replica wrote to {self.location} first (version {version}, this "
                f"replica holds {self._applied})", version=int(version))
        if self._applied is not None:
            self._set_applied(int(version), token)  # the graph applies it on return

    def _set_applied(self, version: int, token: str = "") -> None:
        with self._seen:
            self._applied = version
            self.token = token
            self._seen.notify_all()

    def _gate_entry(self, version: int, token: str) -> bool:
        """Under the graph's write lock: whether stream entry ``version`` is still to be
        applied (not this replica's own write); if so, it counts as applied."""
        if self._applied is not None and version <= self._applied:
            return False
        self._set_applied(version, token)
        return True

    def _gate_snapshot(self, version: int, token: str, epoch: str | None = None) -> bool:
        """Under the graph's write lock: whether a snapshot of ``version`` is not older
        than a write this replica committed meanwhile; if so, it counts as applied (and
        its ``epoch`` is the store's from now: the ETag taken with it names both)."""
        if self._applied is not None and self._applied > version:
            return False
        if epoch is not None:
            self.epoch = epoch
        self._set_applied(version, token)
        return True

    def catch_up(self, timeout: float = CATCH_UP_TIMEOUT) -> None:
        """Wait (outside the graph's locks) until the follower applied every write up to
        the version the last conflict reported."""
        with self._seen:
            self._seen.wait_for(lambda: self._applied is None
                                or self._applied >= self._conflict_version, timeout)

    def position(self) -> tuple[int, str]:
        """``(version, token)`` of the write the attached graph reflects, read together
        (0 and '' before :meth:`attach`)."""
        with self._seen:
            return self._applied or 0, self.token

    @property
    def applied(self) -> int | None:
        """The store version the attached graph reflects (None before :meth:`attach`)."""
        return self._applied

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> tuple[int, list[Change], str, str]:
        """``(version, records, epoch, token)``: one consistent state (a MULTI/EXEC of
        reads); ``token`` is that of the write at ``version``."""
        k = self.keys
        try:
            pipe = self._r.pipeline(transaction=True)
            pipe.get(k["version"]).hgetall(k["frames"]).hgetall(k["descriptions"])
            pipe.hgetall(k["edges"]).hgetall(k["ttls"]).hget(k["meta"], "epoch")
            pipe.get(k["token"]).hgetall(k["cleared"]).hgetall(k["robots"])
            pipe.zrange(k["robot_order"], 0, -1).hgetall(k["robot_hints"])
            version, frames, descs, edges, ttls, epoch, token, cleared, robots, order, \
                hints = pipe.execute()
        except self._redis_mod.RedisError as exc:
            raise self._error(exc, "read") from None
        out: list[Change] = []
        for name in sorted(frames):
            rec = json.loads(frames[name])
            desc = descs.get(name)
            rec["description"] = None if desc is None else desc.decode()
            out.append(record_from_dict(rec))
        loaded = []
        for key in sorted(edges):
            rec = json.loads(edges[key])
            ttl = ttls.get(key)
            rec["ttl"] = None if ttl is None else float(ttl)
            if key in cleared:  # stamp 0, as the SQLite store loads a cleared edge
                rec["stamp_ns" if "stamp_ns" in rec else "stamp"] = 0
            c = record_from_dict(rec)
            if not (isinstance(c.matrix, np.ndarray) and c.matrix.shape in ((4, 4), (3, 4))):
                raise StoreError(f"store {self.location} holds an unreadable transform for "
                                 f"edge {c.parent} -> {c.child}", path=self.location)
            loaded.append(c)
        # tree edges before redundant ones (records that have roles), as SQLite loads them
        loaded.sort(key=lambda c: (getattr(c, "role", "tree") == "redundant", c.parent,
                                   c.child))
        out += loaded
        if cleared:  # dynamic edges whose samples were cleared: the edge, then the clear
            clear = RECORD_TYPES["ClearDynamic"]
            out.append(clear(tuple(tuple(json.loads(key)) for key in sorted(cleared))))
        out += _robot_records(robots, order, hints)  # after the edges their models read
        return int(version or 0), out, (epoch or b"").decode(), (token or b"").decode()

    def load(self) -> list[Change]:
        """The records that rebuild the stored graph: frames first, then edges."""
        return self.snapshot()[1]

    def version(self) -> int:
        """The number of writes committed to the store."""
        try:
            return int(self._r.get(self.keys["version"]) or 0)
        except self._redis_mod.RedisError as exc:
            raise self._error(exc, "read") from None

    # ------------------------------------------------------------------ replication
    def attach(self, graph) -> None:
        """Load the snapshot into ``graph`` (replacing what it holds), become its journal
        and follow the stream in a thread, so writes of other replicas reach it."""
        from .follower import Follower

        version, records, epoch, token = self.snapshot()
        graph.apply_replicated(records, replace=True,
                               gate=lambda: self._gate_snapshot(version, token))
        self.epoch = epoch
        self.graph = graph
        graph.journal = self
        graph.journal_position = self._applied  # (the ETag of the snapshot's state)
        self.follower = Follower(self, graph)
        self.follower.start()

    def new_connection(self, on_connect=None):
        """A separate Redis client (the follower's blocking reads use their own);
        ``on_connect(connection)``, if given, runs at each of its connects in place of
        redis-py's handshake and must call ``connection.on_connect()``."""
        return self._redis_mod.Redis.from_url(self.url, redis_connect_func=on_connect,
                                              **self._conn_args)

    def health(self) -> str | None:
        """None when the replica is in step with the store, else why it is not."""
        f = self.follower
        if f is None:
            return None
        if not f.is_alive() and not f.stopping:
            return "the replica's follower thread stopped: restart this replica"
        return f.problem

    def close(self) -> None:
        """Stop following and release the connections."""
        if self.follower is not None:
            self.follower.stop()
        self._r.close()


def _robot_records(robots: dict, order: list, hints: dict) -> list[AddRobot]:
    """The stored robots as AddRobot records, in the order they were added, each with
    its latest joint hints."""
    by_robot: dict[str, dict] = {}
    for field, angle in hints.items():
        name, joint = json.loads(field)
        by_robot.setdefault(name, {})[joint] = float(angle)
    out = []
    for name in order:
        rec = record_from_dict(json.loads(robots[name]))
        if by_robot.get(rec.name):
            rec = dataclasses.replace(rec, hints={**(rec.hints or {}), **by_robot[rec.name]})
        out.append(rec)
    return out
