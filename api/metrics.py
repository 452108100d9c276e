"""The service's Prometheus metrics: one :class:`ServiceMetrics` per application.

``GET /metrics`` (:mod:`framegraph_service.routers.metrics`) renders the application's registry in
the Prometheus text format. What is measured:

* requests: ``framegraph_http_requests_total{method, route, status}`` and the latency
  histogram ``framegraph_http_request_duration_seconds{method, route}`` (``route`` is the
  route's path template, e.g. ``/frames/{name:path}``, so frame names never become labels),
  counted by :class:`framegraph_service.observe.ObserveMiddleware`;
* open connections ``framegraph_open_connections{type}`` (HTTP requests in flight and open
  WebSockets, as the ASGI application sees them) and subscriptions
  ``framegraph_subscriptions{kind}`` (lookups waiting with ``wait``, and whatever else calls
  :func:`subscription`);
* the graph, read at scrape time: ``framegraph_frames``, ``framegraph_edges``,
  ``framegraph_dynamic_edges``, ``framegraph_stale_edges``, ``framegraph_robots``,
  ``framegraph_graph_version``, and per dynamic edge (at most ``metrics_max_edges`` of them)
  ``framegraph_edge_rate_hz``, ``framegraph_edge_age_seconds``, ``framegraph_edge_stale`` and
  ``framegraph_edge_delay_seconds`` (arrival wall clock minus the sample's stamp);
* the connection guard of ``framegraph serve`` (:mod:`framegraph_service.guard`):
  ``framegraph_connections`` and ``framegraph_connections_max`` (open HTTP connections and
  their cap), ``framegraph_connections_accepted_total``,
  ``framegraph_connections_closed_total{reason}`` (``timeout``, ``cap``),
  ``framegraph_connections_waiting`` (in the kernel's listen queue),
  ``framegraph_connections_accept_paused`` and
  ``framegraph_connections_accept_paused_seconds_total`` (accepting stopped at the cap);
* the store: ``framegraph_store_commit_seconds`` (histogram of journal commits),
  ``framegraph_store_commit_failures_total`` and ``framegraph_store_size_bytes``; with a
  store that groups commits (Redis), ``framegraph_store_group_calls_total`` and
  ``framegraph_store_group_writes_total`` (store calls of the group commit, and the
  writes they carried: their ratio is the mean group size).

Other parts of the service report to it with the functions here: :func:`note_write` after a
write (frame names for the request's log line, arrival delays for the edge metrics) and
:func:`subscription` around a subscription's lifetime.

One process: the registry lives in the process that serves (``framegraph serve`` runs one);
prometheus-client's multiprocess mode is not used.
"""

from __future__ import annotations

import bisect
import contextlib
import contextvars
import os
import threading
import time
from collections.abc import Iterable, Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, disable_created_metrics
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

from framegraph.names import normalize_frame_name

__all__ = ["ServiceMetrics", "metrics_of", "note_write", "subscription", "request_frames",
           "TimedJournal", "MAX_TRACKED_EDGES"]

disable_created_metrics()  # no *_created series: scrapes stay small

MAX_TRACKED_EDGES = 10_000   # arrival records kept (oldest dropped first)
_LATENCY_BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
                    2.5, 5.0, 10.0, 30.0)

# the frame names the current request wrote; set by ObserveMiddleware, appended by note_write
request_frames: contextvars.ContextVar[list[str] | None] = contextvars.ContextVar(
    "framegraph_request_frames", default=None)


def _names(item) -> tuple[str, str, Any, Any]:
    """``(parent, child, stamp, stamp_ns)`` of a write item (dict or tuple, as set_transforms)."""
    if isinstance(item, dict):
        return item["parent"], item["child"], item.get("stamp"), item.get("stamp_ns")
    parent, child = item[0], item[1]
    return parent, child, item[3] if len(item) > 3 else None, None


class _Arrivals:
    """Per edge: when its newest sample arrived, that sample's delay, and the worst delay."""

    def __init__(self, limit: int = MAX_TRACKED_EDGES):
        self._lock = threading.Lock()
        self._edges: dict[tuple[str, str], list[float]] = {}
        self.limit = limit

    def record(self, parent: str, child: str, stamp: float, now: float) -> None:
        key = (parent, child)
        delay = now - stamp
        with self._lock:
            rec = self._edges.pop(key, None)  # re-inserted: the dict stays in recency order
            if rec is None:
                rec = [now, delay, delay]
            else:
                rec[0], rec[1], rec[2] = now, delay, max(rec[2], delay)
            self._edges[key] = rec
            while len(self._edges) > self.limit:
                self._edges.pop(next(iter(self._edges)))

    def get(self, parent: str, child: str) -> list[float] | None:
        with self._lock:
            rec = self._edges.get((parent, child))
            return None if rec is None else list(rec)


class _RequestStats:
    """Request counts, latency histograms, open connections and auth failures.

    Updated by :class:`framegraph_service.observe.ObserveMiddleware` on the event loop (one thread,
    so plain ``+=`` suffices); read by the scrape in another thread from snapshots
    (``list(d.items())`` is one step under the GIL).
    """

    MAX_SERIES = 10_000   # bounded: routes are templates, but methods and statuses vary

    def __init__(self):
        self.counts: dict[tuple[str, str, int], int] = {}
        self.latency: dict[tuple[str, str], list] = {}   # [bucket counts..., sum, count]
        self.open = {"http": 0, "websocket": 0}
        self.auth_failures = 0

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        key = (method, route, status)
        n = self.counts.get(key)
        if n is None and len(self.counts) >= self.MAX_SERIES:
            key = (method, "<other>", status)
            n = self.counts.get(key)
        self.counts[key] = (n or 0) + 1
        hkey = (method, key[1])
        h = self.latency.get(hkey)
        if h is None:
            h = self.latency[hkey] = [0] * (len(_LATENCY_BUCKETS) + 1) + [0.0, 0]
        h[bisect.bisect_left(_LATENCY_BUCKETS, seconds)] += 1
        h[-2] += seconds
        h[-1] += 1
        if status == 401:
            self.auth_failures += 1

    def describe(self):
        return []

    def collect(self):
        from prometheus_client.core import CounterMetricFamily, HistogramMetricFamily

        requests = CounterMetricFamily("framegraph_http_requests", "HTTP requests answered.",
                                       labels=["method", "route", "status"])
        for (method, route, status), n in list(self.counts.items()):
            requests.add_metric([method, route, str(status)], n)
        yield requests
        latency = HistogramMetricFamily("framegraph_http_request_duration_seconds",
                                        "Time from a request's start to its response's end.",
                                        labels=["method", "route"])
        for (method, route), h in list(self.latency.items()):
            h = list(h)
            cumulative, buckets = 0, []
            for bound, n in zip((*_LATENCY_BUCKETS, float("inf")), h[:-2], strict=True):
                cumulative += n
                buckets.append(("+Inf" if bound == float("inf") else repr(float(bound)),
                                cumulative))
            latency.add_metric([method, route], buckets, h[-2])
        yield latency
        conns = GaugeMetricFamily("framegraph_open_connections", "Open HTTP requests and "
                                  "WebSockets.", labels=["type"])
        for kind, n in list(self.open.items()):
            conns.add_metric([kind], n)
        yield conns
        yield CounterMetricFamily("framegraph_auth_failures", "Requests refused for a "
                                  "missing or wrong token.", value=self.auth_failures)


class TimedJournal:
    """A journal wrapper that times each commit into the metrics (everything else forwarded)."""

    def __init__(self, journal, metrics: ServiceMetrics):
        self._journal = journal
        self._metrics = metrics

    def write(self, changes) -> None:
        start = time.perf_counter()
        try:
            self._journal.write(changes)
        except Exception:
            self._metrics.store_failures.inc()
            raise
        finally:
            self._metrics.store_commit.observe(time.perf_counter() - start)

    def __getattr__(self, name):
        return getattr(self._journal, name)


class _GraphCollector:
    """Graph-derived gauges, computed when Prometheus scrapes."""

    def __init__(self, owner: ServiceMetrics):
        self.owner = owner

    def describe(self):
        return []  # computed at scrape time: nothing to check at registration

    def collect(self):
        owner = self.owner
        graph = owner.graph
        if graph is None:
            return
        edges = graph.edges()
        dynamic = [e for e in edges if not e.static]
        stale = sum(1 for e in dynamic if e.stale)
        yield _gauge("framegraph_frames", "Frames in the graph.", len(graph))
        yield _gauge("framegraph_edges", "Edges in the graph.", len(edges))
        yield _gauge("framegraph_dynamic_edges", "Edges with time-stamped samples.", len(dynamic))
        yield _gauge("framegraph_stale_edges", "Dynamic edges older than their ttl.", stale)
        yield _gauge("framegraph_robots", "Robots loaded (from the robot registry, if any).",
                     owner.robot_count())
        yield _gauge("framegraph_graph_version", "The graph's version (one per applied write).",
                     graph.version)
        labels = ["parent", "child"]
        rate = GaugeMetricFamily("framegraph_edge_rate_hz", "Samples per second of a dynamic "
                                 "edge, over the history it keeps.", labels=labels)
        age = GaugeMetricFamily("framegraph_edge_age_seconds", "Seconds since the newest "
                                "sample of a dynamic edge arrived.", labels=labels)
        is_stale = GaugeMetricFamily("framegraph_edge_stale", "1 if the dynamic edge heard "
                                     "nothing for longer than its ttl.", labels=labels)
        delay = GaugeMetricFamily("framegraph_edge_delay_seconds", "Arrival wall clock minus "
                                  "the stamp of the edge's newest sample.", labels=labels)
        shown = dynamic[:owner.max_edges]
        for e in shown:
            key = [e.parent, e.child]
            if e.samples > 1 and e.last_stamp is not None and e.first_stamp is not None \
                    and e.last_stamp > e.first_stamp:
                rate.add_metric(key, (e.samples - 1) / (e.last_stamp - e.first_stamp))
            if e.age is not None:
                age.add_metric(key, e.age)
            is_stale.add_metric(key, 1.0 if e.stale else 0.0)
            rec = owner.arrivals.get(e.parent, e.child)
            if rec is not None:
                delay.add_metric(key, rec[1])
        yield from (rate, age, is_stale, delay)
        yield _gauge("framegraph_edge_series_omitted", "Dynamic edges left out of the per-edge "
                     "metrics (setting metrics_max_edges).", len(dynamic) - len(shown))
        group = getattr(graph, "_group_commit", None)
        if group is not None:
            yield CounterMetricFamily("framegraph_store_group_calls", "Store calls of the "
                                      "group commit.", value=group.calls)
            yield CounterMetricFamily("framegraph_store_group_writes", "Writes the group "
                                      "commit's store calls carried.", value=group.writes)
        size = owner.store_size()
        if size is not None:
            yield _gauge("framegraph_store_size_bytes", "Bytes of the store's files on disk.",
                         size)


class _ConnectionCollector:
    """The connection guard's figures (:mod:`framegraph_service.guard`), when it serves."""

    def __init__(self, owner: ServiceMetrics):
        self.owner = owner

    def describe(self):
        return []

    def collect(self):
        guard = getattr(self.owner.app_state, "connection_guard", None)
        if guard is None:
            return
        yield _gauge("framegraph_connections", "Open HTTP connections, those that have "
                     "not sent a byte yet included (WebSockets not counted).", guard.held)
        yield _gauge("framegraph_connections_max", "The cap on open connections (setting "
                     "max_connections, at most the file-descriptor limit less a reserve).",
                     guard.max_connections)
        closed = CounterMetricFamily("framegraph_connections_closed", "Connections the "
                                     "server closed: a header or body deadline passed "
                                     "(timeout), or a newcomer needed the room (cap).",
                                     labels=["reason"])
        closed.add_metric(["timeout"], guard.closed_by_timeout)
        closed.add_metric(["cap"], guard.closed_by_cap)
        yield closed
        yield CounterMetricFamily("framegraph_connections_accepted", "Connections accepted.",
                                  value=guard.accepted)
        yield _gauge("framegraph_connections_waiting", "Connections the kernel has "
                     "completed that wait to be accepted (listen queue; the server stops "
                     "accepting at the cap).", guard.waiting())
        yield _gauge("framegraph_connections_accept_paused", "1 while the server does not "
                     "accept (at the cap, or out of file descriptors), else 0.",
                     0 if guard.paused_since is None else 1)
        yield CounterMetricFamily("framegraph_connections_accept_paused_seconds",
                                  "Seconds the server did not accept (at the cap, or out "
                                  "of file descriptors).",
                                  value=guard.paused_seconds(time.monotonic()))


def _gauge(name: str, doc: str, value: float) -> GaugeMetricFamily:
    return GaugeMetricFamily(name, doc, value=value)


class ServiceMetrics:
    """The metrics of one application (its own registry, so apps never share counters).

    Examples
    --------
    >>> m = ServiceMetrics()
    >>> m.observe_request("GET", "/health", 200, 0.001)
    >>> b"framegraph_http_requests_total" in m.render()
    True
    """

    def __init__(self, graph=None, *, store_path: str | None = None, max_edges: int = 1000,
                 app_state=None):
        self.registry = CollectorRegistry(auto_describe=False)
        self._graph = graph
        self.store_path = store_path
        self.max_edges = max_edges
        self.app_state = app_state
        self.arrivals = _Arrivals()
        r = self.registry
        # the per-request figures are plain numbers updated on the event loop (the only
        # writer) and turned into metric families at scrape time: a few dict operations per
        # request instead of five locked prometheus-client increments
        self.http = _RequestStats()
        self.subscriptions = Gauge("framegraph_subscriptions", "Open subscriptions to graph "
                                   "changes.", ["kind"], registry=r)
        self.store_commit = Histogram("framegraph_store_commit_seconds", "Time of one store "
                                      "commit (journal write).", buckets=_LATENCY_BUCKETS,
                                      registry=r)
        self.store_failures = Counter("framegraph_store_commit_failures", "Store commits that "
                                      "failed (the write was refused).", registry=r)
        self.subscriptions.labels("lookup_wait")
        r.register(self.http)
        r.register(_GraphCollector(self))
        r.register(_ConnectionCollector(self))

    @property
    def graph(self):
        """The graph the application serves now (``app.state.graph`` once attached)."""
        state = self.app_state
        return getattr(state, "graph", self._graph) if state is not None else self._graph

    # ------------------------------------------------------------------ reporting
    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        """Count one answered request (call from the event loop only)."""
        self.http.observe(method, route, status, seconds)

    def record_arrivals(self, items: Iterable, now: float | None = None) -> None:
        now = time.time() if now is None else now
        for item in items:
            parent, child, stamp, stamp_ns = _names(item)
            if stamp_ns is not None:
                stamp = stamp_ns / 1e9
            if stamp is None:
                continue
            try:
                self.arrivals.record(normalize_frame_name(parent), normalize_frame_name(child),
                                     float(stamp), now)
            except Exception:  # a metric never fails a write that succeeded
                continue

    def robot_count(self) -> int:
        robots = getattr(self.app_state, "robots", None) if self.app_state is not None else None
        if robots is None and self.graph is not None and callable(getattr(self.graph, "robots",
                                                                          None)):
            robots = self.graph.robots()
        try:
            return len(robots) if robots is not None else 0
        except TypeError:
            return 0

    def store_size(self) -> int | None:
        path = self.store_path
        if not path or path == ":memory:" or "://" in path:
            return None
        total, seen = 0, False
        for suffix in ("", "-wal", "-shm"):
            with contextlib.suppress(OSError):
                total += os.path.getsize(path + suffix)
                seen = True
        return total if seen else None

    def render(self) -> bytes:
        from prometheus_client import generate_latest

        return generate_latest(self.registry)


# ---------------------------------------------------------------------- the functions
def metrics_of(app_or_request) -> ServiceMetrics | None:
    """The :class:`ServiceMetrics` of an application (or of a request's application)."""
    app = getattr(app_or_request, "app", app_or_request)
    state = getattr(app, "state", None)
    return getattr(state, "metrics", None)


def note_write(app_or_request, items: Iterable) -> None:
    """Report a write that succeeded: its frames go into the request's log line, its
    stamped samples into the edge delay metrics.

    ``items`` are what :meth:`~framegraph.FrameGraph.set_transforms` takes (dicts or
    tuples); frame names alone (strings) are logged only.
    """
    items = list(items)
    names = request_frames.get()
    if names is not None:
        for item in items:
            if isinstance(item, str):
                names.append(item)
            else:
                parent, child = _names(item)[:2]
                names.append(f"{parent}->{child}")
    m = metrics_of(app_or_request)
    if m is not None:
        m.record_arrivals([i for i in items if not isinstance(i, str)])


@contextlib.contextmanager
def subscription(app_or_request, kind: str) -> Iterator[None]:
    """Count a subscription (``framegraph_subscriptions{kind}``) while the block runs."""
    m = metrics_of(app_or_request)
    gauge = m.subscriptions.labels(kind) if m is not None else None
    if gauge is not None:
        gauge.inc()
    try:
        yield
    finally:
        if gauge is not None:
            gauge.dec()
